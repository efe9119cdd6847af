"""Imitation losses agree with themselves: value, residual, residual Jacobian and gradient.

For every loss class, ``value() == 0.5 ||residual()||^2``, the residual Jacobian matches
central differences of the residual in the tangent space (states) and in the controls, and the
gradient is ``J' residual``: the least-squares route of the learners minimises the objective the
losses report.
"""

from __future__ import annotations

import numpy as np
import pytest

import robots
from ioc.costs.imitation import BoundedLoss, TaskSpaceLoss, TrajectoryLoss
from ioc.dynamics import MultibodyDynamics
from tests.helpers import assert_jacobian_close

T = 6
STEP = 1e-6


@pytest.fixture(scope="module")
def kinova():
    """A robot with continuous joints (nq != nv): the tangent space is not the coordinates."""
    robot = robots.load("kinova")
    return robot, MultibodyDynamics.from_robot(robot, 0.05)


def _trajectory(space, nu, rng):
    xs = np.array([space.random(rng) for _ in range(T + 1)])
    return xs, rng.standard_normal((T, nu))


def _losses(robot, dynamics, rng):
    space = dynamics.space
    demo_xs, demo_us = _trajectory(space, dynamics.nu, rng)
    weights = rng.uniform(0.5, 2.0, space.ndx)
    positions = rng.standard_normal((T + 1, 3))
    return {
        "trajectory": TrajectoryLoss(space, demo_xs),
        "trajectory_weighted_keyframes": TrajectoryLoss(
            space, demo_xs, state_weights=weights, knots=[1, 3, T]
        ),
        "trajectory_controls": TrajectoryLoss(space, demo_xs, demo_us, control_weight=0.3),
        "task_space": TaskSpaceLoss(robot.model, robot.frame, positions, knots=[0, 2, 5, T]),
        # sigma large enough that the residuals sit in the curved part of the saturation
        "bounded": BoundedLoss(TrajectoryLoss(space, demo_xs), sigma=2.0),
        "bounded_controls": BoundedLoss(
            TrajectoryLoss(space, demo_xs, demo_us, control_weight=0.5, knots=[0, 2, 4]),
            sigma=1.5,
        ),
        "bounded_task_space": BoundedLoss(TaskSpaceLoss(robot.model, robot.frame, positions), 1.0),
    }


def _numeric_jacobian(loss, space, xs, us):
    """Central differences of the residual: (n_r, (T + 1) ndx + T nu)."""
    columns = []
    for t in range(T + 1):
        for j in range(space.ndx):
            e = np.zeros(space.ndx)
            e[j] = STEP
            plus, minus = xs.copy(), xs.copy()
            plus[t] = space.integrate(xs[t], e)
            minus[t] = space.integrate(xs[t], -e)
            columns.append((loss.residual(plus, us) - loss.residual(minus, us)) / (2 * STEP))
    for t in range(T):
        for j in range(us.shape[1]):
            plus, minus = us.copy(), us.copy()
            plus[t, j] += STEP
            minus[t, j] -= STEP
            columns.append((loss.residual(xs, plus) - loss.residual(xs, minus)) / (2 * STEP))
    return np.array(columns).T


def _dense(jacobian, ndx, nu):
    """The structured Jacobian applied to unit perturbations of every variable."""
    P = (T + 1) * ndx + T * nu
    dxs, dus = np.zeros((P, T + 1, ndx)), np.zeros((P, T, nu))
    for p in range(P):
        if p < (T + 1) * ndx:
            dxs[p, p // ndx, p % ndx] = 1.0
        else:
            q = p - (T + 1) * ndx
            dus[p, q // nu, q % nu] = 1.0
    return jacobian.apply(dxs, dus)


@pytest.mark.parametrize(
    "name",
    ["trajectory", "trajectory_weighted_keyframes", "trajectory_controls", "task_space", "bounded",
     "bounded_controls", "bounded_task_space"],
)  # fmt: skip
def test_loss_is_half_its_squared_residual_with_a_consistent_jacobian(kinova, name):
    robot, dynamics = kinova
    rng = np.random.default_rng(3)
    loss = _losses(robot, dynamics, rng)[name]
    space, nu = dynamics.space, dynamics.nu
    for _ in range(2):  # two random trajectories, away from the demonstration
        xs, us = _trajectory(space, nu, rng)
        r = loss.residual(xs, us)
        assert loss.value(xs, us) == pytest.approx(0.5 * r @ r, rel=1e-12, abs=1e-14)
        J = _dense(loss.residual_jacobian(xs, us), space.ndx, nu)
        assert_jacobian_close(J, _numeric_jacobian(loss, space, xs, us), rtol=1e-6, label=name)
        lx, lu = loss.gradient(xs, us)
        assert_jacobian_close(np.concatenate((lx.ravel(), lu.ravel())), J.T @ r, rtol=1e-9,
                              label=f"{name} gradient")  # fmt: skip


def test_control_term_is_in_the_residual():
    """The bug of issue 13: with control_weight > 0 the residual dropped the controls."""
    robot = robots.load("planar_arm", n_links=2)
    space = MultibodyDynamics.from_robot(robot, 0.1).space
    xs = np.zeros((T + 1, 4))
    demo_us = np.ones((T, 2))
    loss = TrajectoryLoss(space, xs, demo_us, control_weight=2.0)
    r = loss.residual(xs, np.zeros((T, 2)))
    assert r.size == (T + 1) * 4 + T * 2
    assert loss.value(xs, np.zeros((T, 2))) == pytest.approx(0.5 * 2.0 * T * 2)
    assert 0.5 * r @ r == pytest.approx(loss.value(xs, np.zeros((T, 2))))


def test_bounded_residual_scale_is_smooth_at_zero():
    """The series branch below SERIES_BELOW joins the closed form without a jump."""
    robot = robots.load("planar_arm", n_links=2)
    space = MultibodyDynamics.from_robot(robot, 0.1).space
    demo = np.zeros((T + 1, 4))
    loss = BoundedLoss(TrajectoryLoss(space, demo), sigma=1.0)
    us = np.zeros((T, 2))
    for d in (0.0, 1e-6, 0.3, 0.999, 1.001, 2.0):  # a = d^2 / sigma^2 across SERIES_BELOW = 1
        xs = np.full((T + 1, 4), d / 2.0)  # |r_t|^2 = 4 (d / 2)^2 = d^2
        r = loss.residual(xs, us)
        assert 0.5 * r @ r == pytest.approx(loss.value(xs, us), rel=1e-14, abs=1e-300)
