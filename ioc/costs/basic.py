"""Features that need no kinematics: control effort, joint velocity and joint acceleration.

Notation as in :mod:`ioc.costs.base`: a state ``x = (q, v)`` with configuration ``q`` (nq,) and
velocity ``v`` (nv,) has tangent perturbations ``(dq, dv)``, ``ndx = 2 nv``. Every feature is
``phi = 0.5 ||r||^2_W`` with a diagonal weight vector ``W`` (ones by default):

- :class:`ControlEffort`: ``r = u - u_ref`` (running);
- :class:`JointVelocity`: ``r = v`` (running or terminal);
- :class:`JointAcceleration`: ``r = a(x, u)``, the acceleration of the continuous dynamics
  ``dv/dt = a(q, v, u)`` of a :class:`~ioc.dynamics.integrators.SecondOrderDynamics` (running),
  with the Gauss-Newton Hessian ``J^T W J`` of ``J = (da/dx, da/du)``.

The first two residuals are linear, so their Hessians are exact. No feature scales by ``dt``
(see :mod:`ioc.costs.base`).
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ioc.costs.base import CostDerivatives, EvaluationCache, Requirement
from ioc.costs.fused import CONTROL, STATE, FusedTerm
from ioc.costs.residual import (
    ResidualFeature,
    add_diagonal,
    default_name,
    feature_weights,
)
from ioc.dynamics.integrators import SecondOrderDynamics
from ioc.types import Array, as_vector


class ControlEffort(ResidualFeature):
    """Running control effort ``0.5 ||u - u_ref||^2_W``.

    Args:
        nu: Number of controls.
        reference: ``u_ref`` (nu,); zeros when omitted (e.g. the gravity-compensating control).
        weights: ``W`` (nu,); ones when omitted.
        ndx: Tangent size of the state, needed only when no other feature of a set fixes it and
            the state space is not Euclidean (``FeatureSet`` otherwise takes ``xs.shape[1]``).
        name: Feature name; ``"control_effort"`` by default.
    """

    def __init__(
        self,
        nu: int,
        reference: npt.ArrayLike | None = None,
        weights: npt.ArrayLike | None = None,
        *,
        ndx: int | None = None,
        name: str | None = None,
    ) -> None:
        self.nu = int(nu)
        self.ndx = None if ndx is None else int(ndx)
        self.reference = (
            np.zeros(self.nu) if reference is None else as_vector(reference, nu, "reference")
        )
        self.reference.setflags(write=False)
        self.weights = feature_weights(weights, self.nu)
        self.name = name or "control_effort"

    def fused_term(self) -> FusedTerm:
        """This feature in the fused evaluation of :mod:`ioc.costs.fused`."""
        return FusedTerm(CONTROL, False, self.weights, self.reference)

    def _residual(self, xs, us, rows, cache, jacobians):
        r = us - self.reference
        ru = (
            np.broadcast_to(np.eye(self.nu), (us.shape[0], self.nu, self.nu)) if jacobians else None
        )
        return r, None, ru

    def add_derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache, weight: float, out: CostDerivatives
    ) -> None:
        """Adds ``weight W (u - u_ref)`` to ``lu`` and ``weight diag(W)`` to ``luu``."""
        add_diagonal(out.lu, out.luu, us - self.reference, weight * self.weights)


class JointVelocity(ResidualFeature):
    """Joint velocity ``0.5 ||v||^2_W`` of a state ``x = (q, v)``.

    Args:
        space: A state space with ``nq`` and ``nv`` (e.g. ``MultibodySpace``), or None with
            ``nq`` and ``nv`` given.
        nq: Configuration size, when ``space`` is None.
        nv: Velocity size, when ``space`` is None.
        weights: ``W`` (nv,); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"joint_velocity"`` (``"joint_velocity_terminal"``) by default.

    Raises:
        TypeError: If neither ``space`` nor both ``nq`` and ``nv`` are given.
    """

    def __init__(
        self,
        space: Any = None,
        *,
        nq: int | None = None,
        nv: int | None = None,
        weights: npt.ArrayLike | None = None,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        if space is not None:
            nq, nv = space.nq, space.nv
        elif nq is None or nv is None:
            raise TypeError("JointVelocity needs a space with nq and nv, or both nq= and nv=")
        self.nq, self.nv = int(nq), int(nv)
        self.nx, self.ndx = self.nq + self.nv, 2 * self.nv
        self.weights = feature_weights(weights, self.nv)
        self.terminal = bool(terminal)
        self.name = name or default_name("joint_velocity", self.terminal)
        self._x_columns = slice(self.nv, 2 * self.nv)

    def fused_term(self) -> FusedTerm:
        """This feature in the fused evaluation of :mod:`ioc.costs.fused`."""
        zero = np.zeros(self.nv)
        return FusedTerm(STATE, self.terminal, self.weights, zero, offset=self.nq, column=self.nv)

    def _residual(self, xs, us, rows, cache, jacobians):
        r = xs[rows, self.nq :]
        rx = np.broadcast_to(np.eye(self.nv), (r.shape[0], self.nv, self.nv)) if jacobians else None
        return r, rx, None

    def add_derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache, weight: float, out: CostDerivatives
    ) -> None:
        """Adds ``weight W v`` to the velocity part of ``lx`` and ``weight diag(W)`` to ``lxx``."""
        rows, cols = self.rows(us.shape[0]), self._x_columns
        add_diagonal(
            out.lx[rows, cols],
            out.lxx[rows, cols, cols],
            xs[rows, self.nq :],
            weight * self.weights,
        )


class JointAcceleration(ResidualFeature):
    """Running joint acceleration ``0.5 ||a(x, u)||^2_W`` through the continuous dynamics.

    Uses ``dynamics.acceleration`` for values and ``dynamics.acceleration_derivatives`` (one
    batched call over the running knots, shared with any other feature of the same dynamics) for
    derivatives; the Hessian is Gauss-Newton.

    Args:
        dynamics: A :class:`~ioc.dynamics.integrators.SecondOrderDynamics` (e.g.
            ``MultibodyDynamics``); the feature set's data holds a workspace of it.
        weights: ``W`` (nv,); ones when omitted.
        name: Feature name; ``"joint_acceleration"`` by default.
    """

    def __init__(
        self,
        dynamics: SecondOrderDynamics,
        *,
        weights: npt.ArrayLike | None = None,
        name: str | None = None,
    ) -> None:
        self.dynamics = dynamics
        self.nx, self.ndx, self.nu = dynamics.space.nx, dynamics.space.ndx, dynamics.nu
        self.weights = feature_weights(weights, dynamics.nv)
        self.name = name or "joint_acceleration"
        self._requirement = AccelerationRequirement(dynamics)
        self.requirements = (self._requirement,)

    def _residual(self, xs, us, rows, cache, jacobians):
        a, da_dx, da_du = cache.get(self._requirement.key)
        return a, da_dx, da_du


@dataclass(frozen=True, eq=False)
class AccelerationRequirement:
    """The accelerations ``a(x_t, u_t)`` (and derivatives) at the running knots of one dynamics."""

    dynamics: SecondOrderDynamics

    @property
    def key(self) -> Hashable:
        """One evaluation per dynamics object."""
        return ("acceleration", id(self.dynamics))

    def merge(self, other: Requirement) -> AccelerationRequirement:
        """Returns ``self`` (the work does not depend on the feature)."""
        return self

    def build(self) -> _AccelerationEvaluator:
        """Returns the evaluator."""
        return _AccelerationEvaluator(self.dynamics)


class _AccelerationEvaluator:
    def __init__(self, dynamics: SecondOrderDynamics) -> None:
        self.dynamics = dynamics
        self.data = dynamics.create_data()

    def evaluate(
        self, xs: Array, us: Array, *, derivatives: bool
    ) -> tuple[Array, Array | None, Array | None]:
        """Returns ``a`` (T, nv) and, with ``derivatives``, ``da_dx`` (T, nv, ndx), ``da_du``."""
        T = us.shape[0]
        if derivatives:
            return self.dynamics.acceleration_derivatives(xs[:T], us, data=self.data)
        acceleration, data = self.dynamics.acceleration, self.data
        a = np.empty((T, self.dynamics.nv))
        for t in range(T):
            a[t] = acceleration(xs[t], us[t], data)
        return a, None, None
