from __future__ import annotations

import numpy as np
import pytest

import robots
from ioc.dynamics import (
    RK4,
    ExplicitEuler,
    FiniteDifferenceDynamics,
    MultibodyDynamics,
    SemiImplicitEuler,
    SymbolicDynamics,
    cartpole,
    point_mass,
)
from ioc.errors import ShapeError
from tests.helpers import assert_jacobian_close

INTEGRATORS = [SemiImplicitEuler(), ExplicitEuler(), RK4()]


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=repr)
def test_symbolic_cartpole_equals_pinocchio_cartpole(integrator, rng):
    robot = robots.load("cartpole", cart_mass=1.3, pole_mass=0.4, pole_length=0.8)
    reference = MultibodyDynamics.from_robot(robot, 0.02, integrator=integrator)
    symbolic = cartpole(
        cart_mass=1.3, pole_mass=0.4, pole_length=0.8, dt=0.02, integrator=integrator
    )
    T = 4
    xs = np.array([reference.space.random(rng) for _ in range(T)])
    us = rng.standard_normal((T, 1))
    for x, u in zip(xs, us, strict=True):
        np.testing.assert_allclose(symbolic.step(x, u), reference.step(x, u), atol=1e-12)
    ours, theirs = symbolic.linearize(xs, us), reference.linearize(xs, us)
    np.testing.assert_allclose(ours.fx, theirs.fx, atol=1e-11)
    np.testing.assert_allclose(ours.fu, theirs.fu, atol=1e-11)


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=repr)
def test_symbolic_derivatives_match_finite_differences(integrator, rng):
    dynamics = cartpole(dt=0.05, integrator=integrator)
    reference = FiniteDifferenceDynamics(dynamics)
    for _ in range(3):
        x, u = rng.standard_normal(4), rng.standard_normal(1)
        assert_jacobian_close(dynamics.derivatives(x, u).fx, reference.derivatives(x, u).fx)
        assert_jacobian_close(dynamics.derivatives(x, u).fu, reference.derivatives(x, u).fu)


def test_point_mass_is_a_double_integrator():
    dynamics = point_mass(3, mass=2.0, dt=0.1, integrator=ExplicitEuler())
    x, u = np.array([1.0, 2.0, 3.0, 0.5, -0.5, 0.0]), np.array([2.0, 0.0, -4.0])
    expected = np.concatenate((x[:3] + 0.1 * x[3:], x[3:] + 0.1 * u / 2.0))
    np.testing.assert_allclose(dynamics.step(x, u), expected, atol=1e-15)
    d = dynamics.derivatives(x, u)
    np.testing.assert_allclose(
        d.fx, np.block([[np.eye(3), 0.1 * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    )
    np.testing.assert_allclose(d.fu, np.vstack((np.zeros((3, 3)), 0.05 * np.eye(3))))


def test_symbolic_rejects_wrong_expression_size():
    with pytest.raises(ShapeError, match="expected"):
        SymbolicDynamics(lambda q, v, u: q[0], 2, 1, 0.01)
