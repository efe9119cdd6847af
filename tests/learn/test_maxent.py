from __future__ import annotations

import numpy as np
import pytest

from ioc.learn.maxent import FittedTemperature, FixedTemperature, MaxEntIOC, _prepare
from ioc.types import Trajectory
from tests.helpers import central_gradient
from tests.learn.arm import (
    SOLVER,
    W_TRUE,
    clean_demos,
    noisy_demos,
    perturbed_weights,
    template,
)


def _cosine(w):
    return float(w @ W_TRUE / np.linalg.norm(w) / np.linalg.norm(W_TRUE))


def _dense_nll(demo_terms, w):
    """The Laplace objective from the dense (T nu)^2 Hessian, chained explicitly."""
    d = demo_terms
    T, nu, ndx = d.T, d.nu, d.ndx
    S = np.zeros((T + 1, ndx, T * nu))  # d x_t / d us through the linearized dynamics
    for t in range(T):
        S[t + 1] = d.fx[t] @ S[t]
        S[t + 1][:, t * nu : (t + 1) * nu] += d.fu[t]
    lx, lu, lxx, lux, luu = (np.tensordot(w, a, 1) for a in (d.lx, d.lu, d.lxx, d.lux, d.luu))
    g = sum(S[t].T @ lx[t] for t in range(T + 1)) + lu.ravel()
    H = sum(S[t].T @ lxx[t] @ S[t] for t in range(T + 1))
    for t in range(T):
        E = np.zeros((nu, T * nu))
        E[:, t * nu : (t + 1) * nu] = np.eye(nu)
        C = E.T @ lux[t] @ S[t]
        H = H + C + C.T + E.T @ luu[t] @ E
    sign, logdet = np.linalg.slogdet(H)
    assert sign > 0
    return 0.5 * g @ np.linalg.solve(H, g) - 0.5 * logdet + 0.5 * T * nu * np.log(2 * np.pi)


def test_riccati_evaluation_equals_dense_laplace_formula(rng):
    w = perturbed_weights(rng)
    for demo in clean_demos()[:2]:
        short = Trajectory(demo.xs[:6], demo.us[:5])  # T = 5
        (terms,) = _prepare([short], template())
        parts = terms.terms(w)
        assert parts.mu == 0.0
        value = parts.quad - 0.5 * parts.logdet + 0.5 * parts.n * np.log(2 * np.pi)
        np.testing.assert_allclose(value, _dense_nll(terms, w), rtol=1e-10)


@pytest.mark.parametrize("temperature", [FittedTemperature(), FixedTemperature()])
def test_gradient_matches_finite_differences(rng, temperature):
    learner = MaxEntIOC(temperature=temperature)
    w = perturbed_weights(rng)
    value, gradient = learner.evaluate(clean_demos(), template(), w)
    numeric = central_gradient(lambda v: learner.evaluate(clean_demos(), template(), v)[0], w, 1e-6)
    assert np.isfinite(value)
    np.testing.assert_allclose(gradient, numeric, rtol=1e-6, atol=1e-7 * np.abs(numeric).max())


def test_indefinite_hessian_is_regularised():
    w = W_TRUE.copy()
    w[-1] = -1e-3  # negative control weight: H indefinite
    (terms,) = _prepare(clean_demos()[:1], template())
    parts = terms.terms(w)
    assert parts.mu > 0 and np.isfinite(parts.quad) and np.isfinite(parts.logdet)
    assert np.all(np.isfinite(parts.dquad)) and np.all(np.isfinite(parts.dlogdet))


@pytest.mark.parametrize(
    "noise, bound",
    [(0.0, 1e-6), pytest.param(0.01, 1e-3, marks=pytest.mark.slow)],  # the noise model: ~30 s
)
def test_fitted_temperature_recovers_the_weights(noise, bound):
    """The scale is fitted: from the benchmark's scale (control weight 0.02) the direction is
    recovered. Measured (seed 1): 1 - cosine 3e-11 on exact demos, 3e-6 with noise 0.01."""
    demos = clean_demos() if noise == 0 else noisy_demos(noise, np.random.default_rng(2))
    w0 = perturbed_weights(np.random.default_rng(1))
    learner = MaxEntIOC(SOLVER)
    fit = learner.fit(demos, template(), weights_init=w0)
    assert fit.success, fit.message
    assert fit.weights[-1] == w0[-1]
    assert 1 - _cosine(fit.weights) < bound, fit
    if noise == 0:  # exact rollouts: the Laplace likelihood itself
        assert "0 evaluations with a regularised Hessian" in fit.message
        assert "maximum-likelihood scale" in fit.message
    else:  # off their dynamics: observed through noise
        assert "observation noise" in fit.message
        assert fit.standard_errors is not None and np.all(fit.standard_errors[:-1] > 0)
    assert fit.demo_losses.shape == (len(demos),)
    if noise > 0:  # exact demos are infinitely precise: no finite covariance
        covariance = learner.weight_covariance(demos, template(), fit.weights)
        assert covariance.shape == (4, 4)
        assert np.all(np.linalg.eigvalsh(covariance) > 0)  # a strict maximum of the likelihood
        # Without a solver: the same fit, no plans, losses not measured (NaN), not an error.
        planless = MaxEntIOC(None).fit(demos, template(), weights_init=w0)
        assert planless.status is fit.status, planless.message
        np.testing.assert_allclose(planless.weights, fit.weights, rtol=1e-12)
        assert planless.plans == () and np.all(np.isnan(planless.demo_losses))


@pytest.mark.parametrize("scale, bound", [(1.0, None), (1e4, 1e-5)])
def test_fixed_temperature_is_biased_unless_the_scale_matches(scale, bound):
    """With the scale pinned, the log-det term pushes the free weights up by O(1/scale).

    Measured (seed 1): cosine 0.795 at the benchmark's scale, 0.9999997 at 1e4 times it.
    """
    w0 = scale * perturbed_weights(np.random.default_rng(1))
    fit = MaxEntIOC(SOLVER, temperature=FixedTemperature()).fit(
        clean_demos(), template(), weights_init=w0
    )
    assert fit.success, fit.message
    if bound is None:
        assert _cosine(fit.weights) < 0.9
    else:
        assert 1 - _cosine(fit.weights) < bound


def test_callback_stops_the_fit():
    def stop(info):
        raise StopIteration

    w0 = perturbed_weights(np.random.default_rng(1))
    fit = MaxEntIOC(init=None).fit(clean_demos(), template(), weights_init=w0, callback=stop)
    assert fit.status.name == "STOPPED_BY_CALLBACK"
    assert fit.iterations == 1


def test_fitted_temperature_recovers_the_ur5_obstacle_weights():
    """Measured: cosine 1 - 1e-10 on exact demos (fixed temperature: 0.434)."""
    import robots
    from ioc.app.tasks import OBSTACLE_REACHING_WEIGHTS, obstacle_reaching_benchmark
    from ioc.solvers import ILQR

    robot = robots.load("ur5")
    template_ur5 = obstacle_reaching_benchmark(robot)
    solver = ILQR(max_iter=300, tol=1e-12)
    rng = np.random.default_rng(0)
    demos = [
        solver.solve(
            template_ur5.with_x0(np.r_[robot.q0 + 0.1 * rng.standard_normal(6), [0] * 6])
        ).trajectory
        for _ in range(3)
    ]
    w_true = np.array(OBSTACLE_REACHING_WEIGHTS)
    w0 = w_true * (1 + np.random.default_rng(1).uniform(-0.45, 0.45, w_true.size))
    w0[3] = w_true[3]
    fit = MaxEntIOC(fixed="control").fit(demos, template_ur5, weights_init=w0)
    cosine = fit.weights @ w_true / np.linalg.norm(fit.weights) / np.linalg.norm(w_true)
    assert cosine > 0.999, fit


def test_a_result_without_plans_is_judged_by_its_weights():
    """A solver-less fit has no plans and NaN losses; a good one stayed CONVERGED, not an error."""
    from ioc.learn.base import LearnResult, Status

    def result(weights, plans):
        w = np.asarray(weights, dtype=float)
        losses = np.full(2, np.nan) if not plans else np.array([0.1, np.inf])
        return LearnResult(weights=w, cost=None, demo_losses=losses, status=Status.CONVERGED,
                           message="", iterations=1, history=(), inner_solves=0,
                           plans=plans)  # fmt: skip

    assert result([1.0, 2.0], ()).status is Status.CONVERGED
    assert result([1.0, np.nan], ()).status is Status.NUMERICAL_ERROR
    demo = clean_demos()[0]
    assert result([1.0, 2.0], (demo, demo)).status is Status.NUMERICAL_ERROR  # an infinite loss


@pytest.mark.parametrize("noisy", [False, True])
def test_a_fit_that_cannot_start_anywhere_says_why(monkeypatch, noisy):
    """The objective fails at every starting weight (dev-0014 of the zoo: an obstacle whose
    Laplace Hessian is indefinite everywhere): the message names that, not diverging plans."""
    import ioc.learn.maxent as maxent
    import ioc.learn.maxent_noise as maxent_noise
    from ioc.learn.base import FitStopped, Status

    reason = "the Laplace Hessian is not positive definite at w = [...]"

    def fails(*args, **kwargs):
        raise FitStopped(Status.NUMERICAL_ERROR, reason)

    monkeypatch.setattr(maxent_noise if noisy else maxent, "total" if noisy else "_total", fails)
    demos = noisy_demos(0.01, np.random.default_rng(3)) if noisy else clean_demos()
    fit = MaxEntIOC(SOLVER, observation_noise=noisy, restart=None).fit(demos, template())
    assert fit.status is Status.NUMERICAL_ERROR
    starts = "not finite at any starting weight (weights_init, the inverse_kkt estimate)"
    assert starts in fit.message
    assert reason in fit.message
