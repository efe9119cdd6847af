"""Left arm of the PAL Robotics Talos humanoid, from example-robot-data.

Seven joints: arm_left_2_joint to arm_left_7_joint and the gripper joint gripper_left_joint, all
kept and fully actuated (B = identity). Torque bounds +-effortLimit from the URDF (22.32 N m at
the shoulder down to 1 N m at the gripper), no damping, gravity -9.81 m/s^2 along z. Default
frame "gripper_left_joint" (the gripper joint's frame, the customary end effector of this model
in Crocoddyl's examples); reference configuration the loader's q0 (SRDF half-sitting posture).
"""

from __future__ import annotations

import example_robot_data

from robots._common import fully_actuated
from robots.base import RobotModel

FRAME = "gripper_left_joint"
"""Default end-effector frame."""

DEFAULT_EFFORT = 20.0
"""Torque bound (N m) for a joint whose URDF gives no effort limit (none does today)."""


def load() -> RobotModel:
    """Loads the Talos left arm.

    Returns:
        The robot: nq = nv = nu = 7, frame "gripper_left_joint".
    """
    wrapper = example_robot_data.load("talos_arm")
    return fully_actuated(
        name="talos_arm",
        model=wrapper.model,
        frame=FRAME,
        q0=wrapper.q0,
        default_effort=DEFAULT_EFFORT,
        description="Talos left arm, 6 arm joints and the gripper joint (example-robot-data)",
        visual_model=wrapper.visual_model,
        collision_model=wrapper.collision_model,
    )
