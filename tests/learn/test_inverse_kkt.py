from __future__ import annotations

import numpy as np

from ioc.learn.inverse_kkt import InverseKKT
from ioc.status import Status
from tests.learn.arm import SOLVER, W_TRUE, clean_demos, noisy_demos, template


def test_inverse_kkt_recovers_weights_from_optimal_demos():
    fit = InverseKKT(SOLVER).fit(clean_demos(), template())
    assert fit.success
    assert np.linalg.norm(fit.weights - W_TRUE) / np.linalg.norm(W_TRUE) < 1e-6
    assert fit.demo_losses.max() < 1e-12  # the plans reproduce the demonstrations
    assert not fit.doubts, fit.doubts


def test_inverse_kkt_is_biased_by_noise_where_dlm_is_not():
    """Its residual is evaluated on noisy states: a fast baseline, not an accurate learner."""
    fit = InverseKKT().fit(noisy_demos(0.01, np.random.default_rng(0)), template())
    error = np.linalg.norm(fit.weights - W_TRUE) / np.linalg.norm(W_TRUE)
    assert error > 1e-3 and np.all(fit.weights >= 0)  # about 67% here


def test_inverse_kkt_says_when_its_plans_miss_noisy_demos():
    """Biased by the noise, its plans miss the demonstrations by about 8x the noise they show:
    a converged fit that is not trustworthy says so (a doubt, in the message and fit.json)."""
    fit = InverseKKT(SOLVER).fit(noisy_demos(0.01, np.random.default_rng(0)), template())
    assert fit.status is Status.CONVERGED
    assert any("miss the demonstrations" in d for d in fit.doubts), fit.doubts
    assert "doubtful" in fit.message and fit.to_dict()["doubts"] == list(fit.doubts)
