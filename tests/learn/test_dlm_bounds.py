"""DLM through active control bounds: the sensitivity of the reduced LQR (issue 13, item 3)."""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import numpy as np

from ioc.learn import DirectLossMinimization
from ioc.solvers import ILQR, SolutionSensitivity
from tests.helpers import central_gradient
from tests.learn.arm import STARTS, W_TRUE, perturbed_weights, template

SOLVER = ILQR(max_iter=500, tol=1e-14)
BOUND = 7.0
"""Torque limit (N m): the unbounded plans start at 11.6 N m, so the first knots saturate."""


@cache
def bounded():
    problem = template()
    return replace(problem, u_bounds=(-BOUND * np.ones(2), BOUND * np.ones(2)))


@cache
def demos():
    out = []
    for x0 in STARTS[:2]:
        result = SOLVER.solve(bounded().with_x0(x0))
        assert result.success
        out.append(result.trajectory)
    return tuple(out)


def _clamped(us):
    return int(np.sum(np.isclose(np.abs(us), BOUND, rtol=0, atol=1e-9)))


def test_clamped_controls_have_zero_sensitivity():
    result = SOLVER.solve(bounded().with_x0(STARTS[0]))
    assert _clamped(result.us) >= 2
    sensitivity = SolutionSensitivity(bounded().with_x0(STARTS[0]), result)
    assert sensitivity.clamped.sum() == _clamped(result.us)
    _, dus = sensitivity.jacobian()
    assert np.all(dus[:, sensitivity.clamped] == 0.0)
    assert np.abs(dus[:, ~sensitivity.clamped]).max() > 1e-3  # the free ones do move


def test_gradient_with_active_bounds_matches_central_differences():
    """Measured: agreement to 2e-8 of the largest entry (solver tolerance 1e-14)."""
    learner = DirectLossMinimization(SOLVER)
    w = perturbed_weights(np.random.default_rng(0))
    for demo in demos():
        assert _clamped(demo.us) >= 2
    assert _clamped(SOLVER.solve(bounded().with_x0(STARTS[0]).with_cost(
        bounded().cost.with_weights(w))).us) >= 2  # fmt: skip
    value, gradient = learner.evaluate(demos(), bounded(), w)
    assert value > 1e-3
    numeric = central_gradient(lambda v: learner.evaluate(demos(), bounded(), v)[0], w, 1e-5)
    np.testing.assert_allclose(gradient, numeric, rtol=0, atol=1e-6 * np.abs(numeric).max())


def test_dlm_recovers_the_weights_of_bounded_demonstrations():
    fit = DirectLossMinimization(SOLVER).fit(
        demos(), bounded(), weights_init=perturbed_weights(np.random.default_rng(1))
    )
    assert fit.success, fit.message
    assert np.linalg.norm(fit.weights - W_TRUE) / np.linalg.norm(W_TRUE) < 1e-4
