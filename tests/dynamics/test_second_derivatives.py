"""Second derivatives of the dynamics by central differences of their analytic Jacobians."""

from __future__ import annotations

import numpy as np

from ioc.dynamics import MultibodyDynamics
from ioc.dynamics.finite_difference import second_derivatives


def test_second_derivatives_are_second_order_accurate(double_pendulum, rng):
    """f(x + d) - f(x) - fx d - 0.5 d'fxx d shrinks as |d|^3 (halving d divides it by ~8)."""
    dynamics = MultibodyDynamics(double_pendulum.model, 0.05)
    x, u = dynamics.space.random(rng), rng.standard_normal(2)
    fxx, fux, fuu = second_derivatives(dynamics, x[None], u[None])
    d = dynamics.derivatives(x, u)
    direction_x, direction_u = rng.standard_normal(4), rng.standard_normal(2)

    def remainder(scale):
        dx, du = scale * direction_x, scale * direction_u
        taylor = (
            d.fx @ dx
            + d.fu @ du
            + 0.5 * np.einsum("iab,a,b->i", fxx[0], dx, dx)
            + np.einsum("icb,c,b->i", fux[0], du, dx)
            + 0.5 * np.einsum("icd,c,d->i", fuu[0], du, du)
        )
        actual = dynamics.step(x + dx, u + du) - dynamics.step(x, u)
        return np.linalg.norm(actual - taylor)

    r1, r2 = remainder(0.1), remainder(0.05)
    assert 6.0 < r1 / r2 < 10.0
