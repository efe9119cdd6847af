"""The inner plans of the learners: warm starts that fail."""

from __future__ import annotations

import dataclasses

import numpy as np

from ioc.learn.inner import InnerTask, plan
from ioc.status import Status
from tests.learn.arm import SOLVER, W_TRUE, clean_demos, template


class FailsFromGivenControls:
    """The arm's solver, except that a solve from given controls fails at once, as one from a
    noisy demonstration's controls does when the open-loop rollout of an unstable robot runs
    away (finite, 1e58 on a kinova arm of the zoo: the line search finds no decrease)."""

    def solve(self, problem, us_init=None):
        result = SOLVER.solve(problem, us_init=us_init)
        if us_init is None:
            return result
        return dataclasses.replace(result, status=Status.LINE_SEARCH_FAILED, iterations=0)


def test_a_plan_whose_warm_start_fails_is_solved_again_from_the_solvers_own_start():
    demo = clean_demos()[1]
    task = InnerTask(template(), FailsFromGivenControls(), demo, W_TRUE, us_init=demo.us.copy())
    record = plan(task)
    reference = SOLVER.solve(template().for_demonstration(demo))
    assert record.status is Status.CONVERGED
    np.testing.assert_allclose(record.cost, float(reference.cost), rtol=1e-12)
    np.testing.assert_allclose(record.xs, reference.xs, atol=1e-8)


def test_a_warm_start_around_the_demonstrated_states_is_a_closed_loop():
    """Noisy demonstrated controls roll out open loop far from the demonstration; with its
    states too (``xs_init``) the solver's first pass tracks it (``Fit.around_demos``)."""
    from ioc.solvers import ILQR

    demo = clean_demos()[2]
    noisy = demo.us + 0.5 * np.random.default_rng(0).standard_normal(demo.us.shape)
    one_pass = ILQR(max_iter=1)
    tasks = [InnerTask(template(), one_pass, demo, W_TRUE, us_init=noisy, xs_init=xs)
             for xs in (None, demo.xs)]  # fmt: skip
    open_loop, around = (np.abs(plan(t).xs - demo.xs).max() for t in tasks)
    assert open_loop > 1.0 > 10 * around, (open_loop, around)
