"""Every feature's derivatives against finite differences on three kinds of robot."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ioc.costs import (
    ControlEffort,
    FrameOrientation,
    FramePlacement,
    FramePosition,
    FrameVelocity,
    JointAcceleration,
    JointLimits,
    JointVelocity,
    Posture,
    SphereObstacle,
    StateRegularization,
)
from tests.costs.checks import (
    check_gradient,
    check_hessian,
    check_residual,
    random_trajectory,
    robot_and_dynamics,
)

ROBOTS = ["ur5", "helicopter", "quadrotor", "kinova"]  # fixed base, free-flyers, continuous joints


def _weights(rng, m):
    return rng.uniform(0.5, 2.0, m)


def _frame_position(robot, xs):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, xs[0, : robot.nq])
    return data.oMf[robot.model.getFrameId(robot.frame)]


def _sphere(robot, dynamics, rng, xs, terminal, cover=False):
    """A sphere around the frames' positions, so that some are inside, some in the smoothing
    band and some outside (all inside with ``cover``)."""
    model = robot.model
    frames = [f.name for f in model.frames[1:]][-4:] if model.nframes > 4 else [robot.frame]
    data = model.createData()
    positions = []
    for x in xs:
        pin.framesForwardKinematics(model, data, x[: robot.nq])
        positions += [data.oMf[model.getFrameId(f)].translation.copy() for f in frames]
    positions = np.array(positions)
    center = positions.mean(axis=0) + 0.05 * rng.standard_normal(3)
    distances = np.linalg.norm(positions - center, axis=1)
    radius = float(distances.max() + 0.1 if cover else np.median(distances))
    return SphereObstacle(
        model,
        frames,
        center,
        radius,
        margin=0.05,
        smoothing=0.2 * radius,
        weights=_weights(rng, len(frames)),
        terminal=terminal,
    )


def make_feature(kind, robot, dynamics, rng, xs, terminal=False, cover=False):
    """A feature of the given kind with random references and weights."""
    model, space, nu = robot.model, dynamics.space, robot.nu
    nv = robot.nv
    target = _frame_position(robot, xs)
    if kind == "control_effort":
        return ControlEffort(nu, rng.standard_normal(nu), _weights(rng, nu), ndx=space.ndx)
    if kind == "state_regularization":
        return StateRegularization(
            space, space.random(rng), _weights(rng, 2 * nv), terminal=terminal
        )
    if kind == "posture":
        q_ref = space.random(rng)[: robot.nq]
        return Posture(space, q_ref, _weights(rng, nv), terminal=terminal)
    if kind == "joint_velocity":
        return JointVelocity(space, weights=_weights(rng, nv), terminal=terminal)
    if kind == "joint_acceleration":
        return JointAcceleration(dynamics, weights=_weights(rng, nv))
    if kind == "frame_position":
        goal = target.translation + 0.3 * rng.standard_normal(3)
        return FramePosition(model, robot.frame, goal, _weights(rng, 3), terminal=terminal)
    if kind == "frame_orientation":
        goal = target.rotation @ pin.exp3(rng.standard_normal(3))
        return FrameOrientation(model, robot.frame, goal, _weights(rng, 3), terminal=terminal)
    if kind == "frame_placement":
        goal = target * pin.exp6(pin.Motion(rng.standard_normal(6)))
        return FramePlacement(model, robot.frame, goal, _weights(rng, 6), terminal=terminal)
    if kind.startswith("frame_velocity"):
        rf = {"local": pin.LOCAL, "world": pin.WORLD, "aligned": pin.LOCAL_WORLD_ALIGNED}[
            kind.split("-")[1]
        ]
        return FrameVelocity(
            model, robot.frame, rng.standard_normal(6), rf, _weights(rng, 6), terminal=terminal
        )
    if kind == "joint_limits":
        if model.nq == 7:  # the free-flyer has no limited joint
            return None
        # A margin of a third of the range makes about a third of the coordinates active.
        return JointLimits(model, margin=2.0 / 3.0 * np.pi, weights=_weights(rng, nv))
    if kind == "sphere_obstacle":
        return _sphere(robot, dynamics, rng, xs, terminal, cover)
    raise AssertionError(kind)


STATE_FEATURES = [
    "state_regularization",
    "posture",
    "joint_velocity",
    "frame_position",
    "frame_orientation",
    "frame_placement",
    "frame_velocity-local",
    "frame_velocity-world",
    "frame_velocity-aligned",
    "joint_limits",
    "sphere_obstacle",
]
KINDS = ["control_effort", "joint_acceleration"] + STATE_FEATURES
LINEAR = {"control_effort", "joint_velocity"}


def _cases(kinds):
    return [(name, kind) for name in ROBOTS for kind in kinds]


def _joint_limits_knots(robot, dynamics, rng, xs):
    """Random states may sit exactly inside a joint-limit margin band: that is the point."""
    return xs


@pytest.mark.parametrize(("name", "kind"), _cases(KINDS))
def test_running_feature_derivatives_match_finite_differences(name, kind, rng):
    robot, dynamics = robot_and_dynamics(name)
    for trial in range(2):
        xs, us = random_trajectory(dynamics.space, robot.nu, rng)
        feature = make_feature(kind, robot, dynamics, rng, xs)
        if feature is None:
            pytest.skip(f"{kind} does not apply to {name}")
        label = f"{name} {kind} #{trial}"
        check_gradient(feature, dynamics.space, xs, us, label)
        check_residual(feature, dynamics.space, xs, us, label)
        linear = kind in LINEAR or (
            kind in ("state_regularization", "posture") and dynamics.space.euclidean
        )
        if linear:
            check_hessian(feature, dynamics.space, xs, us, label)


@pytest.mark.parametrize(
    ("name", "kind"), _cases([k for k in STATE_FEATURES if k != "joint_limits"])
)
def test_terminal_feature_derivatives_match_finite_differences(name, kind, rng):
    robot, dynamics = robot_and_dynamics(name)
    xs, us = random_trajectory(dynamics.space, robot.nu, rng)
    feature = make_feature(kind, robot, dynamics, rng, xs, terminal=True)
    check_gradient(feature, dynamics.space, xs, us, f"{name} {kind} terminal")
    check_residual(feature, dynamics.space, xs, us, f"{name} {kind} terminal")


@pytest.mark.parametrize("kind", STATE_FEATURES)
def test_terminal_and_running_features_are_masked(kind, rng):
    robot, dynamics = robot_and_dynamics("kinova")
    T = 4
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=T)
    running = make_feature(kind, robot, dynamics, rng, xs, cover=True)
    if kind == "joint_limits":
        terminal = JointLimits(robot.model, margin=2.0, terminal=True)
    else:
        terminal = make_feature(kind, robot, dynamics, rng, xs, terminal=True, cover=True)
    assert terminal.name.endswith("_terminal") and not running.name.endswith("_terminal")
    v, d = running.values(xs, us), running.derivatives(xs, us)
    assert v[T] == 0.0 and np.all(d.lx[T] == 0.0) and np.all(d.lxx[T] == 0.0)
    assert np.any(v[:T] != 0.0)
    v, d = terminal.values(xs, us), terminal.derivatives(xs, us)
    assert np.all(v[:T] == 0.0) and v[T] > 0.0
    assert np.all(d.lx[:T] == 0.0) and np.all(d.lxx[:T] == 0.0)
    assert np.all(d.lu == 0.0) and np.all(d.lux == 0.0) and np.all(d.luu == 0.0)


def test_control_features_are_zero_at_the_final_knot(rng):
    robot, dynamics = robot_and_dynamics("helicopter")
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=5)
    for feature in (ControlEffort(robot.nu, ndx=12), JointAcceleration(dynamics)):
        values, d = feature.values(xs, us), feature.derivatives(xs, us)
        assert values[-1] == 0.0 and np.all(values[:-1] > 0.0)
        assert d.lx.shape == (6, 12) and np.all(d.lx[-1] == 0.0)


def test_frame_position_is_zero_at_the_target(arm, rng):
    space = robot_and_dynamics("ur5")[1].space
    x = space.random(rng)
    target = _frame_position(arm, x[None]).translation
    feature = FramePosition(arm.model, "tool0", target)
    xs, us = np.tile(x, (4, 1)), rng.standard_normal((3, arm.nu))
    np.testing.assert_allclose(feature.values(xs, us), 0.0, atol=1e-28)
    np.testing.assert_allclose(feature.derivatives(xs, us).lx, 0.0, atol=1e-14)
    moved = FramePosition(arm.model, "tool0", target + [0.3, 0.0, -0.4])
    np.testing.assert_allclose(moved.values(xs, us)[:3], 0.5 * 0.25, rtol=1e-12)


def test_frame_placement_and_orientation_are_zero_at_the_target(floating, rng):
    space = robot_and_dynamics("helicopter")[1].space
    x = space.random(rng)
    M = _frame_position(floating, x[None])
    xs, us = np.tile(x, (3, 1)), np.zeros((2, floating.nu))
    for feature in (
        FramePlacement(floating.model, "body", M),
        FramePlacement(floating.model, "body", M.homogeneous),
        FrameOrientation(floating.model, "body", M.rotation),
    ):
        np.testing.assert_allclose(feature.values(xs, us), 0.0, atol=1e-24)
    # A pure translation error of the placement is the translation seen from the target frame.
    offset = pin.SE3(np.eye(3), np.array([0.1, -0.2, 0.3]))
    feature = FramePlacement(floating.model, "body", M * offset)
    np.testing.assert_allclose(
        feature.residual(xs, us).r[0], [-0.1, 0.2, -0.3, 0, 0, 0], atol=1e-12
    )


def test_sphere_obstacle_is_zero_outside_and_positive_inside(floating):
    model = floating.model
    q = pin.neutral(model)  # the body at the origin
    xs, us = np.tile(np.concatenate((q, np.zeros(6))), (3, 1)), np.zeros((2, 4))

    def value(center, radius, margin=0.0):
        return SphereObstacle(model, "body", center, radius, margin=margin).values(xs, us)[0]

    assert value([2.0, 0.0, 0.0], 1.0) == 0.0
    assert value([1.0, 0.0, 0.0], 0.999) == 0.0
    assert value([1.0, 0.0, 0.0], 0.9, margin=0.2) > 0.0  # within the margin
    deep, shallow = value([0.1, 0.0, 0.0], 1.0), value([0.5, 0.0, 0.0], 1.0)
    assert deep > shallow > 0.0
    # Beyond the smoothing band the residual is the penetration less half the band.
    np.testing.assert_allclose(deep, 0.5 * (1.0 - 0.1 - 0.01) ** 2, rtol=1e-12)


def test_joint_limits_penalize_only_beyond_the_margin(arm):
    feature = JointLimits(arm.model, margin=0.5)
    q = np.zeros(6)
    q[2] = np.pi - 0.25  # the elbow limit is pi: 0.25 inside the 0.5 margin
    q[0] = -2 * np.pi + 0.1
    xs, us = np.tile(np.concatenate((q, np.zeros(6))), (2, 1)), np.zeros((1, 6))
    np.testing.assert_allclose(feature.residual(xs, us).r[0], [-0.4, 0, 0.25, 0, 0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="no joint with finite"):
        JointLimits(robot_and_dynamics("helicopter")[0].model)


def test_state_regularization_matches_space_difference(rng):
    for name in ROBOTS:
        robot, dynamics = robot_and_dynamics(name)
        space = dynamics.space
        reference = space.random(rng)
        feature = StateRegularization(space, reference)
        xs, us = random_trajectory(space, robot.nu, rng)
        r = feature.residual(xs, us).r
        for t in range(3):
            np.testing.assert_allclose(r[t], space.difference(reference, xs[t]), atol=1e-13)
        posture = Posture(space, reference[: robot.nq])
        np.testing.assert_allclose(posture.residual(xs, us).r[:3], r[:3, : robot.nv], atol=1e-13)


def test_invalid_feature_arguments_raise(arm):
    with pytest.raises(ValueError, match="no frame 'nope'"):
        FramePosition(arm.model, "nope", np.zeros(3))
    with pytest.raises(ValueError, match="rotation matrix"):
        FrameOrientation(arm.model, "tool0", 2.0 * np.eye(3))
    with pytest.raises(ValueError, match="unknown reference_frame"):
        FrameVelocity(arm.model, "tool0", reference_frame="body")
    with pytest.raises(ValueError, match="radius"):
        SphereObstacle(arm.model, ["tool0"], np.zeros(3), -1.0)
    with pytest.raises(ValueError, match="non-negative"):
        ControlEffort(6, weights=-np.ones(6))


class _OpaqueSpace:
    """A MultibodySpace seen only through the StateSpace protocol (the generic per-knot path)."""

    def __init__(self, space):
        self._space = space
        self.nx, self.ndx = space.nx, space.ndx

    def difference(self, x0, x1):
        return self._space.difference(x0, x1)

    def difference_jacobians(self, x0, x1):
        return self._space.difference_jacobians(x0, x1)


def test_state_regularization_on_a_generic_space_matches_the_fast_path(rng):
    robot, dynamics = robot_and_dynamics("kinova")
    space = dynamics.space
    reference = space.random(rng)
    fast = StateRegularization(space, reference, _weights(rng, space.ndx))
    generic = StateRegularization(_OpaqueSpace(space), reference, fast.weights)
    xs, us = random_trajectory(space, robot.nu, rng)
    np.testing.assert_allclose(generic.values(xs, us), fast.values(xs, us), rtol=1e-12)
    a, b = generic.derivatives(xs, us), fast.derivatives(xs, us)
    np.testing.assert_allclose(a.lx, b.lx, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.lxx, b.lxx, rtol=1e-12, atol=1e-14)
