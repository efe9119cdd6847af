from __future__ import annotations

import numpy as np
import pytest

from ioc.learn.maxent import MaxEntIOC, _prepare
from ioc.types import Trajectory
from tests.helpers import central_gradient
from tests.learn.arm import SOLVER, W_TRUE, clean_demos, perturbed_weights, template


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
        value, _, mu = terms.terms(w)
        assert mu == 0.0
        np.testing.assert_allclose(value, _dense_nll(terms, w), rtol=1e-10)


def test_gradient_matches_finite_differences(rng):
    learner = MaxEntIOC()
    w = perturbed_weights(rng)
    value, gradient = learner.evaluate(clean_demos(), template(), w)
    numeric = central_gradient(lambda v: learner.evaluate(clean_demos(), template(), v)[0], w, 1e-6)
    assert np.isfinite(value)
    np.testing.assert_allclose(gradient, numeric, rtol=1e-6, atol=1e-7 * np.abs(numeric).max())


def test_indefinite_hessian_is_regularised():
    w = W_TRUE.copy()
    w[-1] = -1e-3  # negative control weight: H indefinite
    (terms,) = _prepare(clean_demos()[:1], template())
    value, gradient, mu = terms.terms(w)
    assert mu > 0 and np.isfinite(value) and np.all(np.isfinite(gradient))


@pytest.mark.parametrize("scale, bound", [(1e3, 1e-3), (1e4, 1e-5)])
def test_recovers_direction_from_exact_demos(scale, bound):
    """Exact demos have g = 0 at w_true; the log-det term biases the free weights by O(1/scale).

    Measured (seed 1): cosine 0.795 at the benchmark's scale (control weight 0.02), 0.99997 at
    1e3 times it, 0.9999997 at 1e4.
    """
    w0 = scale * perturbed_weights(np.random.default_rng(1))
    learner = MaxEntIOC(SOLVER)
    fit = learner.fit(clean_demos(), template(), weights_init=w0)
    assert fit.success, fit.message
    assert fit.weights[-1] == w0[-1]
    assert 1 - _cosine(fit.weights) < bound
    assert "0 evaluations with a regularised Hessian" in fit.message
    assert fit.demo_losses.shape == (len(clean_demos()),)
    covariance = learner.weight_covariance(clean_demos(), template(), fit.weights)
    assert covariance.shape == (4, 4)
    assert np.all(np.linalg.eigvalsh(covariance) > 0)  # a strict maximum of the likelihood


def test_callback_stops_the_fit():
    def stop(info):
        raise StopIteration

    fit = MaxEntIOC().fit(clean_demos(), template(), weights_init=1e3 * W_TRUE, callback=stop)
    assert fit.status.name == "STOPPED_BY_CALLBACK"
    assert fit.iterations == 1
