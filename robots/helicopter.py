"""Aerobatic model helicopter: a free-flying rigid body with four normalized controls.

A simple, sane model in the spirit of the identified models of Abbeel, Coates and Ng's
aerobatic helicopter work (a 5 kg class, ~1.5 m rotor machine), with constants chosen by hand,
not identified: it is meant for airshow-like maneuvers (loops, rolls, flips, inverted flight)
in trajectory optimization and demonstration alignment, not for flight-worthy control design.

Body frame "body": x forward, y left, z up (the rotor shaft); at the identity orientation it is
aligned with the world, whose gravity is -9.81 m/s^2 along z. One rigid body on a
`pinocchio.JointModelFreeFlyer` "root_joint": q = (position, quaternion x, y, z, w), nq = 7,
v = (body-frame linear velocity, body-frame angular velocity), nv = 6.

Mass and inertia (centre of mass at the body origin):
    MASS = 5.0 kg;
    INERTIA = diag(0.18, 0.34, 0.30) kg m^2 (roll, pitch, yaw), a fuselage and tail boom
    slender along x, so roll inertia is the smallest.

Controls u = (roll cyclic, pitch cyclic, tail rotor, collective), each normalized to [-1, 1].
The constant actuation matrix B maps them to the body wrench (force, then torque, in the body
frame, Pinocchio's free-flyer convention):
    torque x = ROLL_GAIN * u[0]      (8 N m per unit roll cyclic),
    torque y = PITCH_GAIN * u[1]     (12 N m per unit pitch cyclic),
    torque z = YAW_GAIN * u[2]       (4 N m per unit tail-rotor pitch),
    force z  = THRUST_GAIN * u[3]    (120 N per unit collective; negative collective pulls
                                      along -z, which inverted flight needs).
Positive controls give positive torques about the body axes (right-hand rule). The main rotor's
reaction torque, the tail rotor's side force and rotor flapping dynamics are not modelled (the
tail control is the net yaw torque).

Damping: tau = B @ u - damping * v with
    damping = (1.0, 1.0, 2.5) N s/m on the body-frame linear velocity (drag, larger along the
    rotor axis from inflow), and (1.0, 1.5, 0.6) N m s/rad on the body angular velocity.
So full cyclic gives steady roll and pitch rates of 8 rad/s (460 deg/s, time constants 0.18 s
and 0.23 s) and full tail about 6.7 rad/s: a flip or a roll takes under a second. Full
collective gives 120 N, 2.4 times the weight: up to 14 m/s^2 of centripetal acceleration at
the bottom of a loop; upside down, collective -0.409 holds an inverted hover.

Hover: at rest the collective must carry the weight, HOVER_COLLECTIVE = MASS * 9.81 /
THRUST_GAIN = 0.409, well inside [-1, 1]; the other controls are zero (see `hover_control`).
Reference configuration: the neutral configuration (origin, identity quaternion).
"""

from __future__ import annotations

import numpy as np
import pinocchio

from robots._common import add_body, static_control
from robots.base import Array, RobotModel

FRAME = "body"
"""Default frame: the body frame at the centre of mass."""

GRAVITY = 9.81
"""Gravitational acceleration (m/s^2), along -z."""

MASS = 5.0
"""Total mass (kg)."""

INERTIA = (0.18, 0.34, 0.30)
"""Principal moments of inertia about the body x, y, z axes (kg m^2)."""

ROLL_GAIN = 8.0
"""Roll torque per unit roll cyclic (N m)."""

PITCH_GAIN = 12.0
"""Pitch torque per unit pitch cyclic (N m)."""

YAW_GAIN = 4.0
"""Yaw torque per unit tail-rotor control (N m)."""

THRUST_GAIN = 120.0
"""Body-z thrust per unit collective (N)."""

LINEAR_DAMPING = (1.0, 1.0, 2.5)
"""Viscous damping of the body-frame linear velocity along x, y, z (N s/m)."""

ANGULAR_DAMPING = (1.0, 1.5, 0.6)
"""Viscous damping of the body angular velocity about x, y, z (N m s/rad)."""

CONTROL_LIMIT = 1.0
"""Every control lies in [-CONTROL_LIMIT, CONTROL_LIMIT] (normalized stick units)."""

HOVER_COLLECTIVE = MASS * GRAVITY / THRUST_GAIN
"""Collective that carries the weight at rest (about 0.409)."""


def load() -> RobotModel:
    """Builds the helicopter.

    Returns:
        The robot: nq = 7, nv = 6, nu = 4, frame "body".
    """
    model = pinocchio.Model()
    model.name = "helicopter"
    model.gravity = pinocchio.Motion(np.array([0.0, 0.0, -GRAVITY]), np.zeros(3))
    inertia = pinocchio.Inertia(MASS, np.zeros(3), np.diag(INERTIA))
    add_body(
        model,
        0,
        pinocchio.JointModelFreeFlyer(),
        pinocchio.SE3.Identity(),
        "root_joint",
        FRAME,
        inertia,
    )
    actuation = np.zeros((6, 4))
    actuation[3, 0] = ROLL_GAIN
    actuation[4, 1] = PITCH_GAIN
    actuation[5, 2] = YAW_GAIN
    actuation[2, 3] = THRUST_GAIN
    return RobotModel(
        name="helicopter",
        model=model,
        frame=FRAME,
        q0=pinocchio.neutral(model),
        actuation=actuation,
        damping=np.concatenate([LINEAR_DAMPING, ANGULAR_DAMPING]),
        u_lower=np.full(4, -CONTROL_LIMIT),
        u_upper=np.full(4, CONTROL_LIMIT),
        description=(
            f"aerobatic helicopter, {MASS} kg rigid body, roll/pitch cyclic, tail and collective"
        ),
    )


def hover_control(robot: RobotModel) -> Array:
    """Controls that hold the helicopter still at its reference configuration.

    Args:
        robot: The helicopter, as returned by `load`.

    Returns:
        Controls (4,): (0, 0, 0, HOVER_COLLECTIVE).
    """
    return static_control(robot)
