from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import robots
from ioc import numdiff
from ioc.dynamics import (
    RK4,
    ExplicitEuler,
    FiniteDifferenceDynamics,
    LinearActuation,
    MultibodyDynamics,
    SemiImplicitEuler,
)
from ioc.errors import NonFiniteError, ShapeError
from tests.helpers import assert_jacobian_close

INTEGRATORS = [SemiImplicitEuler(), ExplicitEuler(), RK4()]
# Central differences with h = 1e-6 are exact to ~1e-9 here; 1e-6 relative leaves a wide margin
# while still catching any wrong term (those show up at 1e-3 and above).
RTOL = 1e-6


def _knots(robot, dynamics, rng, n=3):
    """Random states (q within limits, v ~ N(0, 1)) and controls within half the bounds."""
    lower = np.where(np.isfinite(robot.u_lower), robot.u_lower, -10.0)
    upper = np.where(np.isfinite(robot.u_upper), robot.u_upper, 10.0)
    mid, half = 0.5 * (lower + upper), 0.25 * (upper - lower)
    return [
        (dynamics.space.random(rng), mid + half * rng.uniform(-1, 1, robot.nu)) for _ in range(n)
    ]


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=repr)
@pytest.mark.parametrize("name", robots.names())
def test_dynamics_derivatives_match_finite_differences(name, integrator, rng):
    robot = robots.load(name)
    dynamics = MultibodyDynamics.from_robot(robot, 0.01, integrator=integrator)
    reference = FiniteDifferenceDynamics(dynamics)
    for x, u in _knots(robot, dynamics, rng):
        analytic, numeric = dynamics.derivatives(x, u), reference.derivatives(x, u)
        assert_jacobian_close(analytic.fx, numeric.fx, rtol=RTOL, label=f"{name} fx")
        assert_jacobian_close(analytic.fu, numeric.fu, rtol=RTOL, label=f"{name} fu")


@pytest.mark.parametrize("name", robots.names())
def test_integrate_difference_round_trip(name, rng):
    space = MultibodyDynamics.from_robot(robots.load(name), 0.01).space
    for _ in range(5):
        x, y = space.random(rng), space.random(rng)
        z = space.integrate(x, space.difference(x, y))
        np.testing.assert_allclose(space.difference(y, z), 0.0, atol=1e-10)
        np.testing.assert_allclose(z[space.nq :], y[space.nq :], atol=1e-12)


@pytest.mark.parametrize("name", ["kinova", "helicopter", "quadrotor", "ur5"])
def test_space_jacobians_match_finite_differences(name, rng):
    space = MultibodyDynamics.from_robot(robots.load(name), 0.01).space
    from ioc.spaces import EuclideanSpace

    tangent = EuclideanSpace(space.ndx)
    for _ in range(3):
        x, y = space.random(rng), space.random(rng)
        dx = 0.3 * rng.standard_normal(space.ndx)
        Jx, Jdx = space.integrate_jacobians(x, dx)
        assert_jacobian_close(
            Jx,
            numdiff.jacobian(lambda z: space.integrate(z, dx), x, space_in=space, space_out=space),
        )
        assert_jacobian_close(
            Jdx,
            numdiff.jacobian(
                lambda d: space.integrate(x, d), dx, space_in=tangent, space_out=space
            ),
        )
        J0, J1 = space.difference_jacobians(x, y)
        assert_jacobian_close(
            J0, numdiff.jacobian(lambda z: space.difference(z, y), x, space_in=space)
        )
        assert_jacobian_close(
            J1, numdiff.jacobian(lambda z: space.difference(x, z), y, space_in=space)
        )


def test_euler_step_equals_aba_then_hand_integration(arm, rng):
    dt = 0.01
    dynamics = MultibodyDynamics(arm.model, dt)
    data = arm.model.createData()
    for x, u in [(dynamics.space.random(rng), 10 * rng.standard_normal(arm.nu)) for _ in range(3)]:
        q, v = x[: arm.nq], x[arm.nq :]
        a = pin.aba(arm.model, data, q, v, u)
        v_next = v + dt * a
        q_next = pin.integrate(arm.model, q, dt * v_next)
        np.testing.assert_allclose(
            dynamics.step(x, u), np.concatenate((q_next, v_next)), atol=1e-12, rtol=0
        )


def test_explicit_euler_step_uses_current_velocity(arm, rng):
    dt = 0.01
    dynamics = MultibodyDynamics(arm.model, dt, integrator=ExplicitEuler())
    x, u = dynamics.space.random(rng), rng.standard_normal(arm.nu)
    q, v = x[: arm.nq], x[arm.nq :]
    a = pin.aba(arm.model, arm.model.createData(), q, v, u)
    expected = np.concatenate((pin.integrate(arm.model, q, dt * v), v + dt * a))
    np.testing.assert_allclose(dynamics.step(x, u), expected, atol=1e-12, rtol=0)


def test_rk4_converges_at_fourth_order(double_pendulum, rng):
    """Halving dt divides the one-step error (against a fine reference) by about 2^5."""
    x, u = np.array([0.5, -0.3, 0.2, 0.1]), np.array([0.3, -0.2])
    model = double_pendulum.model

    def advance(dt, steps):
        dyn = MultibodyDynamics(model, dt, integrator=RK4())
        y = x
        for _ in range(steps):
            y = dyn.step(y, u)
        return y

    reference = advance(0.05 / 64, 64)
    errors = [np.linalg.norm(advance(0.05 / n, n) - reference) for n in (1, 2)]
    assert 20 < errors[0] / errors[1] < 45


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=repr)
def test_linearize_stacks_per_knot_derivatives(integrator, rng):
    robot = robots.load("kinova")
    dynamics = MultibodyDynamics.from_robot(robot, 0.01, integrator=integrator)
    T = 5
    xs = np.array([dynamics.space.random(rng) for _ in range(T + 1)])
    us = rng.standard_normal((T, robot.nu))
    stacked = dynamics.linearize(xs, us)
    assert stacked.fx.shape == (T, 12, 12) and stacked.fu.shape == (T, 12, 6)
    for t in range(T):
        one = dynamics.derivatives(xs[t], us[t])
        np.testing.assert_allclose(stacked.fx[t], one.fx, atol=1e-14)
        np.testing.assert_allclose(stacked.fu[t], one.fu, atol=1e-14)


def test_damped_joint_subset_actuation_derivatives(double_pendulum, rng):
    actuation = LinearActuation(np.array([[1.0], [0.0]]), damping=np.array([0.3, 0.7]))
    dynamics = MultibodyDynamics(double_pendulum.model, 0.01, actuation=actuation)
    reference = FiniteDifferenceDynamics(dynamics)
    for _ in range(3):
        x, u = dynamics.space.random(rng), rng.standard_normal(1)
        assert_jacobian_close(dynamics.derivatives(x, u).fx, reference.derivatives(x, u).fx)
        assert_jacobian_close(dynamics.derivatives(x, u).fu, reference.derivatives(x, u).fu)
    # The damping torque really enters: the acceleration changes with it at fixed u.
    undamped = MultibodyDynamics(
        double_pendulum.model, 0.01, actuation=LinearActuation([[1.0], [0.0]])
    )
    x = np.array([0.1, 0.2, 1.0, -1.0])
    assert not np.allclose(dynamics.step(x, [0.0]), undamped.step(x, [0.0]))


def test_rollout_matches_repeated_steps(arm, rng):
    dynamics = MultibodyDynamics(arm.model, 0.01)
    x0 = dynamics.space.random(rng)
    us = rng.standard_normal((4, arm.nu))
    xs = dynamics.rollout(x0, us)
    assert xs.shape == (5, arm.nq + arm.nv)
    x = x0
    for t in range(4):
        x = dynamics.step(x, us[t])
        np.testing.assert_array_equal(xs[t + 1], x)


def test_bad_inputs_raise_clear_errors(arm):
    dynamics = MultibodyDynamics(arm.model, 0.01)
    x, u = np.zeros(12), np.zeros(6)
    with pytest.raises(ShapeError, match=r"x has shape \(11,\); expected \(12,\)"):
        dynamics.step(np.zeros(11), u)
    with pytest.raises(ShapeError, match=r"u has shape \(7,\); expected \(6,\)"):
        dynamics.derivatives(x, np.zeros(7))
    with pytest.raises(NonFiniteError, match="x has non-finite"):
        dynamics.step(np.full(12, np.nan), u)
    with pytest.raises(ShapeError, match="us has shape"):
        dynamics.linearize(np.zeros((3, 12)), np.zeros((2, 5)))
    with pytest.raises(ShapeError, match="xs has shape"):
        dynamics.linearize(np.zeros((5, 12)), np.zeros((2, 6)))
    with pytest.raises(ValueError, match="dt must be"):
        MultibodyDynamics(arm.model, 0.0)
    with pytest.raises(ShapeError, match="actuation has nv = 2"):
        MultibodyDynamics(arm.model, 0.01, actuation=LinearActuation(np.eye(2)))


def test_dynamics_pickle_and_threads_share_one_model(arm, rng):
    import pickle
    from concurrent.futures import ThreadPoolExecutor

    dynamics = MultibodyDynamics(arm.model, 0.01)
    xs = np.array([dynamics.space.random(rng) for _ in range(8)])
    us = rng.standard_normal((8, 6))
    expected = [dynamics.step(x, u) for x, u in zip(xs, us, strict=True)]
    twin = pickle.loads(pickle.dumps(dynamics))
    np.testing.assert_array_equal(twin.step(xs[0], us[0]), expected[0])
    # One instance from several threads: each thread writes its own default data.
    with ThreadPoolExecutor(4) as pool:
        steps = list(pool.map(lambda i: dynamics.step(xs[i], us[i]), range(8)))
    np.testing.assert_array_equal(np.array(steps), np.array(expected))
    # Explicit workspaces give the same results as the default one.
    data = dynamics.create_data()
    np.testing.assert_array_equal(dynamics.step(xs[1], us[1], data=data), expected[1])


@pytest.mark.parametrize("name", robots.names())
def test_difference_many_matches_difference_row_by_row(name, rng):
    space = MultibodyDynamics.from_robot(robots.load(name), 0.01).space
    x0s = np.array([space.random(rng) for _ in range(40)])
    # far pairs, near pairs (the Taylor branches of the SE(3) log) and identical pairs
    scales = np.repeat([3.0, 1e-2, 1e-5, 1e-9, 0.0], 8)[:, None]
    steps = scales * rng.standard_normal((40, space.ndx))
    x1s = np.array([space.integrate(x, dx) for x, dx in zip(x0s, steps, strict=True)])
    for joint in space.model.joints:
        if joint.shortname() == "JointModelFreeFlyer":  # q and -q: the same orientation
            x1s[::3, joint.idx_q + 3 : joint.idx_q + 7] *= -1.0
    expected = np.array([space.difference(a, b) for a, b in zip(x0s, x1s, strict=True)])
    np.testing.assert_allclose(space.difference_many(x0s, x1s), expected, rtol=0, atol=1e-12)


def test_difference_many_jacobian_matches_difference_jacobians(floating, rng):
    space = MultibodyDynamics.from_robot(floating, 0.01).space
    for _ in range(3):
        x, y = space.random(rng), space.random(rng)
        J0, J1 = space.difference_jacobians(x, y)
        assert_jacobian_close(
            J0,
            numdiff.jacobian(
                lambda z: space.difference_many(z[None], y[None])[0], x, space_in=space
            ),
        )
        assert_jacobian_close(
            J1,
            numdiff.jacobian(
                lambda z: space.difference_many(x[None], z[None])[0], y, space_in=space
            ),
        )
