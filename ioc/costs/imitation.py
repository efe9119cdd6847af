"""Imitation losses between a demonstration and a planned trajectory.

A loss ``L(xs, us) = sum_t l_t(x_t, u_t)`` compares a plan with a demonstration on the problem's
time grid. Every loss here is also a cost feature (``values``, ``derivatives`` over the whole
horizon, with Gauss-Newton Hessians), so that it can be added to a ``LinearCost`` for
loss-augmented planning (max-margin's most violated constraint, the direct-loss perturbation),
and exposes ``value`` and ``gradient`` for the learners' outer loops. Each is a least-squares
loss, ``L = 0.5 ||rho(xs, us)||^2``, with the residual ``rho`` (:meth:`residual`, a flat
vector: the per-knot state part, then the per-step control part) and its Jacobian
(:meth:`residual_jacobian`, a :class:`ResidualJacobian`).

- :class:`TrajectoryLoss`: ``0.5 sum_t m_t ||x_t (-) xd_t||^2_W + 0.5 c sum_t m_t ||u_t - ud_t||^2``
  in the tangent space, with a per-knot mask ``m`` (all ones, or keyframes only);
- :class:`TaskSpaceLoss`: ``0.5 sum_t m_t ||p(q_t) - pd_t||^2`` on a frame's positions, for
  demonstrations recorded in task space only;
- :class:`BoundedLoss`: ``sum_t m_t (1 - exp(-d_t^2 / sigma^2))`` of either, bounded per step
  so that ``cost - loss`` stays bounded below (Ratliff et al. 2006 use such losses); its
  residual is the inner one rescaled per knot, ``rho_t = g(d_t^2) r_t`` with
  ``0.5 g^2 d^2 = m (1 - exp(-d^2 / (m sigma^2)))`` (``g`` is smooth, ``sqrt(2) / sigma`` at 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ioc.costs.base import CostDerivatives, EvaluationCache
from ioc.costs.frames import FramePosition
from ioc.errors import ShapeError
from ioc.types import Array, as_matrix

__all__ = ["BoundedLoss", "ResidualJacobian", "TaskSpaceLoss", "TrajectoryLoss"]

SERIES_BELOW = 1.0
"""Below this ``a = d^2 / (m sigma^2)`` the bounded loss's residual scale uses the Taylor series
of ``phi(a) = (1 - exp(-a)) / a`` and ``phi'``: the closed forms lose digits to cancellation
near 0 (``phi'`` as ``eps / a^2``), and 18 terms are exact to 1e-16 for ``a < 1``."""
_PHI = np.array([(-1.0) ** k / math.factorial(k + 1) for k in range(18)])
"""Taylor coefficients of ``phi``: ``sum_k (-a)^k / (k + 1)!``."""


@dataclass(frozen=True)
class ResidualJacobian:
    """The Jacobian of a loss residual whose knot ``t`` depends on ``x_t`` and ``u_t`` only.

    The residual's state part is ``(T + 1, r)`` (one block per knot), its control part
    ``(T, s)`` (one per step); the blocks absent (None) are zero.
    """

    x: Array
    """d rho_state_t / d x_t, (T + 1, r, ndx)."""
    u: Array | None = None
    """d rho_control_t / d u_t, (T, s, nu)."""
    x_u: Array | None = None
    """d rho_state_t / d u_t for t < T, (T, r, nu)."""
    u_x: Array | None = None
    """d rho_control_t / d x_t, (T, s, ndx)."""

    def apply(self, dxs: Array, dus: Array) -> Array:
        """``d rho / d p`` from ``dxs = d xs / d p`` (P, T + 1, ndx), ``dus`` (P, T, nu): (n_r, P)."""
        P = dxs.shape[0]
        state = np.einsum("tij,ktj->tik", self.x, dxs)
        if self.x_u is not None:
            state[:-1] += np.einsum("tij,ktj->tik", self.x_u, dus)
        if self.u is None:
            return state.reshape(-1, P)
        control = np.einsum("tij,ktj->tik", self.u, dus)
        if self.u_x is not None:
            control += np.einsum("tij,ktj->tik", self.u_x, dxs[:, :-1])
        return np.concatenate((state.reshape(-1, P), control.reshape(-1, P)))


def _flat(state: Array, control: Array | None) -> Array:
    return state.ravel() if control is None else np.concatenate((state.ravel(), control.ravel()))


class TrajectoryLoss:
    """Squared tangent-space distance to demonstrated states (and optionally controls).

    Args:
        space: The state space of the problem.
        xs: Demonstrated states (T + 1, nx) on the problem's time grid.
        us: Demonstrated controls (T, nu); needed when ``control_weight > 0``.
        state_weights: Diagonal weights ``W`` (ndx,); ones when omitted.
        control_weight: Weight ``c`` of the control term.
        knots: Indices of the knots compared (keyframes); all knots when omitted.
        name: Feature name when used inside a cost.
    """

    def __init__(
        self,
        space,
        xs: npt.ArrayLike,
        us: npt.ArrayLike | None = None,
        *,
        state_weights: npt.ArrayLike | None = None,
        control_weight: float = 0.0,
        knots: npt.ArrayLike | None = None,
        name: str = "loss",
    ) -> None:
        xs = np.asarray(xs, dtype=float)
        if xs.ndim != 2 or xs.shape[1] != space.nx:
            raise ShapeError(f"xs has shape {xs.shape}; expected (T + 1, nx) = (T + 1, {space.nx})")
        self.space, self.name = space, name
        self.T = xs.shape[0] - 1
        self.xs = as_matrix(xs, xs.shape, "xs")
        self.nx, self.ndx = space.nx, space.ndx
        self.control_weight = float(control_weight)
        if not self.control_weight >= 0:
            raise ValueError(f"control_weight must be >= 0; got {control_weight}")
        if self.control_weight > 0:
            if us is None:
                raise ValueError("control_weight > 0 needs demonstrated controls us")
            self.us = as_matrix(us, (self.T, np.shape(us)[1]), "us", "(T, nu)")
        else:
            self.us = None
        w = np.ones(space.ndx) if state_weights is None else np.asarray(state_weights, float)
        if w.shape != (space.ndx,):
            raise ShapeError(f"state_weights has shape {w.shape}; expected (ndx,) = ({space.ndx},)")
        self.state_weights = w
        self.mask = _mask(knots, self.T + 1)

    def residual(self, xs: Array, us: Array) -> Array:
        """``sqrt(m W) (x_t (-) xd_t)`` per knot, then ``sqrt(c m) (u_t - ud_t)`` per step, flat."""
        return _flat(*self.residual_parts(xs, us))

    def residual_parts(self, xs: Array, us: Array) -> tuple[Array, Array | None]:
        """The residual's state part (T + 1, ndx) and control part (T, nu) or None."""
        state = np.sqrt(self.mask[:, None] * self.state_weights) * self._difference(xs)
        if self.us is None:
            return state, None
        return state, self._control_scale()[:, None] * (us - self.us)

    def residual_jacobian(self, xs: Array, us: Array) -> ResidualJacobian:
        """Jacobian of :meth:`residual`."""
        x = np.sqrt(self.mask[:, None] * self.state_weights)[:, :, None] * (
            self._difference_jacobians(xs)
        )
        if self.us is None:
            return ResidualJacobian(x)
        nu = self.us.shape[1]
        return ResidualJacobian(x, self._control_scale()[:, None, None] * np.eye(nu))

    def value(self, xs: Array, us: Array) -> float:
        """The loss."""
        return float(self.values(xs, us).sum())

    def values(self, xs: Array, us: Array, cache=None) -> Array:
        """Per-knot loss terms (T + 1,)."""
        d = self._difference(xs)
        out = 0.5 * self.mask * ((d * d) @ self.state_weights)
        if self.us is not None:
            e = us - self.us
            out[:-1] += 0.5 * self.control_weight * self.mask[:-1] * np.sum(e * e, axis=1)
        return out

    def gradient(self, xs: Array, us: Array) -> tuple[Array, Array]:
        """``(dL/dxs (T + 1, ndx), dL/dus (T, nu))`` in the tangent space."""
        d = self.derivatives(xs, us)
        return d.lx, d.lu

    def derivatives(self, xs: Array, us: Array, cache=None) -> CostDerivatives:
        """Gradient and Gauss-Newton Hessian at every knot."""
        T, nu = us.shape
        out = CostDerivatives.zeros(T, self.ndx, nu)
        d = self._difference(xs)
        J = self._difference_jacobians(xs)  # (T + 1, ndx, ndx) d(diff)/dx
        mw = self.mask[:, None] * self.state_weights
        out.lx[:] = np.einsum("tji,tj->ti", J, mw * d)
        out.lxx[:] = np.einsum("tji,tj,tjk->tik", J, mw, J)
        if self.us is not None:
            c = self.control_weight * self.mask[:-1, None]
            out.lu[:] = c * (us - self.us)
            out.luu[:] = c[:, :, None] * np.eye(nu)
        return out

    def _control_scale(self) -> Array:
        return np.sqrt(self.control_weight * self.mask[:-1])

    def _difference(self, xs: Array) -> Array:
        if getattr(self.space, "euclidean", False):
            return xs - self.xs
        return np.array([self.space.difference(a, b) for a, b in zip(self.xs, xs, strict=True)])

    def _difference_jacobians(self, xs: Array) -> Array:
        if getattr(self.space, "euclidean", False):
            return np.broadcast_to(np.eye(self.ndx), (xs.shape[0], self.ndx, self.ndx))
        return np.array(
            [self.space.difference_jacobians(a, b)[1] for a, b in zip(self.xs, xs, strict=True)]
        )


class TaskSpaceLoss:
    """Squared distance of a frame's positions to demonstrated task-space positions.

    Args:
        model: The Pinocchio model.
        frame: Frame name.
        positions: Demonstrated positions (T + 1, 3) on the problem's time grid (m).
        knots: Indices of the knots compared; all knots when omitted.
        name: Feature name when used inside a cost.
    """

    def __init__(
        self, model, frame: str, positions: npt.ArrayLike, *, knots: npt.ArrayLike | None = None,
        name: str = "loss",
    ) -> None:  # fmt: skip
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ShapeError(f"positions has shape {positions.shape}; expected (T + 1, 3)")
        self.T = positions.shape[0] - 1
        self.positions = as_matrix(positions, positions.shape, "positions")
        self.mask = _mask(knots, self.T + 1)
        self.name = name
        # A running and a terminal frame-position feature with zero targets share one
        # kinematics pass and give the positions and Jacobians at every knot.
        self._running = FramePosition(model, frame, np.zeros(3), name=f"{name}_running")
        self._terminal = FramePosition(
            model, frame, np.zeros(3), terminal=True, name=f"{name}_final"
        )
        self.requirements = self._running.requirements + self._terminal.requirements
        self.ndx = 2 * model.nv

    def _positions(self, xs, us, cache, jacobians):
        """Frame positions (T + 1, 3) and, with ``jacobians``, their Jacobians (T + 1, 3, ndx)."""
        feats = (self._running, self._terminal)
        if cache is None:
            cache = EvaluationCache.for_features(feats, xs, us, derivatives=jacobians)
        if not jacobians:  # a values-only evaluation (inside a cost) has no Jacobians
            T = us.shape[0]
            p = np.empty((T + 1, 3))
            for f in feats:
                p[f.rows(T)] = f._residual(xs, us, f.rows(T), cache, False)[0]
            return p, None
        # Each feature's residual is p - 0 at its own knots and zero elsewhere: their sum is p.
        running, terminal = (f.residual(xs, us, cache) for f in feats)
        return running.r + terminal.r, running.rx + terminal.rx

    def residual(self, xs: Array, us: Array) -> Array:
        """``sqrt(m) (p_t - pd_t)`` per knot, flat ((T + 1) 3,)."""
        return self.residual_parts(xs, us)[0].ravel()

    def residual_parts(self, xs: Array, us: Array) -> tuple[Array, None]:
        """The residual per knot (T + 1, 3), and no control part."""
        p, _ = self._positions(xs, us, None, False)
        return np.sqrt(self.mask)[:, None] * (p - self.positions), None

    def residual_jacobian(self, xs: Array, us: Array) -> ResidualJacobian:
        """Jacobian of :meth:`residual`."""
        _, J = self._positions(xs, us, None, True)
        return ResidualJacobian(np.sqrt(self.mask)[:, None, None] * J)

    def value(self, xs: Array, us: Array) -> float:
        """The loss."""
        return float(self.values(xs, us).sum())

    def values(self, xs: Array, us: Array, cache=None) -> Array:
        """Per-knot loss terms (T + 1,)."""
        p, _ = self._positions(xs, us, cache, False)
        d = p - self.positions
        return 0.5 * self.mask * np.sum(d * d, axis=1)

    def gradient(self, xs: Array, us: Array) -> tuple[Array, Array]:
        """``(dL/dxs (T + 1, ndx), dL/dus (T, nu))``."""
        d = self.derivatives(xs, us)
        return d.lx, d.lu

    def derivatives(self, xs: Array, us: Array, cache=None) -> CostDerivatives:
        """Gradient and Gauss-Newton Hessian at every knot."""
        T, nu = us.shape
        nv = self.ndx // 2
        p, J = self._positions(xs, us, cache, True)
        J = J[:, :, :nv]
        d = self.mask[:, None] * (p - self.positions)
        out = CostDerivatives.zeros(T, self.ndx, nu)
        out.lx[:, :nv] = np.einsum("tji,tj->ti", J, d)
        out.lxx[:, :nv, :nv] = np.einsum("t,tji,tjk->tik", self.mask, J, J)
        return out


class BoundedLoss:
    """``sum_t m_t (1 - exp(-r_t'r_t / sigma^2))`` of a loss's per-knot residual ``r_t``.

    Each step contributes at most 1, so ``cost - scale * loss`` stays bounded below and the
    loss-augmented problem is well posed. The Hessian keeps the positive part of the exact one,
    ``2 e / sigma^2 J'J`` with ``e = exp(-|r|^2 / sigma^2)``.

    Args:
        loss: A :class:`TrajectoryLoss` or :class:`TaskSpaceLoss` (its residual and Jacobian).
        sigma: Distance scale of the saturation, in the residual's units.
    """

    def __init__(self, loss, sigma: float) -> None:
        if not sigma > 0:
            raise ValueError(f"sigma must be positive; got {sigma}")
        self.loss, self.sigma = loss, float(sigma)
        self.name = f"bounded_{loss.name}"
        self.requirements = getattr(loss, "requirements", ())

    @property
    def mask(self) -> Array:
        """The inner loss's per-knot mask (T + 1,)."""
        return self.loss.mask

    def value(self, xs: Array, us: Array) -> float:
        """The loss."""
        return float(self.values(xs, us).sum())

    def values(self, xs: Array, us: Array, cache=None) -> Array:
        """Per-knot loss terms (T + 1,)."""
        s = 2.0 * self.loss.values(xs, us, cache)  # = m |r|^2_W
        active = self.loss.mask > 0
        out = np.zeros_like(s)
        m = self.loss.mask[active]
        out[active] = -m * np.expm1(-s[active] / (m * self.sigma**2))  # exact for small s
        return out

    def residual(self, xs: Array, us: Array) -> Array:
        """``g(s_t) r_t``: the inner residual rescaled per knot (see the module docstring)."""
        return _flat(*self.residual_parts(xs, us))

    def residual_parts(self, xs: Array, us: Array) -> tuple[Array, Array | None]:
        """The rescaled state part (T + 1, r) and control part (T, s) or None."""
        g, _ = self._scale(xs, us)
        state, control = self.loss.residual_parts(xs, us)
        return g[:, None] * state, None if control is None else g[:-1, None] * control

    def residual_jacobian(self, xs: Array, us: Array) -> ResidualJacobian:
        """Jacobian of :meth:`residual`: ``g J + 2 g'(s) r (r'J)`` per knot, where ``s_t`` sums
        both parts of knot ``t``, so that each part also moves with the other's variable.
        """
        g, dg = self._scale(xs, us)
        state, control = self.loss.residual_parts(xs, us)
        inner = self.loss.residual_jacobian(xs, us)
        ds_dx = 2.0 * np.einsum("ti,tij->tj", state, inner.x)  # d s_t / d x_t from the state part
        x = g[:, None, None] * inner.x + dg[:, None, None] * state[:, :, None] * ds_dx[:, None, :]
        if control is None:
            return ResidualJacobian(x)
        ds_du = 2.0 * np.einsum("ti,tij->tj", control, inner.u)
        G, dG = g[:-1, None, None], dg[:-1, None, None]
        return ResidualJacobian(
            x=x,
            u=G * inner.u + dG * control[:, :, None] * ds_du[:, None, :],
            x_u=dG * state[:-1, :, None] * ds_du[:, None, :],
            u_x=dG * control[:, :, None] * ds_dx[:-1, None, :],
        )

    def gradient(self, xs: Array, us: Array) -> tuple[Array, Array]:
        """``(dL/dxs, dL/dus)``."""
        d = self.derivatives(xs, us)
        return d.lx, d.lu

    def derivatives(self, xs: Array, us: Array, cache=None) -> CostDerivatives:
        """Gradient (exact) and the positive part of the Hessian."""
        inner = self.loss.derivatives(xs, us, cache)  # gradient of 0.5 m|r|^2, GN m J'J
        m = self.loss.mask
        s = 2.0 * self.loss.values(xs, us, cache)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(m > 0, 2.0 / self.sigma**2 * np.exp(-s / (m * self.sigma**2)), 0.0)
        T = us.shape[0]
        return CostDerivatives(
            lx=scale[:, None] * inner.lx,
            lu=scale[:-1, None] * inner.lu,
            lxx=scale[:, None, None] * inner.lxx,
            lux=scale[:-1, None, None] * inner.lux,
            luu=scale[:-1, None, None] * inner.luu[:T],
        )

    def _scale(self, xs: Array, us: Array) -> tuple[Array, Array]:
        """``g(s_t)`` and ``g'(s_t)`` per knot (T + 1,), ``s_t = m_t |r_t|^2`` of the inner loss.

        With ``a = s / (m sigma^2)`` and ``phi(a) = (1 - exp(-a)) / a``,
        ``g = sqrt(2 phi(a)) / sigma`` and ``g' = phi'(a) / (sigma sqrt(2 phi(a)) m sigma^2)``.
        """
        m = self.loss.mask
        s = 2.0 * self.loss.values(xs, us)
        g, dg = np.zeros_like(s), np.zeros_like(s)
        active = m > 0
        c = m[active] * self.sigma**2
        a = s[active] / c
        small = a < SERIES_BELOW
        b = np.where(small, 1.0, a)  # the closed forms, evaluated away from a = 0 only
        phi = np.where(small, np.polynomial.polynomial.polyval(a, _PHI), -np.expm1(-b) / b)
        dphi = np.where(
            small, np.polynomial.polynomial.polyval(a, _PHI[1:] * np.arange(1, _PHI.size)),
            (np.exp(-b) * (b + 1) - 1) / (b * b),
        )  # fmt: skip
        root = np.sqrt(2.0 * phi) / self.sigma
        g[active] = root
        dg[active] = dphi / (self.sigma**2 * root) / c
        return g, dg


def _mask(knots, n: int) -> Array:
    mask = np.zeros(n)
    if knots is None:
        mask[:] = 1.0
        return mask
    idx = np.asarray(knots, dtype=int)
    if idx.ndim != 1 or idx.size == 0 or idx.min() < 0 or idx.max() >= n:
        raise ValueError(f"knots must be indices within [0, {n}); got {knots!r}")
    mask[idx] = 1.0
    return mask
