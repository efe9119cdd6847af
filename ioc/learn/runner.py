"""Where a fit's inner work runs and where it is recorded: the :class:`Runner`.

A learner hands its batches of inner tasks (:mod:`ioc.learn.inner`) to ``runner.map``, which
runs them serially or on a ``concurrent.futures.Executor`` (a process pool,
``dask.distributed.Client(...).get_executor()``), keeps their order, and with a checkpoint
folder records every batch in a :class:`ioc.checkpoint.Journal`. Resuming replays the recorded
batches while their inputs match: inputs are compared by value (the tasks' arrays and the
records' canonical arrays, :meth:`ioc.learn.inner.Record.to_arrays`), never by where they ran,
so a checkpoint written on two workers resumes serially, and the other way round. The serial run
goes through the same functions, so the outputs do not depend on the executor.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

from ioc.checkpoint import Journal, fingerprint
from ioc.learn.inner import InnerTask, PlanRecord, Record, plan

__all__ = ["Runner"]


class Runner:
    """Runs batches of task functions, serially or on an executor, through an optional checkpoint.

    Args:
        executor: A ``concurrent.futures.Executor`` (or anything with ``submit``), or None.
        checkpoint: Folder of a checkpoint written as the fit goes (:mod:`ioc.checkpoint`).
        resume: Continue the checkpoint in ``checkpoint``: the fit replays the recorded batches
            and ends with the uninterrupted fit's result.

    A runner serves one top-level fit at a time; the fits it runs inside (an initialisation,
    the starts of a multi-start) share its checkpoint, in order.
    """

    def __init__(self, executor=None, checkpoint=None, *, resume: bool = False) -> None:
        self.executor, self.checkpoint, self.resume = executor, checkpoint, bool(resume)
        self.journal: Journal | None = None
        self._depth = 0
        self.solves = 0
        """Number of :func:`~ioc.learn.inner.plan` tasks run or replayed."""
        self.solve_time = 0.0
        """Their summed solve times (as measured where they ran)."""

    @contextlib.contextmanager
    def session(self, identity: str):
        """The scope of one fit: the outermost opens the checkpoint for the fit ``identity``.

        Raises:
            CheckpointError: See :class:`ioc.checkpoint.Journal`.
        """
        if self._depth == 0 and self.checkpoint is not None:
            self.journal = Journal(self.checkpoint, identity, resume=self.resume)
        self._depth += 1
        try:
            yield self
        finally:
            self._depth -= 1
            if self._depth == 0:
                self.journal = None

    def map(self, function: Callable, *columns) -> list[Record]:
        """``[function(*args) for args in zip(*columns)]``, in order.

        ``function`` returns a :class:`~ioc.learn.inner.Record` of the type ``function.record``.
        """
        calls = list(zip(*columns, strict=True))

        def compute() -> list[Record]:
            if self.executor is None:
                return [function(*args) for args in calls]
            futures = [self.executor.submit(function, *args) for args in calls]
            return [future.result() for future in futures]

        if self.journal is None:
            out = compute()
        else:
            inputs = fingerprint([[_by_value(a) for a in args] for args in calls])
            arrays = self.journal.batch(
                function.__name__, inputs, lambda: [r.to_arrays() for r in compute()]
            )
            out = [function.record.from_arrays(a) for a in arrays]
        if function is plan:
            self.solves += len(out)
            self.solve_time += float(sum(r.time for r in out))
        return out

    def __repr__(self) -> str:
        where = "serial" if self.executor is None else type(self.executor).__name__
        return f"Runner({where}, checkpoint={self.checkpoint!r})"


def _by_value(value) -> object:
    """What an input contributes to a batch's digest: its values, not where it was computed."""
    if isinstance(value, InnerTask):
        return value.digest()
    if isinstance(value, PlanRecord):
        return {k: v for k, v in value.to_arrays().items() if k != "time"}
    if isinstance(value, Record):
        return value.to_arrays()
    return value
