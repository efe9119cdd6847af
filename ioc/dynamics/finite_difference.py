"""Dynamics derivatives by central finite differences.

:class:`FiniteDifferenceDynamics` differentiates another model's ``step`` (for prototyping a
model without analytic derivatives, and as the reference in derivative tests);
:func:`second_derivatives` differences a model's analytic first derivatives (DDP's second-order
terms, the exact Hessians of the sensitivities).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ioc import numdiff
from ioc.dynamics.base import Dynamics, DynamicsBase
from ioc.spaces import EuclideanSpace
from ioc.types import Array


class FiniteDifferenceDynamics(DynamicsBase):
    """Wraps a dynamics model, replacing its derivatives by central differences.

    Args:
        dynamics: The model whose ``step`` is differentiated.
        step: Finite-difference step in the tangent space.
    """

    def __init__(self, dynamics: Dynamics, *, step: float = numdiff.DEFAULT_STEP) -> None:
        self.dynamics = dynamics
        self.space = dynamics.space
        self.nu = dynamics.nu
        self.dt = dynamics.dt
        self.fd_step = float(step)
        self._controls = EuclideanSpace(dynamics.nu)

    def create_data(self) -> Any:
        """Returns the wrapped model's workspace."""
        return self.dynamics.create_data()

    def _step(self, x: Array, u: Array, data: Any) -> Array:
        return self.dynamics.step(x, u, check=False, data=data)

    def _derivatives(self, x: Array, u: Array, data: Any) -> tuple[Array, Array]:
        fx = numdiff.jacobian(
            lambda y: self._step(y, u, data),
            x,
            space_in=self.space,
            space_out=self.space,
            step=self.fd_step,
        )
        fu = numdiff.jacobian(
            lambda w: self._step(x, w, data),
            u,
            space_in=self._controls,
            space_out=self.space,
            step=self.fd_step,
        )
        return fx, fu

    def __repr__(self) -> str:
        return f"FiniteDifferenceDynamics({self.dynamics!r}, step={self.fd_step})"


def second_derivatives(
    dynamics: Dynamics, xs: Array, us: Array, *, step: float = 1e-5, data: Any = None
) -> tuple[Array, Array, Array]:
    """Second derivatives of the dynamics by central differences of ``linearize``.

    Perturbs every knot at once along each tangent direction (the derivatives at a knot depend
    on that knot only), so the cost is ``2 (ndx + nu)`` linearizations of the horizon.

    Args:
        dynamics: The dynamics.
        xs: States (T, nx) (or more rows; the first T are used).
        us: Controls (T, nu).
        step: Difference step; 1e-5 balances truncation (h^2) and rounding (eps / h).
        data: The dynamics' workspace; this thread's default when omitted.

    Returns:
        ``fxx`` (T, ndx, ndx, ndx), ``fux`` (T, ndx, nu, ndx), ``fuu`` (T, ndx, nu, nu), indexed
        [knot, output, first argument, second argument], symmetrized where symmetric.
    """
    space, h = dynamics.space, step
    T, nu = us.shape
    ndx = space.ndx
    xs = xs[:T]
    fxx = np.empty((T, ndx, ndx, ndx))
    fux = np.empty((T, ndx, nu, ndx))
    fuu = np.empty((T, ndx, nu, nu))
    e = np.zeros(ndx)
    euclidean = getattr(space, "euclidean", False)
    for b in range(ndx):
        e[b] = h
        if euclidean:  # integrate is the sum
            plus, minus = xs + e, xs - e
        else:
            plus = np.array([space.integrate(x, e) for x in xs])
            minus = np.array([space.integrate(x, -e) for x in xs])
        e[b] = 0.0
        dp = dynamics.linearize(plus, us, check=False, data=data)
        dm = dynamics.linearize(minus, us, check=False, data=data)
        fxx[..., b] = (dp.fx - dm.fx) / (2 * h)
        fux[..., b] = (dp.fu - dm.fu) / (2 * h)
    for d in range(nu):
        du = np.zeros(nu)
        du[d] = h
        dp = dynamics.linearize(xs, us + du, check=False, data=data)
        dm = dynamics.linearize(xs, us - du, check=False, data=data)
        fuu[..., d] = (dp.fu - dm.fu) / (2 * h)
    # Symmetrize in the two arguments, which halves the differencing noise.
    fxx = 0.5 * (fxx + fxx.transpose(0, 1, 3, 2))
    fuu = 0.5 * (fuu + fuu.transpose(0, 1, 3, 2))
    return fxx, fux, fuu
