"""Progress of long steps: a bar on a terminal, a line every few seconds otherwise.

On a terminal :class:`Progress` draws a ``tqdm`` bar. When standard error is a file or a pipe
(a log, CI, ``nohup``) a bar's carriage returns are noise, and silence looks like a hang, so a
background thread writes one plain line every :data:`INTERVAL` seconds instead, with the count,
the latest figures and the elapsed time, also while a long iteration is still running.

Iterative algorithms that may stop early (a fit, EM) have no meaningful total: their bar counts
iterations and their rate without an estimated time to ``max_iter``. Only a known amount of work
(the cells of an experiment) gets a total and an ETA.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import IO

INTERVAL = 5.0
"""Seconds between two progress lines when not on a terminal."""


class Progress:
    """Progress of one step (module docstring); a context manager.

    Args:
        description: What is running (``"fit"``, ``"experiment"``).
        unit: What is counted (``"iterations"``, ``"cells"``).
        total: The amount of work, or None when it may end early.
        initial: Work already done (resumed cells).
        stream: Where to write; standard error by default.
        interval: Seconds between two lines when ``stream`` is not a terminal.
    """

    def __init__(
        self,
        description: str,
        unit: str,
        *,
        total: int | None = None,
        initial: int = 0,
        stream: IO[str] | None = None,
        interval: float = INTERVAL,
    ) -> None:
        self.description, self.unit, self.total = description, unit, total
        self.count, self.figures = initial, ""
        self.stream = sys.stderr if stream is None else stream
        self.start = time.monotonic()
        self._bar = None
        self._stop = threading.Event()
        self._thread = None
        if _is_terminal(self.stream):
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=initial, desc=description, unit=f" {unit}",
                             leave=False, file=self.stream)  # fmt: skip
        else:
            self._thread = threading.Thread(
                target=self._report, args=(interval,), name="ioc-progress", daemon=True
            )
            self._thread.start()

    def update(self, n: int = 1, **figures: object) -> None:
        """Counts ``n`` more units; ``figures`` (e.g. ``loss="1.2e-3"``) are shown beside."""
        self.count += n
        if figures:
            self.figures = ", ".join(f"{key} {value}" for key, value in figures.items())
        if self._bar is not None:
            self._bar.update(n)
            if figures:
                self._bar.set_postfix(figures, refresh=False)

    def line(self) -> str:
        """The current state as one line (what the thread writes)."""
        done = f"{self.count}" + (f"/{self.total}" if self.total is not None else "")
        figures = f", {self.figures}" if self.figures else ""
        elapsed = time.monotonic() - self.start
        return f"{self.description}: {done} {self.unit}{figures}, {elapsed:.0f} s"

    def close(self) -> None:
        """Ends the bar or the thread (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def _report(self, interval: float) -> None:
        while not self._stop.wait(interval):
            print(self.line(), file=self.stream, flush=True)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


@contextlib.contextmanager
def iterations(description: str, figure: str, *, enabled: bool = True) -> Iterator[Callable | None]:
    """The callback of a learner or EM showing its iterations, for the ``with`` block.

    Args:
        description: What is running (``"fit"``).
        figure: The field of the iteration record shown beside the count (``"loss"``).
        enabled: False yields None (no callback, nothing shown).
    """
    if not enabled:
        yield None
        return
    with Progress(description, "iterations") as progress:

        def update(info) -> None:
            progress.update(**{figure: f"{getattr(info, figure):.4e}"})

        yield update


def _is_terminal(stream: IO[str]) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # closed
        return False
