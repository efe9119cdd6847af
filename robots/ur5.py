"""Universal Robots UR5: a 6-joint industrial arm from example-robot-data.

Fully actuated (B = identity), torque bounds +-effortLimit from the URDF (150 N m on the three
proximal joints, 28 N m on the wrist), no damping, gravity -9.81 m/s^2 along z. Default frame
"tool0" (the tool flange); reference configuration all zeros (the loader's q0, arm stretched
horizontally).
"""

from __future__ import annotations

import example_robot_data

from robots._common import fully_actuated
from robots.base import RobotModel

FRAME = "tool0"
"""Default end-effector frame."""

DEFAULT_EFFORT = 150.0
"""Torque bound (N m) for a joint whose URDF gives no effort limit (none does today)."""


def load() -> RobotModel:
    """Loads the UR5 arm.

    Returns:
        The robot: nq = nv = nu = 6, frame "tool0".
    """
    wrapper = example_robot_data.load("ur5")
    return fully_actuated(
        name="ur5",
        model=wrapper.model,
        frame=FRAME,
        q0=wrapper.q0,
        default_effort=DEFAULT_EFFORT,
        description="Universal Robots UR5, 6-joint arm (example-robot-data)",
        visual_model=wrapper.visual_model,
        collision_model=wrapper.collision_model,
    )
