"""A template may rebuild each demonstration's features (its own goal): DLM then fits them all."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import robots
from ioc import (
    FDDP,
    ControlEffort,
    DirectLossMinimization,
    FramePosition,
    LinearCost,
    MultibodyDynamics,
    Problem,
    TrajectoryLoss,
)

ROBOT = robots.load("point_mass", dim=2)
DYNAMICS = MultibodyDynamics.from_robot(ROBOT, 0.1)
SOLVER = FDDP(max_iter=50, tol=1e-12)
W_TRUE = np.array([10.0, 1.0, 0.1])


def cost_to(goal) -> LinearCost:
    features = [
        FramePosition(ROBOT.model, ROBOT.frame, goal, terminal=True, name="goal"),
        FramePosition(ROBOT.model, ROBOT.frame, goal, name="pull"),
        ControlEffort(ROBOT.nu, ndx=4, name="effort"),
    ]
    return LinearCost(features, W_TRUE)


GOALS = ([0.3, 0.1, 0.0], [-0.2, 0.4, 0.0], [0.1, -0.3, 0.0])
STARTS = [np.array([0.05 * k, -0.05 * k, 0.0, 0.0]) for k in range(3)]


@dataclass(frozen=True)
class GoalTemplate(Problem):
    """Each demonstration's problem aims at the goal of its task (known by its start here)."""

    def for_demonstration(self, demo) -> Problem:
        problem = super().for_demonstration(demo)
        k = min(range(3), key=lambda i: np.abs(STARTS[i] - demo.xs[0]).max())
        return problem.with_cost(cost_to(GOALS[k]).with_weights(self.cost.weights))


def test_dlm_fits_demonstrations_of_different_goals_through_their_own_problems():
    demos = [
        SOLVER.solve(Problem(DYNAMICS, cost_to(goal), x0, 20)).trajectory
        for goal, x0 in zip(GOALS, STARTS, strict=True)
    ]
    start = cost_to(GOALS[0]).with_weights([3.0, 3.0, 0.1])
    template = GoalTemplate(DYNAMICS, start, demos[0].xs[0], 20)

    def loss(problem, demo):
        return TrajectoryLoss(problem.dynamics.space, demo.xs)

    fit = DirectLossMinimization(SOLVER, loss=loss, fixed="effort").fit(demos, template)
    np.testing.assert_allclose(fit.weights, W_TRUE, rtol=1e-4)
    assert np.max(fit.demo_losses) < 1e-10
    # One goal for all (the template's) cannot reproduce the other two demonstrations.
    plain = Problem(DYNAMICS, template.cost, template.x0, 20)
    one_goal = DirectLossMinimization(SOLVER, loss=loss, fixed="effort").fit(demos, plain)
    assert np.max(one_goal.demo_losses) > 1e-3
