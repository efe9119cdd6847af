"""Franka Emika Panda: the 7-joint arm from example-robot-data, fingers removed.

The loader's model has 9 joints; the two finger joints (panda_finger_joint1/2) are locked at
the loader's q0 with `pinocchio.buildReducedModel`, and the visual and collision models are
reduced with it, leaving the 7 revolute arm joints. Fully actuated (B = identity), torque bounds
+-effortLimit from the URDF (87 N m on joints 1-4, 12 N m on joints 5-7), no damping, gravity
-9.81 m/s^2 along z. Default frame "panda_hand_tcp" (tool centre point between the fingers);
reference configuration the loader's q0 for the arm joints (SRDF "default" posture).
"""

from __future__ import annotations

import example_robot_data
import pinocchio

from robots._common import fully_actuated
from robots.base import RobotModel

FRAME = "panda_hand_tcp"
"""Default end-effector frame."""

LOCKED_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
"""Joints removed from the loader's model (locked at its q0)."""

DEFAULT_EFFORT = 87.0
"""Torque bound (N m) for a joint whose URDF gives no effort limit (none does today)."""


def load() -> RobotModel:
    """Loads the Panda arm without its fingers.

    Returns:
        The robot: nq = nv = nu = 7, frame "panda_hand_tcp".
    """
    wrapper = example_robot_data.load("panda")
    full = wrapper.model
    locked = [full.getJointId(joint) for joint in LOCKED_JOINTS]
    model, (visual_model, collision_model) = pinocchio.buildReducedModel(
        full, [wrapper.visual_model, wrapper.collision_model], locked, wrapper.q0
    )
    kept = [  # configuration indices of the arm joints, each of nq = 1
        full.idx_qs[joint_id]
        for joint_id in range(1, full.njoints)
        if full.names[joint_id] not in LOCKED_JOINTS
    ]
    return fully_actuated(
        name="panda",
        model=model,
        frame=FRAME,
        q0=wrapper.q0[kept],
        default_effort=DEFAULT_EFFORT,
        description="Franka Emika Panda, 7 arm joints, fingers locked (example-robot-data)",
        visual_model=visual_model,
        collision_model=collision_model,
    )
