"""Per-thread default workspaces of immutable models (Crocoddyl's model / ``createData()`` split).

A model (dynamics, feature set, problem) holds configuration only; the buffers a computation
writes (``pinocchio.Data``, stacked Jacobians) live in a *data* object that ``create_data()``
returns, and a solver run creates its own. Calls that pass no data use a default one per model
and per thread, built on first use and never pickled, so a model can be shared between threads
and sent to other processes as it is.
"""

from __future__ import annotations

import threading
from typing import Any


class ThreadDefaultData:
    """Mixin: ``thread_data()`` is this thread's ``create_data()``, kept out of pickles.

    Subclasses implement ``create_data()``.
    """

    def create_data(self) -> Any:
        """Returns a fresh workspace for this model."""
        raise NotImplementedError

    def thread_data(self) -> Any:
        """This thread's default workspace: built on first use, then reused by every call.

        Reuse is safe: results are copied out of a workspace before the next call writes it.
        """
        local = self.__dict__.get("_thread_data")
        if local is None:
            local = self.__dict__.setdefault("_thread_data", threading.local())
        data = getattr(local, "data", None)
        if data is None:
            data = local.data = self.create_data()
        return data

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_thread_data", None)
        return state
