"""The two-link arm benchmark of the IOC literature: demonstrations under known weights."""

from __future__ import annotations

from functools import cache, lru_cache

import numpy as np

import robots
from ioc.app.tasks import TWO_LINK_ARM_WEIGHTS, two_link_arm_problem
from ioc.solvers import ILQR
from ioc.types import Trajectory

STARTS = np.array([[0.2, -0.5, 0, 0], [-0.4, 0.8, 0, 0], [1.0, 1.2, 0, 0], [-1.0, -0.3, 0, 0]])
HELD_OUT = np.array([[0.6, -1.0, 0, 0], [-0.8, 0.4, 0, 0], [0.0, 1.5, 0, 0], [1.3, -0.6, 0, 0]])
W_TRUE = np.array(TWO_LINK_ARM_WEIGHTS)
SOLVER = ILQR(max_iter=200, tol=1e-14)


@lru_cache(maxsize=1)
def template():
    return two_link_arm_problem(robots.load("planar_arm", n_links=2), STARTS[0])


@cache
def clean_demos():
    problem = template()
    out = []
    for x0 in STARTS:
        result = SOLVER.solve(problem.with_x0(np.array(x0)))
        assert result.success
        out.append(Trajectory(result.xs, result.us))
    return tuple(out)


def noisy_demos(noise, rng):
    return [
        Trajectory(
            d.xs + noise * rng.standard_normal(d.xs.shape),
            d.us + noise * rng.standard_normal(d.us.shape),
        )
        for d in clean_demos()
    ]


def perturbed_weights(rng, spread=0.45):
    w = W_TRUE * (1 + rng.uniform(-spread, spread, W_TRUE.size))
    w[-1] = W_TRUE[-1]  # the control weight fixes the scale
    return w


def plans(weights, starts):
    problem = template()
    cost = problem.cost.with_weights(weights)
    return [SOLVER.solve(problem.with_x0(np.array(x0)).with_cost(cost)) for x0 in starts]
