"""The default warm start holds the start state still; on gravity-loaded arms it beats zeros."""

import numpy as np
import pinocchio as pin
import pytest

import robots
from ioc import (
    ILQR,
    ControlEffort,
    FramePosition,
    JointVelocity,
    LinearActuation,
    LinearCost,
    MultibodyDynamics,
    Problem,
)
from ioc.solvers import quasi_static, zero_controls

Q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_quasi_static_controls_hold_the_start_still(name, rng):
    robot = robots.load(name)
    dynamics = MultibodyDynamics.from_robot(robot, dt=0.01)
    x0 = dynamics.space.random(rng)
    x0[robot.nq :] = 0.0
    problem = Problem(dynamics, LinearCost([ControlEffort(robot.nu)], [1.0]), x0, horizon=5)
    us = quasi_static(problem)
    assert us.shape == (5, robot.nu)
    xs = dynamics.rollout(x0, us)
    np.testing.assert_allclose(xs, np.tile(x0, (6, 1)), atol=1e-10)
    # it is not the zero control: gravity needs torque
    assert np.linalg.norm(us[0]) > 1.0


def test_static_control_cancels_coriolis_and_damping_at_a_moving_state(rng):
    robot = robots.load("planar_arm", n_links=3, gravity=9.81)
    actuation = LinearActuation(np.eye(3)[:, :3], np.full(3, 0.3))
    dynamics = MultibodyDynamics(robot.model, 0.01, actuation=actuation)
    x = dynamics.space.random(rng)
    np.testing.assert_allclose(dynamics.acceleration(x, dynamics.static_control(x)), 0, atol=1e-9)


def _ur5_reaching(control_weight):
    robot = robots.load("ur5")
    dynamics = MultibodyDynamics.from_robot(robot, dt=0.02)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, Q0)
    start = data.oMf[robot.model.getFrameId(robot.frame)].translation
    target = start + np.array([-0.2, 0.2, 0.1])
    features = [
        FramePosition(robot.model, robot.frame, target),
        ControlEffort(robot.nu),
        JointVelocity(dynamics.space),
        FramePosition(robot.model, robot.frame, target, terminal=True),
    ]
    cost = LinearCost(features, [1.0, control_weight, 1e-2, 100.0])
    return Problem(dynamics, cost, np.concatenate((Q0, np.zeros(6))), horizon=60)


def test_gravity_loaded_arm_reaches_a_lower_cost_from_the_default_start():
    problem = _ur5_reaching(1e-3)
    default = ILQR(max_iter=300).solve(problem)
    zero = ILQR(max_iter=300, initial_controls=zero_controls).solve(problem)
    assert default.success
    # from zero controls the arm falls in the first rollout and iLQR stops in a worse minimum
    assert default.cost < 0.8 * zero.cost


def test_the_zero_start_stays_selectable_from_a_config(tmp_path):
    from ioc.app import config

    text = (
        'robot = "planar_arm"\ndt = 0.1\nhorizon = 5\n[x0]\nq = [0.1, 0.2]\n'
        '[[features]]\nname = "control_effort"\nweight = 1.0\n'
        '[solver]\nmethod = "ilqr"\nwarm_start = "zero"\n'
    )
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert config.load(path).solver.initial_controls is zero_controls
    path.write_text(text.replace('"zero"', '"hover"'))
    with pytest.raises(config.ConfigError, match=r"warm_start.*'hover'.*allowed"):
        config.load(path)
