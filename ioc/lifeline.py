"""Child processes that end when their parent dies, even by ``SIGKILL``.

A killed parent runs no cleanup, so its pool workers and servers would live on. A process
started by ``ioc`` therefore watches its parent: :func:`exit_with_parent` starts a daemon
thread that checks the parent's process id every :data:`POLL` seconds and ends the process as
soon as it changes (the orphan was re-parented to init or a subreaper). It is the initializer
of the command line's worker pools; for a program that is not ours (the MeshCat server) this
file is also a launcher that needs nothing but the standard library, so that the child does not
import ``ioc``::

    python -u path/to/ioc/lifeline.py PARENT_PID MODULE [ARGS...]

runs ``python -m MODULE ARGS...`` under the same watch.
"""

from __future__ import annotations

import os
import runpy
import signal
import sys
import threading
import time

POLL = 0.25
"""Seconds between two checks of the parent (a test asks for no child after 5 s)."""


def exit_with_parent(parent: int, *, ignore_interrupts: bool = True) -> None:
    """Ends this process when ``parent`` is no longer its parent.

    Args:
        parent: Process id of the parent (``os.getpid()`` in the parent, passed to the child).
        ignore_interrupts: Ignore ``SIGINT`` here: Ctrl-C in a terminal reaches the whole
            process group, and the parent, not each child, reports it and shuts the work down.
    """
    if ignore_interrupts:
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(POLL)
        os._exit(1)  # no cleanup: the parent that would have collected the results is gone

    if os.getppid() != parent:  # died before we started watching
        os._exit(1)
    threading.Thread(target=watch, name="ioc-lifeline", daemon=True).start()


def _main(argv: list[str]) -> None:
    parent, module, *args = argv
    exit_with_parent(int(parent), ignore_interrupts=False)
    sys.argv = [module, *args]
    runpy.run_module(module, run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    _main(sys.argv[1:])
