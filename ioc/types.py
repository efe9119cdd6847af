"""Shared array alias, input validation helpers and the :class:`Trajectory` record."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ioc.errors import NonFiniteError, ShapeError

Array = npt.NDArray[np.float64]


def as_vector(value: npt.ArrayLike, size: int, name: str) -> Array:
    """Converts ``value`` to a fresh finite float64 vector of the given size.

    Args:
        value: Anything ``numpy.asarray`` accepts.
        size: Expected length.
        name: Argument name used in error messages.

    Returns:
        A new array of shape (size,).

    Raises:
        ShapeError: If the value is not a vector of that size.
        NonFiniteError: If it holds NaN or infinite entries.
    """
    array = np.array(value, dtype=float)
    if array.shape != (size,):
        raise ShapeError(f"{name} has shape {array.shape}; expected ({size},)")
    if not np.all(np.isfinite(array)):
        raise NonFiniteError(
            f"{name} has non-finite entries at {np.flatnonzero(~np.isfinite(array))}"
        )
    return array


def as_matrix(value: npt.ArrayLike, shape: tuple[int, int], name: str, label: str = "") -> Array:
    """Converts ``value`` to a fresh finite float64 array of the given 2-D shape.

    Args:
        value: Anything ``numpy.asarray`` accepts.
        shape: Expected shape.
        name: Argument name used in error messages.
        label: Optional description of the expected shape, e.g. ``"(horizon, nu)"``.

    Returns:
        A new array of the given shape.

    Raises:
        ShapeError: If the shape differs.
        NonFiniteError: If it holds NaN or infinite entries.
    """
    array = np.array(value, dtype=float)
    if array.shape != shape:
        expected = f"{label} = {shape}" if label else f"{shape}"
        raise ShapeError(f"{name} has shape {array.shape}; expected {expected}")
    if not np.all(np.isfinite(array)):
        rows = np.unique(np.nonzero(~np.isfinite(array))[0])
        raise NonFiniteError(f"{name} has non-finite entries in rows {rows}")
    return array


@dataclass(frozen=True)
class Trajectory:
    """States and controls over a horizon of ``T`` control steps.

    ``len(trajectory)`` is the number of controls ``T``.
    """

    xs: Array
    """States, shape (T + 1, nx)."""
    us: Array
    """Controls, shape (T, nu)."""

    def __post_init__(self) -> None:
        xs = np.array(self.xs, dtype=float)
        us = np.array(self.us, dtype=float)
        if xs.ndim != 2 or us.ndim != 2:
            raise ShapeError(
                f"xs and us must be 2-D (time-major); got xs {xs.shape} and us {us.shape}"
            )
        if xs.shape[0] != us.shape[0] + 1:
            raise ShapeError(
                f"xs has shape {xs.shape}; expected (len(us) + 1, nx) = ({us.shape[0] + 1}, nx)"
            )
        xs.setflags(write=False)
        us.setflags(write=False)
        object.__setattr__(self, "xs", xs)
        object.__setattr__(self, "us", us)

    def __len__(self) -> int:
        return self.us.shape[0]

    def __repr__(self) -> str:
        return f"Trajectory(T={len(self)}, nx={self.xs.shape[1]}, nu={self.us.shape[1]})"
