"""DLM on the UR5 obstacle-reaching task (5 features, one of them an obstacle clearance)."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from ioc.app.tasks import OBSTACLE_REACHING_WEIGHTS, obstacle_reaching_benchmark
from ioc.learn import DirectLossMinimization
from ioc.solvers import ILQR
from ioc.types import Trajectory

SOLVER = ILQR(max_iter=300, tol=1e-12)
W_TRUE = np.array(OBSTACLE_REACHING_WEIGHTS)


@pytest.fixture(scope="module")
def task():
    robot = robots.load("ur5")
    template = obstacle_reaching_benchmark(robot)
    rng = np.random.default_rng(0)
    starts = [
        np.concatenate((robot.q0 + 0.1 * rng.standard_normal(robot.nq), np.zeros(robot.nv)))
        for _ in range(6)
    ]
    demos = []
    for x0 in starts[:4]:
        result = SOLVER.solve(template.with_x0(x0))
        assert result.success
        demos.append(Trajectory(result.xs, result.us))
    return template, demos, starts[4:]


def test_obstacle_is_active_in_the_demonstrations(task):
    template, demos, _ = task
    obstacle = [template.cost.features.counts(d.xs, d.us)[-1] for d in demos]
    assert max(obstacle) > 1e-4


@pytest.mark.slow  # about 8 s of UR5 fits
def test_dlm_recovers_ur5_weights_and_generalizes(task):
    template, demos, held_out = task
    rng = np.random.default_rng(1)
    w0 = W_TRUE * (1 + rng.uniform(-0.45, 0.45, W_TRUE.size))
    w0[3] = W_TRUE[3]
    fit = DirectLossMinimization(SOLVER, fixed="control").fit(demos, template, weights_init=w0)
    assert fit.success, fit.message
    assert np.linalg.norm(fit.weights - W_TRUE) / np.linalg.norm(W_TRUE) < 1e-3
    for x0 in held_out:
        learned = SOLVER.solve(template.with_x0(x0).with_cost(fit.cost))
        true = SOLVER.solve(template.with_x0(x0))
        assert np.sqrt(np.mean((learned.xs - true.xs) ** 2)) < 1e-3


@pytest.mark.slow
def test_dlm_with_refined_starts_on_noisy_ur5_demos(task):
    template, demos, _ = task
    errors = []
    for seed in range(2):
        rng = np.random.default_rng(seed)
        noisy = [
            Trajectory(
                d.xs + 0.01 * rng.standard_normal(d.xs.shape),
                d.us + 0.01 * rng.standard_normal(d.us.shape),
            )
            for d in demos
        ]
        w0 = W_TRUE * (1 + rng.uniform(-0.45, 0.45, W_TRUE.size))
        w0[3] = W_TRUE[3]
        fit = DirectLossMinimization(SOLVER, fixed="control", refine_starts=True).fit(
            noisy, template, weights_init=w0
        )
        errors.append(np.linalg.norm(fit.weights - W_TRUE) / np.linalg.norm(W_TRUE))
    assert max(errors) < 0.01, errors  # 0.3% and 0.6% measured; 1.5% without refining


def test_inverse_kkt_is_exact_on_exact_ur5_demos(task):
    from ioc.learn import InverseKKT

    template, demos, _ = task
    fit = InverseKKT(fixed="control").fit(demos, template)
    cosine = fit.weights @ W_TRUE / (np.linalg.norm(fit.weights) * np.linalg.norm(W_TRUE))
    assert cosine > 1 - 1e-9
