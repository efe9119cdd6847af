"""Progress: a line every few seconds when not on a terminal, a bar without a false total."""

from __future__ import annotations

import io
import time

from ioc.app.progress import Progress, iterations
from ioc.learn.base import LearnIterationInfo


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_pipe_gets_a_line_every_interval_also_while_nothing_finishes():
    """Piped output showed no progress at all."""
    stream = io.StringIO()
    with Progress("fit", "iterations", stream=stream, interval=0.05) as progress:
        progress.update(loss="1.0e-01")
        time.sleep(0.3)  # a long iteration: lines keep coming, with the latest figures
    lines = stream.getvalue().splitlines()
    assert len(lines) >= 2
    assert all(line.startswith("fit: 1 iterations, loss 1.0e-01, ") for line in lines)
    assert lines[-1].endswith(" s")
    count = len(lines)
    time.sleep(0.15)
    assert len(stream.getvalue().splitlines()) == count  # closed: no more lines


def test_a_terminal_gets_a_bar_that_does_not_count_to_max_iter():
    """The fit bar counted to max_iter: an ETA of 2:39 for a 4-iteration fit."""
    stream = Terminal()
    with iterations("fit", "loss", enabled=True) as callback:
        assert callback is not None
    progress = Progress("fit", "iterations", stream=stream)
    assert progress._bar is not None and progress._bar.total is None
    info = LearnIterationInfo(1, [1.0], 0.5, 0.1)
    progress.update(loss=f"{info.loss:.4e}")
    shown = str(progress._bar)  # what the bar draws now: a count and a rate, no "<" remaining
    progress.close()
    assert shown.startswith("fit: 1 iterations [") and "loss=5.0000e-01" in shown
    assert "<" not in shown


def test_a_known_amount_of_work_has_a_total():
    stream = io.StringIO()
    progress = Progress("experiment", "cells", total=12, initial=4, stream=stream, interval=10)
    progress.update()
    assert progress.line().startswith("experiment: 5/12 cells, ")
    progress.close()


def test_quiet_and_verbose_show_nothing():
    with iterations("fit", "loss", enabled=False) as callback:
        assert callback is None
