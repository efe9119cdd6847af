"""Kinova Jaco 2 (j2s6s200): a 6-joint arm with continuous joints, from example-robot-data.

Joints 1, 4 and 6 are continuous (unbounded revolute): Pinocchio represents each by
(cos, sin), so nq = 9 while nv = 6; use `pinocchio.integrate`/`difference`, never `q + v`.
The fingers are fixed in this model. Fully actuated (B = identity), torque bounds +-effortLimit
from the URDF (40, 80, 40, 20, 20, 20 N m), no damping, gravity -9.81 m/s^2 along z. Default frame
"j2s6s200_end_effector" (the URDF's end-effector link between the fingers); reference
configuration the loader's q0 (SRDF "arm_up" posture).
"""

from __future__ import annotations

import example_robot_data

from robots._common import fully_actuated
from robots.base import RobotModel

FRAME = "j2s6s200_end_effector"
"""Default end-effector frame."""

DEFAULT_EFFORT = 40.0
"""Torque bound (N m) for a joint whose URDF gives no effort limit (none does today)."""


def load() -> RobotModel:
    """Loads the Kinova Jaco 2 arm.

    Returns:
        The robot: nq = 9, nv = nu = 6, frame "j2s6s200_end_effector".
    """
    wrapper = example_robot_data.load("kinova")
    return fully_actuated(
        name="kinova",
        model=wrapper.model,
        frame=FRAME,
        q0=wrapper.q0,
        default_effort=DEFAULT_EFFORT,
        description="Kinova Jaco 2 j2s6s200, 6 joints, 3 continuous (example-robot-data)",
        visual_model=wrapper.visual_model,
        collision_model=wrapper.collision_model,
    )
