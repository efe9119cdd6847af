"""Rigid-body dynamics on Pinocchio: the discrete forward dynamics of a model.

The state is ``x = (q, v)`` on a :class:`~ioc.spaces.multibody.MultibodySpace` (Pinocchio's
configuration ``q`` (nq,) and velocity ``v`` (nv,), tangent space of size ``2 nv``).

The continuous dynamics are forward dynamics by the articulated-body algorithm (ABA),
``a = ABA(q, v, tau)`` with ``tau = B u - damping * v`` (:class:`LinearActuation`); their
derivatives come from ``computeABADerivatives`` and are chained through the chosen integrator
(:mod:`ioc.dynamics.integrators`). The model is immutable; its workspace is a
:class:`MultibodyData` from :meth:`MultibodyDynamics.create_data`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

from ioc import native
from ioc.dynamics.actuation import LinearActuation
from ioc.dynamics.integrators import (
    Integrator,
    SecondOrderDynamics,
    SemiImplicitEuler,
    euler_knot_jacobians,
)
from ioc.errors import ShapeError
from ioc.spaces.multibody import MultibodySpace
from ioc.types import Array


class MultibodyData:
    """The workspace of one :class:`MultibodyDynamics`: a ``pinocchio.Data`` and views into it.

    Args:
        model: The Pinocchio model.
    """

    __slots__ = ("aba_buffers", "pinocchio")

    def __init__(self, model: pin.Model) -> None:
        self.pinocchio = model.createData()
        # Views of the buffers computeABADerivatives writes in place: each attribute access
        # builds a new wrapper, which costs as much as copying a matrix; Data never reallocates.
        d = self.pinocchio
        self.aba_buffers = (d.ddq_dq, d.ddq_dv, d.Minv, d.ddq)


class EulerStep(NamedTuple):
    """The parameters of an Euler step on a vector space, for the compiled loops (ioc.native)."""

    model: pin.Model
    B: np.ndarray
    """Actuation matrix (nv, nu)."""
    damping: np.ndarray
    """Viscous damping (nv,)."""
    dt: float
    semi_implicit: bool
    fully_actuated: bool
    """``tau = u`` exactly (``B = I``, no damping)."""


class MultibodyDynamics(SecondOrderDynamics):
    """Discrete forward dynamics of a Pinocchio model with analytic derivatives.

    Immutable and picklable; the methods write into a :class:`MultibodyData` passed as ``data=``
    (this thread's default when omitted), so one instance serves any number of threads.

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
        self._B = actuation.matrix
        self._damping = actuation.damping if actuation.damped else None
        self._fully_actuated = (
            actuation.nu == model.nv
            and np.array_equal(actuation.matrix, np.eye(model.nv))
            and not actuation.damped
        )
        # Vector-space configurations with an Euler step take the compiled per-knot path.
        self._euler = (
            getattr(self.integrator, "semi_implicit", None) if self.space.euclidean else None
        )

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

    def create_data(self) -> MultibodyData:
        """Returns a fresh workspace (a ``pinocchio.Data`` of the model)."""
        return MultibodyData(self.model)

    @property
    def euler_step(self) -> EulerStep | None:
        """The Euler step's parameters when the compiled loops apply, else None.

        They apply to vector-space configurations with an Euler integrator once
        :mod:`ioc.native` is built.
        """
        if self._euler is None or native.kernels() is None:
            return None
        B, damping = self._B, self.actuation.damping
        return EulerStep(self.model, B, damping, self.dt, self._euler, self._fully_actuated)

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

    def static_control(self, x: Array, data: MultibodyData | None = None) -> Array:
        """The control that holds the state still: zero acceleration at ``x``.

        Solves ``B u = rnea(q, v, 0) + damping * v`` in the least-squares sense (gravity, and
        at ``v != 0`` the Coriolis and damping forces); at ``v = 0`` this is Crocoddyl's
        ``quasiStatic``. An underactuated model gets the control closest to holding still.

        Args:
            x: State (nx,).
            data: A workspace; this thread's default when omitted.

        Returns:
            The control, shape (nu,).
        """
        nq = self.nq
        q, v = x[:nq], x[nq:]
        pdata = self._data(data).pinocchio
        tau = pin.rnea(self.model, pdata, q, v, np.zeros(self.nv)).copy()
        if self._damping is not None:
            tau += self._damping * v
        if self._fully_actuated:
            return tau
        u, *_ = np.linalg.lstsq(self._B, tau, rcond=None)
        return u

    def acceleration(self, x: Array, u: Array, data: MultibodyData | None = None) -> Array:
        """Returns ``ABA(q, v, tau(x, u))``, shape (nv,), without validation."""
        nq = self.nq
        tau = u if self._fully_actuated else self.torque(x, u)
        pdata = self._data(data).pinocchio
        return pin.aba(self.model, pdata, x[:nq], x[nq:], tau).copy()

    def acceleration_derivatives(
        self,
        xs: Array,
        us: Array,
        *,
        with_acceleration: bool = True,
        data: MultibodyData | None = None,
    ) -> tuple[Array | None, Array, Array]:
        """Accelerations and derivatives at N knots; see ``SecondOrderDynamics``."""
        data = self._data(data)
        model, pdata, nv = self.model, data.pinocchio, self.nv
        N = xs.shape[0]
        qs, vs, taus = self._knot_torques(xs, us)
        da_dx = np.empty((N, nv, 2 * nv))
        Minv = np.empty((N, nv, nv))
        a = np.empty((N, nv)) if with_acceleration else None
        da_dq, da_dv = da_dx[:, :, :nv], da_dx[:, :, nv:]
        # Only Pinocchio calls and copies in the per-knot loop; the chain rule is batched by the
        # integrator.
        ddq_dq, ddq_dv, data_Minv, ddq = data.aba_buffers
        derivatives = pin.computeABADerivatives
        for t in range(N):
            derivatives(model, pdata, qs[t], vs[t], taus[t])
            da_dq[t] = ddq_dq
            da_dv[t] = ddq_dv
            Minv[t] = data_Minv
            if a is not None:
                a[t] = ddq
        if self._damping is not None:
            da_dv -= Minv * self._damping
        da_du = Minv if self._fully_actuated else Minv @ self._B
        return a, da_dx, da_du

    def rollout(self, x0: Array, us: Array, *, data: MultibodyData | None = None) -> Array:
        """Simulates the controls ``us`` (T, nu) from ``x0`` (nx,); returns xs (T + 1, nx).

        Vector-space configurations with an Euler step run in one compiled call when
        :mod:`ioc.native` is built (the closed loop of zero gains).
        """
        step = self.euler_step
        if step is None:
            return super().rollout(x0, us, data=data)
        x0, us = self._check_rollout(x0, us)
        us = np.ascontiguousarray(us)
        T, nx, ndx = us.shape[0], self.space.nx, self.space.ndx
        xs, us_out = np.empty((T + 1, nx)), np.empty_like(us)
        zeros = np.zeros((T + 1, max(nx, ndx * self.nu)))
        native.kernels().rollout(
            self.model, self._data(data).pinocchio, *step[1:], x0, zeros[:, :nx].copy(), us,
            zeros[:T, : self.nu * ndx].copy(), zeros[:T, : self.nu].copy(), 0.0, False, us[0],
            us[0], False, zeros[0, :1].copy(), xs, us_out,
        )  # fmt: skip
        return xs

    def _knot_torques(self, xs: Array, us: Array) -> tuple[Array, Array, Array]:
        """Configurations, velocities and torques of N knots."""
        nq = self.nq
        qs, vs = xs[:, :nq], xs[:, nq:]
        taus = us if self._fully_actuated else us @ self._B.T
        if self._damping is not None:
            taus = taus - self._damping * vs
        return qs, vs, taus

    def _linearize(self, xs: Array, us: Array, data: MultibodyData) -> tuple[Array, Array]:
        """N knots; vector-space configurations with Euler integration take a compiled path.

        Each knot is one ``computeABADerivatives`` call and one compiled kernel writing ``fx[t]``
        and ``fu[t]`` straight from Pinocchio's buffers (no stacked copies, no batched chain rule).
        """
        if self._euler is None:
            return super()._linearize(xs, us, data)
        model, pdata, ndx = self.model, data.pinocchio, self.space.ndx
        N = xs.shape[0]
        step = self.euler_step
        if step is not None:  # the whole horizon in one compiled call
            fx, fu = np.empty((N, ndx, ndx)), np.empty((N, ndx, self.nu))
            native.kernels().linearize(
                model, pdata, *step[1:], np.ascontiguousarray(xs), np.ascontiguousarray(us), fx, fu
            )
            return fx, fu
        qs, vs, taus = self._knot_torques(xs, us)
        fx, fu = np.empty((N, ndx, ndx)), np.empty((N, ndx, self.nu))
        ddq_dq, ddq_dv, Minv, _ = data.aba_buffers
        B, damping, dt = self._B, self.actuation.damping, self.dt
        semi_implicit = self._euler
        derivatives = pin.computeABADerivatives
        for t in range(N):
            derivatives(model, pdata, qs[t], vs[t], taus[t])
            euler_knot_jacobians(t, fx, fu, ddq_dq, ddq_dv, Minv, B, damping, dt, semi_implicit)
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
