"""State spaces: where states live and how they are perturbed.

A state ``x`` (size ``nx``) may live on a manifold (quaternions of a free-flyer, unit complex
numbers of a continuous joint); every derivative in ``ioc`` is taken in the tangent space of size
``ndx``. ``integrate(x, dx)`` is ``x (+) dx`` and ``difference(x0, x1)`` is ``x1 (-) x0``, so that
``integrate(x0, difference(x0, x1)) == x1``. The Jacobians are those of these two maps with respect
to tangent perturbations of their arguments, in Pinocchio's convention (``J @ d`` is the first-order
change of the result when the argument ``x`` becomes ``x (+) d``).

This module provides the :class:`StateSpace` protocol and :class:`EuclideanSpace`; the space of a
Pinocchio model, ``MultibodySpace``, lives in :mod:`ioc.spaces.multibody` (it imports Pinocchio).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ioc.types import Array


@runtime_checkable
class StateSpace(Protocol):
    """A differentiable manifold of states with its tangent space."""

    nx: int
    """Size of a state ``x``."""
    ndx: int
    """Size of the tangent space."""

    def integrate(self, x: Array, dx: Array) -> Array:
        """Returns ``x (+) dx``, shape (nx,)."""
        ...

    def difference(self, x0: Array, x1: Array) -> Array:
        """Returns ``x1 (-) x0``, shape (ndx,)."""
        ...

    def integrate_jacobians(self, x: Array, dx: Array) -> tuple[Array, Array]:
        """Returns the Jacobians of ``integrate`` w.r.t. ``x`` and ``dx``, (ndx, ndx) each."""
        ...

    def difference_jacobians(self, x0: Array, x1: Array) -> tuple[Array, Array]:
        """Returns the Jacobians of ``difference`` with respect to ``x0`` and ``x1``."""
        ...

    def neutral(self) -> Array:
        """Returns the neutral (zero) state, shape (nx,)."""
        ...

    def random(self, rng: np.random.Generator) -> Array:
        """Returns a random state, shape (nx,)."""
        ...


class EuclideanSpace:
    """The vector space R^n: ``integrate`` is addition and ``difference`` subtraction.

    Args:
        n: Dimension.
        scale: Standard deviation of the Gaussian used by :meth:`random`.
    """

    euclidean = True
    """``integrate`` is plain addition (solvers use this to skip calls)."""

    def __init__(self, n: int, *, scale: float = 1.0) -> None:
        if int(n) != n or n < 1:
            raise ValueError(f"n must be a positive integer; got {n!r}")
        self.nx = self.ndx = int(n)
        self._scale = float(scale)
        self._eye = np.eye(self.nx)
        self._eye.setflags(write=False)

    def integrate(self, x: Array, dx: Array) -> Array:
        """Returns ``x + dx``."""
        return x + dx

    def difference(self, x0: Array, x1: Array) -> Array:
        """Returns ``x1 - x0``."""
        return x1 - x0

    def integrate_jacobians(self, x: Array, dx: Array) -> tuple[Array, Array]:
        """Returns two identity matrices (fresh copies)."""
        return self._eye.copy(), self._eye.copy()

    def difference_jacobians(self, x0: Array, x1: Array) -> tuple[Array, Array]:
        """Returns ``(-I, I)``."""
        return -self._eye, self._eye.copy()

    def neutral(self) -> Array:
        """Returns the zero vector."""
        return np.zeros(self.nx)

    def random(self, rng: np.random.Generator) -> Array:
        """Returns a Gaussian sample with the space's scale."""
        return self._scale * rng.standard_normal(self.nx)

    def __repr__(self) -> str:
        return f"EuclideanSpace(n={self.nx})"
