"""How a command of ``ioc`` ends: one line per error, an exit status, what an interrupt keeps.

Exit statuses: 0 on success; 1 when the command ran but its result is not to be trusted (the
command says so itself, in one line); 2 with ``ioc: error: ...`` on a usage error, bad input or
a fault; 130 on Ctrl-C, with ``ioc: interrupted; checkpoint kept in DIR`` (or what was written,
or ``nothing written``). No traceback reaches the user: library errors, OS errors (in words,
:func:`ioc.app.paths.os_error_text`), a lost worker or scheduler (with how to resume) and
running out of memory all become one line.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

from ioc.app import paths
from ioc.app.executors import lost_errors, lost_message
from ioc.errors import IOCError


class CLIError(Exception):
    """A user error reported as one line."""


class Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line, as every other error of ``ioc``."""

    def error(self, message: str):
        """Prints ``ioc: error: PROG: MESSAGE (see PROG --help)`` and exits with status 2."""
        print(f"ioc: error: {self.prog}: {one_line(message)} (see {self.prog} --help)",
              file=sys.stderr)  # fmt: skip
        raise SystemExit(2)


class Outputs:
    """What a command wrote so far and its checkpoint, for the message of an interrupt."""

    def __init__(self) -> None:
        self.written: list[str] = []
        self.checkpoint: tuple[str, str] | None = None
        """The checkpoint folder and the file that marks a checkpoint in it."""

    def wrote(self, *names) -> None:
        """Records files written (in full: they are written atomically)."""
        self.written += [str(name) for name in names]

    def kept(self) -> str:
        """What is kept after an interrupt: the checkpoint, else the files written."""
        if self.checkpoint is not None and (Path(self.checkpoint[0]) / self.checkpoint[1]).exists():
            return f"checkpoint kept in {self.checkpoint[0]}"
        return f"wrote {', '.join(self.written)}" if self.written else "nothing written"


def run(command: Callable, args: argparse.Namespace) -> int:
    """Runs ``command(args, outputs)`` and turns how it ended into an exit status.

    Floating-point ``RuntimeWarning``s (overflow in numpy or SciPy on extreme data) are not
    shown unless ``--verbose``: the command reports a result that is not finite itself.
    """
    outputs = Outputs()
    try:
        with warnings.catch_warnings():
            if not getattr(args, "verbose", False):
                warnings.simplefilter("ignore", RuntimeWarning)
            return command(args, outputs) or 0
    except KeyboardInterrupt:
        print(f"ioc: interrupted; {outputs.kept()}", file=sys.stderr)
        return 130
    except lost_errors() as error:  # before OSError: Dask's closed connection is one
        checkpoint = outputs.checkpoint[0] if outputs.checkpoint else None
        print(f"ioc: error: {lost_message(error, checkpoint)}", file=sys.stderr)
    except MemoryError:
        print("ioc: error: out of memory (the problem or the demonstrations need more memory "
              "than this machine has)", file=sys.stderr)  # fmt: skip
    except OSError as error:
        print(f"ioc: error: {one_line(paths.os_error_text(error))}", file=sys.stderr)
    except (CLIError, IOCError, ValueError, TypeError) as error:
        print(f"ioc: error: {one_line(error)}", file=sys.stderr)
    return 2


def one_line(error: Exception | str) -> str:
    """The text of an error on one line (its type's name when it has no text)."""
    text = str(error).strip() or type(error).__name__
    return " ".join(text.split())
