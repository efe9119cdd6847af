"""Callbacks run after each solver iteration; ``PrintIterations`` is what ``verbose=2`` installs."""

from __future__ import annotations

import sys
from typing import TextIO

from ioc.solvers.results import IterationInfo


class PrintIterations:
    """Prints an iteration table with fixed-width columns, the header every 20 rows.

    Args:
        stream: Where to print; standard output by default.
    """

    HEADER = f"{'iter':>5} {'cost':>12} {'stop':>10} {'step':>10} {'reg':>10} {'gap':>10}"

    def __init__(self, stream: TextIO | None = None) -> None:
        self._stream = stream
        self._rows = 0

    def __call__(self, info: IterationInfo) -> None:
        """Prints one row."""
        stream = self._stream or sys.stdout
        if self._rows % 20 == 0:
            print(self.HEADER, file=stream)
        self._rows += 1
        print(
            f"{info.iteration:5d} {info.cost:12.6e} {info.grad_norm:10.3e} {info.step:10.3e} "
            f"{info.reg:10.3e} {info.gap:10.3e}",
            file=stream,
        )
