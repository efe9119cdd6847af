"""The fuzz campaign's table at the end of the session (``tests/fuzz/budget.py``)."""

from __future__ import annotations

from tests.fuzz import budget


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    lines = budget.table()
    if lines:
        terminalreporter.section("fuzz campaign")
        for line in lines:
            terminalreporter.write_line(line)
