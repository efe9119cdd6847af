"""Motion features (progress, line deviation, approach, via region, lift): derivatives, values."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from ioc import FDDP, JointAcceleration, LinearCost, MultibodyDynamics, Problem
from ioc.costs import (
    ApproachLine,
    ChordProfile,
    FramePosition,
    GoalProgress,
    Lift,
    LineDeviation,
    ViaRegion,
    registry,
)
from ioc.costs.motion import minimum_jerk_profile
from ioc.errors import ValidationError
from tests.costs.checks import (
    check_gradient,
    check_hessian,
    check_residual,
    random_trajectory,
    robot_and_dynamics,
)

KINDS = [
    "goal_progress",
    "goal_progress_timing",
    "line_deviation",
    "approach_line",
    "via_region",
    "lift",
    "chord_profile",
]


def make(kind, robot, rng):
    """A motion feature with random task parameters and windows that leave some knots out."""
    model, frame = robot.model, robot.frame
    s, g = rng.standard_normal(3), rng.standard_normal(3)
    if kind == "goal_progress":
        return GoalProgress(model, frame, s, g, onset=0.1, offset=0.8, window=(0.1, 0.9))
    if kind == "goal_progress_timing":
        timing = np.sort(rng.uniform(size=7))
        return GoalProgress(model, frame, s, g, timing=timing, window=(0.1, 0.9))
    if kind == "line_deviation":
        return LineDeviation(model, frame, s, g, window=(0.0, 0.6))
    if kind == "approach_line":
        return ApproachLine(model, frame, g, rng.standard_normal(3), window=(0.5, 1.0))
    if kind == "via_region":
        return ViaRegion(model, frame, s, window=(0.3, 0.7))
    if kind == "lift":
        return Lift(model, frame, s, g, height=0.3, up=rng.standard_normal(3), window=(0.2, 1.0))
    axis = ("along", "normal", "side")[rng.integers(3)]
    return ChordProfile(
        model, frame, s, g, axis=axis, height=0.4, center=0.4, width=0.3, window=(0.2, 1.0)
    )


@pytest.mark.parametrize("name", ["ur5", "kinova", "helicopter"])
@pytest.mark.parametrize("kind", KINDS)
def test_motion_feature_derivatives_match_finite_differences(name, kind, rng):
    robot, dynamics = robot_and_dynamics(name)
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=6)
    feature = make(kind, robot, rng)
    label = f"{name} {kind}"
    d = check_gradient(feature, dynamics.space, xs, us, label)
    check_residual(feature, dynamics.space, xs, us, label)
    if name == "ur5":  # a fixed base: the residual is linear in p, not in q
        assert np.all(d.lu == 0) and np.all(d.lx[-1] == 0)
    active = feature.values(xs, us) > 0
    phases = np.arange(7) / 6
    begin, end = feature.window
    np.testing.assert_array_equal(active[:6], (phases[:6] >= begin) & (phases[:6] <= end))


@pytest.fixture(scope="module")
def mass():
    """A 3-D point mass: the frame position is the configuration."""
    robot = robots.load("point_mass", dim=3)
    return robot, MultibodyDynamics.from_robot(robot, 0.1)


def _states(positions):
    return np.hstack((positions, np.zeros_like(positions)))


@pytest.mark.parametrize("kind", KINDS)
def test_motion_feature_hessians_are_exact_on_a_point_mass(mass, kind, rng):
    robot, dynamics = mass  # p = q: the residuals are linear in the state
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=6)
    check_hessian(make(kind, robot, rng), dynamics.space, xs, us, f"point mass {kind}")


def test_features_vanish_on_their_reference_motion(mass):
    robot, _ = mass
    model, frame, T = robot.model, robot.frame, 20
    s, g = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.4, 0.2])
    phases = np.arange(T + 1) / T
    line = s + minimum_jerk_profile(phases)[:, None] * (g - s)
    xs, us = _states(line), np.zeros((T, 3))
    for feature in (GoalProgress(model, frame, s, g), LineDeviation(model, frame, s, g),
                    Lift(model, frame, s, g, height=0.0)):  # fmt: skip
        np.testing.assert_allclose(feature.values(xs, us), 0.0, atol=1e-28)
    lifted = line + (4 * 0.2 * phases * (1 - phases))[:, None] * np.array([0.0, 0.0, 1.0])
    lift = Lift(model, frame, s, g, height=0.2)
    np.testing.assert_allclose(lift.values(_states(lifted), us), 0.0, atol=1e-28)
    # Off the line the deviation is the distance to it; the progress ignores lateral offsets.
    normal = np.cross(g - s, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    moved = _states(line + 0.1 * normal)
    np.testing.assert_allclose(LineDeviation(model, frame, s, g).values(moved, us)[:T], 0.005)
    np.testing.assert_allclose(GoalProgress(model, frame, s, g).values(moved, us), 0, atol=1e-28)
    approach = ApproachLine(model, frame, g, [0.0, 0.0, -2.0], window=(0.5, 1.0))
    above = _states(g + np.outer(np.linspace(0.3, 0.0, T + 1), [0.0, 0.0, 1.0]))
    np.testing.assert_allclose(approach.values(above, us), 0.0, atol=1e-28)


def test_via_region_counts_only_inside_its_window(mass):
    robot, _ = mass
    c = np.array([0.2, 0.0, 0.1])
    via = ViaRegion(robot.model, robot.frame, c, window=(0.25, 0.5))
    xs, us = _states(np.zeros((9, 3))), np.zeros((8, 3))
    expected = np.zeros(9)
    expected[2:5] = 0.5 * c @ c  # phases 2/8, 3/8 and 4/8
    np.testing.assert_allclose(via.values(xs, us), expected)


def test_two_lifts_sum_to_one_of_the_weighted_height(mass, rng):
    robot, _ = mass
    model, frame = robot.model, robot.frame
    s, g = rng.standard_normal(3), rng.standard_normal(3)
    low, high = Lift(model, frame, s, g, height=0.0), Lift(model, frame, s, g, height=0.4)
    mixed = Lift(model, frame, s, g, height=0.4 * 3.0 / 4.0)
    differences = []
    for _ in range(3):
        xs, us = _states(rng.standard_normal((11, 3))), np.zeros((10, 3))
        total = (1.0 * low.values(xs, us) + 3.0 * high.values(xs, us)).sum()
        differences.append(total - 4.0 * mixed.values(xs, us).sum())
    np.testing.assert_allclose(differences, differences[0], rtol=1e-10)  # a constant


def test_a_progress_cost_sets_the_timing_of_the_plan(mass):
    robot, dynamics = mass
    model, frame, T = robot.model, robot.frame, 30
    s, g = np.zeros(3), np.array([0.3, 0.1, 0.0])

    def progress_of_plan(onset):
        features = [
            FramePosition(model, frame, g, terminal=True, name="goal"),
            JointAcceleration(dynamics, name="acceleration"),
            GoalProgress(model, frame, s, g, onset=onset, offset=1.0),
        ]
        cost = LinearCost(features, [1e3, 1e-3, 10.0])
        plan = FDDP(max_iter=50).solve(Problem(dynamics, cost, np.zeros(6), T))
        assert plan.success
        return (plan.xs[:, :3] - s) @ (g - s) / ((g - s) @ (g - s))

    early, late = progress_of_plan(0.0), progress_of_plan(0.5)
    phases = np.arange(T + 1) / T
    np.testing.assert_allclose(early, minimum_jerk_profile(phases), atol=0.03)
    np.testing.assert_allclose(late, minimum_jerk_profile(phases, 0.5), atol=0.03)
    assert late[T // 2] < 0.03 < early[T // 2] - 0.4


def test_a_given_timing_is_the_progress_reference(mass, rng):
    robot, _ = mass
    model, frame, T = robot.model, robot.frame, 12
    s, g = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.4, 0.2])
    phases = np.arange(T + 1) / T
    xs, us = _states(rng.standard_normal((T + 1, 3))), np.zeros((T, 3))
    progress = (xs[:T, :3] - s) @ (g - s) / ((g - s) @ (g - s))
    timing = np.array([0.0, 0.05, 0.3, 0.9, 1.0])  # samples at phases 0, 1/4, .., 1
    values = GoalProgress(model, frame, s, g, timing=timing).values(xs, us)
    reference = np.interp(phases[:T], np.linspace(0, 1, 5), timing)
    np.testing.assert_allclose(values[:T], 0.5 * (progress - reference) ** 2, rtol=1e-12)
    fine = minimum_jerk_profile(np.linspace(0.0, 1.0, 1201))  # sampled finely: the default
    sampled = GoalProgress(model, frame, s, g, timing=fine).values(xs, us)
    np.testing.assert_allclose(sampled, GoalProgress(model, frame, s, g).values(xs, us),
                               rtol=1e-4, atol=1e-9)  # fmt: skip


def test_motion_features_validate_their_parameters(mass):
    robot, _ = mass
    model, frame = robot.model, robot.frame
    with pytest.raises(ValidationError, match="start and goal coincide"):
        GoalProgress(model, frame, np.ones(3), np.ones(3))
    with pytest.raises(ValidationError, match="onset < offset"):
        GoalProgress(model, frame, np.zeros(3), np.ones(3), onset=0.5, offset=0.5)
    for timing in ([0.5], [[0.0, 1.0]], [0.0, np.nan], "fast"):
        with pytest.raises(ValidationError, match="timing must be a finite vector of >= 2"):
            GoalProgress(model, frame, np.zeros(3), np.ones(3), timing=timing)
    with pytest.raises(ValidationError, match="a timing or an onset and offset, not both"):
        GoalProgress(model, frame, np.zeros(3), np.ones(3), timing=[0.0, 1.0], onset=0.2)
    with pytest.raises(ValidationError, match="window must satisfy"):
        ViaRegion(model, frame, np.zeros(3), window=(0.6, 0.4))
    with pytest.raises(ValidationError, match="direction has norm"):
        ApproachLine(model, frame, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="frame"):
        ViaRegion(model, "no_such_frame", np.zeros(3), window=(0.0, 1.0))


def test_registry_builds_the_motion_features_on_the_robot_frame(mass):
    robot, dynamics = mass
    feature = registry.build(
        "approach_line", robot=robot, dynamics=dynamics, goal=[0, 0, 1], direction=[0, 0, 1],
        window=[0.8, 1.0],
    )  # fmt: skip
    assert isinstance(feature, ApproachLine) and feature.window == (0.8, 1.0)
    assert registry.parameters("via_region") == ("frame", "center", "window", "name")
    with pytest.raises(TypeError, match="needs the parameter 'height'"):
        registry.build("lift", robot=robot, start=[0, 0, 0], goal=[1, 0, 0])


def test_chord_profiles_measure_the_motion_in_the_start_goal_frame(mass):
    robot, _ = mass
    model, frame, T = robot.model, robot.frame, 20
    s, g = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.4, 0.3])  # a level chord: n = up
    L, e = np.linalg.norm(g - s), (g - s) / np.linalg.norm(g - s)
    side = np.cross(e, [0.0, 0.0, 1.0])
    phases = np.arange(T + 1) / T
    bump = np.where(np.abs(phases - 0.4) < 0.3, np.cos(0.5 * np.pi * (phases - 0.4) / 0.3) ** 2, 0)
    # Progress advanced by 0.2 L at phase 0.4, a rise of 0.1 L and a sideways swing of -0.3 L.
    path = (
        s
        + (minimum_jerk_profile(phases) + 0.2 * bump)[:, None] * (g - s)
        + L * bump[:, None] * (0.1 * np.array([0.0, 0.0, 1.0]) - 0.3 * side)
    )
    xs, us = _states(path), np.zeros((T, 3))
    for axis, height in (("along", 0.2), ("normal", 0.1), ("side", -0.3)):
        kw = {"axis": axis, "center": 0.4, "width": 0.3}
        exact = ChordProfile(model, frame, s, g, height=height, **kw)
        np.testing.assert_allclose(exact.values(xs, us), 0.0, atol=1e-26)
        off = ChordProfile(model, frame, s, g, height=height + 0.5, **kw)
        np.testing.assert_allclose(off.values(xs, us)[:T], 0.5 * (0.5 * bump[:T]) ** 2, atol=1e-15)
    # Scaling the whole motion about the start leaves every profile unchanged.
    scaled = _states(s + 3.0 * (path - s))
    big = ChordProfile(model, frame, s, s + 3.0 * (g - s), axis="side", height=-0.3, center=0.4,
                       width=0.3)  # fmt: skip
    np.testing.assert_allclose(big.values(scaled, us), 0.0, atol=1e-24)


def test_two_chord_profiles_sum_to_one_of_the_weighted_height(mass, rng):
    robot, _ = mass
    model, frame = robot.model, robot.frame
    s, g = rng.standard_normal(3), rng.standard_normal(3)
    pair = [ChordProfile(model, frame, s, g, axis="normal", height=h) for h in (-0.4, 0.4)]
    mixed = ChordProfile(model, frame, s, g, axis="normal", height=0.4 * (3.0 - 1.0) / 4.0)
    differences = []
    for _ in range(3):
        xs, us = _states(rng.standard_normal((11, 3))), np.zeros((10, 3))
        total = (1.0 * pair[0].values(xs, us) + 3.0 * pair[1].values(xs, us)).sum()
        differences.append(total - 4.0 * mixed.values(xs, us).sum())
    np.testing.assert_allclose(differences, differences[0], rtol=1e-10)  # a constant


def test_chord_profiles_validate_their_parameters(mass):
    robot, _ = mass
    model, frame, s = robot.model, robot.frame, np.zeros(3)
    with pytest.raises(ValidationError, match="axis must be one of along, normal, side"):
        ChordProfile(model, frame, s, np.ones(3), axis="up")
    with pytest.raises(ValidationError, match="width must be positive"):
        ChordProfile(model, frame, s, np.ones(3), width=0.0)
    with pytest.raises(ValidationError, match="part of up normal to goal - start"):
        ChordProfile(model, frame, s, np.array([0.0, 0.0, 2.0]), axis="side")
    with pytest.raises(ValidationError, match="goal - start has norm"):
        ChordProfile(model, frame, s, s)
