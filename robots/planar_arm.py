"""Planar serial arm with n uniform links, built in code.

Every joint is revolute about z; at q = 0 the links lie end to end along +x, link i spanning
x in [(i - 1) l, i l]. Each link is a uniform thin rod of length l and mass m: centre of mass at
its midpoint, inertia m l^2 / 12 about the y and z axes through it (zero about the rod's own
axis). Gravity, when nonzero, acts along -y (in the plane of motion), so q = 0 is a horizontal
arm. The frame "tip" sits at the free end of the last link.

Two links with l = m = 1 and zero gravity (the defaults) give the two-link arm used in the
inverse optimal control literature. Fully actuated (B = identity), no damping, torque bounds
+-`torque_limit` on every joint (see `load` for the default), reference configuration zeros.
"""

from __future__ import annotations

import numpy as np
import pinocchio

from robots._common import add_body, add_point_frame
from robots.base import RobotModel

FRAME = "tip"
"""Default frame, at the free end of the last link."""

BASE_TORQUE_LIMIT = 10.0
"""Torque bound (N m) of the default `torque_limit` in zero gravity; see `load`."""


def load(
    *,
    n_links: int = 2,
    link_length: float = 1.0,
    link_mass: float = 1.0,
    gravity: float = 0.0,
    torque_limit: float | None = None,
) -> RobotModel:
    """Builds the planar arm.

    Args:
        n_links: Number of links and joints, at least 1.
        link_length: Length l of every link (m), positive.
        link_mass: Mass m of every link (kg), positive.
        gravity: Gravitational acceleration along -y (m/s^2); 0 for a horizontal table.
        torque_limit: Bound on every joint torque (N m). None means
            `BASE_TORQUE_LIMIT + m g l n^2`, i.e. 10 N m plus twice the shoulder's static
            torque holding the stretched arm horizontal against gravity (m g l n^2 / 2).

    Returns:
        The robot: nq = nv = nu = n_links, frame "tip".

    Raises:
        ValueError: If a size or physical parameter is out of range.
    """
    if n_links < 1:
        raise ValueError(f"n_links must be at least 1; got {n_links}")
    if link_length <= 0.0 or link_mass <= 0.0:
        raise ValueError(
            f"link_length and link_mass must be positive; got {link_length} and {link_mass}"
        )
    if torque_limit is None:
        torque_limit = BASE_TORQUE_LIMIT + link_mass * abs(gravity) * link_length * n_links**2
    if torque_limit <= 0.0:
        raise ValueError(f"torque_limit must be positive; got {torque_limit}")

    model = pinocchio.Model()
    model.name = "planar_arm"
    model.gravity = pinocchio.Motion(np.array([0.0, -gravity, 0.0]), np.zeros(3))
    rod = np.diag([0.0, 1.0, 1.0]) * link_mass * link_length**2 / 12.0
    inertia = pinocchio.Inertia(link_mass, np.array([link_length / 2.0, 0.0, 0.0]), rod)
    offset = pinocchio.SE3(np.eye(3), np.array([link_length, 0.0, 0.0]))
    link = 0  # the world frame
    for i in range(1, n_links + 1):
        placement = pinocchio.SE3.Identity() if i == 1 else offset
        _, link = add_body(
            model, link, pinocchio.JointModelRZ(), placement, f"joint{i}", f"link{i}", inertia
        )
    add_point_frame(model, FRAME, link, (link_length, 0.0, 0.0))
    return RobotModel(
        name="planar_arm",
        model=model,
        frame=FRAME,
        q0=np.zeros(n_links),
        actuation=np.eye(n_links),
        damping=np.zeros(n_links),
        u_lower=np.full(n_links, -torque_limit),
        u_upper=np.full(n_links, torque_limit),
        description=(
            f"planar arm, {n_links} uniform rods of {link_length} m and {link_mass} kg, "
            f"gravity {gravity} m/s^2 along -y"
        ),
    )
