"""Dynamics written as formulas, differentiated by CasADi.

A second-order system on a vector space is given by its acceleration ``a(q, v, u)`` as a Python
function of CasADi symbols; CasADi generates ``a`` and its Jacobians, which are evaluated over all
knots of a horizon in one mapped call, and the integrators of :mod:`ioc.dynamics.integrators`
discretize it exactly as they do Pinocchio models. Two models from the literature are provided:
:func:`point_mass` (a double integrator) and :func:`cartpole`.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import casadi as ca
import numpy as np

from ioc.dynamics.integrators import Integrator, SecondOrderDynamics, SemiImplicitEuler
from ioc.errors import ShapeError
from ioc.spaces import EuclideanSpace
from ioc.types import Array

AccelerationFormula = Callable[[ca.SX, ca.SX, ca.SX], ca.SX]


class SymbolicDynamics(SecondOrderDynamics):
    """A second-order system ``dv/dt = a(q, v, u)`` on R^n written with CasADi symbols.

    Args:
        acceleration: Function of the symbols ``q`` (n,), ``v`` (n,), ``u`` (nu,) returning the
            acceleration expression (n,).
        n: Number of degrees of freedom (nq = nv = n).
        nu: Number of controls.
        dt: Time step in seconds.
        integrator: As for ``MultibodyDynamics``; semi-implicit Euler by default.

    Raises:
        ShapeError: If the expression does not have n entries.
    """

    def __init__(
        self,
        acceleration: AccelerationFormula,
        n: int,
        nu: int,
        dt: float,
        *,
        integrator: Integrator | None = None,
    ) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds; got {dt!r}")
        q, v, u = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("u", nu)
        a = ca.vec(ca.SX(acceleration(q, v, u)))
        if a.shape != (n, 1):
            raise ShapeError(f"acceleration returned shape {a.shape}; expected (n, 1) = ({n}, 1)")
        x = ca.vertcat(q, v)
        self._a = ca.Function("a", [x, u], [a])
        self._da = ca.Function("da", [x, u], [a, ca.jacobian(a, x), ca.jacobian(a, u)])
        self.space = EuclideanSpace(2 * n)
        self.nq = self.nv = int(n)
        self.nu = int(nu)
        self.dt = float(dt)
        self.integrator = integrator or SemiImplicitEuler()

    @property
    def euclidean(self) -> bool:
        """Always True."""
        return True

    def acceleration(self, x: Array, u: Array, data: None = None) -> Array:
        """Returns ``a(x, u)``, shape (n,)."""
        return np.asarray(self._a(x, u)).reshape(self.nv)

    def acceleration_derivatives(
        self, xs: Array, us: Array, *, with_acceleration: bool = True, data: None = None
    ) -> tuple[Array | None, Array, Array]:
        """Accelerations and derivatives at N knots in one mapped CasADi call."""
        N, nv, nu = xs.shape[0], self.nv, self.nu
        a, da_dx, da_du = _mapped(self._da, N)(xs.T, us.T)
        # A mapped call stacks the N results side by side: (rows, N * cols).
        a = np.asarray(a).T.copy()
        da_dx = np.asarray(da_dx).reshape(nv, N, 2 * nv).transpose(1, 0, 2).copy()
        da_du = np.asarray(da_du).reshape(nv, N, nu).transpose(1, 0, 2).copy()
        return (a if with_acceleration else None), da_dx, da_du

    def integrate_many(self, xs: Array, dxs: Array) -> Array:
        """Returns ``xs + dxs``."""
        return xs + dxs

    def integrate_jacobians_many(self, xs: Array, dxs: Array) -> None:
        """Returns None: the space is Euclidean."""
        return None

    def __repr__(self) -> str:
        return (
            f"SymbolicDynamics(n={self.nv}, nu={self.nu}, dt={self.dt}, "
            f"integrator={self.integrator!r})"
        )


@lru_cache(maxsize=64)
def _mapped(function: ca.Function, n: int) -> ca.Function:
    return function.map(n)


def point_mass(
    dim: int = 2, *, mass: float = 1.0, dt: float = 0.01, integrator=None
) -> SymbolicDynamics:
    """A point mass driven by a force: ``a = u / mass`` in ``dim`` dimensions.

    Args:
        dim: Number of dimensions.
        mass: Mass in kg.
        dt: Time step in seconds.
        integrator: As for :class:`SymbolicDynamics`.
    """
    return SymbolicDynamics(lambda q, v, u: u / mass, dim, dim, dt, integrator=integrator)


def cartpole(
    *,
    cart_mass: float = 1.0,
    pole_mass: float = 0.1,
    pole_length: float = 0.5,
    gravity: float = 9.81,
    dt: float = 0.01,
    integrator: Integrator | None = None,
) -> SymbolicDynamics:
    """The cart-pole with a uniform pole, force on the cart (the model of ``robots.cartpole``).

    ``q = (p, theta)``: cart position (m) and pole angle (rad), ``theta = 0`` upright and positive
    towards +x. With ``l = L / 2`` the distance to the pole's centre of mass and
    ``I = m_p L^2 / 12``, the Lagrange equations are
    ``M(theta) dv/dt = (u + m_p l sin(theta) w^2, m_p g l sin(theta))`` with
    ``M = [[m_c + m_p, m_p l cos(theta)], [m_p l cos(theta), m_p l^2 + I]]`` and ``w = v[1]``.

    Args:
        cart_mass: Cart mass in kg.
        pole_mass: Pole mass in kg.
        pole_length: Full pole length ``L`` in m.
        gravity: Gravity acceleration in m/s^2.
        dt: Time step in seconds.
        integrator: As for :class:`SymbolicDynamics`.
    """
    mc, mp, g = cart_mass, pole_mass, gravity
    ell, inertia = pole_length / 2.0, pole_mass * pole_length**2 / 12.0

    def acceleration(q: ca.SX, v: ca.SX, u: ca.SX) -> ca.SX:
        s, c, w = ca.sin(q[1]), ca.cos(q[1]), v[1]
        M = ca.vertcat(
            ca.horzcat(mc + mp, mp * ell * c), ca.horzcat(mp * ell * c, mp * ell**2 + inertia)
        )
        return ca.solve(M, ca.vertcat(u[0] + mp * ell * s * w**2, mp * g * ell * s))

    return SymbolicDynamics(acceleration, 2, 1, dt, integrator=integrator)
