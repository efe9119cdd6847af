"""Configuration and state features of Pinocchio models: regularization and joint limits.

Notation as in :mod:`ioc.costs.base`: ``x = (q, v)``, tangent perturbations ``(dq, dv)``,
``ndx = 2 nv``. Every feature is ``phi = 0.5 ||r||^2_W`` with a diagonal ``W`` (ones by
default), exact gradient ``J_r^T W r`` and Gauss-Newton Hessian ``J_r^T W J_r``:

=================== ============================================== ===========================
feature             residual ``r``                                 Jacobian ``J_r``
=================== ============================================== ===========================
StateRegularization ``x (-) x_ref`` (ndx,)                         ``d difference / d x1``
Posture             ``q (-) q_ref`` (nv,)                          ``dDifference`` on ``q``
JointLimits         ``max(0, q - ub') + min(0, q - lb')``          0 or 1 per coordinate
=================== ============================================== ===========================
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ioc.costs.base import CostDerivatives, EvaluationCache
from ioc.costs.fused import STATE, FusedTerm
from ioc.costs.residual import (
    ResidualFeature,
    add_diagonal,
    add_gauss_newton,
    default_name,
    feature_weights,
    frozen,
)
from ioc.spaces import EuclideanSpace, StateSpace
from ioc.spaces.multibody import MultibodySpace
from ioc.types import Array, as_vector

__all__ = ["JointLimits", "Posture", "StateRegularization"]

_NO_LIMIT = 1e6
"""Position limits at or beyond this magnitude are "no limit" (URDFs write "none" as huge)."""


class StateRegularization(ResidualFeature):
    """State regularization ``0.5 ||x (-) x_ref||^2_W``: ``r = space.difference(x_ref, x)``.

    On a Euclidean space (``space.euclidean`` or :class:`~ioc.spaces.EuclideanSpace`) this is
    ``x - x_ref`` with identity Jacobian and no per-knot work; on a ``MultibodySpace`` the
    configuration part is Pinocchio's ``difference`` with ``dDifference`` in one per-knot loop;
    on any other space the space's ``difference`` and ``difference_jacobians`` are called per knot.

    Args:
        space: The state space.
        reference: ``x_ref`` (nx,).
        weights: ``W`` (ndx,); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"state_regularization"`` (``..._terminal``) by default.
    """

    def __init__(
        self,
        space: StateSpace,
        reference: npt.ArrayLike,
        weights: npt.ArrayLike | None = None,
        *,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        self.space = space
        self.nx, self.ndx = space.nx, space.ndx
        self.reference = as_vector(reference, space.nx, "reference")
        self.reference.setflags(write=False)
        self.weights = feature_weights(weights, space.ndx)
        self.terminal = bool(terminal)
        self.name = name or default_name("state_regularization", self.terminal)
        self._euclidean = _is_euclidean(space)
        self._configuration = (
            _ConfigurationDifference(space.model, self.reference[: space.nq])
            if isinstance(space, MultibodySpace) and not self._euclidean
            else None
        )

    def fused_term(self) -> FusedTerm | None:
        """This feature in the fused evaluation of :mod:`ioc.costs.fused` (Euclidean spaces)."""
        if not self._euclidean or self.nx != self.ndx:
            return None
        return FusedTerm(STATE, self.terminal, self.weights, self.reference)

    def _residual(self, xs, us, rows, cache, jacobians):
        x = xs[rows]
        n = x.shape[0]
        if self._euclidean:
            rx = np.broadcast_to(np.eye(self.ndx), (n, self.ndx, self.ndx)) if jacobians else None
            return x - self.reference, rx, None
        if self._configuration is not None:
            nq, nv = self.space.nq, self.space.nv
            rq, Jq = self._configuration(x[:, :nq], jacobians)
            r = np.concatenate((rq, x[:, nq:] - self.reference[nq:]), axis=1)
            rx = None
            if jacobians:
                rx = np.zeros((n, 2 * nv, 2 * nv))
                rx[:, :nv, :nv] = Jq
                rx[:, np.arange(nv, 2 * nv), np.arange(nv, 2 * nv)] = 1.0
            return r, rx, None
        r = np.array([self.space.difference(self.reference, xt) for xt in x]).reshape(n, self.ndx)
        rx = None
        if jacobians:
            rx = np.array(
                [self.space.difference_jacobians(self.reference, xt)[1] for xt in x]
            ).reshape(n, self.ndx, self.ndx)
        return r, rx, None

    def add_derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache, weight: float, out: CostDerivatives
    ) -> None:
        """Adds ``weight`` times the gradient and Gauss-Newton Hessian to ``out``."""
        rows = self.rows(us.shape[0])
        W = weight * self.weights
        if self._euclidean:
            add_diagonal(out.lx[rows], out.lxx[rows], xs[rows] - self.reference, W)
        elif self._configuration is not None:
            nq, nv = self.space.nq, self.space.nv
            x = xs[rows]
            rq, Jq = self._configuration(x[:, :nq], True)
            add_gauss_newton(out.lx[rows, :nv], out.lxx[rows, :nv, :nv], rq, Jq, W[:nv])
            add_diagonal(
                out.lx[rows, nv:], out.lxx[rows, nv:, nv:], x[:, nq:] - self.reference[nq:], W[nv:]
            )
        else:
            super().add_derivatives(xs, us, cache, weight, out)


class Posture(ResidualFeature):
    """Configuration regularization ``0.5 ||q (-) q_ref||^2_W`` (Pinocchio's ``difference``).

    Args:
        space: A ``MultibodySpace`` (or anything with ``model``, ``nq``, ``nv``).
        reference: ``q_ref`` (nq,).
        weights: ``W`` (nv,); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"posture"`` (``"posture_terminal"``) by default.
    """

    def __init__(
        self,
        space: MultibodySpace,
        reference: npt.ArrayLike,
        weights: npt.ArrayLike | None = None,
        *,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        self.space = space
        nq, nv = space.nq, space.nv
        self.nx, self.ndx = nq + nv, 2 * nv
        self.reference = as_vector(reference, nq, "reference")
        self.reference.setflags(write=False)
        self.weights = feature_weights(weights, nv)
        self.terminal = bool(terminal)
        self.name = name or default_name("posture", self.terminal)
        self._x_columns = slice(0, nv)
        self._configuration = _ConfigurationDifference(space.model, self.reference)

    def _residual(self, xs, us, rows, cache, jacobians):
        rq, Jq = self._configuration(xs[rows, : self.space.nq], jacobians)
        if Jq is not None and Jq.ndim == 2:
            Jq = np.broadcast_to(Jq, (rq.shape[0],) + Jq.shape)
        return rq, Jq, None

    def add_derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache, weight: float, out: CostDerivatives
    ) -> None:
        """Adds ``weight`` times the gradient and Gauss-Newton Hessian to ``out``."""
        rows, nv = self.rows(us.shape[0]), self.space.nv
        rq, Jq = self._configuration(xs[rows, : self.space.nq], True)
        W = weight * self.weights
        if Jq.ndim == 2:  # Euclidean: the identity
            add_diagonal(out.lx[rows, :nv], out.lxx[rows, :nv, :nv], rq, W)
        else:
            add_gauss_newton(out.lx[rows, :nv], out.lxx[rows, :nv, :nv], rq, Jq, W)


class _ConfigurationDifference:
    """``q (-) q_ref`` and its Jacobian with respect to ``q`` for many configurations."""

    def __init__(self, model: pin.Model, reference: Array) -> None:
        self.model, self.reference = model, reference
        self.euclidean = all(j.nq == j.nv for j in model.joints)
        # As MultibodySpace.difference: continuous-joint angles by atan2 (exact near zero).
        circles = [j for j in model.joints[1:] if j.nq == 2 and j.nv == 1]
        self._circle_q = np.array([j.idx_q for j in circles], dtype=int)
        self._circle_v = np.array([j.idx_v for j in circles], dtype=int)

    def __call__(self, qs: Array, jacobians: bool) -> tuple[Array, Array | None]:
        """Returns ``r`` (n, nv) and ``dr/dq`` (n, nv, nv) (the 2-D identity when Euclidean)."""
        model, q0, nv = self.model, self.reference, self.model.nv
        n = qs.shape[0]
        if self.euclidean:
            return qs - q0, (np.eye(nv) if jacobians else None)
        r = np.empty((n, nv))
        J = np.empty((n, nv, nv)) if jacobians else None
        difference, d_difference, ARG1 = pin.difference, pin.dDifference, pin.ARG1
        for t in range(n):
            r[t] = difference(model, q0, qs[t])
            if J is not None:
                J[t] = d_difference(model, q0, qs[t], ARG1)
        if self._circle_q.size:
            i = self._circle_q
            c0, s0, c1, s1 = q0[i], q0[i + 1], qs[:, i], qs[:, i + 1]
            r[:, self._circle_v] = np.arctan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
        return r, J


class JointLimits(ResidualFeature):
    """Smooth joint-limit penalty ``0.5 ||max(0, q - ub') + min(0, q - lb')||^2_W``.

    ``ub' = upper - margin`` and ``lb' = lower + margin``, over the coordinates of vector-space
    joints (revolute, prismatic, ...) with finite limits; continuous joints and free-flyers have
    none. The penalty is C1 (its gradient is continuous), with the Gauss-Newton Hessian
    ``diag(W * active)``.

    Args:
        model: The Pinocchio model (``lowerPositionLimit``, ``upperPositionLimit``).
        margin: Distance inside the limits where the penalty starts (rad or m).
        weights: ``W`` (nv,), indexed by velocity coordinate (entries of unlimited coordinates
            are ignored); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"joint_limits"`` (``"joint_limits_terminal"``) by default.

    Raises:
        ValueError: If no joint of the model has finite limits, or ``margin`` is not finite.
    """

    def __init__(
        self,
        model: pin.Model,
        margin: float = 0.0,
        weights: npt.ArrayLike | None = None,
        *,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        if not np.isfinite(margin):
            raise ValueError(f"margin must be finite; got {margin!r}")
        iq, iv = [], []
        for joint in model.joints[1:]:
            if joint.nq == joint.nv:
                iq.extend(range(joint.idx_q, joint.idx_q + joint.nq))
                iv.extend(range(joint.idx_v, joint.idx_v + joint.nv))
        iq, iv = np.array(iq, dtype=int), np.array(iv, dtype=int)
        lower, upper = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
        finite = (np.abs(lower) < _NO_LIMIT) & (np.abs(upper) < _NO_LIMIT) & (upper > lower)
        if not finite.any():
            raise ValueError("the model has no joint with finite position limits")
        self.model = model
        self.margin = float(margin)
        self.nx, self.ndx = model.nq + model.nv, 2 * model.nv
        self.q_indices, self.v_indices = iq[finite], iv[finite]
        self.lower = frozen(lower[finite] + self.margin)
        self.upper = frozen(upper[finite] - self.margin)
        self.weights = feature_weights(weights, model.nv)[self.v_indices]
        self.weights.setflags(write=False)
        self.terminal = bool(terminal)
        self.name = name or default_name("joint_limits", self.terminal)
        self._x_columns = slice(0, model.nv)

    def _violation(self, xs: Array, rows: slice) -> Array:
        q = xs[rows][:, self.q_indices]
        return np.maximum(0.0, q - self.upper) + np.minimum(0.0, q - self.lower)

    def _residual(self, xs, us, rows, cache, jacobians):
        r = self._violation(xs, rows)
        if not jacobians:
            return r, None, None
        rx = np.zeros((r.shape[0], r.shape[1], self.model.nv))
        rx[:, np.arange(r.shape[1]), self.v_indices] = r != 0.0
        return r, rx, None

    def add_derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache, weight: float, out: CostDerivatives
    ) -> None:
        """Adds ``weight W r`` and ``weight diag(W * active)`` on the limited coordinates."""
        rows, i = self.rows(us.shape[0]), self.v_indices
        r = self._violation(xs, rows)
        W = weight * self.weights
        out.lx[rows, i] += W * r
        out.lxx[rows, i, i] += W * (r != 0.0)


def _is_euclidean(space: StateSpace) -> bool:
    return isinstance(space, EuclideanSpace) or bool(getattr(space, "euclidean", False))
