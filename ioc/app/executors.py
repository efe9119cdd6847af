"""The executors of ``--workers N`` and ``--scheduler ADDRESS``, and what losing one means.

Local workers are a ``ProcessPoolExecutor`` whose processes exit when the command dies, even by
``SIGKILL`` (:func:`ioc.lifeline.exit_with_parent`), and ignore Ctrl-C, which the command
reports. A worker killed midway breaks the pool (``BrokenProcessPool``); a Dask scheduler that
dies cancels the futures (``CancelledError``) or closes the connection: :func:`lost_errors`
lists these, and :func:`lost_message` says what happened and that ``--resume`` continues from the
checkpoint.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
from collections.abc import Iterator
from concurrent.futures import CancelledError, Executor, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from functools import partial

from ioc import lifeline
from ioc.errors import ValidationError


def lost_errors() -> tuple[type[BaseException], ...]:
    """What an executor raises when it lost a worker or its scheduler.

    A broken process pool, cancelled futures and, when Dask is in use (already imported: it is
    not imported for this), a closed connection to the scheduler and a worker killed too often.
    """
    errors: list[type[BaseException]] = [BrokenProcessPool, CancelledError]
    dask = sys.modules.get("distributed")
    if dask is not None:
        from distributed.comm.core import CommClosedError

        errors += [CommClosedError, dask.KilledWorker]
    return tuple(errors)


@contextlib.contextmanager
def executor(workers: int | None, scheduler: str | None) -> Iterator[Executor | None]:
    """The executor of ``--workers`` or ``--scheduler``, shut down at the end; None for serial.

    On an error the pending work is cancelled rather than waited for; on Ctrl-C the worker
    processes are also ended (the command's are the process's only multiprocessing children).

    Raises:
        ValidationError: If ``workers`` is below 1, Dask is missing or the scheduler is
            unreachable.
    """
    if workers is not None:
        if workers < 1:
            raise ValidationError(f"--workers must be >= 1; got {workers}")
        initializer = partial(lifeline.exit_with_parent, os.getpid())
        pool = ProcessPoolExecutor(workers, initializer=initializer)
        try:
            yield pool
        except KeyboardInterrupt:  # stop now: a running task may take minutes to finish
            for worker in multiprocessing.active_children():
                worker.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    elif scheduler is not None:
        try:
            import distributed
        except ImportError:
            raise ValidationError(
                "--scheduler needs Dask: pip install 'ioc[dist]' (in a source checkout: "
                "pip install -e '.[dist]')"
            ) from None
        try:
            client = distributed.Client(scheduler, timeout=30)
        except (OSError, TimeoutError) as error:
            raise ValidationError(f"--scheduler {scheduler}: cannot connect ({error})") from None
        with client:
            yield client.get_executor()
    else:
        yield None


def lost_message(error: BaseException, checkpoint: str | None) -> str:
    """One line for a lost worker or scheduler, saying how to continue."""
    what = (
        "a worker process died" if isinstance(error, BrokenProcessPool)
        else f"the Dask scheduler or a worker was lost ({type(error).__name__})"
    )  # fmt: skip
    if checkpoint is None:
        return f"{what}; the run stopped (with --checkpoint DIR, --resume would continue it)"
    return f"{what}; rerun with --resume to continue from the checkpoint in {checkpoint}"
