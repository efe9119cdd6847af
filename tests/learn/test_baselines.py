"""Behavioural cloning and DAgger against a learned cost on held-out starts (what IOC buys)."""

from __future__ import annotations

import numpy as np
import pytest

from ioc.learn import DirectLossMinimization
from ioc.learn.baselines import BehaviouralCloning, DAgger
from ioc.types import Trajectory
from tests.learn.arm import (
    HELD_OUT,
    SOLVER,
    W_TRUE,
    clean_demos,
    perturbed_weights,
    plans,
    template,
)


def _held_out_rmse(trajectories):
    true = plans(W_TRUE, HELD_OUT)
    return float(
        np.mean(
            [np.sqrt(np.mean((a.xs - b.xs) ** 2)) for a, b in zip(trajectories, true, strict=True)]
        )
    )


def test_dagger_beats_cloning_and_a_learned_cost_beats_both():
    problem = template()
    bc = BehaviouralCloning().fit(clean_demos(), problem)
    dagger = DAgger(SOLVER, W_TRUE, iterations=3).fit(clean_demos(), problem)
    bc_error = _held_out_rmse([bc.policy.rollout(problem.dynamics, x0) for x0 in HELD_OUT])
    dagger_error = _held_out_rmse([dagger.policy.rollout(problem.dynamics, x0) for x0 in HELD_OUT])
    fit = DirectLossMinimization(SOLVER).fit(
        clean_demos(), problem, weights_init=perturbed_weights(np.random.default_rng(0))
    )
    ioc_error = _held_out_rmse(plans(fit.weights, HELD_OUT))
    # Measured: cloning 0.37, DAgger 0.10, DLM 6e-11 (rad, rad/s).
    assert dagger_error < 0.5 * bc_error
    assert ioc_error < 1e-3 * dagger_error


def test_cloning_needs_one_horizon():
    d = clean_demos()
    short = Trajectory(d[1].xs[:20], d[1].us[:19])
    with pytest.raises(ValueError, match="one horizon"):
        BehaviouralCloning().fit([d[0], short], template())
