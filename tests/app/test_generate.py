from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import robots
from ioc.app.generate import add_noise, generate
from ioc.costs import ControlEffort, LinearCost, StateRegularization
from ioc.data import DemoSet
from ioc.dynamics import MultibodyDynamics
from ioc.errors import NotConvergedError, ShapeError
from ioc.solvers import ILQR, Problem
from tests.solvers.lq import LinearDynamics

W_TRUE = np.array([1.0, 1e-2])
T = 20


@pytest.fixture(scope="module")
def problem():
    """Regulate the double pendulum to hanging down (q1 = pi) over T = 20 steps of 0.05 s."""
    robot = robots.load("double_pendulum")
    dynamics = MultibodyDynamics.from_robot(robot, 0.05)
    x_ref = np.array([np.pi, 0.0, 0.0, 0.0])
    cost = LinearCost(
        [StateRegularization(dynamics.space, x_ref), ControlEffort(dynamics.nu)], W_TRUE
    )
    return Problem(dynamics, cost, x_ref, T)


STARTS = np.array(
    [
        [np.pi + 0.3, -0.2, 0.0, 0.0],
        [np.pi - 0.4, 0.5, 0.5, 0.0],
        [np.pi + 0.6, 0.3, 0.0, -1.0],
    ]
)


def test_noise_free_demos_are_the_solver_solutions(problem):
    solver = ILQR(max_iter=200)
    demos = generate(problem, STARTS, W_TRUE, solver=solver, robot="double_pendulum")
    assert isinstance(demos, DemoSet) and demos.names == ("demo_0", "demo_1", "demo_2")
    assert demos.robot == "double_pendulum" and demos.dt == 0.05 and demos.units == "SI"
    for demo, x0 in zip(demos, STARTS, strict=True):
        result = solver.solve(problem.with_x0(x0))
        assert result.success
        np.testing.assert_array_equal(demo.t, 0.05 * np.arange(T + 1))
        np.testing.assert_array_equal(demo.states(), result.xs)
        np.testing.assert_array_equal(demo.u, result.us)
        np.testing.assert_array_equal(demo.q[0], x0[:2])


def test_noise_has_the_requested_std_and_uses_only_the_given_rng(problem):
    solver, sigma = ILQR(max_iter=200), 0.01
    clean = generate(problem, STARTS, W_TRUE, solver=solver, robot="double_pendulum")
    noisy = generate(
        problem, STARTS, W_TRUE, solver=solver, robot="double_pendulum", noise=sigma,
        rng=np.random.default_rng(7),
    )  # fmt: skip
    again = generate(
        problem, STARTS, W_TRUE, solver=solver, robot="double_pendulum", noise=sigma,
        rng=np.random.default_rng(7),
    )  # fmt: skip
    assert noisy == again, "the same generator seed gives the same demonstrations"
    errors = np.concatenate(
        [
            np.concatenate(((n.states() - c.states()).ravel(), (n.u - c.u).ravel()))
            for n, c in zip(noisy, clean, strict=True)
        ]
    )
    assert errors.size == 3 * ((T + 1) * 4 + T * 2)  # every sample is perturbed, the first too
    # 372 draws: the sample std is within 20% of sigma with overwhelming probability (5 sigmas).
    assert 0.8 * sigma < errors.std() < 1.2 * sigma
    assert abs(errors.mean()) < 4 * sigma / np.sqrt(errors.size)
    np.testing.assert_array_equal(noisy[0].t, clean[0].t)
    with pytest.raises(TypeError, match="rng"):
        generate(problem, STARTS, W_TRUE, solver=solver, robot="x", noise=sigma)


def test_added_noise_is_the_noise_generate_adds_drawn_again(problem):
    solver, sigma, space = ILQR(max_iter=200), 0.01, problem.dynamics.space
    clean = generate(problem, STARTS, W_TRUE, solver=solver, robot="double_pendulum")
    noisy = generate(
        problem, STARTS, W_TRUE, solver=solver, robot="double_pendulum", noise=sigma,
        rng=np.random.default_rng(7),
    )  # fmt: skip
    same = add_noise(clean, space, sigma, np.random.default_rng(7))
    assert same.demos == noisy.demos, "the same draws, in the same order, as generate's"
    assert same.source == f"{clean.source}; noise 0.01 added" and same.dt == clean.dt
    other = add_noise(clean, space, sigma, np.random.default_rng(8))
    assert all(np.abs(o.u - n.u).max() > 1e-4 for o, n in zip(other, noisy, strict=True))
    assert add_noise(clean, space, 0.0, None) is clean
    with pytest.raises(ValueError, match="non-negative"):
        add_noise(clean, space, -0.1, np.random.default_rng(0))
    with pytest.raises(TypeError, match="rng"):
        add_noise(clean, space, sigma, 7)
    bare = DemoSet([clean[0].__class__("a", clean[0].t, clean[0].q, clean[0].v)])
    with pytest.raises(ValueError, match="demo 'a' needs q, v and u"):
        add_noise(bare, space, sigma, np.random.default_rng(0))
    wide = robots.load("kinova")
    with pytest.raises(ShapeError, match="states of size 4; the space has nx = "):
        add_noise(clean, MultibodyDynamics.from_robot(wide, 0.05).space, sigma,
                  np.random.default_rng(0))  # fmt: skip


def test_suboptimal_demos_use_their_own_weights(problem):
    solver, w_other = ILQR(max_iter=200), np.array([1.0, 1.0])
    demos = generate(
        problem, STARTS, W_TRUE, solver=solver, robot="double_pendulum", suboptimal={1: w_other},
        names=["a", "b", "c"],
    )  # fmt: skip
    expected = solver.solve(
        problem.with_x0(STARTS[1]).with_cost(problem.cost.with_weights(w_other))
    )
    np.testing.assert_array_equal(demos["b"].u, expected.us)
    nominal = solver.solve(problem.with_x0(STARTS[1]))
    assert np.abs(demos["b"].u - nominal.us).max() > 1e-3
    assert "suboptimal demos [1]" in demos.source
    with pytest.raises(ValueError, match="suboptimal has demo index 3"):
        generate(problem, STARTS, W_TRUE, solver=solver, robot="x", suboptimal={3: w_other})


def test_generated_set_round_trips_through_a_file(problem, tmp_path):
    demos = generate(
        problem, STARTS[:2], W_TRUE, solver=ILQR(max_iter=200), robot="double_pendulum",
        noise=0.01, rng=np.random.default_rng(1),
    )  # fmt: skip
    demos.save(tmp_path / "demos.npz")
    assert DemoSet.load(tmp_path / "demos.npz") == demos


def test_a_failed_solve_raises_with_the_start_index(problem):
    class FailsOnSecondStart:
        """ILQR, cut to one iteration on the second solve."""

        def __init__(self):
            self.calls = 0

        def solve(self, problem):
            self.calls += 1
            return ILQR(max_iter=1 if self.calls == 2 else 200).solve(problem)

    with pytest.raises(NotConvergedError, match=r"start 1 \('demo_1'\) did not converge: maximum"):
        generate(problem, STARTS, W_TRUE, solver=FailsOnSecondStart(), robot="x")


class WeightedQuadratic:
    """w[0] 0.5 |x|^2 + w[1] 0.5 |u|^2 summed over the horizon (the terminal state included)."""

    def __init__(self, weights):
        self.weights = np.asarray(weights, dtype=float)

    def with_weights(self, weights):
        return WeightedQuadratic(weights)

    def value(self, xs, us, check=True):
        return 0.5 * self.weights[0] * np.sum(xs**2) + 0.5 * self.weights[1] * np.sum(us**2)

    def derivatives(self, xs, us, check=True):
        (T, nu), nx = us.shape, xs.shape[1]
        w_x, w_u = self.weights
        return SimpleNamespace(
            lx=w_x * xs,
            lu=w_u * us,
            lxx=np.tile(w_x * np.eye(nx), (T + 1, 1, 1)),
            lux=np.zeros((T, nu, nx)),
            luu=np.tile(w_u * np.eye(nu), (T, 1, 1)),
        )


def test_euclidean_states_split_in_halves():
    dt = 0.1
    A = np.block([[np.eye(2), dt * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
    B = np.vstack((0.5 * dt**2 * np.eye(2), dt * np.eye(2)))
    problem = Problem(LinearDynamics(A, B), WeightedQuadratic([1.0, 0.1]), np.zeros(4), 15)
    starts = np.array([[1.0, -1.0, 0.0, 0.5]])
    demos = generate(problem, starts, [1.0, 0.1], solver=ILQR(max_iter=20), robot="point_mass")
    result = ILQR(max_iter=20).solve(problem.with_x0(starts[0]))
    np.testing.assert_array_equal(demos[0].q, result.xs[:, :2])
    np.testing.assert_array_equal(demos[0].v, result.xs[:, 2:])
    odd = Problem(
        LinearDynamics(np.eye(3), np.ones((3, 1))), WeightedQuadratic([1, 1]), np.zeros(3), 5
    )
    with pytest.raises(ValueError, match="nx = 3"):
        generate(odd, np.zeros((1, 3)), [1.0, 1.0], solver=ILQR(), robot="x")


def test_noise_on_continuous_joints_stays_on_the_manifold():
    robot = robots.load("kinova")
    dynamics = MultibodyDynamics.from_robot(robot, 0.01)
    x_ref = np.concatenate((robot.q0, np.zeros(robot.nv)))
    cost = LinearCost(
        [StateRegularization(dynamics.space, x_ref), ControlEffort(dynamics.nu)], [1.0, 1e-4]
    )
    problem = Problem(dynamics, cost, x_ref, 10)
    rng = np.random.default_rng(3)
    starts = np.array([dynamics.space.integrate(x_ref, 0.1 * rng.standard_normal(12))])
    demos = generate(
        problem, starts, [1.0, 1e-4], solver=ILQR(max_iter=200), robot="kinova", noise=0.01,
        rng=rng,
    )  # fmt: skip
    demos.check_robot(robot)
    circles = [j.idx_q for j in robot.model.joints[1:] if j.nq == 2]
    q = demos[0].q
    for i in circles:
        np.testing.assert_allclose(np.hypot(q[:, i], q[:, i + 1]), 1.0, atol=1e-12)
