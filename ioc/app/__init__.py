"""The application on top of the library: command line, configurations, problem specs,
benchmark tasks, synthetic demonstrations, experiments and plots.

Nothing in the library below (``dynamics``, ``costs``, ``solvers``, ``learn``, ``align``,
``data``) imports this package.
"""
