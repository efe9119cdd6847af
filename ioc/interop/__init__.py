"""Bridges to other optimal-control libraries.

:mod:`ioc.interop.crocoddyl`: ``from_crocoddyl(shooting_problem)`` builds the ioc ``Problem`` of
a Crocoddyl problem (same dynamics, features and weights) and ``to_crocoddyl(fit,
shooting_problem)`` writes learned weights back (the ``croc`` extra). Import the submodule
itself: this package imports nothing, so that Crocoddyl is loaded only when it is used.
"""
