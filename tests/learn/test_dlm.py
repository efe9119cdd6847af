from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ioc.errors import ShapeError
from ioc.learn import (
    BlackBox,
    DirectLossMinimization,
    PerturbationGradient,
    TaskSpaceLoss,
    TrajectoryLoss,
)
from ioc.learn import dlm as dlm_module
from ioc.learn.inner import JacobianRecord
from ioc.status import Status
from ioc.types import Trajectory
from tests.helpers import central_gradient
from tests.learn.arm import (
    HELD_OUT,
    SOLVER,
    W_TRUE,
    clean_demos,
    noisy_demos,
    perturbed_weights,
    plans,
    template,
)


def _relative_error(w):
    return np.linalg.norm(w - W_TRUE) / np.linalg.norm(W_TRUE)


def test_loss_and_exact_gradient_vanish_at_true_weights():
    value, gradient = DirectLossMinimization(SOLVER).evaluate(clean_demos(), template(), W_TRUE)
    assert value < 1e-16
    # Residuals of ~1e-8 (the inner tolerance) remain. The gradient in log-weights (what the
    # learner descends): the control weight of 0.02 scales its plain derivative by 50.
    assert np.abs(gradient * W_TRUE).max() < 1e-7


def test_exact_gradient_matches_finite_differences_through_the_solver(rng):
    learner = DirectLossMinimization(SOLVER)
    w = perturbed_weights(rng)
    value, gradient = learner.evaluate(clean_demos(), template(), w)
    assert value > 1e-4  # away from the optimum: the gradient is not trivially small
    numeric = central_gradient(lambda v: learner.evaluate(clean_demos(), template(), v)[0], w, 1e-5)
    np.testing.assert_allclose(gradient, numeric, rtol=1e-4, atol=1e-6 * np.abs(numeric).max())


def test_perturbation_estimate_converges_to_the_exact_gradient(rng):
    w = perturbed_weights(rng)
    _, exact = DirectLossMinimization(SOLVER).evaluate(clean_demos(), template(), w)
    errors = []
    for epsilon in (1e-3, 1e-4, 1e-5, 1e-6):  # the loss's control term: first order from 1e-3
        learner = DirectLossMinimization(SOLVER, gradient=PerturbationGradient(epsilon))
        _, estimate = learner.evaluate(clean_demos(), template(), w)
        errors.append(np.linalg.norm(estimate - exact) / np.linalg.norm(exact))
    # First order in epsilon: each tenfold decrease divides the error by about ten.
    assert all(b < 0.3 * a for a, b in zip(errors, errors[1:], strict=False)), errors
    assert errors[-1] < 1e-3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exact_route_recovers_true_weights_from_exact_demos(seed):
    rng = np.random.default_rng(seed)
    fit = DirectLossMinimization(SOLVER, init=None).fit(
        clean_demos(), template(), weights_init=perturbed_weights(rng)
    )
    assert fit.success, fit.message
    assert _relative_error(fit.weights) < 1e-3
    assert fit.weights[-1] == W_TRUE[-1]  # the fixed scale


@pytest.mark.slow
@pytest.mark.parametrize("noise, bound", [(0.01, 0.015), (0.03, 0.045)])
def test_exact_route_with_noisy_demos(noise, bound):
    """Median over seeds within the stated bar (1% at 0.01, 3% at 0.03); each seed within bound."""
    errors = []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        fit = DirectLossMinimization(SOLVER).fit(
            noisy_demos(noise, rng), template(), weights_init=perturbed_weights(rng)
        )
        errors.append(_relative_error(fit.weights))
    assert np.median(errors) <= noise, errors
    assert max(errors) <= bound, errors


def test_plans_from_held_out_starts_match_true_plans():
    rng = np.random.default_rng(3)
    fit = DirectLossMinimization(SOLVER).fit(
        noisy_demos(0.01, rng), template(), weights_init=perturbed_weights(rng)
    )
    learned, true = plans(fit.weights, HELD_OUT), plans(W_TRUE, HELD_OUT)
    rms = [np.sqrt(np.mean((a.xs - b.xs) ** 2)) for a, b in zip(learned, true, strict=True)]
    assert max(rms) < 5e-3  # rad and rad/s


@pytest.mark.slow
def test_perturbation_and_blackbox_routes_recover_weights():
    rng = np.random.default_rng(4)
    w0 = perturbed_weights(rng)
    perturbation = DirectLossMinimization(SOLVER, gradient=PerturbationGradient(1e-4)).fit(
        clean_demos(), template(), weights_init=w0
    )
    assert _relative_error(perturbation.weights) < 1e-3
    blackbox = DirectLossMinimization(SOLVER, gradient=BlackBox(), max_iter=40).fit(
        clean_demos(), template(), weights_init=w0
    )
    assert _relative_error(blackbox.weights) < 2e-2


def test_task_space_and_keyframe_demos():
    problem = template()
    robot_model = problem.dynamics.model
    rng = np.random.default_rng(5)
    w0 = perturbed_weights(rng, spread=0.3)
    tip = []
    for d in clean_demos():
        data = robot_model.createData()
        import pinocchio as pin

        positions = []
        for x in d.xs:
            pin.framesForwardKinematics(robot_model, data, x[:2])
            positions.append(data.oMf[robot_model.getFrameId("tip")].translation.copy())
        tip.append(np.array(positions))

    def task_space(problem, demo):  # the loss is a function of the demonstration
        i = next(i for i, d in enumerate(clean_demos()) if np.array_equal(d.xs, demo.xs))
        return TaskSpaceLoss(robot_model, "tip", tip[i])

    fit = DirectLossMinimization(SOLVER, loss=task_space, max_iter=60).fit(
        clean_demos(), problem, weights_init=w0
    )
    assert _relative_error(fit.weights) < 1e-2, fit

    def keyframes(problem, demo):
        return TrajectoryLoss(problem.dynamics.space, demo.xs, knots=[5, 15, 25, 35])

    fit = DirectLossMinimization(SOLVER, loss=keyframes).fit(
        clean_demos(), problem, weights_init=w0
    )
    assert _relative_error(fit.weights) < 1e-3, fit


def test_bad_inputs_raise_clear_errors():
    learner = DirectLossMinimization(SOLVER)
    demo = clean_demos()[0]
    with pytest.raises(ShapeError, match=r"expected the problem's \(nx, nu\) = \(4, 2\)"):
        learner.fit([Trajectory(np.zeros((36, 12)), np.zeros((35, 6)))], template())
    with pytest.raises(ValueError, match="all zeros"):
        learner.fit([demo], template(), weights_init=np.zeros(5))
    with pytest.raises(ValueError, match="fixed names no feature"):
        DirectLossMinimization(SOLVER, fixed="nope").fit([demo], template())
    with pytest.raises(TypeError, match="gradient must be ExactGradient"):
        DirectLossMinimization(SOLVER, gradient="magic")
    with pytest.raises(ShapeError, match="weights_init has shape"):
        learner.fit([demo], template(), weights_init=np.ones(3))


def test_fit_from_a_saved_demo_set(tmp_path):
    """The whole user path: generate, save, load, check the robot, learn."""
    import robots
    from ioc.app.generate import generate
    from ioc.data import DemoSet
    from tests.learn.arm import STARTS

    demos = generate(
        template(), STARTS, W_TRUE, solver=SOLVER, robot="planar_arm", noise=0.001,
        rng=np.random.default_rng(0),
    )  # fmt: skip
    path = tmp_path / "arm.npz"
    demos.save(path)
    loaded = DemoSet.load(path).check_robot(robots.load("planar_arm", n_links=2))
    rng = np.random.default_rng(1)
    fit = DirectLossMinimization(SOLVER).fit(
        loaded, template(), weights_init=perturbed_weights(rng)
    )
    assert _relative_error(fit.weights) < 3e-3
    assert len(fit.plans) == len(loaded) and fit.demo_losses.shape == (len(loaded),)


@pytest.mark.slow
def test_refining_the_starts_removes_the_bias_of_noisy_recorded_starts():
    plain, refined = [], []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        demos, w0 = noisy_demos(0.01, rng), perturbed_weights(rng)
        fit = DirectLossMinimization(SOLVER, refine_starts=False).fit(
            demos, template(), weights_init=w0
        )
        plain.append(_relative_error(fit.weights))
        assert "starts taken as exact" in fit.message
        fit = DirectLossMinimization(SOLVER).fit(demos, template(), weights_init=w0)
        refined.append(_relative_error(fit.weights))
        assert fit.success and "starts refined" in fit.message  # chosen from the data
    assert np.median(refined) < 0.6 * np.median(plain), (plain, refined)
    assert np.median(refined) < 0.005 and max(refined) < 0.015  # medians 0.36% vs 0.95%


def test_exact_demonstrations_keep_their_starts_and_raise_no_doubt():
    fit = DirectLossMinimization(SOLVER).fit(clean_demos(), template(),
                                             weights_init=perturbed_weights(np.random.default_rng(6)))  # fmt: skip
    assert "starts taken as exact" in fit.message and not fit.doubts
    assert _relative_error(fit.weights) < 1e-6


def test_refine_starts_needs_the_exact_residual_route():
    with pytest.raises(ValueError, match="refine_starts needs"):
        DirectLossMinimization(SOLVER, gradient=PerturbationGradient(), refine_starts=True).fit(
            clean_demos(), template()
        )


@pytest.mark.slow  # a few seconds: the default run keeps under its 3-minute budget
def test_features_that_cannot_explain_the_demos_make_a_doubtful_fit():
    """Without the q1 and final-state features the plans cannot reach the demonstrations."""
    from ioc.costs import LinearCost

    problem = template()
    features = problem.cost.features.features
    keep = [1, 2, 4]  # q2, velocity, control
    cost = LinearCost([features[k] for k in keep], W_TRUE[keep])
    fit = DirectLossMinimization(SOLVER, max_iter=20).fit(clean_demos(), problem.with_cost(cost))
    assert fit.doubts and "miss the demonstrations" in fit.doubts[0]
    assert "tried: no lower loss" in fit.message  # tighter inner solves do not help it
    assert "doubtful" in fit.message and fit.to_dict()["doubts"] == list(fit.doubts)
    # residuals that are misfit, not noise, do not reweight the controls
    assert "controls not reweighted" in fit.message and "controls weighted 1 " in fit.message
    # both candidate starts had a short run, and the fit went on from the one that ended lowest
    # (the exact demonstrations' smoothed estimate would be the same: not tried)
    chosen, ended = _screened(fit.message)
    assert len(ended) == 2 and ended[chosen] == min(ended.values())
    assert "restarted" in fit.message and "the first fit kept" in fit.message  # nothing explains


def _screened(message: str) -> tuple[str, dict[str, float]]:
    """The start a screened fit went on from and the loss each short run ended at."""
    import re

    head = re.search(r"started from (.+?) \(lowest loss after \d+ evaluations from each start: "
                     r"(.+?)\);", message)  # fmt: skip
    assert head, message
    ended = {m.group(1): float(m.group(2))
             for m in re.finditer(r"(.+?) x [^:]+: [^ ]+ -> ([^,]+)(?:, |$)", head.group(2))}  # fmt: skip
    return head.group(1), ended


def test_without_screening_the_fit_starts_from_the_best_candidate_by_its_objective():
    demos = noisy_demos(0.01, np.random.default_rng(3))
    fit = DirectLossMinimization(SOLVER, screen=0, max_iter=3).fit(demos, template())
    assert "started from" in fit.message and "lowest loss after" not in fit.message
    with pytest.raises(ValueError, match="screen must be >= 0"):
        DirectLossMinimization(SOLVER, screen=-1)


def test_a_weight_the_demos_do_not_need_stays_positive_and_is_reported():
    """Demos made without the velocity term: its weight falls towards the floor, never to 0."""
    w_true = W_TRUE.copy()
    w_true[2] = 0.0
    problem = template()
    demos = [d.trajectory for d in plans(w_true, [problem.x0, *HELD_OUT[:2]])]
    fit = DirectLossMinimization(SOLVER, max_iter=60, init=None).fit(
        demos, problem, weights_init=perturbed_weights(np.random.default_rng(7))
    )
    ratio = fit.weights[2] / fit.weights[-1]
    assert 1e-12 <= ratio < 1e-3, fit  # the fixed (control) weight is 0.02
    others = np.delete(fit.weights, 2)
    assert np.linalg.norm(others - np.delete(w_true, 2)) / np.linalg.norm(w_true) < 1e-3


class _FailsAtSomeWeights:
    """The test solver, but the solves at the second and third weights it meets end at their
    iteration limit: the least squares' first two trial points."""

    def __init__(self, failing=(1, 2)):
        self.seen, self.failing = [], failing

    def solve(self, problem, us_init=None, xs_init=None):
        key = tuple(problem.cost.weights)
        if key not in self.seen:
            self.seen.append(key)
        result = SOLVER.solve(problem, us_init=us_init, xs_init=xs_init)
        if self.seen.index(key) in self.failing:
            return dataclasses.replace(result, status=Status.MAX_ITER)
        return result


def test_a_trial_point_whose_inner_solve_fails_is_a_rejected_step():
    solver = _FailsAtSomeWeights()
    fit = DirectLossMinimization(solver, init=None).fit(
        clean_demos()[:2], template(), weights_init=perturbed_weights(np.random.default_rng(2))
    )
    assert fit.success and "2 trial steps rejected" in fit.message, fit.message
    assert len(solver.seen) > 3 and _relative_error(fit.weights) < 1e-6


def test_an_unconverged_solve_at_the_first_point_stops_the_fit():
    fit = DirectLossMinimization(_FailsAtSomeWeights(failing=(0,)), init=None).fit(
        clean_demos()[:2], template(), weights_init=perturbed_weights(np.random.default_rng(2))
    )
    assert fit.status is Status.NUMERICAL_ERROR and "did not converge" in fit.message


def test_a_trial_point_at_a_saddle_of_the_inner_problem_is_a_rejected_step(monkeypatch):
    """A step the trust region would take (a lower loss) whose plan is no strict minimum (the
    sensitivity's Riccati sweep fails there, as at a saddle of the inner problem) is rejected
    like a diverged solve: the fit goes on, instead of stopping at the point it cannot
    differentiate (test-0019 of the zoo's test split stopped with numerical_error so)."""
    seen, real = [], dlm_module.residual_jacobian

    def saddle_at_first_steps(task, record, starts=False):
        key = tuple(task.weights)
        if key not in seen:
            seen.append(key)
        if seen.index(key) in (1, 2):
            return JacobianRecord(None, error="the reduced Hessian is not positive definite")
        return real(task, record, starts)

    monkeypatch.setattr(dlm_module, "residual_jacobian", saddle_at_first_steps)
    fit = DirectLossMinimization(SOLVER, init=None).fit(
        clean_demos()[:2], template(), weights_init=perturbed_weights(np.random.default_rng(2))
    )
    assert fit.success and "2 trial steps rejected" in fit.message, fit.message
    assert "strict local minimum" in fit.message
    assert len(seen) > 3 and _relative_error(fit.weights) < 1e-6


def test_without_an_init_learner_a_noisy_fit_starts_from_weights_init():
    """``init=None`` starts from ``weights_init``, as documented: on noisy demonstrations the
    screen used to start the fit from the inverse-KKT estimate of the smoothed demonstrations
    instead (its zero entries filled from ``weights_init``), so a zoo fit 'from the truth'
    (``scripts/bench_zoo.py --start truth``) did not start there."""
    w0 = perturbed_weights(np.random.default_rng(4))
    fit = DirectLossMinimization(SOLVER, init=None, max_iter=3).fit(
        noisy_demos(0.01, np.random.default_rng(0))[:2], template(), weights_init=w0
    )
    assert np.array_equal(fit.history[0].weights, w0), fit.history[0].weights
    assert "smoothed" not in fit.message, fit.message
