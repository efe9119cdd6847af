"""Rigid-body dynamics on Pinocchio: the state space of a model and its discrete dynamics.

The state is ``x = (q, v)`` with Pinocchio's configuration ``q`` (nq,) and velocity ``v`` (nv,);
the tangent space has size ``2 nv``. ``integrate`` and ``difference`` are Pinocchio's on ``q`` and
plain arithmetic on ``v``, exactly as Crocoddyl's ``StateMultibody``.

The continuous dynamics are forward dynamics by the articulated-body algorithm (ABA),
``a = ABA(q, v, tau)`` with ``tau = B u - damping * v`` (:class:`LinearActuation`); their
derivatives come from ``computeABADerivatives`` and are chained through the chosen integrator
(:mod:`ioc.dynamics.integrators`).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
import pinocchio as pin

from ioc.dynamics.actuation import LinearActuation
from ioc.dynamics.integrators import (
    ExplicitEuler,
    Integrator,
    SecondOrderDynamics,
    SemiImplicitEuler,
)
from ioc.errors import ShapeError
from ioc.types import Array


class MultibodySpace:
    """State space ``(q, v)`` of a Pinocchio model.

    Args:
        model: The Pinocchio model.
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.nq, self.nv = model.nq, model.nv
        self.nx, self.ndx = model.nq + model.nv, 2 * model.nv
        self.euclidean = all(j.nq == j.nv for j in model.joints)
        # Unbounded revolute joints store (cos, sin); see difference() for why they are redone here.
        circles = [j for j in model.joints[1:] if j.nq == 2 and j.nv == 1]
        self._circle_q = np.array([j.idx_q for j in circles], dtype=int)
        self._circle_v = np.array([j.idx_v for j in circles], dtype=int)
        self._random_low, self._random_high = self._random_ranges(model)

    def integrate(self, x: Array, dx: Array) -> Array:
        """Returns ``x (+) dx``: ``(integrate(q, dq), v + dv)``."""
        nq, nv = self.nq, self.nv
        return np.concatenate((pin.integrate(self.model, x[:nq], dx[:nv]), x[nq:] + dx[nv:]))

    def difference(self, x0: Array, x1: Array) -> Array:
        """Returns ``x1 (-) x0``: ``(difference(q0, q1), v1 - v0)``.

        The angle of an unbounded revolute joint is recomputed as ``atan2`` of the relative
        rotation: Pinocchio's SO(2) log returns 0 whenever rounding pushes the trace of the
        relative rotation above 2, which collapses relative angles below about 1e-8 rad and makes
        finite differences through ``difference`` noisy. Elsewhere the two agree to rounding.
        """
        nq = self.nq
        dq = pin.difference(self.model, x0[:nq], x1[:nq])
        if self._circle_q.size:
            i = self._circle_q
            c0, s0, c1, s1 = x0[i], x0[i + 1], x1[i], x1[i + 1]
            dq[self._circle_v] = np.arctan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
        return np.concatenate((dq, x1[nq:] - x0[nq:]))

    def integrate_jacobians(self, x: Array, dx: Array) -> tuple[Array, Array]:
        """Jacobians of ``integrate`` with respect to ``x`` and ``dx``, (ndx, ndx) each."""
        nq, nv = self.nq, self.nv
        Jx, Jdx = np.eye(self.ndx), np.eye(self.ndx)
        Jx[:nv, :nv], Jdx[:nv, :nv] = pin.dIntegrate(self.model, x[:nq], dx[:nv])
        return Jx, Jdx

    def difference_jacobians(self, x0: Array, x1: Array) -> tuple[Array, Array]:
        """Jacobians of ``difference`` with respect to ``x0`` and ``x1``, (ndx, ndx) each."""
        nq, nv = self.nq, self.nv
        J0, J1 = -np.eye(self.ndx), np.eye(self.ndx)
        J0[:nv, :nv], J1[:nv, :nv] = pin.dDifference(self.model, x0[:nq], x1[:nq])
        return J0, J1

    def neutral(self) -> Array:
        """Returns ``(neutral(model), 0)``."""
        return np.concatenate((pin.neutral(self.model), np.zeros(self.nv)))

    def random(self, rng: np.random.Generator) -> Array:
        """Returns a random state.

        ``q`` is the neutral configuration moved by a tangent vector drawn uniformly within the
        joint limits (within [-pi, pi] per tangent coordinate where a joint has no finite limits,
        such as continuous joints and free-flyers); ``v`` is standard normal.
        """
        dq = rng.uniform(self._random_low, self._random_high)
        q = pin.integrate(self.model, pin.neutral(self.model), dq)
        return np.concatenate((q, rng.standard_normal(self.nv)))

    @staticmethod
    def _random_ranges(model: pin.Model) -> tuple[Array, Array]:
        low, high = np.full(model.nv, -np.pi), np.full(model.nv, np.pi)
        for joint in model.joints[1:]:
            if joint.nq != joint.nv:
                continue
            iq, iv = (
                slice(joint.idx_q, joint.idx_q + joint.nq),
                slice(joint.idx_v, joint.idx_v + joint.nv),
            )
            lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
            finite = (
                (np.abs(lo) < 1e6) & (np.abs(hi) < 1e6) & (hi > lo)
            )  # URDFs write "none" as huge
            low[iv] = np.where(finite, lo, -np.pi)
            high[iv] = np.where(finite, hi, np.pi)
        return low, high

    def __repr__(self) -> str:
        return f"MultibodySpace(nq={self.nq}, nv={self.nv}, euclidean={self.euclidean})"

    def difference_many(self, x0s: Array, x1s: Array) -> Array:
        """Row-wise :meth:`difference`: ``x1s[i] (-) x0s[i]``, vectorized over the rows.

        Vector-space joints subtract, unbounded revolute joints take the ``atan2`` of
        :meth:`difference`, and a free-flyer follows Pinocchio's SE(3) difference through the
        relative quaternion (``log6`` of ``explog-quaternion.hxx``, with its Taylor branches), so
        the result agrees with :meth:`difference` to rounding. Models with other joints
        (spherical, planar) fall back to :meth:`difference` per row.

        Args:
            x0s: States (M, nx).
            x1s: States (M, nx).

        Returns:
            Tangent vectors, shape (M, ndx).
        """
        x0s, x1s = np.asarray(x0s, dtype=float), np.asarray(x1s, dtype=float)
        joints = self.model.joints[1:]
        free_flyer = "JointModelFreeFlyer"
        if not all(j.nq == j.nv or j.nv == 1 or j.shortname() == free_flyer for j in joints):
            rows = [self.difference(a, b) for a, b in zip(x0s, x1s, strict=True)]
            return np.array(rows).reshape(x0s.shape[0], self.ndx)
        out = np.empty((x0s.shape[0], self.ndx))
        out[:, self.nv :] = x1s[:, self.nq :] - x0s[:, self.nq :]
        eps = np.finfo(float).eps
        for joint in joints:
            q0 = x0s[:, joint.idx_q : joint.idx_q + joint.nq]
            q1 = x1s[:, joint.idx_q : joint.idx_q + joint.nq]
            dq = out[:, joint.idx_v : joint.idx_v + joint.nv]
            if joint.nq == joint.nv:
                dq[:] = q1 - q0
                continue
            if joint.nv == 1:  # (cos, sin)
                c0, s0, c1, s1 = q0[:, 0], q0[:, 1], q1[:, 0], q1[:, 1]
                dq[:, 0] = np.arctan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
                continue
            # free-flyer (p, quaternion (x, y, z, w)): the relative rotation conj(quat0) quat1
            # and p1 - p0 rotated by conj(quat0), by Eigen's formulas
            p0, u0, w0 = q0[:, :3], q0[:, 3:6], q0[:, 6:]
            p1, u1, w1 = q1[:, :3], q1[:, 3:6], q1[:, 6:]
            w = w0 * w1 + np.sum(u0 * u1, axis=1, keepdims=True)
            u = w0 * u1 - w1 * u0 - np.cross(u0, u1)
            t = -2.0 * np.cross(u0, p1 - p0)
            dp = p1 - p0 + w0 * t - np.cross(u0, t)
            # log3 of the relative quaternion, taken with w >= 0
            sign = np.where(w >= 0.0, 1.0, -1.0)
            w, u = sign * w, sign * u
            norm_sq = np.sum(u * u, axis=1, keepdims=True)
            norm = np.sqrt(norm_sq + eps * eps)
            half = np.arctan2(norm, w)
            small = norm_sq < eps ** (1.0 / 3.0)
            with np.errstate(divide="ignore", invalid="ignore"):  # in the branches not taken
                theta = np.where(small, 2.0 * (1.0 - norm_sq / (w * w) / 3.0) * norm / w, 2 * half)
                th2_2 = theta * theta / 4.0
                inv_sinc = np.where(
                    small, 2.0 * (1.0 + th2_2 / 6.0 + 7.0 / 360.0 * th2_2**2), theta / np.sin(half)
                )
                omega = inv_sinc * u
                t2 = np.sum(omega * omega, axis=1, keepdims=True)
                beta = np.where(
                    theta <= eps**0.25,
                    (1.0 / 3.0 - t2 / 4.0 / 45.0) / 4.0,
                    1.0 / t2 - (w / norm) * 0.5 / theta,
                )
            wxp = np.cross(omega, dp)
            dq[:, :3] = dp - 0.5 * wxp + beta * np.cross(omega, wxp)
            dq[:, 3:] = omega
        return out


class MultibodyDynamics(SecondOrderDynamics):
    """Discrete forward dynamics of a Pinocchio model with analytic derivatives.

    Owns a private ``pinocchio.Data``: one instance is not thread-safe; use :meth:`copy` to get an
    independent one per thread or process.

    Args:
        model: The Pinocchio model.
        dt: Time step in seconds.
        integrator: :class:`SemiImplicitEuler` (default, Crocoddyl's Euler), ``ExplicitEuler`` or
            ``RK4``.
        actuation: Map from controls to generalized forces; fully actuated when omitted.

    Raises:
        ValueError: If ``dt`` is not positive and finite.
        ShapeError: If the actuation does not match the model's nv.
    """

    def __init__(
        self,
        model: pin.Model,
        dt: float,
        *,
        integrator: Integrator | None = None,
        actuation: LinearActuation | None = None,
    ) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds; got {dt!r}")
        actuation = actuation or LinearActuation.full(model.nv)
        if actuation.nv != model.nv:
            raise ShapeError(
                f"actuation has nv = {actuation.nv}; expected the model's nv = {model.nv}"
            )
        self.model = model
        self.dt = float(dt)
        self.integrator = integrator or SemiImplicitEuler()
        self.actuation = actuation
        self.space = MultibodySpace(model)
        self.nq, self.nv, self.nu = model.nq, model.nv, actuation.nu
        self._data = model.createData()
        # Views of the buffers computeABADerivatives writes in place: each attribute access
        # builds a new wrapper, which costs as much as copying a matrix; Data never reallocates.
        d = self._data
        self._aba_buffers = (d.ddq_dq, d.ddq_dv, d.Minv, d.ddq)
        self._B = actuation.matrix
        self._damping = actuation.damping if actuation.damped else None
        self._fully_actuated = (
            actuation.nu == model.nv
            and np.array_equal(actuation.matrix, np.eye(model.nv))
            and not actuation.damped
        )
        # Vector-space configurations with an Euler step take the compiled per-knot paths.
        self._euclidean_euler = self.space.euclidean and type(self.integrator) in (
            SemiImplicitEuler,
            ExplicitEuler,
        )
        self._semi_implicit = type(self.integrator) is SemiImplicitEuler

    @classmethod
    def from_robot(
        cls, robot: Any, dt: float, *, integrator: Integrator | None = None
    ) -> MultibodyDynamics:
        """Builds the dynamics of a ``robots.RobotModel`` with its actuation and damping.

        Args:
            robot: A ``robots.RobotModel`` (``model``, ``actuation`` (nv, nu), ``damping`` (nv,)).
            dt: Time step in seconds.
            integrator: As in the constructor.
        """
        actuation = LinearActuation(robot.actuation, robot.damping)
        return cls(robot.model, dt, integrator=integrator, actuation=actuation)

    def copy(self) -> MultibodyDynamics:
        """Returns an equivalent instance with its own ``pinocchio.Data``."""
        return MultibodyDynamics(
            self.model, self.dt, integrator=self.integrator, actuation=self.actuation
        )

    @property
    def euclidean(self) -> bool:
        """Whether the configuration space is a vector space."""
        return self.space.euclidean

    def torque(self, x: Array, u: Array) -> Array:
        """Generalized forces ``tau = B u - damping * v``, shape (nv,)."""
        tau = u.copy() if self._fully_actuated else self._B @ u
        if self._damping is not None:
            tau = tau - self._damping * x[self.nq :]
        return tau

    def static_control(self, x: Array) -> Array:
        """The control that holds the state still: zero acceleration at ``x``.

        Solves ``B u = rnea(q, v, 0) + damping * v`` in the least-squares sense (gravity, and
        at ``v != 0`` the Coriolis and damping forces); at ``v = 0`` this is Crocoddyl's
        ``quasiStatic``. An underactuated model gets the control closest to holding still.

        Args:
            x: State (nx,).

        Returns:
            The control, shape (nu,).
        """
        nq = self.nq
        q, v = x[:nq], x[nq:]
        tau = pin.rnea(self.model, self._data, q, v, np.zeros(self.nv)).copy()
        if self._damping is not None:
            tau += self._damping * v
        if self._fully_actuated:
            return tau
        u, *_ = np.linalg.lstsq(self._B, tau, rcond=None)
        return u

    def acceleration(self, x: Array, u: Array) -> Array:
        """Returns ``ABA(q, v, tau(x, u))``, shape (nv,), without validation."""
        nq = self.nq
        tau = u if self._fully_actuated else self.torque(x, u)
        return pin.aba(self.model, self._data, x[:nq], x[nq:], tau).copy()

    def acceleration_derivatives(
        self, xs: Array, us: Array, *, with_acceleration: bool = True
    ) -> tuple[Array | None, Array, Array]:
        """Accelerations and derivatives at N knots; see ``SecondOrderDynamics``."""
        model, data, nq, nv = self.model, self._data, self.nq, self.nv
        N = xs.shape[0]
        qs, vs = xs[:, :nq], xs[:, nq:]
        taus = us if self._fully_actuated else us @ self._B.T
        if self._damping is not None:
            taus = taus - self._damping * vs
        da_dx = np.empty((N, nv, 2 * nv))
        Minv = np.empty((N, nv, nv))
        a = np.empty((N, nv)) if with_acceleration else None
        da_dq, da_dv = da_dx[:, :, :nv], da_dx[:, :, nv:]
        # Only Pinocchio calls and copies in the per-knot loop; the chain rule is batched by the
        # integrator.
        ddq_dq, ddq_dv, data_Minv, ddq = self._aba_buffers
        derivatives = pin.computeABADerivatives
        for t in range(N):
            derivatives(model, data, qs[t], vs[t], taus[t])
            da_dq[t] = ddq_dq
            da_dv[t] = ddq_dv
            Minv[t] = data_Minv
            if a is not None:
                a[t] = ddq
        if self._damping is not None:
            da_dv -= Minv * self._damping
        da_du = Minv if self._fully_actuated else Minv @ self._B
        return a, da_dx, da_du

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
        """Closed-loop rollout of an affine feedback policy; see ``DynamicsBase.rollout_policy``.

        For vector-space configurations with an Euler integrator, each knot is one compiled
        kernel (policy, torque, Euler update) and one ``pinocchio.aba`` call, which reads the
        knot from a buffer the kernel fills and leaves the acceleration in ``data.ddq``.
        """
        if not self._euclidean_euler:
            return super().rollout_policy(x0, xs_ref, us_ref, K, k, alpha, u_bounds=u_bounds)
        model, data, nq = self.model, self._data, self.nq
        T = us_ref.shape[0]
        xs = np.empty((T + 1, self.space.nx))
        us = np.empty((T, self.nu))
        xs[0] = x0
        x = np.empty(self.space.nx)
        q, v = x[:nq], x[nq:]
        tau = np.empty(self.nv)
        a = self._aba_buffers[3]  # data.ddq, overwritten in place by each aba call
        bounded = u_bounds is not None
        lb, ub = u_bounds if bounded else (us_ref[0], us_ref[0])
        B, damping, dt = self._B, self.actuation.damping, self.dt
        semi_implicit = self._semi_implicit
        aba = pin.aba
        with np.errstate(all="ignore"):
            u_ff = us_ref - alpha * k
            for t in range(T + 1):
                _policy_knot(
                    t, xs, us, x, tau, a, u_ff, xs_ref, K, bounded, lb, ub, B, damping, dt,
                    semi_implicit,
                )  # fmt: skip
                if t < T:
                    aba(model, data, q, v, tau)
        return xs, us

    def _derivatives(self, x: Array, u: Array) -> tuple[Array, Array]:
        """One knot; vector-space configurations with Euler integration take a compiled path."""
        if not self._euclidean_euler:
            return super()._derivatives(x, u)
        fx, fu = self._linearize(x[None], u[None])
        return fx[0], fu[0]

    def _linearize(self, xs: Array, us: Array) -> tuple[Array, Array]:
        """N knots; vector-space configurations with Euler integration take a compiled path.

        Each knot is one ``computeABADerivatives`` call and one compiled kernel writing ``fx[t]``
        and ``fu[t]`` straight from Pinocchio's buffers (no stacked copies, no batched chain rule).
        """
        if not self._euclidean_euler:
            return super()._linearize(xs, us)
        model, data, nq, ndx = self.model, self._data, self.nq, self.space.ndx
        N = xs.shape[0]
        qs, vs = xs[:, :nq], xs[:, nq:]
        taus = us if self._fully_actuated else us @ self._B.T
        if self._damping is not None:
            taus = taus - self._damping * vs
        fx, fu = np.empty((N, ndx, ndx)), np.empty((N, ndx, self.nu))
        ddq_dq, ddq_dv, Minv, _ = self._aba_buffers
        B, damping, dt = self._B, self.actuation.damping, self.dt
        semi_implicit = self._semi_implicit
        derivatives = pin.computeABADerivatives
        for t in range(N):
            derivatives(model, data, qs[t], vs[t], taus[t])
            _euler_jacobians(t, fx, fu, ddq_dq, ddq_dv, Minv, B, damping, dt, semi_implicit)
        return fx, fu

    def integrate_many(self, xs: Array, dxs: Array) -> Array:
        """Returns ``xs[i] (+) dxs[i]`` for N knots, shape (N, nx)."""
        nq, nv = self.nq, self.nv
        out = np.empty_like(xs)
        out[:, nq:] = xs[:, nq:] + dxs[:, nv:]
        if self.euclidean:
            out[:, :nq] = xs[:, :nq] + dxs[:, :nv]
        else:
            for t in range(xs.shape[0]):
                out[t, :nq] = pin.integrate(self.model, xs[t, :nq], dxs[t, :nv])
        return out

    def integrate_jacobians_many(self, xs: Array, dxs: Array) -> tuple[Array, Array] | None:
        """Pinocchio's ``dIntegrate`` at N knots, or None for Euclidean models."""
        if self.euclidean:
            return None
        N, nq, nv = xs.shape[0], self.nq, self.nv
        Jq, Jd = np.empty((N, nv, nv)), np.empty((N, nv, nv))
        for t in range(N):
            Jq[t], Jd[t] = pin.dIntegrate(self.model, xs[t, :nq], dxs[t, :nv])
        return Jq, Jd

    def __repr__(self) -> str:
        return (
            f"MultibodyDynamics(nq={self.nq}, nv={self.nv}, nu={self.nu}, dt={self.dt}, "
            f"integrator={self.integrator!r})"
        )


@numba.njit(cache=True)
def _policy_knot(
    t, xs, us, x, tau, a, u_ff, xs_ref, K, bounded, lb, ub, B, damping, dt, semi_implicit
):  # fmt: skip
    """One knot of ``rollout_policy`` for vector-space configurations, in place.

    Completes ``xs[t]`` from ``xs[t-1]`` and the acceleration ``a`` (t > 0), then (t < T) copies
    it to ``x`` and writes ``us[t] = u_ff[t] - K[t] (xs[t] - xs_ref[t])`` (clamped), with
    ``u_ff = us_ref - alpha k``, and ``tau = B us[t] - damping * v_t``.
    """
    nv = B.shape[0]
    nq = xs.shape[1] - nv
    if t > 0:
        for i in range(nv):
            v = xs[t - 1, nq + i]
            v_next = v + dt * a[i]
            xs[t, nq + i] = v_next
            xs[t, i] = xs[t - 1, i] + dt * (v_next if semi_implicit else v)
    if t == us.shape[0]:
        return
    x[:] = xs[t]
    nu, ndx = K.shape[1], K.shape[2]
    for i in range(nu):
        s = u_ff[t, i]
        for j in range(ndx):
            s -= K[t, i, j] * (xs[t, j] - xs_ref[t, j])
        if bounded:
            s = min(max(s, lb[i]), ub[i])
        us[t, i] = s
    for i in range(nv):
        s = -damping[i] * xs[t, nq + i]
        for j in range(nu):
            s += B[i, j] * us[t, j]
        tau[i] = s


@numba.njit(cache=True)
def _euler_jacobians(t, fx, fu, da_dq, da_dv, Minv, B, damping, dt, semi_implicit):
    """Writes ``fx[t]``, ``fu[t]`` of an Euler step on a vector space from ABA's derivatives.

    With ``A = [da_dq, da_dv - Minv diag(damping)]`` and ``Bu = Minv B``: the velocity rows are
    ``[0, I] + dt A`` and ``dt Bu``; the configuration rows are ``[I, dt I] + dt (dt A)`` and
    ``dt (dt Bu)`` (semi-implicit) or ``[I, dt I]`` and 0 (explicit), rounded as the batched
    integrators round them.
    """
    nv, nu = B.shape
    for i in range(nv):
        for j in range(nv):
            a_q = dt * da_dq[i, j]
            a_v = dt * (da_dv[i, j] - Minv[i, j] * damping[j])
            fx[t, nv + i, j] = a_q
            fx[t, nv + i, nv + j] = a_v
            fx[t, i, j] = dt * a_q if semi_implicit else 0.0
            fx[t, i, nv + j] = dt * a_v if semi_implicit else 0.0
        fx[t, i, nv + i] += dt
        fx[t, i, i] += 1.0
        fx[t, nv + i, nv + i] += 1.0
        for j in range(nu):
            s = 0.0
            for p in range(nv):
                s += Minv[i, p] * B[p, j]
            s *= dt
            fu[t, nv + i, j] = s
            fu[t, i, j] = dt * s if semi_implicit else 0.0
