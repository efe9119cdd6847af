"""The one vocabulary of outcomes shared by solvers, learners and the alignment.

Not converging is never an exception: every result carries a :class:`Status` and a message, and
:class:`Outcome` gives it scipy's ``success`` and, on demand, ``raise_for_status()``.
"""

from __future__ import annotations

import enum

from ioc.errors import NotConvergedError


class Status(enum.Enum):
    """How a solve, a fit or an alignment ended."""

    CONVERGED = "converged"
    MAX_ITER = "maximum number of iterations reached"
    LINE_SEARCH_FAILED = "line search could not decrease the cost"
    NUMERICAL_ERROR = "non-finite value encountered"
    STOPPED_BY_CALLBACK = "stopped by callback"


class Outcome:
    """``success`` and ``raise_for_status()`` for a result with ``status`` and ``message``."""

    status: Status
    message: str

    @property
    def success(self) -> bool:
        """Whether the run converged."""
        return self.status is Status.CONVERGED

    def raise_for_status(self):
        """Returns self if converged, else raises :class:`NotConvergedError` with the message."""
        if not self.success:
            raise NotConvergedError(self.message)
        return self
