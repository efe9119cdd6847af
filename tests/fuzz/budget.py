"""What every fuzz case must respect, and the campaign's figures.

Each case runs inside :func:`case`: it fails when it takes more than :data:`SECONDS` of CPU
time (the process's, all threads: on a machine shared by many, wall time measures the others'
work too; ``SIGALRM`` interrupts a case after :data:`HANG` s of wall time, a hang), or when the
process's peak resident memory grows by more than :data:`BYTES` during it (Linux:
the peak is reset through ``/proc/self/clear_refs`` before the case and read from ``VmHWM``
after; elsewhere memory is not measured). Every case is recorded under its target (the reader,
the MAT importers, the config loader, the command line); ``conftest.py`` prints the table at
the end of the session: cases, how they ended, the worst time and the worst memory growth.

Each fuzz test runs at two scales (:data:`SCALES`): a subset by default and ten times as many
cases, a superset, under ``-m slow``.
"""

from __future__ import annotations

import signal
import time
from contextlib import contextmanager
from dataclasses import dataclass

import pytest

SECONDS = 5.0
"""Most CPU time a case may take."""
HANG = 60.0
"""Wall time after which a case counts as a hang."""
BYTES = 500e6
"""Most a case may grow the process's peak resident memory by."""
SCALES = [pytest.param(1, id="subset"), pytest.param(10, id="full", marks=pytest.mark.slow)]
"""Multipliers of a test's number of cases: 1 by default, 10 with ``-m slow``."""


@dataclass
class Figures:
    """The campaign's figures for one target."""

    cases: int = 0
    results: int = 0
    """Cases that ended in a valid result (a mutation that kept the input valid)."""
    refused: int = 0
    """Cases that ended in the library's own error (``IOCError``; exit 2 at the CLI)."""
    crashes: int = 0
    """Cases that ended in another exception (the test fails; a segfault ends the run)."""
    hangs: int = 0
    """Cases interrupted after :data:`SECONDS`."""
    worst_seconds: float = 0.0
    """The most CPU time of a case."""
    worst_wall: float = 0.0
    worst_bytes: float | None = None


FIGURES: dict[str, Figures] = {}


def _status(key: str) -> int | None:
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith(key):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
        return True
    except OSError:
        return False


class _Hang(AssertionError):
    """A case interrupted by the alarm."""


class Case:
    """The outcome of one case, set by the test: ``refused()`` or ``result()``."""

    def __init__(self) -> None:
        self.outcome: str | None = None

    def refused(self) -> None:
        self.outcome = "refused"

    def result(self) -> None:
        self.outcome = "result"


@contextmanager
def case(target: str):
    """One fuzz case of ``target`` (module docstring); yields a :class:`Case` to mark."""

    figures = FIGURES.setdefault(target, Figures())

    def timeout(signum, frame):
        raise _Hang(f"a {target} case took more than {HANG} s (a hang)")

    previous = signal.signal(signal.SIGALRM, timeout)
    measured = _reset_peak()
    start_rss = _status("VmRSS:") if measured else None
    start, cpu = time.perf_counter(), time.process_time()
    signal.setitimer(signal.ITIMER_REAL, HANG)
    outcome = Case()
    try:
        yield outcome
    except _Hang:
        figures.cases += 1
        figures.hangs += 1
        raise
    except BaseException:
        figures.cases += 1
        figures.crashes += 1
        raise
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    elapsed, wall = time.process_time() - cpu, time.perf_counter() - start
    grown = None
    if measured and start_rss is not None:
        peak = _status("VmHWM:")
        grown = None if peak is None else max(0, peak - start_rss)
    figures.cases += 1
    figures.worst_seconds = max(figures.worst_seconds, elapsed)
    figures.worst_wall = max(figures.worst_wall, wall)
    if grown is not None:
        figures.worst_bytes = max(figures.worst_bytes or 0, grown)
    if outcome.outcome == "refused":
        figures.refused += 1
    elif outcome.outcome == "result":
        figures.results += 1
    assert outcome.outcome is not None, f"a {target} case ended without an outcome"
    assert elapsed <= SECONDS, f"a {target} case took {elapsed:.1f} s of CPU"
    assert grown is None or grown <= BYTES, f"a {target} case grew memory by {grown / 1e6:.0f} MB"


def table() -> list[str]:
    """The figures as the lines of a table (for the terminal summary)."""
    if not FIGURES:
        return []
    lines = [
        "| target | cases | refused (IOCError) | valid results | crashes | hangs | worst time "
        "(CPU / wall) | worst memory |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for target, f in sorted(FIGURES.items()):
        memory = "n/a" if f.worst_bytes is None else f"{f.worst_bytes / 1e6:.0f} MB"
        lines.append(
            f"| {target} | {f.cases} | {f.refused} | {f.results} | {f.crashes} | {f.hangs} | "
            f"{f.worst_seconds:.2f} s / {f.worst_wall:.2f} s | {memory} |"
        )
    total = sum(f.cases for f in FIGURES.values())
    lines.append(f"{total} cases in all (a segfault would have ended the run before this table)")
    return lines
