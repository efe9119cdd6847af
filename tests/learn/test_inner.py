"""The inner plans of the learners: warm starts that fail."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ioc.app import config
from ioc.learn.inner import InnerTask, plan
from ioc.solvers import FDDP, ILQR
from ioc.status import Status
from ioc.types import Trajectory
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
    demo = clean_demos()[2]
    noisy = demo.us + 0.5 * np.random.default_rng(0).standard_normal(demo.us.shape)
    one_pass = ILQR(max_iter=1)
    tasks = [InnerTask(template(), one_pass, demo, W_TRUE, us_init=noisy, xs_init=xs)
             for xs in (None, demo.xs)]  # fmt: skip
    open_loop, around = (np.abs(plan(t).xs - demo.xs).max() for t in tasks)
    assert open_loop > 1.0 > 10 * around, (open_loop, around)


def test_a_plan_single_shooting_cannot_start_is_solved_by_multiple_shooting():
    """dev-0013 of the zoo: from its noisy demonstration and from the quasi-static start, the
    panda's single-shooting solves diverge; FDDP from the demonstration's states converges."""
    data = Path(__file__).parents[1] / "data"
    cfg = config.load(data / "zoo_dev0013_panda.toml")
    with np.load(data / "zoo_dev0013_panda_demo.npz", allow_pickle=False) as f:
        demo = Trajectory(f["xs"], f["us"])
    problem = cfg.problem.for_demonstration(demo)
    assert isinstance(cfg.solver, ILQR)
    for result in (cfg.solver.solve(problem, us_init=demo.us, xs_init=demo.xs),
                   cfg.solver.solve(problem)):  # fmt: skip
        assert result.status is Status.LINE_SEARCH_FAILED and result.cost > 1e20
    task = InnerTask(cfg.problem, cfg.solver, demo, cfg.weights, us_init=demo.us, xs_init=demo.xs)
    record = plan(task)
    reference = FDDP.like(cfg.solver).solve(problem, us_init=demo.us, xs_init=demo.xs)
    assert record.status is Status.CONVERGED and reference.status is Status.CONVERGED
    np.testing.assert_allclose(record.cost, reference.cost, rtol=1e-12)
    assert record.cost < 20.0  # the demonstration itself costs 1.3e3 (noise)


def test_fddp_like_takes_the_options_of_another_solver():
    solver = ILQR(max_iter=7, tol=1e-5, reg_init=1e-6, reg_min=1e-8, reg_max=1e4, reg_factor=4.0,
                  accept_ratio=0.2, verbose=2)  # fmt: skip
    fddp = FDDP.like(solver)
    assert isinstance(fddp, FDDP) and fddp.multiple_shooting and fddp.verbose == 0
    for name in ("max_iter", "tol", "reg_init", "reg_min", "reg_max", "reg_factor",
                 "accept_ratio", "initial_controls"):  # fmt: skip
        assert getattr(fddp, name) == getattr(solver, name), name
