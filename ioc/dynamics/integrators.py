"""Time integrators for second-order systems on manifolds, and the base class they act on.

Notation: a state is ``x = (q, v)`` with configuration ``q`` (nq,) and velocity ``v`` (nv,); its
tangent space has size ``ndx = 2 nv`` with perturbations ``(dq, dv)``. The continuous dynamics
give the acceleration ``a(x, u)`` (nv,). Every integrator here takes the form

    x_next = x (+) delta(x, u),     delta in the tangent space at x,

with

- ``SemiImplicitEuler``: ``delta = (dt (v + dt a), dt a)``, i.e. ``v' = v + dt a`` and
  ``q' = q (+) dt v'``: Crocoddyl's ``IntegratedActionModelEuler`` (symplectic Euler);
- ``ExplicitEuler``: ``delta = (dt v, dt a)``, the forward Euler step common in the IOC literature;
- ``RK4``: the classical Runge-Kutta step on ``f(x) = (v, a)``, each stage evaluated at
  ``x (+) c dt k`` and the stages combined in the tangent space at ``x``.

The derivatives follow by the chain rule,
``fx = J_x(x, delta) + J_delta(x, delta) d(delta)/dx`` and ``fu = J_delta(x, delta) d(delta)/du``,
where ``J_x, J_delta`` are the Jacobians of ``integrate`` (block-diagonal: Pinocchio's
``dIntegrate`` on ``q``, the identity on ``v``). Every integrator linearizes a whole horizon with
batched array arithmetic around one batched call of the acceleration derivatives.
"""

from __future__ import annotations

from typing import Any, Protocol

import numba
import numpy as np

from ioc.dynamics.base import DynamicsBase
from ioc.types import Array


class SecondOrderDynamics(DynamicsBase):
    """Discrete dynamics of a second-order system ``dv/dt = a(q, v, u)`` through an integrator.

    Subclasses set ``space``, ``nu``, ``dt``, ``nq``, ``nv`` and ``integrator`` and implement the
    acceleration and its derivatives; the integrator does the rest.
    """

    nq: int
    nv: int
    integrator: Integrator

    def acceleration(self, x: Array, u: Array, data: Any = None) -> Array:
        """Returns ``a(x, u)``, shape (nv,), without validation (``data`` as in ``step``)."""
        raise NotImplementedError

    def acceleration_derivatives(
        self, xs: Array, us: Array, *, with_acceleration: bool = True, data: Any = None
    ) -> tuple[Array | None, Array, Array]:
        """Accelerations and their derivatives at N knots, without validation.

        Args:
            xs: States, shape (N, nx).
            us: Controls, shape (N, nu).
            with_acceleration: Also return the accelerations (else ``None`` in their place).
            data: A workspace from ``create_data``; this thread's default when omitted.

        Returns:
            ``a`` (N, nv) or None, ``da_dx`` (N, nv, ndx) and ``da_du`` (N, nv, nu).
        """
        raise NotImplementedError

    def integrate_many(self, xs: Array, dxs: Array) -> Array:
        """Returns ``xs[i] (+) dxs[i]`` for N knots, shape (N, nx)."""
        raise NotImplementedError

    def integrate_jacobians_many(self, xs: Array, dxs: Array) -> tuple[Array, Array] | None:
        """Jacobians of the configuration part of ``integrate`` at N knots.

        Returns:
            ``(dq_next/dq, dq_next/d(dq))``, each (N, nv, nv), or None when the configuration
            space is Euclidean and both are the identity.
        """
        raise NotImplementedError

    @property
    def euclidean(self) -> bool:
        """Whether the configuration space is a vector space (``integrate`` is addition)."""
        raise NotImplementedError

    def _step(self, x: Array, u: Array, data: Any) -> Array:
        return self.integrator.step(self, x, u, data)

    def _derivatives(self, x: Array, u: Array, data: Any) -> tuple[Array, Array]:
        fx, fu = self._linearize(x[None], u[None], data)
        return fx[0], fu[0]

    def _linearize(self, xs: Array, us: Array, data: Any) -> tuple[Array, Array]:
        return self.integrator.linearize(self, xs, us, data)


class Integrator(Protocol):
    """Discretizes a :class:`SecondOrderDynamics` system over its time step."""

    semi_implicit: bool | None
    """For the two Euler steps, whether the configuration moves by the new velocity (True) or
    the old one (False), which compiled per-knot paths specialise on; None for other schemes."""

    def step(self, system: SecondOrderDynamics, x: Array, u: Array, data: Any) -> Array:
        """Returns the next state (``data``: the system's workspace)."""
        ...

    def linearize(
        self, system: SecondOrderDynamics, xs: Array, us: Array, data: Any
    ) -> tuple[Array, Array]:
        """Returns ``fx`` (N, ndx, ndx) and ``fu`` (N, ndx, nu) at N knots."""
        ...


def _compose(
    system: SecondOrderDynamics, xs: Array, deltas: Array | None, ddx: Array, ddu: Array
) -> tuple[Array, Array]:
    """Chains ``d(delta)/dx`` (N, ndx, ndx) and ``d(delta)/du`` through ``x (+) delta``.

    ``ddx`` and ``ddu`` are overwritten. ``deltas`` may be None for Euclidean systems.
    """
    nv = system.nv
    jacobians = None if system.euclidean else system.integrate_jacobians_many(xs, deltas)
    if jacobians is not None:
        Jq, Jd = jacobians
        ddx[:, :nv] = Jd @ ddx[:, :nv]
        ddu[:, :nv] = Jd @ ddu[:, :nv]
        ddx[:, :nv, :nv] += Jq
    else:
        ddx[:, np.arange(nv), np.arange(nv)] += 1.0
    ddx[:, np.arange(nv, 2 * nv), np.arange(nv, 2 * nv)] += 1.0
    return ddx, ddu


class SemiImplicitEuler:
    """Symplectic Euler: ``v' = v + dt a(q, v, u)``, ``q' = q (+) dt v'`` (Crocoddyl's Euler)."""

    semi_implicit = True

    def step(self, system: SecondOrderDynamics, x: Array, u: Array, data: Any) -> Array:
        """Returns the next state."""
        dt, nq = system.dt, system.nq
        a = system.acceleration(x, u, data)
        if system.euclidean:  # the rollout hot path: one compiled update, no integrate call
            return _symplectic_euclidean(x, a, dt, nq)
        v_next = x[nq:] + dt * a
        return system.space.integrate(x, np.concatenate((dt * v_next, dt * a)))

    def linearize(
        self, system: SecondOrderDynamics, xs: Array, us: Array, data: Any
    ) -> tuple[Array, Array]:
        """Returns ``fx`` (N, ndx, ndx) and ``fu`` (N, ndx, nu)."""
        dt, nv = system.dt, system.nv
        a, da_dx, da_du = system.acceleration_derivatives(
            xs, us, with_acceleration=not system.euclidean, data=data
        )
        N = xs.shape[0]
        ddx = np.empty((N, 2 * nv, 2 * nv))
        ddu = np.empty((N, 2 * nv, us.shape[1]))
        ddx[:, nv:] = dt * da_dx
        ddx[:, :nv] = dt * ddx[:, nv:]
        ddx[:, np.arange(nv), np.arange(nv, 2 * nv)] += dt
        ddu[:, nv:] = dt * da_du
        ddu[:, :nv] = dt * ddu[:, nv:]
        deltas = None
        if a is not None:
            dv = dt * a
            deltas = np.concatenate((dt * (xs[:, system.nq :] + dv), dv), axis=1)
        return _compose(system, xs, deltas, ddx, ddu)

    def __repr__(self) -> str:
        return "SemiImplicitEuler()"


@numba.njit(cache=True)
def _symplectic_euclidean(x, a, dt, nq):
    """``(q + dt v', v')`` with ``v' = v + dt a``, for a vector-space configuration."""
    out = np.empty_like(x)
    for i in range(x.shape[0] - nq):
        v_next = x[nq + i] + dt * a[i]
        out[nq + i] = v_next
        out[i] = x[i] + dt * v_next
    return out


class ExplicitEuler:
    """Forward Euler: ``q' = q (+) dt v``, ``v' = v + dt a(q, v, u)``."""

    semi_implicit = False

    def step(self, system: SecondOrderDynamics, x: Array, u: Array, data: Any) -> Array:
        """Returns the next state."""
        dt, v = system.dt, x[system.nq :]
        a = system.acceleration(x, u, data)
        return system.space.integrate(x, np.concatenate((dt * v, dt * a)))

    def linearize(
        self, system: SecondOrderDynamics, xs: Array, us: Array, data: Any
    ) -> tuple[Array, Array]:
        """Returns ``fx`` (N, ndx, ndx) and ``fu`` (N, ndx, nu)."""
        dt, nv = system.dt, system.nv
        a, da_dx, da_du = system.acceleration_derivatives(
            xs, us, with_acceleration=not system.euclidean, data=data
        )
        N = xs.shape[0]
        ddx = np.zeros((N, 2 * nv, 2 * nv))
        ddu = np.zeros((N, 2 * nv, us.shape[1]))
        ddx[:, nv:] = dt * da_dx
        ddx[:, np.arange(nv), np.arange(nv, 2 * nv)] = dt
        ddu[:, nv:] = dt * da_du
        deltas = None
        if a is not None:
            deltas = np.concatenate((dt * xs[:, system.nq :], dt * a), axis=1)
        return _compose(system, xs, deltas, ddx, ddu)

    def __repr__(self) -> str:
        return "ExplicitEuler()"


class RK4:
    """Classical fourth-order Runge-Kutta on ``f(x) = (v, a)``, stages on the manifold.

    Stage ``i`` is evaluated at ``x_i = x (+) c_i dt k_{i-1}`` with ``c = (0, 1/2, 1/2, 1)`` and
    ``x_next = x (+) dt/6 (k1 + 2 k2 + 2 k3 + k4)``; on a vector space this is the textbook RK4.
    """

    semi_implicit = None
    _c = (0.0, 0.5, 0.5, 1.0)
    _b = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)

    def step(self, system: SecondOrderDynamics, x: Array, u: Array, data: Any) -> Array:
        """Returns the next state."""
        nq, dt = system.nq, system.dt
        total = np.zeros(system.space.ndx)
        k = None
        for c, b in zip(self._c, self._b, strict=True):
            xi = x if k is None else system.space.integrate(x, c * dt * k)
            k = np.concatenate((xi[nq:], system.acceleration(xi, u, data)))
            total += b * k
        return system.space.integrate(x, dt * total)

    def linearize(
        self, system: SecondOrderDynamics, xs: Array, us: Array, data: Any
    ) -> tuple[Array, Array]:
        """Returns ``fx`` (N, ndx, ndx) and ``fu`` (N, ndx, nu)."""
        nq, nv, dt = system.nq, system.nv, system.dt
        N, ndx, nu = xs.shape[0], 2 * nv, us.shape[1]
        total = np.zeros((N, ndx))
        total_dx = np.zeros((N, ndx, ndx))
        total_du = np.zeros((N, ndx, nu))
        k = dk_dx = dk_du = None
        for c, b in zip(self._c, self._b, strict=True):
            if k is None:
                xi, dxi_dx, dxi_du = xs, None, None
            else:
                # x_i = x (+) c dt k_{i-1}: chain the previous stage through integrate.
                delta = c * dt * k
                xi = system.integrate_many(xs, delta)
                dxi_dx, dxi_du = _compose(system, xs, delta, c * dt * dk_dx, c * dt * dk_du)
            a, da_dx, da_du = system.acceleration_derivatives(xi, us, data=data)
            # k_i = f(x_i) = (v_i, a_i), Df(x_i) = [[0, I], [da_dx]] in the tangent space at x_i.
            k = np.concatenate((xi[:, nq:], a), axis=1)
            if dxi_dx is None:
                dk_dx = np.concatenate((np.zeros((N, nv, ndx)), da_dx), axis=1)
                dk_dx[:, np.arange(nv), np.arange(nv, ndx)] = 1.0
                dk_du = np.concatenate((np.zeros((N, nv, nu)), da_du), axis=1)
            else:
                dk_dx = np.concatenate((dxi_dx[:, nv:], da_dx @ dxi_dx), axis=1)
                dk_du = np.concatenate((dxi_du[:, nv:], da_dx @ dxi_du + da_du), axis=1)
            total += b * k
            total_dx += b * dk_dx
            total_du += b * dk_du
        delta = dt * total
        return _compose(system, xs, delta, dt * total_dx, dt * total_du)

    def __repr__(self) -> str:
        return "RK4()"


@numba.njit(cache=True)
def euler_knot_jacobians(t, fx, fu, da_dq, da_dv, Minv, B, damping, dt, semi_implicit):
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
