from __future__ import annotations

import numpy as np
import pytest

import robots
from ioc.app.tasks import TWO_LINK_ARM_WEIGHTS, two_link_arm_problem
from ioc.costs import LinearCost
from ioc.costs.imitation import BoundedLoss, TrajectoryLoss
from ioc.errors import ShapeError
from ioc.learn.base import Status
from ioc.learn.max_margin import (
    ConstraintGeneration,
    MaxMarginPlanning,
    Subgradient,
    _Gain,
    bounded_trajectory_loss,
)
from ioc.numdiff import jacobian
from ioc.solvers import ILQR
from ioc.types import Trajectory
from tests.helpers import assert_jacobian_close

W_TRUE = np.array(TWO_LINK_ARM_WEIGHTS)
STARTS = [
    [0.2, -0.5, 0.0, 0.0],
    [-0.4, 0.8, 0.0, 0.0],
    [1.0, 1.2, 0.0, 0.0],
    [-1.0, -0.3, 0.0, 0.0],
    [0.5, 0.5, 0.0, 0.0],
]
HELD_OUT = [[0.8, -0.8, 0.0, 0.0], [-0.6, 0.3, 0.0, 0.0]]
# Every weight off by 45 %, alternately up and down: cosine 0.912 with the true weights.
W_INIT = W_TRUE * np.array([1.45, 0.55, 1.45, 0.55, 1.45])
SUBOPTIMAL = 3
"""The demonstration generated with the q1 weight doubled in the inconsistent set."""


def cosine(a, b) -> float:
    return float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))


def solve(template, x0, weights):
    problem = template.with_x0(np.array(x0, dtype=float))
    result = ILQR(max_iter=200, tol=1e-12).solve(
        problem.with_cost(problem.cost.with_weights(weights))
    )
    return Trajectory(result.xs, result.us)


@pytest.fixture(scope="module")
def template():
    return two_link_arm_problem(robots.load("planar_arm", n_links=2), STARTS[0])


@pytest.fixture(scope="module")
def demos(template):
    return [solve(template, x0, W_TRUE) for x0 in STARTS]


@pytest.fixture(scope="module")
def inconsistent_demos(template, demos):
    doubled = W_TRUE * np.array([2.0, 1.0, 1.0, 1.0, 1.0])
    out = list(demos)
    out[SUBOPTIMAL] = solve(template, STARTS[SUBOPTIMAL], doubled)
    return out


METHODS = {"subgradient": Subgradient, "constraint_generation": ConstraintGeneration}


def learner(method):
    return MaxMarginPlanning(ILQR(max_iter=100, tol=1e-8), method=METHODS[method]())


@pytest.fixture(scope="module")
def fits(template, demos):
    """Both methods fitted lazily on the exact demonstrations: method -> (learner, result)."""
    cache = {}

    def fit(method):
        if method not in cache:
            mmp = learner(method)
            cache[method] = mmp, mmp.fit(demos, template, weights_init=W_INIT)
        return cache[method]

    return fit


@pytest.fixture(
    params=[pytest.param("subgradient", marks=pytest.mark.slow), "constraint_generation"]
)
def fitted(request, fits):
    return fits(request.param)


def test_negated_bounded_loss_derivatives(template, rng):
    # The augmented problem's -L: gradient against differences of the values, Hessian (exact
    # given the inner Gauss-Newton Hessian) against differences of the analytic gradient.
    T, space = 6, template.dynamics.space
    xd, ud = rng.standard_normal((T + 1, 4)), rng.standard_normal((T, 2))
    loss = BoundedLoss(
        TrajectoryLoss(space, xd, ud, control_weight=0.7, knots=[0, 2, 3, T]), sigma=0.8
    )
    gain = _Gain(loss)
    xs = xd + 0.5 * rng.standard_normal(xd.shape)
    us = ud + 0.5 * rng.standard_normal(ud.shape)
    d = gain.derivatives(xs, us)
    for t in (0, 2, 3):

        def knot(z, t=t):
            X, U = xs.copy(), us.copy()
            X[t], U[t] = z[:4], z[4:]
            return X, U

        def value(z, t=t):
            return np.array([gain.values(*knot(z))[t]])

        def gradient(z, t=t):
            dz = gain.derivatives(*knot(z))
            return np.concatenate((dz.lx[t], dz.lu[t]))

        z = np.concatenate((xs[t], us[t]))
        assert_jacobian_close(np.concatenate((d.lx[t], d.lu[t]))[None], jacobian(value, z))
        hessian = np.block([[d.lxx[t], d.lux[t].T], [d.lux[t], d.luu[t]]])
        assert_jacobian_close(hessian, jacobian(gradient, z), label=f"knot {t}")


def test_max_margin_recovers_true_direction_on_exact_demos(fitted):
    mmp, result = fitted
    assert cosine(result.weights, W_TRUE) >= 0.99
    assert np.all(result.weights >= 0)
    if mmp.method == "constraint_generation":
        assert result.status is Status.CONVERGED, result.message


def test_demos_beat_loss_augmented_plans_up_to_slack(fitted, template, demos):
    # Independent loss-augmented plans: the bounded loss as a plain feature of weight -margin
    # (its positive-part Hessian, not the learner's), solved from the demonstration and from
    # the learned plan. The margin constraints are local (the solver finds local minima), and
    # two local solves agree to about 1e-6 of the demonstration's cost.
    mmp, result = fitted
    w = result.weights
    slacks = mmp.slacks(demos, template, w)
    assert slacks.shape == (len(demos),) and np.all(slacks >= 0)
    features = template.cost.features
    for i, demo in enumerate(demos):
        problem = template.with_x0(demo.xs[0])
        loss = bounded_trajectory_loss(problem, demo)
        augmented = LinearCost((*features.features, loss), np.append(w, -mmp.margin))
        demo_cost = float(w @ features.counts(demo.xs, demo.us))
        for us_init in (demo.us, result.plans[i].us):
            plan = ILQR(max_iter=500, tol=1e-10).solve(
                problem.with_cost(augmented), us_init=us_init
            )
            violation = demo_cost - augmented.value(plan.xs, plan.us)
            assert violation <= slacks[i] + 1e-5 * demo_cost


def test_max_margin_plans_from_held_out_starts_match_true_plans(fitted, template):
    # Measured RMS state errors: 2e-4 to 8e-4 (rad, rad/s), both methods.
    _, result = fitted
    for x0 in HELD_OUT:
        learned, true = solve(template, x0, result.weights), solve(template, x0, W_TRUE)
        assert np.sqrt(np.mean((learned.xs - true.xs) ** 2)) < 1e-2


@pytest.mark.parametrize(
    "method", [pytest.param("subgradient", marks=pytest.mark.slow), "constraint_generation"]
)
def test_max_margin_tolerates_a_suboptimal_demo(method, template, inconsistent_demos):
    mmp = learner(method)
    result = mmp.fit(inconsistent_demos, template, weights_init=W_INIT)
    assert cosine(result.weights, W_TRUE) >= 0.98
    slacks = mmp.slacks(inconsistent_demos, template, result.weights)
    assert np.argmax(slacks) == SUBOPTIMAL


@pytest.mark.slow  # the subgradient fit takes about 30 s
def test_subgradient_objective_decreases(template, demos, fits):
    mmp, result = fits("subgradient")
    initial = 0.5 * mmp.reg * W_INIT @ W_INIT + mmp.slacks(demos, template, W_INIT).mean()
    np.testing.assert_allclose(result.history[0].weights, W_INIT)
    np.testing.assert_allclose(result.history[0].loss, initial, rtol=1e-9)
    assert result.history[-1].loss < 0.2 * initial
    best = min(h.loss for h in result.history)
    assert result.history[-1].loss >= best


def test_max_margin_result_fields(fitted, demos):
    _, result = fitted
    M, K = len(demos), len(W_TRUE)
    assert result.weights.shape == (K,)
    assert result.demo_losses.shape == (M,)
    assert len(result.plans) == M and result.iterations == len(result.history)
    assert result.inner_solves > M
    assert set(result.timing) == {"total", "learn", "plans", "inner"}
    assert 0 < result.timing["inner"] <= result.timing["total"]
    assert 0 < result.timing["plans"] < result.timing["total"]  # the final plans, timed apart
    assert result.timing["learn"] + result.timing["plans"] <= result.timing["total"]
    np.testing.assert_array_equal(result.cost.weights, result.weights)
    assert result.history[-1].grad_norm >= 0
    assert "slack" in result.message and result.status.name in repr(result)


def test_max_margin_stops_on_callback(template, demos):
    seen = []

    def stop(info):
        seen.append(info.iteration)
        raise StopIteration

    result = learner("subgradient").fit(demos[:2], template, weights_init=W_INIT, callback=stop)
    assert result.status is Status.STOPPED_BY_CALLBACK and seen == [1]
    np.testing.assert_allclose(result.weights, W_INIT)


def test_max_margin_validates_inputs(template, demos):
    mmp = learner("subgradient")
    with pytest.raises(ValueError, match="all zeros"):
        mmp.fit(demos, template, weights_init=np.zeros(5))
    with pytest.raises(ValueError, match="negative"):
        mmp.fit(demos, template, weights_init=-W_TRUE)
    with pytest.raises(ShapeError, match="expected"):
        mmp.fit(demos, template, weights_init=W_TRUE[:4])
    bad = Trajectory(demos[0].xs[:, :2], demos[0].us)
    with pytest.raises(ShapeError, match="expected"):
        mmp.fit([bad], template)
    with pytest.raises(TypeError, match="method must be Subgradient"):
        MaxMarginPlanning(ILQR(), method="newton")
    with pytest.raises(ValueError, match="margin"):
        MaxMarginPlanning(ILQR(), margin=0.0)
    with pytest.raises(ValueError, match="qp_plugin"):
        ConstraintGeneration(qp_plugin="no_such_plugin")
