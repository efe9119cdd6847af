"""Double pendulum from example-robot-data, with a frame at the tip of its second link.

Two revolute joints about x (links along z at q = 0, so q = 0 is the upright, unstable
equilibrium and gravity -9.81 m/s^2 along z pulls the links down). The URDF declares no effort
limit (effort = 0), so the torque bounds are +-`DEFAULT_EFFORT`. Fully actuated (B = identity);
the URDF's joint damping (0.05) is not applied: `damping` is zero like the other arms.

The URDF's link2 frame sits at the elbow joint; this module adds a frame "tip" on link2 at the
far end of its mesh, `TIP_OFFSET` from the elbow, as the default frame. Reference
configuration zeros (the loader's q0).
"""

from __future__ import annotations

import example_robot_data

from robots._common import add_point_frame, fully_actuated
from robots.base import RobotModel

FRAME = "tip"
"""Default frame, attached to link2 at its free end."""

TIP_OFFSET = (0.0, 0.0, 0.22)
"""Position (m) of "tip" in the link2 frame: the far end of the link2 mesh."""

DEFAULT_EFFORT = 5.0
"""Torque bound (N m) on both joints; about 7 times the largest static gravity torque on
joint1 (0.75 N m, both links horizontal)."""


def load() -> RobotModel:
    """Loads the double pendulum.

    Returns:
        The robot: nq = nv = nu = 2, frame "tip".
    """
    wrapper = example_robot_data.load("double_pendulum")
    model = wrapper.model
    add_point_frame(model, FRAME, model.getFrameId("link2"), TIP_OFFSET)
    return fully_actuated(
        name="double_pendulum",
        model=model,
        frame=FRAME,
        q0=wrapper.q0,
        default_effort=DEFAULT_EFFORT,
        description="double pendulum, 2 revolute joints about x (example-robot-data)",
        visual_model=wrapper.visual_model,
        collision_model=wrapper.collision_model,
    )
