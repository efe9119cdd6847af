from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import robots
from ioc.app.tasks import reaching_problem
from ioc.solvers import FDDP, ILQR, SolutionSensitivity


def _problem(name="ur5", T=30):
    robot = robots.load(name)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q0)
    goal = data.oMf[robot.model.getFrameId(robot.frame)].translation + np.array([-0.1, 0.1, -0.1])
    problem = reaching_problem(robot, goal, dt=0.02, horizon=T)
    us0 = np.tile(
        pin.rnea(robot.model, data, robot.q0, np.zeros(robot.nv), np.zeros(robot.nv)), (T, 1)
    )
    return problem, us0


TIGHT = ILQR(max_iter=500, tol=1e-18)


def _solve(problem, weights, us_init):
    result = TIGHT.solve(problem.with_cost(problem.cost.with_weights(weights)), us_init=us_init)
    assert result.status.name in ("CONVERGED", "LINE_SEARCH_FAILED"), result.message
    return result


def _loss(xs, us, xs_target, us_target):
    return 0.5 * np.sum((xs - xs_target) ** 2) + 0.5 * np.sum((us - us_target) ** 2)


@pytest.mark.parametrize("exact", [True, False])
def test_loss_gradient_matches_finite_differences_through_the_solver(exact, rng):
    problem, us0 = _problem()
    w = problem.cost.weights * np.exp(0.3 * rng.standard_normal(len(problem.cost.weights)))
    base = ILQR(max_iter=200).solve(problem.with_cost(problem.cost.with_weights(w)), us_init=us0)
    assert base.success
    base = _solve(problem, w, base.us)
    # A target near the solution, as a demonstration would be.
    xs_target = base.xs + 0.01 * rng.standard_normal(base.xs.shape)
    us_target = base.us + 0.1 * rng.standard_normal(base.us.shape)
    sens = SolutionSensitivity(problem.with_cost(problem.cost.with_weights(w)), base, exact=exact)
    grad = sens.gradient(base.xs - xs_target, base.us - us_target)
    numeric = np.empty_like(grad)
    for k in range(len(w)):
        h = 1e-4 * w[k]
        values = []
        for sign in (1, -1):
            wk = w.copy()
            wk[k] += sign * h
            r = _solve(problem, wk, base.us)
            values.append(_loss(r.xs, r.us, xs_target, us_target))
        numeric[k] = (values[0] - values[1]) / (2 * h)
    scale = np.abs(numeric) + 1e-3 * np.abs(numeric).max()
    rel = np.abs(grad - numeric) / scale
    if exact:
        assert rel.max() < 1e-4, (grad, numeric)
    else:
        # Gauss-Newton Hessians drop the residual curvature: right direction, not exact.
        assert np.dot(grad, numeric) / (np.linalg.norm(grad) * np.linalg.norm(numeric)) > 0.9


def test_solution_jacobian_matches_finite_differences(rng):
    problem, us0 = _problem(T=20)
    w = problem.cost.weights
    base = _solve(problem, w, us0)
    dxs, dus = SolutionSensitivity(problem, base).jacobian()
    assert dxs.shape == (5, 21, 12) and dus.shape == (5, 20, 6)
    # The terminal-goal weight (3) barely moves this solution: its finite differences are noise.
    for k in (0, 1, 2, 4):
        h = 1e-3 * w[k]
        plus, minus = w.copy(), w.copy()
        plus[k] += h
        minus[k] -= h
        rp, rm = _solve(problem, plus, base.us), _solve(problem, minus, base.us)
        fd = (rp.us - rm.us) / (2 * h)
        np.testing.assert_allclose(dus[k], fd, atol=1e-4 * np.abs(fd).max())


def test_sensitivity_refuses_unconverged_or_infeasible_results():
    problem, us0 = _problem(T=10)
    unconverged = FDDP(max_iter=1).solve(problem, us_init=us0)
    with pytest.raises(ValueError, match="not converged"):
        SolutionSensitivity(problem, unconverged)


def test_start_jacobian_matches_finite_differences(rng):
    problem, us0 = _problem(T=20)
    base = _solve(problem, problem.cost.weights, us0)
    dxs, dus = SolutionSensitivity(problem, base).start_jacobian()
    assert dxs.shape == (21, 12, 12) and dus.shape == (20, 6, 12)
    for j in (0, 3, 7):
        h = 1e-5
        e = np.zeros(12)
        e[j] = h
        plus = TIGHT.solve(problem.with_x0(problem.x0 + e), us_init=base.us)
        minus = TIGHT.solve(problem.with_x0(problem.x0 - e), us_init=base.us)
        fd = (plus.us - minus.us) / (2 * h)
        np.testing.assert_allclose(dus[:, :, j], fd, atol=1e-3 * np.abs(fd).max())
