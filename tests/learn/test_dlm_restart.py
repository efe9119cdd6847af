"""DLM's failure-triggered restart (:mod:`ioc.learn.dlm_rescue`) on the two-link arm."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ioc.learn import DirectLossMinimization, ExactGradient, Restart
from ioc.status import Status
from tests.learn.arm import SOLVER, W_TRUE, clean_demos, noisy_demos, perturbed_weights, template


def _relative_error(w):
    return np.linalg.norm(w - W_TRUE) / np.linalg.norm(W_TRUE)


@dataclasses.dataclass(frozen=True)
class _StuckFirstFit(ExactGradient):
    """The exact route whose first fit stays where it starts: a wrong basin by construction
    (the arm's loss has none that the least squares falls into), so that the fit ends with its
    plans far above the noise and only the restart can move it.
    """

    def minimise(self, run, theta0):
        return theta0, Status.CONVERGED, "stuck by the test"


@dataclasses.dataclass(frozen=True)
class _NeverRestart(Restart):
    def rescue(self, run, theta, status, message):
        raise AssertionError("a fit that ends near the noise restarted")


def _stuck_learner(restart):
    return DirectLossMinimization(SOLVER, gradient=_StuckFirstFit(), screen=1, restart=restart)


def test_a_fit_stuck_far_above_the_noise_restarts_and_finds_the_weights():
    demos = noisy_demos(0.01, np.random.default_rng(11))
    w0 = W_TRUE.copy()
    w0[:-1] *= 30.0  # far from the truth: one screened evaluation does not reach the noise
    stuck = _stuck_learner(None).fit(demos, template(), weights_init=w0)
    assert any("miss the demonstrations" in d for d in stuck.doubts), stuck.message
    # the screen's other candidate only (no max-margin estimate, no perturbation): the cheapest
    fit = _stuck_learner(Restart(margin_iter=0, perturbed=0)).fit(demos, template(),
                                                                  weights_init=w0)  # fmt: skip
    assert "restarted from " in fit.message, fit.message
    # no screened run ended near the noise: the screen added the smoothed demonstrations' estimate
    assert "the inverse_kkt estimate of the smoothed demonstrations x" in fit.message
    assert not any("miss the demonstrations" in d for d in fit.doubts), fit.message
    assert _relative_error(fit.weights) < 0.02 < _relative_error(stuck.weights)
    assert fit.weights[-1] == W_TRUE[-1]


def test_a_fit_that_ends_near_the_noise_pays_no_restart():
    fit = DirectLossMinimization(SOLVER, restart=_NeverRestart()).fit(
        clean_demos(), template(), weights_init=perturbed_weights(np.random.default_rng(6))
    )
    assert fit.success and "restart" not in fit.message, fit.message
    assert _relative_error(fit.weights) < 1e-6


def test_restart_options_are_checked():
    with pytest.raises(ValueError, match="spread > 0"):
        Restart(spread=0.0)
    with pytest.raises(ValueError, match="counts >= 0"):
        Restart(candidates=-1)
    with pytest.raises(TypeError, match="restart must be Restart"):
        DirectLossMinimization(SOLVER, restart="yes")
