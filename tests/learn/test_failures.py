"""Issue 13: every failure of a fit ends in a status, never in an exception (adversarial
inputs on the two-link arm)."""

from __future__ import annotations

import numpy as np
import pytest

from ioc.errors import NonFiniteError
from ioc.learn import registry
from ioc.learn.base import FitStopped, Status
from ioc.learn.dlm import DirectLossMinimization
from ioc.learn.feature_matching import MWAL, AbbeelNgProjection, _margin_qp
from ioc.learn.max_margin import MaxMarginPlanning
from ioc.learn.maxent import MaxEntIOC
from ioc.learn.maxent_noise import NoisyDemo
from ioc.types import Trajectory
from tests.learn.arm import SOLVER, clean_demos, noisy_demos, template


def _wild(count=4):
    """Demonstrations with noise 10: far off the dynamics (their plans diverge)."""
    return noisy_demos(10.0, np.random.default_rng(0))[:count]


def _wilder():
    """A demonstration with noise 1e5, whose linearization overflows. At noise 10 the open-loop
    map did, but the smoothing's feedback (:func:`ioc.learn.maxent_noise.stabilizing_gains`)
    keeps it finite, and MaxEnt then fits a noise level of 752 with every weight doubtful."""
    return noisy_demos(1e5, np.random.default_rng(0))[:1]


def test_smoothing_a_demonstration_far_off_the_dynamics_is_a_numerical_error():
    demo = _wilder()[0]
    problem = template().for_demonstration(demo)
    with pytest.raises(FitStopped, match="not finite") as caught:
        NoisyDemo(problem, demo).smooth(problem, demo, 1.0)
    assert caught.value.status is Status.NUMERICAL_ERROR


def test_maxent_on_demonstrations_far_off_the_dynamics_ends_in_a_status():
    """It raised LinAlgError ('SVD did not converge') from the smoothing."""
    result = registry.create("maxent", SOLVER, {"max_iter": 5}).fit(_wilder(), template())
    assert result.status is Status.NUMERICAL_ERROR
    assert "smoothing" in result.message


@pytest.mark.slow
def test_dlm_on_demonstrations_far_off_the_dynamics_ends_in_a_status():
    """Its screen's smoothed inverse-KKT start raised LinAlgError (8 s)."""
    result = registry.create("dlm", SOLVER, {"max_iter": 5}).fit(_wild(), template())
    assert result.status is not Status.CONVERGED


@pytest.mark.parametrize("name", ["projection", "feature_max_margin", "mwal", "frank_wolfe"])
def test_apprenticeship_whose_first_plan_diverges_ends_in_a_status(name):
    """It raised ValueError('the initial policy could not be planned')."""
    learner = registry.create(name, SOLVER, {"max_iter": 5})
    result = learner.fit(_wild(1), template())
    assert result.status is Status.NUMERICAL_ERROR
    assert "no policy was planned" in result.message
    np.testing.assert_array_equal(result.weights, template().cost.weights)
    assert learner.fit_mixture(_wild(1), template()).learn.status is Status.NUMERICAL_ERROR


@pytest.mark.parametrize("name", ["dlm", "maxent", "inverse_kkt", "projection", "scale_search"])
def test_a_fixed_weight_of_zero_is_refused_before_any_work(name):
    """DLM raised scipy's 'Each lower bound must be strictly less than each upper bound' after
    its screen; inverse KKT returned all-zero weights as CONVERGED."""
    w = template().cost.weights.copy()
    w[-1] = 0.0
    learner = registry.create(name, SOLVER, {})
    with pytest.raises(ValueError, match="fixed weight 'control' must be positive"):
        learner.fit(_wild(1), template(), weights_init=w)


def _huge_controls():
    """Clean demonstrations with controls x 1e200: their squares overflow."""
    return [Trajectory(d.xs, d.us * 1e200) for d in clean_demos()]


@pytest.mark.parametrize("name", ["inverse_kkt", "projection", "mwal", "max_margin"])
def test_demonstrations_too_large_to_square_end_in_a_status(name):
    """Inverse KKT raised LinAlgError ('SVD did not converge'), and with it DLM's and MaxEnt's
    default start; the apprenticeship learners raised NonFiniteError from their first plan;
    max-margin planning ended MAX_ITER with 'best objective nan'."""
    result = registry.create(name, SOLVER, {}).fit(_huge_controls(), template())
    assert result.status is Status.NUMERICAL_ERROR
    assert "not finite" in result.message


def test_a_margin_qp_no_plugin_can_solve_is_infeasible_not_an_exception():
    """OSQP raised RuntimeError ('new KKT matrix is not quasidefinite') out of the
    feature-matching max-margin fit on a demonstration sample of 1e300."""
    assert _margin_qp(np.array([[np.nan, 1.0], [1.0, np.inf]])) is None


@pytest.mark.parametrize("name", ["dlm", "max_margin", "inverse_kkt", "projection", "bc"])
def test_a_non_finite_demonstration_is_refused_before_any_work(name):
    """A NaN state raised NonFiniteError ('xs has non-finite entries') from inside the fit,
    after DLM's and MaxEnt's initial estimate; the policy baselines reported diverging
    rollouts."""
    demos = list(clean_demos())
    xs = demos[0].xs.copy()
    xs[3, 0] = np.nan
    demos[0] = Trajectory(xs, demos[0].us)
    with pytest.raises(NonFiniteError, match="demonstration's states have non-finite entries"):
        registry.create(name, SOLVER, {}).fit(demos, template())


@pytest.mark.parametrize(
    "learner", [DirectLossMinimization, MWAL, AbbeelNgProjection, MaxEntIOC, MaxMarginPlanning]
)
def test_max_iter_0_is_refused_at_construction(learner):
    """DLM raised scipy's '`max_nfev` must be None or positive integer' after its initial
    estimate; MWAL raised UnboundLocalError; MaxEnt accepted it."""
    with pytest.raises(ValueError, match="max_iter must be >= 1; got 0"):
        learner(SOLVER, max_iter=0)
