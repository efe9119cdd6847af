"""Dynamics whose derivatives are central finite differences of another model's ``step``.

For prototyping a model without analytic derivatives, and as the reference in derivative tests.
"""

from __future__ import annotations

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

    def _step(self, x: Array, u: Array) -> Array:
        return self.dynamics.step(x, u, check=False)

    def _derivatives(self, x: Array, u: Array) -> tuple[Array, Array]:
        fx = numdiff.jacobian(
            lambda y: self._step(y, u),
            x,
            space_in=self.space,
            space_out=self.space,
            step=self.fd_step,
        )
        fu = numdiff.jacobian(
            lambda w: self._step(x, w),
            u,
            space_in=self._controls,
            space_out=self.space,
            step=self.fd_step,
        )
        return fx, fu

    def __repr__(self) -> str:
        return f"FiniteDifferenceDynamics({self.dynamics!r}, step={self.fd_step})"
