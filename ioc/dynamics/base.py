"""The discrete-time dynamics protocol and the shared machinery of its implementations.

A dynamics model maps a state and a control to the next state, ``x_{t+1} = f(x_t, u_t)``, over a
fixed time step ``dt``. Its derivatives ``fx = df/dx`` (ndx, ndx) and ``fu = df/du`` (ndx, nu) are
taken in the tangent space of the state space (see :mod:`ioc.spaces`).

Public methods validate their inputs (shapes, finiteness) unless called with ``check=False``,
which solvers use inside their loops after validating once at their own boundary.

Models are immutable and hold no workspace: the buffers a model writes (``pinocchio.Data``) live
in the object its ``create_data()`` returns (None for models that need none), which every
method takes as ``data=``; without it, the model's default data of the calling thread is used
(:mod:`ioc.workspace`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ioc.errors import ShapeError
from ioc.spaces import StateSpace
from ioc.types import Array, as_matrix, as_vector
from ioc.workspace import ThreadDefaultData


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

    def create_data(self) -> Any:
        """Returns a workspace for the other methods' ``data=`` (None if none is needed)."""
        ...

    def step(self, x: Array, u: Array, *, check: bool = True, data: Any = None) -> Array:
        """Returns the next state, shape (nx,)."""
        ...

    def derivatives(
        self, x: Array, u: Array, *, check: bool = True, data: Any = None
    ) -> DynamicsDerivatives:
        """Returns ``fx`` (ndx, ndx) and ``fu`` (ndx, nu) at one knot."""
        ...

    def linearize(
        self, xs: Array, us: Array, *, check: bool = True, data: Any = None
    ) -> DynamicsDerivatives:
        """Returns ``fx`` (T, ndx, ndx) and ``fu`` (T, ndx, nu) at the knots ``(xs[t], us[t])``."""
        ...

    def rollout(self, x0: Array, us: Array, *, data: Any = None) -> Array:
        """Returns the states (T + 1, nx) reached from ``x0`` under the controls ``us``."""
        ...


class DynamicsBase(ThreadDefaultData):
    """Validation, rollout and a knot-by-knot ``linearize`` shared by the implementations.

    Subclasses set ``space``, ``nu`` and ``dt`` and implement ``_step(x, u, data)`` and
    ``_derivatives(x, u, data) -> (fx, fu)``; they may override ``_linearize`` with a faster batch
    and ``create_data`` when they need a workspace (``data`` is then never None in the hooks).
    """

    space: StateSpace
    nu: int
    dt: float

    def create_data(self) -> Any:
        """Returns None: these dynamics need no workspace."""
        return None

    def step(self, x: Array, u: Array, *, check: bool = True, data: Any = None) -> Array:
        """Returns the next state ``f(x, u)``.

        Args:
            x: State, shape (nx,).
            u: Control, shape (nu,).
            check: Validate shapes and finiteness (solvers pass False after validating once).
            data: A workspace from :meth:`create_data`; this thread's default when omitted.

        Returns:
            The next state, shape (nx,).

        Raises:
            ShapeError: If ``x`` or ``u`` has the wrong size.
            NonFiniteError: If they hold NaN or infinite values.
        """
        if check:
            x, u = self._check_knot(x, u)
        return self._step(x, u, self._data(data))

    def derivatives(
        self, x: Array, u: Array, *, check: bool = True, data: Any = None
    ) -> DynamicsDerivatives:
        """Returns ``fx`` (ndx, ndx) and ``fu`` (ndx, nu) at ``(x, u)``; arguments as ``step``."""
        if check:
            x, u = self._check_knot(x, u)
        fx, fu = self._derivatives(x, u, self._data(data))
        return DynamicsDerivatives(fx, fu)

    def linearize(
        self, xs: Array, us: Array, *, check: bool = True, data: Any = None
    ) -> DynamicsDerivatives:
        """Linearizes the dynamics at every knot ``(xs[t], us[t])`` of a horizon.

        Args:
            xs: States, shape (T + 1, nx) or (T, nx); only the first T are used.
            us: Controls, shape (T, nu).
            check: Validate shapes and finiteness.
            data: As in :meth:`step`.

        Returns:
            Stacked ``fx`` (T, ndx, ndx) and ``fu`` (T, ndx, nu).
        """
        if check:
            xs, us = self._check_horizon(xs, us)
        T = us.shape[0]
        fx, fu = self._linearize(xs[:T], us, self._data(data))
        return DynamicsDerivatives(fx, fu)

    def rollout(self, x0: Array, us: Array, *, data: Any = None) -> Array:
        """Simulates the controls ``us`` (T, nu) from ``x0`` (nx,); returns xs (T + 1, nx)."""
        x0, us = self._check_rollout(x0, us)
        data = self._data(data)
        xs = np.empty((us.shape[0] + 1, self.space.nx))
        xs[0] = x0
        for t, u in enumerate(us):
            xs[t + 1] = self._step(xs[t], u, data)
        return xs

    def _data(self, data: Any) -> Any:
        return self.thread_data() if data is None else data

    def _step(self, x: Array, u: Array, data: Any) -> Array:
        raise NotImplementedError

    def _derivatives(self, x: Array, u: Array, data: Any) -> tuple[Array, Array]:
        raise NotImplementedError

    def _linearize(self, xs: Array, us: Array, data: Any) -> tuple[Array, Array]:
        T, ndx = us.shape[0], self.space.ndx
        fx, fu = np.empty((T, ndx, ndx)), np.empty((T, ndx, self.nu))
        for t in range(T):
            fx[t], fu[t] = self._derivatives(xs[t], us[t], data)
        return fx, fu

    def _check_rollout(self, x0: Array, us: Array) -> tuple[Array, Array]:
        x0 = as_vector(x0, self.space.nx, "x0")
        us = np.asarray(us, dtype=float)
        if us.ndim != 2 or us.shape[1] != self.nu:
            raise ShapeError(f"us has shape {us.shape}; expected (horizon, nu) = (T, {self.nu})")
        return x0, us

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
