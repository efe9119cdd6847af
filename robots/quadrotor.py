"""Quadrotor: the Hector base from example-robot-data on a free-flyer joint, with four thrusters.

`example_robot_data.load("hector")` already roots the single rigid body (1.477 kg, inertia
diag(0.01152, 0.01152, 0.0218) kg m^2, centre of mass at the body origin) on a
`pinocchio.JointModelFreeFlyer` "root_joint": q = (position, quaternion x, y, z, w), nq = 7,
nv = 6. Gravity -9.81 m/s^2 along z.

Controls u (nu = 4) are the rotor thrusts (N), in the "+" layout of Crocoddyl's quadrotor
example: rotor 1 at +x, rotor 2 at +y, rotor 3 at -x, rotor 4 at -y, each `ARM_LENGTH` from the
centre of mass, all thrusting along body +z. Rotor drag gives a yaw torque of
`TORQUE_COEFFICIENT / THRUST_COEFFICIENT` N m per N of thrust, negative for rotors 1 and 3,
positive for rotors 2 and 4. The free-flyer generalized force is the body wrench in the local
frame (force, then torque), so the actuation matrix is

    B = [[ 0,  0,  0,  0],      force x
         [ 0,  0,  0,  0],      force y
         [ 1,  1,  1,  1],      force z (thrust)
         [ 0,  d,  0, -d],      torque x (roll)
         [-d,  0,  d,  0],      torque y (pitch)
         [-k,  k, -k,  k]]      torque z (yaw), k = cm / cf

with d = 0.1525 m, cf = 6.6e-5, cm = 1e-6. Thrust bounds [THRUST_MIN, THRUST_MAX] per rotor; no
damping. Reference configuration: the neutral configuration (origin, identity quaternion),
where `hover_control` (mass * g / 4 on each rotor, about 3.62 N) holds it still. Frame
"base_link".
"""

from __future__ import annotations

import example_robot_data
import numpy as np
import pinocchio

from robots._common import static_control
from robots.base import Array, RobotModel

FRAME = "base_link"
"""Default frame: the body frame."""

ARM_LENGTH = 0.1525
"""Distance from the centre of mass to each rotor (m), Crocoddyl's `d_cog`."""

THRUST_COEFFICIENT = 6.6e-5
"""Rotor thrust coefficient cf (N per squared rotor speed unit), Crocoddyl's `cf`."""

TORQUE_COEFFICIENT = 1e-6
"""Rotor drag-torque coefficient cm (N m per squared rotor speed unit), Crocoddyl's `cm`."""

THRUST_MIN = 0.0
"""Lower thrust bound per rotor (N): rotors only push."""

THRUST_MAX = 5.0
"""Upper thrust bound per rotor (N), Crocoddyl's `u_lim`; 20 N total, 1.38 times the weight."""


def load() -> RobotModel:
    """Loads the quadrotor.

    Returns:
        The robot: nq = 7, nv = 6, nu = 4, frame "base_link".
    """
    wrapper = example_robot_data.load("hector")
    d, k = ARM_LENGTH, TORQUE_COEFFICIENT / THRUST_COEFFICIENT
    actuation = np.array(
        [
            [0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0],
            [1.0, 1.0, 1.0, 1.0],
            [0.0, d, 0.0, -d],
            [-d, 0.0, d, 0.0],
            [-k, k, -k, k],
        ]
    )
    return RobotModel(
        name="quadrotor",
        model=wrapper.model,
        frame=FRAME,
        q0=pinocchio.neutral(wrapper.model),
        actuation=actuation,
        damping=np.zeros(6),
        u_lower=np.full(4, THRUST_MIN),
        u_upper=np.full(4, THRUST_MAX),
        description="Hector quadrotor on a free flyer, four rotor thrusts (example-robot-data)",
        visual_model=wrapper.visual_model,
        collision_model=wrapper.collision_model,
    )


def hover_control(robot: RobotModel) -> Array:
    """Rotor thrusts that hold the quadrotor still at its reference configuration.

    Args:
        robot: The quadrotor, as returned by `load`.

    Returns:
        Thrusts (4,): mass * g / 4 on each rotor.
    """
    return static_control(robot)
