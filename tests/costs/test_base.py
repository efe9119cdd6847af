"""FeatureSet and LinearCost: combination, shared evaluation, validation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ioc import native
from ioc.costs import (
    ControlEffort,
    CostDerivatives,
    FeatureSet,
    FramePosition,
    FrameVelocity,
    JointAcceleration,
    LinearCost,
    StateRegularization,
)
from ioc.errors import NonFiniteError, ShapeError
from ioc.types import Trajectory
from tests.costs.checks import random_trajectory, robot_and_dynamics


def _reaching(name="ur5", rng=None):
    robot, dynamics = robot_and_dynamics(name)
    space = dynamics.space
    x0 = np.concatenate((robot.q0, np.zeros(robot.nv)))
    goal = np.array([0.3, 0.2, 0.4])
    features = [
        FramePosition(robot.model, robot.frame, goal),
        StateRegularization(space, x0),
        ControlEffort(robot.nu, ndx=space.ndx),
        FramePosition(robot.model, robot.frame, goal, terminal=True),
        StateRegularization(space, x0, terminal=True),
        FrameVelocity(robot.model, robot.frame, terminal=True),
        JointAcceleration(dynamics),
    ]
    return robot, dynamics, features


@pytest.mark.parametrize("name", ["ur5", "helicopter"])
def test_linear_cost_is_weights_at_counts(name, rng):
    robot, dynamics, features = _reaching(name)
    weights = rng.uniform(0.1, 2.0, len(features))
    cost = LinearCost(features, weights)
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=6)
    counts = cost.counts(xs, us)
    assert counts.shape == (len(features),)
    np.testing.assert_allclose(cost.value(xs, us), weights @ counts, rtol=1e-12)
    np.testing.assert_allclose(
        cost.knot_values(xs, us), cost.features.values(xs, us) @ weights, rtol=1e-12
    )
    np.testing.assert_array_equal(cost.counts(Trajectory(xs, us)), counts)
    for k, feature in enumerate(features):
        np.testing.assert_allclose(counts[k], feature.values(xs, us).sum(), rtol=1e-12)


@pytest.mark.parametrize("name", ["ur5", "helicopter"])
def test_linear_cost_derivatives_are_the_weighted_sum(name, rng):
    robot, dynamics, features = _reaching(name)
    weights = rng.uniform(0.1, 2.0, len(features))
    weights[2] = 0.0  # skipped, and must not matter
    cost = LinearCost(features, weights)
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=6)
    total = cost.derivatives(xs, us)
    per_feature = cost.features.derivatives(xs, us)
    for field in ("lx", "lu", "lxx", "lux", "luu"):
        expected = sum(w * getattr(d, field) for w, d in zip(weights, per_feature, strict=True))
        np.testing.assert_allclose(getattr(total, field), expected, rtol=1e-12, atol=1e-12)
        standalone = sum(
            w * getattr(f.derivatives(xs, us), field)
            for w, f in zip(weights, features, strict=True)
        )
        np.testing.assert_allclose(getattr(total, field), standalone, rtol=1e-12, atol=1e-12)
    ndx = dynamics.space.ndx
    assert total.lx.shape == (7, ndx) and total.lxx.shape == (7, ndx, ndx)
    assert total.lux.shape == (6, robot.nu, ndx) and total.luu.shape == (6, robot.nu, robot.nu)


def test_with_weights_returns_a_new_cost(rng):
    _, _, features = _reaching()
    cost = LinearCost(features, np.ones(len(features)))
    other = cost.with_weights(2.0 * np.ones(len(features)))
    assert other is not cost and other.names == cost.names
    np.testing.assert_array_equal(cost.weights, 1.0)
    np.testing.assert_array_equal(other.weights, 2.0)
    with pytest.raises(ValueError):
        cost.weights[0] = 5.0


def test_weights_are_copied_from_the_caller():
    _, _, features = _reaching()
    w = np.ones(len(features))
    cost = LinearCost(features, w)
    w[0] = 3.0
    assert cost.weights[0] == 1.0


def test_bad_weights_raise():
    _, _, features = _reaching()
    with pytest.raises(ShapeError, match=r"weights has shape \(3,\); expected"):
        LinearCost(features, np.ones(3))
    with pytest.raises(ShapeError, match="expected"):
        LinearCost(features, np.ones((len(features), 1)))
    bad = np.ones(len(features))
    bad[1] = np.nan
    with pytest.raises(NonFiniteError, match="weights"):
        LinearCost(features, bad)


def test_bad_trajectories_raise(rng):
    robot, dynamics, features = _reaching()
    cost = LinearCost(features, np.ones(len(features)))
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=4)
    with pytest.raises(ShapeError, match=r"us has shape \(4, 5\); expected \(horizon, nu\)"):
        cost.value(xs, us[:, :5])
    with pytest.raises(ShapeError, match=r"xs has shape \(4, 12\); expected \(horizon \+ 1, nx\)"):
        cost.derivatives(xs[:4], us)
    xs[1, 0] = np.inf
    with pytest.raises(NonFiniteError, match="xs has non-finite"):
        cost.counts(xs, us)


def test_duplicate_names_and_conflicting_sizes_raise():
    robot, dynamics, _ = _reaching()
    with pytest.raises(ValueError, match="duplicate feature names"):
        FeatureSet([ControlEffort(6), ControlEffort(6)])
    with pytest.raises(ShapeError, match="disagree on nu"):
        FeatureSet([ControlEffort(6), ControlEffort(4, name="other")])


def test_control_only_set_takes_ndx_from_the_feature(rng):
    robot, dynamics = robot_and_dynamics("helicopter")
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=3)
    d = LinearCost([ControlEffort(robot.nu, ndx=12)], [1.0]).derivatives(xs, us)
    assert d.lx.shape == (4, 12)


def test_one_kinematics_pass_per_knot_shared_by_values_and_derivatives(rng, monkeypatch):
    monkeypatch.setattr(native, "_loaded", None)  # count the Python path's Pinocchio calls
    robot, dynamics, features = _reaching()
    features = features[:5]  # frame positions and state terms: no velocity derivatives
    cost = LinearCost(features, np.ones(len(features)))
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=5)
    data = cost.create_data()  # builds the evaluators (their set-up calls Pinocchio)
    calls = {"jacobians": 0, "kinematics": 0}

    def counting(name, original):
        def wrapper(*args):
            calls[name] += 1
            return original(*args)

        return wrapper

    monkeypatch.setattr(
        pin, "computeJointJacobians", counting("jacobians", pin.computeJointJacobians)
    )
    monkeypatch.setattr(pin, "forwardKinematics", counting("kinematics", pin.forwardKinematics))
    value = cost.value(xs, us, data=data)
    assert calls == {"jacobians": 6, "kinematics": 0}  # running and terminal knots, once each
    derivatives = cost.derivatives(xs.copy(), us, data=data)  # equal configurations: reused
    assert calls == {"jacobians": 6, "kinematics": 0}
    moved = xs.copy()
    moved[2, 0] += 0.1
    cost.derivatives(moved, us, data=data)
    assert calls == {"jacobians": 12, "kinematics": 0}
    fresh = LinearCost(features, np.ones(len(features)))
    assert fresh.value(xs, us) == value
    expected = fresh.derivatives(xs, us)
    for name in ("lx", "lu", "lxx", "lux", "luu"):
        np.testing.assert_array_equal(getattr(derivatives, name), getattr(expected, name))


def test_terminal_only_set_evaluates_only_the_final_knot(rng, monkeypatch):
    monkeypatch.setattr(native, "_loaded", None)  # count the Python path's Pinocchio calls
    robot, dynamics = robot_and_dynamics("ur5")
    feature = FramePosition(robot.model, robot.frame, np.zeros(3), terminal=True)
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=20)
    features = FeatureSet([feature])
    data = features.create_data()
    calls = []
    original = pin.computeJointJacobians
    monkeypatch.setattr(pin, "computeJointJacobians", lambda *a: calls.append(1) or original(*a))
    features.weighted_derivatives(xs, us, np.ones(1), data=data)
    assert len(calls) == 1


def test_cost_derivatives_zeros_shapes():
    d = CostDerivatives.zeros(4, 12, 6)
    assert d.lx.shape == (5, 12) and d.lu.shape == (4, 6) and d.lxx.shape == (5, 12, 12)
    assert d.lux.shape == (4, 6, 12) and d.luu.shape == (4, 6, 6)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_fused_evaluation_equals_the_features_own(name, rng):
    """The one-kernel pass of ioc.costs.fused against the feature-by-feature evaluation."""
    from ioc.costs import JointVelocity

    robot, dynamics = robot_and_dynamics(name)
    space = dynamics.space
    frames = [robot.frame, robot.model.frames[robot.model.nframes - 2].name]
    features = [
        FramePosition(robot.model, frames[0], rng.uniform(-0.5, 0.5, 3), rng.uniform(0, 2, 3)),
        FramePosition(robot.model, frames[1], rng.uniform(-0.5, 0.5, 3), terminal=True),
        StateRegularization(space, space.random(rng), rng.uniform(0, 2, space.ndx)),
        StateRegularization(space, space.random(rng), terminal=True),
        ControlEffort(robot.nu, rng.standard_normal(robot.nu), rng.uniform(0, 2, robot.nu)),
        JointVelocity(space, terminal=True, name="v"),
    ]
    fused = FeatureSet(features)
    assert fused._fused is not None
    plain = FeatureSet(features)
    plain._fused = None
    xs, us = random_trajectory(space, robot.nu, rng, horizon=7)
    weights = np.append(rng.uniform(0.1, 3.0, len(features) - 1), 0.0)
    np.testing.assert_allclose(
        fused.weighted_values(xs, us, weights), plain.weighted_values(xs, us, weights),
        rtol=1e-13, atol=1e-13,
    )  # fmt: skip
    got, want = (s.weighted_derivatives(xs, us, weights) for s in (fused, plain))
    for a, b in zip(got._arrays(), want._arrays(), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_a_feature_without_a_fused_form_keeps_the_set_feature_by_feature():
    robot, dynamics, features = _reaching()
    assert FeatureSet(features)._fused is None  # FrameVelocity, JointAcceleration
    assert FeatureSet(features[:5])._fused is not None
