"""The discrete-time dynamics protocol and the shared machinery of its implementations.

A dynamics model maps a state and a control to the next state, ``x_{t+1} = f(x_t, u_t)``, over a
fixed time step ``dt``. Its derivatives ``fx = df/dx`` (ndx, ndx) and ``fu = df/du`` (ndx, nu) are
taken in the tangent space of the state space (see :mod:`ioc.spaces`).

Public methods validate their inputs (shapes, finiteness) unless called with ``check=False``,
which solvers use inside their loops after validating once at their own boundary.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numba
import numpy as np

from ioc.errors import ShapeError
from ioc.spaces import StateSpace
from ioc.types import Array, as_matrix, as_vector


@dataclass(frozen=True)
class DynamicsDerivatives:
    """First derivatives of the dynamics at one knot or stacked over a horizon."""

    fx: Array
    """d x_next / d x in the tangent space, (ndx, ndx) or stacked (T, ndx, ndx)."""
    fu: Array
    """d x_next / d u, (ndx, nu) or stacked (T, ndx, nu)."""


@runtime_checkable
class Dynamics(Protocol):
    """Discrete-time dynamics ``x_next = step(x, u)`` with tangent-space derivatives."""

    space: StateSpace
    nu: int
    dt: float

    def step(self, x: Array, u: Array, *, check: bool = True) -> Array:
        """Returns the next state, shape (nx,)."""
        ...

    def derivatives(self, x: Array, u: Array, *, check: bool = True) -> DynamicsDerivatives:
        """Returns ``fx`` (ndx, ndx) and ``fu`` (ndx, nu) at one knot."""
        ...

    def linearize(self, xs: Array, us: Array, *, check: bool = True) -> DynamicsDerivatives:
        """Returns ``fx`` (T, ndx, ndx) and ``fu`` (T, ndx, nu) at the knots ``(xs[t], us[t])``."""
        ...

    def rollout(self, x0: Array, us: Array) -> Array:
        """Returns the states (T + 1, nx) reached from ``x0`` under the controls ``us``."""
        ...

    def rollout_policy(
        self,
        x0: Array,
        xs_ref: Array,
        us_ref: Array,
        K: Array,
        k: Array,
        alpha: float = 1.0,
        *,
        u_bounds: tuple[Array, Array] | None = None,
    ) -> tuple[Array, Array]:
        """Simulates ``u_t = us_ref[t] - alpha k[t] - K[t] (x_t (-) xs_ref[t])`` from ``x0``."""
        ...


class DynamicsBase:
    """Validation, rollout and a knot-by-knot ``linearize`` shared by the implementations.

    Subclasses set ``space``, ``nu`` and ``dt`` and implement ``_step(x, u)`` and
    ``_derivatives(x, u) -> (fx, fu)``; they may override ``_linearize`` with a faster batch.
    """

    space: StateSpace
    nu: int
    dt: float

    def step(self, x: Array, u: Array, *, check: bool = True) -> Array:
        """Returns the next state ``f(x, u)``.

        Args:
            x: State, shape (nx,).
            u: Control, shape (nu,).
            check: Validate shapes and finiteness (solvers pass False after validating once).

        Returns:
            The next state, shape (nx,).

        Raises:
            ShapeError: If ``x`` or ``u`` has the wrong size.
            NonFiniteError: If they hold NaN or infinite values.
        """
        if check:
            x, u = self._check_knot(x, u)
        return self._step(x, u)

    def derivatives(self, x: Array, u: Array, *, check: bool = True) -> DynamicsDerivatives:
        """Returns ``fx`` (ndx, ndx) and ``fu`` (ndx, nu) at ``(x, u)``; arguments as ``step``."""
        if check:
            x, u = self._check_knot(x, u)
        fx, fu = self._derivatives(x, u)
        return DynamicsDerivatives(fx, fu)

    def linearize(self, xs: Array, us: Array, *, check: bool = True) -> DynamicsDerivatives:
        """Linearizes the dynamics at every knot ``(xs[t], us[t])`` of a horizon.

        Args:
            xs: States, shape (T + 1, nx) or (T, nx); only the first T are used.
            us: Controls, shape (T, nu).
            check: Validate shapes and finiteness.

        Returns:
            Stacked ``fx`` (T, ndx, ndx) and ``fu`` (T, ndx, nu).
        """
        if check:
            xs, us = self._check_horizon(xs, us)
        T = us.shape[0]
        fx, fu = self._linearize(xs[:T], us)
        return DynamicsDerivatives(fx, fu)

    def rollout(self, x0: Array, us: Array) -> Array:
        """Simulates the controls ``us`` (T, nu) from ``x0`` (nx,); returns xs (T + 1, nx)."""
        x0 = as_vector(x0, self.space.nx, "x0")
        us = np.asarray(us, dtype=float)
        if us.ndim != 2 or us.shape[1] != self.nu:
            raise ShapeError(f"us has shape {us.shape}; expected (horizon, nu) = (T, {self.nu})")
        xs = np.empty((us.shape[0] + 1, self.space.nx))
        xs[0] = x0
        for t, u in enumerate(us):
            xs[t + 1] = self._step(xs[t], u)
        return xs

    def rollout_policy(
        self,
        x0: Array,
        xs_ref: Array,
        us_ref: Array,
        K: Array,
        k: Array,
        alpha: float = 1.0,
        *,
        u_bounds: tuple[Array, Array] | None = None,
    ) -> tuple[Array, Array]:
        """Simulates a time-varying affine feedback policy (the solvers' forward pass).

        ``u_t = us_ref[t] - alpha k[t] - K[t] (x_t (-) xs_ref[t])``, clamped to ``u_bounds``.
        Inputs are trusted (no validation): this is the solvers' inner loop.

        Args:
            x0: Initial state (nx,).
            xs_ref: Reference states (T + 1, nx).
            us_ref: Reference controls (T, nu).
            K: Feedback gains (T, nu, ndx).
            k: Feedforward terms (T, nu).
            alpha: Step length scaling ``k``.
            u_bounds: Optional ``(lower, upper)`` control bounds, each (nu,).

        Returns:
            States (T + 1, nx) and controls (T, nu); non-finite values propagate, never raise.
        """
        T = us_ref.shape[0]
        xs = np.empty((T + 1, self.space.nx))
        us = np.empty((T, self.nu))
        bounded = u_bounds is not None
        lb, ub = u_bounds if bounded else (us_ref[0], us_ref[0])
        x = xs[0] = x0
        difference, step = self.space.difference, self._step
        with np.errstate(all="ignore"):
            for t in range(T):
                u = us[t] = feedback_control(
                    us_ref[t], k[t], K[t], difference(xs_ref[t], x), alpha, bounded, lb, ub
                )
                x = xs[t + 1] = step(x, u)
        return xs, us

    def _linearize(self, xs: Array, us: Array) -> tuple[Array, Array]:
        T, ndx = us.shape[0], self.space.ndx
        fx, fu = np.empty((T, ndx, ndx)), np.empty((T, ndx, self.nu))
        for t in range(T):
            fx[t], fu[t] = self._derivatives(xs[t], us[t])
        return fx, fu

    def _check_knot(self, x: Array, u: Array) -> tuple[Array, Array]:
        return as_vector(x, self.space.nx, "x"), as_vector(u, self.nu, "u")

    def _check_horizon(self, xs: Array, us: Array) -> tuple[Array, Array]:
        us = np.asarray(us, dtype=float)
        if us.ndim != 2 or us.shape[1] != self.nu:
            raise ShapeError(f"us has shape {us.shape}; expected (horizon, nu) = (T, {self.nu})")
        T = us.shape[0]
        us = as_matrix(us, (T, self.nu), "us")
        xs = np.asarray(xs, dtype=float)
        rows = T + 1 if xs.ndim == 2 and xs.shape[0] == T + 1 else T
        xs = as_matrix(
            xs, (rows, self.space.nx), "xs", f"(horizon + 1, nx) or (horizon, nx), T={T}"
        )
        return xs, us


@numba.njit(cache=True)
def feedback_control(u_ref, k, K, dx, alpha, bounded, lb, ub):
    """The control ``u_ref - alpha k - K dx``, clamped to ``[lb, ub]`` when ``bounded``."""
    nu, ndx = K.shape
    u = np.empty(nu)
    for i in range(nu):
        s = u_ref[i] - alpha * k[i]
        for j in range(ndx):
            s -= K[i, j] * dx[j]
        if bounded:
            s = min(max(s, lb[i]), ub[i])
        u[i] = s
    return u
