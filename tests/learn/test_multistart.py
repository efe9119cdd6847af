"""Multi-start: random starts around weights_init, always or only while the plans miss."""

from __future__ import annotations

import dataclasses

import numpy as np

from ioc.learn import DirectLossMinimization, MultiStart, registry
from ioc.learn.fit import MISS_DOUBT
from ioc.status import Status
from tests.learn.arm import SOLVER, clean_demos, perturbed_weights, template


class _Scripted:
    """DLM on the arm, its results marked as missing the demonstrations for the first
    ``missing`` fits (a wrong basin, as the doubt says)."""

    def __init__(self, missing: int, status=None):
        self.inner = DirectLossMinimization(SOLVER, max_iter=5)
        self.missing, self.starts, self.status = missing, [], status
        self.fixed, self.init = self.inner.fixed, self.inner.init

    def fit(self, demos, template, *, weights_init=None, callback=None, runner=None):
        self.starts.append(np.array(weights_init))
        fit = self.inner.fit(demos, template, weights_init=weights_init, runner=runner)
        if len(self.starts) <= self.missing:
            fit = dataclasses.replace(fit, doubts=(f"{MISS_DOUBT} by 1 RMS",))
        if self.status is not None:
            fit = dataclasses.replace(fit, status=self.status)
        return fit


def test_on_miss_runs_no_other_start_when_the_first_fit_reaches_the_noise():
    learner = _Scripted(missing=0)
    fit = MultiStart(learner, starts=4, on_miss=True).fit(clean_demos()[:2], template())
    bare = DirectLossMinimization(SOLVER, max_iter=5).fit(clean_demos()[:2], template())
    assert len(learner.starts) == 1
    assert np.array_equal(fit.weights, bare.weights) and fit.message == bare.message


def test_on_miss_stops_at_the_first_start_whose_plans_do_not_miss():
    learner = _Scripted(missing=2)
    fit = MultiStart(learner, starts=4, on_miss=True).fit(clean_demos()[:2], template())
    assert len(learner.starts) == 3  # two missing fits, then the first that does not
    assert not fit.doubts and "start 2 of 3 starts, the first whose plans" in fit.message
    assert len({s.tobytes() for s in learner.starts}) == 3  # the starts differ


def test_a_fit_stopped_by_its_callback_runs_no_other_start():
    learner = _Scripted(missing=4, status=Status.STOPPED_BY_CALLBACK)
    fit = MultiStart(learner, starts=4, on_miss=True).fit(clean_demos()[:2], template())
    assert len(learner.starts) == 1 and fit.status is Status.STOPPED_BY_CALLBACK


def test_multi_start_always_runs_every_start_and_keeps_the_lowest_objective():
    learner = _Scripted(missing=0)
    fit = MultiStart(learner, starts=3, seed=1).fit(
        clean_demos()[:2], template(), weights_init=perturbed_weights(np.random.default_rng(0))
    )
    assert len(learner.starts) == 3 and "of 3 starts, the lowest objective" in fit.message
    objectives = [float(v) for v in fit.message.split("objectives ")[1].rstrip(")").split(", ")]
    assert np.isclose(fit.history[-1].loss, min(objectives), rtol=1e-4)


def test_dlm_by_default_tries_random_starts_while_its_plans_miss():
    learner = registry.create("dlm", SOLVER, {})
    assert isinstance(learner, MultiStart) and learner.on_miss and learner.starts == 4
    assert isinstance(registry.create("dlm", SOLVER, {"miss_starts": 0}), DirectLossMinimization)
    assert not registry.create("dlm", SOLVER, {"multi_start": 2}).on_miss
