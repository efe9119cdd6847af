"""The scale-search baseline: a learner added in three files (its module, the registry, this)."""

from __future__ import annotations

import numpy as np

from ioc.learn import registry
from tests.learn.arm import SOLVER, W_TRUE, plans, template


def test_scale_search_finds_the_balance_of_the_fixed_weight():
    w_true = W_TRUE.copy()
    w_true[:-1] *= 3.0  # demonstrations with the free weights 3x the benchmark's
    problem = template()
    demos = [p.trajectory for p in plans(w_true, [problem.x0])]
    learner = registry.create("scale_search", SOLVER, {"max_iter": 15})
    fit = learner.fit(demos, problem, weights_init=W_TRUE)
    np.testing.assert_allclose(fit.weights, w_true, rtol=1e-2)
    assert fit.weights[-1] == W_TRUE[-1] and fit.iterations == 15
    assert "scale search: s = 2.9" in fit.message or "scale search: s = 3" in fit.message
    assert fit.demo_losses.max() < 1e-3
