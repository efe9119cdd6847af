from __future__ import annotations

import numpy as np
import pytest

from ioc.solvers import DDP, FDDP, ILQR, Problem, Status
from tests.solvers.lq import random_lq, riccati_solution

SOLVERS = [ILQR, DDP, FDDP]


@pytest.mark.parametrize("Solver", SOLVERS)
def test_solver_reaches_riccati_solution_in_one_iteration_on_lq(Solver, rng):
    dynamics, cost, x0, T = random_lq(rng)
    xs_ref, us_ref, K_ref = riccati_solution(dynamics, cost, x0, T)
    result = Solver(max_iter=5).solve(Problem(dynamics, cost, x0, T))
    assert result.success, result.message
    np.testing.assert_allclose(result.xs, xs_ref, atol=1e-9)
    np.testing.assert_allclose(result.us, us_ref, atol=1e-9)
    # The first (full) step lands on the optimum; the second iteration only confirms it.
    assert result.history[0].step == 1.0
    assert result.history[0].cost == pytest.approx(cost.value(xs_ref, us_ref), rel=1e-12)
    assert result.iterations <= 2
    np.testing.assert_allclose(result.K, K_ref, atol=1e-9)


def test_fddp_from_infeasible_warm_start_closes_gaps_on_lq(rng):
    dynamics, cost, x0, T = random_lq(rng)
    xs_ref, us_ref, _ = riccati_solution(dynamics, cost, x0, T)
    xs_init = xs_ref + 0.3 * rng.standard_normal(xs_ref.shape)
    result = FDDP(max_iter=20).solve(Problem(dynamics, cost, x0, T), xs_init=xs_init)
    assert result.success, result.message
    np.testing.assert_allclose(result.xs, xs_ref, atol=1e-8)
    assert np.abs(result.gaps).max() < 1e-12
    assert result.history[0].step == 1.0  # on a linear problem the full step closes every gap


def test_cost_is_non_increasing_over_history_from_feasible_start(rng):
    dynamics, cost, x0, T = random_lq(rng)
    result = ILQR(max_iter=10).solve(Problem(dynamics, cost, x0, T), us_init=np.ones((T, 2)))
    costs = [cost.value(*dynamics_rollout(dynamics, x0, np.ones((T, 2))))] + [
        h.cost for h in result.history
    ]
    assert all(b <= a + 1e-12 for a, b in zip(costs, costs[1:], strict=False))


def dynamics_rollout(dynamics, x0, us):
    return dynamics.rollout(x0, us), us


def test_box_constrained_lq_satisfies_kkt(rng):
    dynamics, cost, x0, T = random_lq(rng)
    _, us_free, _ = riccati_solution(dynamics, cost, x0, T)
    bound = 0.5 * np.abs(us_free).max()
    lower, upper = np.full(2, -bound), np.full(2, bound)
    problem = Problem(dynamics, cost, x0, T, u_bounds=(lower, upper))
    for Solver in SOLVERS:
        result = Solver(max_iter=50).solve(problem)
        assert result.success, result.message
        us = result.us
        assert np.all(us >= lower - 1e-12) and np.all(us <= upper + 1e-12)
        assert np.any(np.isclose(np.abs(us), bound))  # the bounds are active
        # KKT: the adjoint gradient of the cost w.r.t. the controls points outwards at active
        # bounds and vanishes elsewhere.
        grad = total_gradient(dynamics, cost, result.xs, us)
        free = (us > lower + 1e-9) & (us < upper - 1e-9)
        assert np.abs(grad[free]).max() < 1e-6
        assert np.all(grad[us <= lower + 1e-9] >= -1e-6)
        assert np.all(grad[us >= upper - 1e-9] <= 1e-6)


def total_gradient(dynamics, cost, xs, us):
    """d cost(rollout(us)) / d us by the adjoint recursion."""
    d = cost.derivatives(xs, us)
    lam = d.lx[-1]
    grad = np.empty_like(us)
    for t in reversed(range(us.shape[0])):
        grad[t] = d.lu[t] + dynamics.B.T @ lam
        lam = d.lx[t] + dynamics.A.T @ lam
    return grad


def test_non_finite_rollout_ends_with_numerical_error_status(rng):
    dynamics, cost, x0, T = random_lq(rng)
    dynamics.A = dynamics.A * 1e80  # the rollout overflows
    result = ILQR().solve(Problem(dynamics, cost, x0, T))
    assert result.status is Status.NUMERICAL_ERROR
    assert "not finite" in result.message


def test_callback_stop_iteration(rng):
    dynamics, cost, x0, T = random_lq(rng)

    def stop(info):
        raise StopIteration

    result = ILQR().solve(Problem(dynamics, cost, x0, T), callback=stop)
    assert result.status is Status.STOPPED_BY_CALLBACK and result.iterations == 1


def test_ddp_reaches_a_stationary_point_on_ur5_reaching():
    from tests.solvers.adjoint import control_gradient
    from tests.solvers.reaching import reaching_problem

    problem, meta, arrays = reaching_problem("ur5")
    result = DDP(max_iter=100).solve(problem, us_init=arrays["us_init"])
    assert result.success, result.message
    assert np.abs(control_gradient(problem, result.xs, result.us)).max() < 1e-6
    # DDP may find another local optimum than Crocoddyl's Gauss-Newton DDP, never a worse one
    # on this problem (it lands 0.2% lower).
    assert result.cost <= meta["results"]["ddp"]["cost"] * (1 + 1e-9)


def test_non_finite_derivatives_end_with_numerical_error_status(rng):
    dynamics, cost, x0, T = random_lq(rng)
    calls = []
    original = dynamics._linearize

    def poisoned(xs, us, data):
        calls.append(1)
        fx, fu = original(xs, us, data)
        if len(calls) > 1:
            fx = fx.copy()
            fx[3, 0, 0] = np.nan
        return fx, fu

    dynamics._linearize = poisoned
    result = ILQR().solve(Problem(dynamics, cost, x0, T), us_init=np.ones((T, 2)))
    assert result.status is Status.NUMERICAL_ERROR
    assert "non-finite derivatives at iteration 2" in result.message
    assert np.all(np.isfinite(result.us))


def test_verbose_two_prints_an_iteration_table(rng, capsys):
    dynamics, cost, x0, T = random_lq(rng)
    ILQR(verbose=2).solve(Problem(dynamics, cost, x0, T))
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["iter", "cost", "stop", "step", "reg", "gap"]
    assert lines[1].split()[0] == "1" and "ILQR" in lines[-1]


def test_warm_start_shapes_are_validated(rng):
    from ioc.errors import ShapeError

    dynamics, cost, x0, T = random_lq(rng)
    problem = Problem(dynamics, cost, x0, T)
    with pytest.raises(ShapeError, match=r"us_init has shape \(19, 2\); expected \(horizon, nu\)"):
        ILQR().solve(problem, us_init=np.zeros((19, 2)))
    with pytest.raises(ShapeError, match="xs_init has shape"):
        FDDP().solve(problem, xs_init=np.zeros((T, 4)))
    with pytest.raises(ValueError, match="u_bounds: lower > upper"):
        Problem(dynamics, cost, x0, T, u_bounds=(np.ones(2), np.zeros(2)))


def test_problem_goes_to_a_process_pool_as_it_is():
    """A problem pickles with no workspace inside: a worker process solves it bit for bit."""
    import multiprocessing
    import pickle
    from concurrent.futures import ProcessPoolExecutor

    from tests.solvers.reaching import reaching_problem

    problem, _, arrays = reaching_problem("ur5")
    solver = FDDP(max_iter=200)
    here = solver.solve(problem, us_init=arrays["us_init"])
    assert len(pickle.dumps(problem)) < 100_000  # models and arrays only, no pinocchio.Data
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork")) as pool:
        there = pool.submit(solver.solve, problem, arrays["us_init"]).result()
    np.testing.assert_array_equal(there.xs, here.xs)
    assert there.iterations == here.iterations


def test_ddp_switches_to_newton_near_the_optimum_and_converges_quadratically():
    """DDP iterates as ILQR, then takes Newton's step: fewer iterations, a quadratic tail.

    With the Gauss-Newton cost Hessians (classic DDP) each iteration divides the expected
    decrease by a roughly constant factor instead.
    """
    import robots
    from ioc.app.tasks import reaching_problem as build
    from ioc.costs import frame_positions

    robot = robots.load("ur5")
    goal = frame_positions(robot.model, robot.frame, robot.q0[None])[0] + [-0.2, 0.1, -0.15]
    problem = build(robot, goal, horizon=40)
    ilqr = ILQR(max_iter=200).solve(problem)
    ddp = DDP(max_iter=200).solve(problem)
    assert ddp.success, ddp.message
    assert ddp.iterations <= ilqr.iterations
    assert ddp.cost <= ilqr.cost * (1 + 1e-9)
    stops = [h.grad_norm for h in ddp.history]
    assert stops[-1] < 1e-2 * stops[-2] and stops[-2] < 1e-1 * stops[-3]
    classic = DDP(max_iter=200, exact_cost_hessians=False, newton_from_start=True)
    gauss_newton = [h.grad_norm for h in classic.solve(problem).history]
    assert all(b > 1e-3 * a for a, b in zip(gauss_newton[-4:-1], gauss_newton[-3:], strict=True))


def test_ddp_falls_back_to_gauss_newton_where_newtons_model_is_not_convex(monkeypatch):
    """Forced to try Newton's step after every trusted step, DDP meets indefinite Hessians near
    the start: it takes Gauss-Newton's step there instead of raising the regularisation."""
    import robots
    from ioc.app.tasks import reaching_problem as build
    from ioc.costs import frame_positions
    from ioc.solvers import shooting

    robot = robots.load("ur5")
    goal = frame_positions(robot.model, robot.frame, robot.q0[None])[0] + [-0.2, 0.1, -0.15]
    problem = build(robot, goal, horizon=20)
    failed = []
    riccati = shooting.riccati

    def counting(lq, reg, out):
        knot = riccati(lq, reg, out)
        if knot >= 0 and lq.second_order is not None:
            failed.append(knot)
        return knot

    monkeypatch.setattr(shooting, "riccati", counting)
    monkeypatch.setattr(shooting, "NEWTON_SWITCH", np.inf)
    ddp = DDP(max_iter=200).solve(problem)
    assert failed, "Newton's model was convex at every try: the fallback went untested"
    assert ddp.success, ddp.message
    assert max(h.reg for h in ddp.history) == DDP().reg_min
    assert ddp.cost <= ILQR(max_iter=200).solve(problem).cost * (1 + 1e-9)
    failed.clear()
    from_start = DDP(max_iter=200, newton_from_start=True).solve(problem)
    assert failed and max(h.reg for h in from_start.history) > DDP().reg_min
