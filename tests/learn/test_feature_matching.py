from __future__ import annotations

import numpy as np
import pytest

from ioc.learn.feature_matching import (
    MWAL,
    AbbeelNgMaxMargin,
    AbbeelNgProjection,
    FrankWolfeApprenticeship,
)
from tests.learn.arm import SOLVER, W_TRUE, clean_demos, perturbed_weights, template


def _cosine(w):
    return float(w @ W_TRUE / np.linalg.norm(w) / np.linalg.norm(W_TRUE))


def _w0(seed=0):
    return perturbed_weights(np.random.default_rng(seed))


def _first_below(objective, epsilon):
    hits = np.flatnonzero(objective <= epsilon)
    return int(hits[0]) if hits.size else None


def test_projection_distance_decreases_monotonically():
    fit = AbbeelNgProjection(SOLVER, epsilon=1e-3, max_iter=40).fit_mixture(
        clean_demos(), template(), weights_init=_w0()
    )
    t = fit.objective
    assert np.all(np.diff(t) <= 1e-14), t
    assert t[-1] < 0.1 * t[0]  # measured: 0.456 -> 0.031 after 40 best responses
    # The distance is that of the mixture: coefficients on the simplex reproduce it.
    assert np.isclose(fit.coefficients.sum(), 1.0) and np.all(fit.coefficients >= 0)
    mixture = fit.mixture_features / fit.expert
    np.testing.assert_allclose(np.linalg.norm(mixture - 1), t[-1], rtol=1e-9)
    assert fit.learn.weights[-1] == _w0()[-1]
    print(f"projection: t = {t[-1]:.3e}, best single cosine {_cosine(fit.learn.weights):.4f}")


def test_frank_wolfe_without_away_steps_is_the_projection_method():
    kwargs = dict(epsilon=0.0, max_iter=15)
    projection = AbbeelNgProjection(SOLVER, **kwargs).fit_mixture(
        clean_demos(), template(), weights_init=_w0()
    )
    frank_wolfe = FrankWolfeApprenticeship(SOLVER, away_steps=False, **kwargs).fit_mixture(
        clean_demos(), template(), weights_init=_w0()
    )
    np.testing.assert_allclose(frank_wolfe.objective, projection.objective, rtol=1e-9)
    np.testing.assert_allclose(frank_wolfe.coefficients, projection.coefficients, atol=1e-9)
    np.testing.assert_allclose(frank_wolfe.weights, projection.weights, rtol=1e-9)


def test_frank_wolfe_with_away_steps_is_monotone():
    fit = FrankWolfeApprenticeship(SOLVER, epsilon=0.0, max_iter=20).fit_mixture(
        clean_demos(), template(), weights_init=_w0()
    )
    assert np.all(np.diff(fit.objective) <= 1e-14), fit.objective
    assert "away steps" in fit.learn.message or fit.learn.status.name == "MAX_ITER"


@pytest.mark.xfail(
    strict=True,
    reason="measured counterexample: the oracle (planner with weights clipped to >= 0) is "
    "inexact, and away steps slow FW down here: to reach t <= 0.1, 18 vs 9 iterations (seed 0)",
)
def test_away_steps_reach_the_projection_point_in_no_more_iterations():
    kwargs = dict(epsilon=0.0, max_iter=25)
    projection = AbbeelNgProjection(SOLVER, **kwargs).fit_mixture(
        clean_demos(), template(), weights_init=_w0()
    )
    away = FrankWolfeApprenticeship(SOLVER, **kwargs).fit_mixture(
        clean_demos(), template(), weights_init=_w0()
    )
    target = 0.1
    n_projection = _first_below(projection.objective, target)
    n_away = _first_below(away.objective, target)
    assert n_projection is not None
    assert n_away is not None and n_away <= n_projection


def test_max_margin_is_non_increasing_and_terminates_below_epsilon():
    epsilon = 1e-3
    fit = AbbeelNgMaxMargin(SOLVER, epsilon=epsilon, max_iter=60).fit_mixture(
        clean_demos(), template(), weights_init=_w0()
    )
    t = fit.objective
    assert fit.learn.success, fit.learn.message
    assert t[-1] <= epsilon
    assert np.all(np.diff(t) <= 1e-9), t
    assert np.all(fit.weights >= 0)
    print(
        f"max-margin: {fit.learn.iterations} iterations, t = {t[-1]:.2e}, best single cosine "
        f"{_cosine(fit.learn.weights):.4f}"
    )


def test_mwal_game_value_decreases_and_mixture_is_uniform():
    fit = MWAL(SOLVER, max_iter=30).fit_mixture(clean_demos(), template(), weights_init=_w0())
    assert fit.learn.iterations == 30
    np.testing.assert_allclose(fit.coefficients, np.full(30, 1 / 30))
    assert fit.objective[-1] < 0.5 * fit.objective[0]
    assert fit.learn.demo_losses.shape == (len(clean_demos()),)
    print(f"MWAL: game value {fit.objective[-1]:.3e}, cosine {_cosine(fit.learn.weights):.4f}")


def test_fit_returns_the_best_single_policy_and_callback_stops():
    def stop(info):
        if info.iteration == 3:
            raise StopIteration

    fit = AbbeelNgProjection(SOLVER, max_iter=20).fit(
        clean_demos(), template(), weights_init=_w0(), callback=stop
    )
    assert fit.status.name == "STOPPED_BY_CALLBACK"
    assert fit.iterations == 3
    assert len(fit.plans) == len(clean_demos())


def test_max_margin_from_the_expert_weights_solves_no_qp_and_prints_nothing(capfd):
    """From the weights that made the demonstrations, the first policy matches the expert to
    rounding (counts within 1e-9): the margin is then below epsilon without a QP, which every
    plugin failed on (qpOASES, the last, printing its copyright banner to stdout)."""
    fit = AbbeelNgMaxMargin(SOLVER, max_iter=3).fit(clean_demos()[:2], template())
    assert fit.success and "t = 0.000e+00 <= epsilon" in fit.message, fit.message
    assert capfd.readouterr().out == ""
