"""The compiled kernels (ioc.native) against the Python path: same iterates, same results."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

import robots
from ioc import native
from ioc.costs import ControlEffort, FramePosition, LinearCost, StateRegularization
from ioc.dynamics import ExplicitEuler, MultibodyDynamics
from ioc.solvers import FDDP, ILQR, Problem
from tests.solvers.reaching import reaching_problem

compiled = pytest.mark.skipif(
    native.kernels() is None, reason="ioc.native not built (python -m ioc.native build)"
)


def _python_path(monkeypatch):
    monkeypatch.setattr(native, "_loaded", None)


def _solve_both(monkeypatch, solve):
    fast = solve()
    with monkeypatch.context() as m:
        _python_path(m)
        slow = solve()
    return fast, slow


def _assert_same(fast, slow):
    assert fast.iterations == slow.iterations
    assert fast.status is slow.status
    np.testing.assert_allclose(fast.xs, slow.xs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.us, slow.us, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.K, slow.K, rtol=0, atol=1e-9 * max(1.0, np.abs(slow.K).max()))
    assert fast.cost == pytest.approx(slow.cost, rel=1e-12)


@compiled
@pytest.mark.parametrize("bounded", [False, True])
def test_compiled_and_python_paths_agree_on_the_reaching_problem(monkeypatch, bounded):
    problem, _, arrays = reaching_problem("ur5", bounded=bounded)
    solver = FDDP(max_iter=200, tol=5e-5 if bounded else 1e-9)
    fast, slow = _solve_both(monkeypatch, lambda: solver.solve(problem, us_init=arrays["us_init"]))
    _assert_same(fast, slow)


@compiled
def test_compiled_and_python_paths_agree_with_gaps_damping_and_explicit_euler(monkeypatch, rng):
    """An under-actuated, damped arm with explicit Euler from an infeasible start (FDDP)."""
    robot = robots.load("planar_arm", n_links=3)
    actuation = np.eye(robot.nv)[:, :2]  # the last joint is passive
    damped = dataclasses.replace(
        robot,
        damping=np.full(robot.nv, 0.3),
        actuation=actuation,
        u_lower=robot.u_lower[:2],
        u_upper=robot.u_upper[:2],
    )
    dynamics = MultibodyDynamics.from_robot(damped, 0.02, integrator=ExplicitEuler())
    space = dynamics.space
    x0 = space.random(rng)
    goal = rng.uniform(-0.5, 0.5, 3)
    cost = LinearCost(
        [
            FramePosition(robot.model, robot.frame, goal, terminal=True, name="goal"),
            StateRegularization(space, x0, name="state"),
            ControlEffort(dynamics.nu, ndx=space.ndx, name="u"),
        ],
        [10.0, 1e-2, 1e-3],
    )
    problem = Problem(dynamics, cost, x0, 40)
    xs_init = dynamics.rollout(x0, np.zeros((40, dynamics.nu))) + 0.01 * rng.standard_normal(
        (41, space.nx)
    )
    for solver in (FDDP(max_iter=60), ILQR(max_iter=60)):
        fast, slow = _solve_both(monkeypatch, lambda s=solver: s.solve(problem, xs_init=xs_init))
        _assert_same(fast, slow)


def test_missing_module_falls_back_with_one_note(monkeypatch, tmp_path, caplog):
    monkeypatch.setattr(native, "_loaded", native._UNSET)
    monkeypatch.setenv("IOC_NATIVE_CACHE", str(tmp_path))
    with caplog.at_level(logging.INFO, logger="ioc.native"):
        assert native.kernels() is None
        assert native.kernels() is None  # decided once: one note
    monkeypatch.setattr(native, "_loaded", native._UNSET)
    monkeypatch.setenv("CXX", str(tmp_path / "no-such-compiler"))
    with caplog.at_level(logging.INFO, logger="ioc.native"):
        assert native.kernels() is None
    notes = [r for r in caplog.records if "Python path" in r.getMessage()]
    assert len(notes) == 2 and not any(r.exc_info for r in caplog.records)
    assert native.path().startswith("Python")  # what the benchmarks print beside their times
    assert notes[1].levelno == logging.WARNING and "no-such-compiler" in notes[1].getMessage()
    problem, _, arrays = reaching_problem("ur5")
    assert ILQR(max_iter=5).solve(problem, us_init=arrays["us_init"]).iterations == 5


def test_failed_build_is_a_clear_error(monkeypatch, tmp_path):
    from ioc.native import build

    monkeypatch.setenv("IOC_NATIVE_CACHE", str(tmp_path))
    monkeypatch.setenv("CXX", "false")  # a "compiler" that always fails
    with pytest.raises(build.BuildError, match="compiler failed; see"):
        build.build_module()


@compiled
def test_a_diverging_compiled_rollout_returns_non_finite_states():
    """A line-search trial may blow up: the compiled loop carries inf and NaN, never aborts."""
    from ioc.solvers.rollout import feedback_rollout

    problem, _, arrays = reaching_problem("ur5")
    dynamics, T = problem.dynamics, problem.horizon
    xs = dynamics.rollout(problem.x0, arrays["us_init"])
    K = np.full((T, dynamics.nu, dynamics.space.ndx), 1e150)
    k = np.full((T, dynamics.nu), -1e150)
    data = dynamics.create_data()
    xs_try, _ = feedback_rollout(dynamics, data, problem.x0, (xs, arrays["us_init"]), (K, k), 1.0)
    assert not np.all(np.isfinite(xs_try))
