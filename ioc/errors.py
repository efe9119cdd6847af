"""Exceptions raised by ``ioc``.

Every exception subclasses both :class:`IOCError` and the builtin it refines, so callers can catch
either ``ioc.IOCError`` or the usual ``ValueError`` / ``RuntimeError``.
"""

from __future__ import annotations


class IOCError(Exception):
    """Base class of every error raised by ``ioc``."""


class ShapeError(IOCError, ValueError):
    """An array has the wrong shape or size."""


class NonFiniteError(IOCError, ValueError):
    """An input array holds NaN or infinite values."""


class NotConvergedError(IOCError, RuntimeError):
    """A solver or learner did not converge (raised only by ``raise_for_status``)."""


class ValidationError(IOCError, ValueError):
    """An input value is invalid: out of range, out of order, of the wrong type or name."""
