"""The weights' standard errors: Gauss-Newton at the solution, calibrated on repeated draws."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from ioc.learn import DirectLossMinimization
from ioc.learn.precision import Precision, curvature_errors, gauss_newton_errors, imprecise
from tests.learn.arm import SOLVER, W_TRUE, clean_demos, noisy_demos, template


def test_gauss_newton_errors_of_a_linear_regression():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((50, 3))
    y = A @ np.array([1.0, -2.0, 0.5]) + 0.1 * rng.standard_normal(50)
    theta, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = A @ theta - y
    errors, sigma = gauss_newton_errors(A, r, 2)
    assert sigma == pytest.approx(np.sqrt(r @ r / 47))
    expected = sigma * np.sqrt(np.diag(np.linalg.inv(A.T @ A))[:2])
    np.testing.assert_allclose(errors, expected, rtol=1e-10)
    assert np.all(np.isnan(gauss_newton_errors(A[:3], r[:3], 2)[0]))  # no residual left over
    doubt = imprecise(["a", "b"], np.array([0.01, 0.05]))
    assert doubt.startswith("the demonstrations determine 'b' +/-5%")
    assert imprecise(["a"], np.array([0.01])) == ""


def test_curvature_errors_keep_the_determined_parameters_beside_a_flat_or_negative_one():
    """A positive-definite Hessian gives sqrt(diag(H^-1)); a flat or negative direction along
    one parameter makes it undetermined (infinite error) and leaves the others those of their
    own block (where a Cholesky of the whole Hessian gave none)."""
    rng = np.random.default_rng(1)
    B = rng.standard_normal((3, 3))
    block = B @ B.T + np.eye(3)
    expected = np.sqrt(np.diag(np.linalg.inv(block)))
    np.testing.assert_allclose(curvature_errors(block, 3), expected, rtol=1e-10)
    for curvature in (0.0, -2.0):
        H = np.zeros((4, 4))
        H[:3, :3], H[3, 3] = block, curvature
        errors = curvature_errors(H, 4)
        np.testing.assert_allclose(errors[:3], expected, rtol=1e-8)
        assert errors[3] == np.inf
        assert imprecise(["a", "b", "c", "d"], errors, bar=10 * expected.max()).count("'d'") == 1
    assert np.all(np.isnan(curvature_errors(-block, 2)))  # no positive curvature at all


@pytest.mark.slow
def test_standard_errors_match_the_spread_over_noise_draws():
    """Twelve noise draws (0.02 on the states and controls of the two-link arm's four demos),
    fitted from the true weights: the spread of each log-weight matches the median reported
    standard error within a factor 2. The spread of 12 draws is itself uncertain by about
    1 / sqrt(2 * 11) = 21 %, so a calibrated error leaves [0.5, 2] with probability below 1e-3
    per weight; the first-order approximation adds little at this noise (ratios 0.68 to 1.02
    when this test was written)."""
    estimates, errors = [], []
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        fit = DirectLossMinimization(SOLVER, init=None).fit(
            noisy_demos(0.02, rng), template(), weights_init=W_TRUE
        )
        assert fit.success, fit.message
        estimates.append(np.log(fit.weights[:-1]))
        errors.append(fit.standard_errors[:-1])
        assert fit.standard_errors[-1] == 0.0  # the fixed weight
    spread = np.std(estimates, axis=0, ddof=1)
    ratio = spread / np.median(errors, axis=0)
    assert np.all((0.5 < ratio) & (ratio < 2.0)), ratio
    # and so does the precision predicted before any fit, from the exact demonstrations
    predicted = DirectLossMinimization(SOLVER).precision(clean_demos(), template(), W_TRUE, 0.02)
    ratio = spread / predicted.standard_errors[:-1]
    assert np.all((0.5 < ratio) & (ratio < 2.0)), ratio


def test_predicted_precision_is_that_of_a_fit_at_the_noise_it_assumes():
    """Before any fit, from the exact demonstrations: the standard errors that a fit of noisy
    ones reports (at the noise its residuals show), linear in the noise, none without it."""
    learner = DirectLossMinimization(SOLVER, init=None, max_iter=20)
    predicted = learner.precision(clean_demos(), template(), W_TRUE, 0.05)
    fit = learner.fit(noisy_demos(0.05, np.random.default_rng(1)), template(), weights_init=W_TRUE)
    assert predicted.names == fit.cost.names and predicted.standard_errors[-1] == 0.0
    ratio = predicted.standard_errors[:-1] / fit.standard_errors[:-1]
    assert np.all((0.67 < ratio) & (ratio < 1.5)), ratio
    half = learner.precision(clean_demos(), template(), W_TRUE, 0.025)
    np.testing.assert_allclose(half.standard_errors, predicted.standard_errors / 2, rtol=1e-9)
    assert not np.any(learner.precision(clean_demos(), template(), W_TRUE, 0.0).standard_errors)
    with pytest.raises(ValueError, match="non-negative"):
        learner.precision(clean_demos(), template(), W_TRUE, -0.01)


def test_recovery_chance_of_one_free_weight_is_the_normal_probability():
    """w = (a exp(z), b), z ~ N(0, s^2): |w - w*| / |w*| <= tol exactly when
    log(1 - c) <= z <= log(1 + c), c = tol |w*| / a."""
    a, b, s, tol = 3.0, 4.0, 0.02, 0.01
    precision = Precision(("a", "b"), np.array([0]), np.array([[s**2]]))
    c = tol * 5.0 / a
    exact = scipy.stats.norm.cdf(np.log1p(c) / s) - scipy.stats.norm.cdf(np.log1p(-c) / s)
    assert precision.recovery_chance(np.array([a, b]), tol, samples=20000) == pytest.approx(
        exact, abs=0.01
    )
    assert precision.standard_errors == pytest.approx([s, 0.0])


def test_standard_errors_in_the_result_message_and_report():
    rng = np.random.default_rng(1)
    fit = DirectLossMinimization(SOLVER, init=None, max_iter=20).fit(
        noisy_demos(0.05, rng), template(), weights_init=W_TRUE
    )
    names = fit.cost.names
    report = fit.to_dict()
    assert list(report["standard_errors"]) == list(names)
    assert np.all(fit.standard_errors[:-1] > 0) and "standard errors q1 +/-" in fit.message
    imprecise_weights = [n for n, e in zip(names, fit.standard_errors, strict=True) if e > 0.02]
    assert imprecise_weights  # at this noise q2 and dq2 are known to about 3 %
    assert any(all(repr(n) in d for n in imprecise_weights) for d in fit.doubts), fit.doubts
