"""Cart-pole built in code: a cart on a rail along x carrying a pole that swings in the x-z plane.

Joints: "cart" prismatic along x (q[0], m), then "pole" revolute about y (q[1], rad) at the
cart's origin. At q[1] = 0 the pole points straight up (+z), the unstable equilibrium; q[1] = pi
hangs down, so a swing-up starts from (x, pi). Positive q[1] tilts the tip towards +x.

The cart is a point mass; the pole is a uniform thin rod of length L and mass m_p (centre of
mass at L / 2, inertia m_p L^2 / 12 about the x and y axes through it). Note that the classic
Barto-Sutton / Gym cart-pole's `length = 0.5` is a half-length: its pole is `pole_length=1.0`
here. The frame "pole_tip" sits at the pole's free end. Gravity -9.81 m/s^2 along z.

Only the cart is actuated: actuation = [[1], [0]], u = horizontal force on the cart (N), bounded
by +-`force_limit`. No damping. Reference configuration zeros (pole upright).
"""

from __future__ import annotations

import numpy as np
import pinocchio

from robots._common import add_body, add_point_frame
from robots.base import RobotModel

FRAME = "pole_tip"
"""Default frame, at the free end of the pole."""

GRAVITY = 9.81
"""Gravitational acceleration (m/s^2), along -z."""


def load(
    *,
    cart_mass: float = 1.0,
    pole_mass: float = 0.1,
    pole_length: float = 0.5,
    force_limit: float = 10.0,
) -> RobotModel:
    """Builds the cart-pole.

    Args:
        cart_mass: Cart mass (kg), positive.
        pole_mass: Pole mass (kg), positive.
        pole_length: Full pole length (m), positive.
        force_limit: Bound on the force pushing the cart (N), positive; the default accelerates
            the default cart-pole at about 9 m/s^2.

    Returns:
        The robot: nq = nv = 2, nu = 1, frame "pole_tip".

    Raises:
        ValueError: If a parameter is not positive.
    """
    for label, value in (
        ("cart_mass", cart_mass),
        ("pole_mass", pole_mass),
        ("pole_length", pole_length),
        ("force_limit", force_limit),
    ):
        if value <= 0.0:
            raise ValueError(f"{label} must be positive; got {value}")

    model = pinocchio.Model()
    model.name = "cartpole"
    model.gravity = pinocchio.Motion(np.array([0.0, 0.0, -GRAVITY]), np.zeros(3))
    identity = pinocchio.SE3.Identity()
    point = pinocchio.Inertia(cart_mass, np.zeros(3), np.zeros((3, 3)))
    _, cart = add_body(model, 0, pinocchio.JointModelPX(), identity, "cart", "cart_link", point)
    rod = np.diag([1.0, 1.0, 0.0]) * pole_mass * pole_length**2 / 12.0
    inertia = pinocchio.Inertia(pole_mass, np.array([0.0, 0.0, pole_length / 2.0]), rod)
    _, pole = add_body(
        model, cart, pinocchio.JointModelRY(), identity, "pole", "pole_link", inertia
    )
    add_point_frame(model, FRAME, pole, (0.0, 0.0, pole_length))
    return RobotModel(
        name="cartpole",
        model=model,
        frame=FRAME,
        q0=np.zeros(2),
        actuation=np.array([[1.0], [0.0]]),
        damping=np.zeros(2),
        u_lower=np.array([-force_limit]),
        u_upper=np.array([force_limit]),
        description=(
            f"cart-pole, cart {cart_mass} kg, uniform pole {pole_mass} kg and {pole_length} m, "
            "cart force actuated"
        ),
    )
