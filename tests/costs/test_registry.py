from __future__ import annotations

import numpy as np
import pytest

from ioc.costs import LinearCost, registry
from tests.costs.checks import random_trajectory, robot_and_dynamics

PARAMS = {
    "frame_position": {"target": [0.3, 0.2, 0.4]},
    "frame_orientation": {"target": np.eye(3).tolist()},
    "frame_placement": {"target": np.eye(4).tolist()},
    "frame_velocity": {"reference_frame": "world"},
    "sphere_obstacle": {"center": [0.3, 0.0, 0.3], "radius": 0.1},
    "goal_progress": {"start": [0.0, 0.0, 0.0], "goal": [0.3, 0.2, 0.4]},
    "line_deviation": {"start": [0.0, 0.0, 0.0], "goal": [0.3, 0.2, 0.4]},
    "approach_line": {"goal": [0.3, 0.2, 0.4], "direction": [0.0, 0.0, 1.0]},
    "via_region": {"center": [0.3, 0.0, 0.3], "window": [0.2, 0.6]},
    "lift": {"start": [0.0, 0.0, 0.0], "goal": [0.3, 0.2, 0.4], "height": 0.1},
    "chord_profile": {"start": [0.0, 0.0, 0.0], "goal": [0.3, 0.2, 0.4], "axis": "side"},
}


def test_every_registry_feature_builds_and_evaluates(rng):
    robot, dynamics = robot_and_dynamics("ur5")
    features = [
        registry.build(name, robot=robot, dynamics=dynamics, **PARAMS.get(name, {}))
        for name in registry.names()
    ]
    assert len(registry.names()) == 17
    cost = LinearCost(features, np.ones(len(features)))
    xs, us = random_trajectory(dynamics.space, robot.nu, rng, horizon=3)
    assert np.isfinite(cost.value(xs, us))
    assert cost.derivatives(xs, us).lxx.shape == (4, 12, 12)


def test_registry_passes_terminal_and_name(arm):
    feature = registry.build(
        "frame_position", robot=arm, dynamics=None, target=[0, 0, 1], terminal=True, name="goal"
    )
    assert feature.name == "goal" and feature.terminal


def test_unknown_feature_lists_the_known_ones(arm):
    with pytest.raises(
        ValueError, match="unknown feature 'reach'.*control_effort.*sphere_obstacle"
    ):
        registry.build("reach", robot=arm, dynamics=None)


def test_unknown_parameter_is_a_type_error_naming_it(arm):
    with pytest.raises(TypeError, match="no parameter 'wieghts'.*weights"):
        registry.build("control_effort", robot=arm, dynamics=None, wieghts=[1.0] * 6)
    with pytest.raises(TypeError, match="needs the parameter 'target'"):
        registry.build("frame_position", robot=arm, dynamics=None)
    assert "radius" in registry.parameters("sphere_obstacle")
