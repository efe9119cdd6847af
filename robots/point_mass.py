"""Point mass on prismatic joints: a 2-D or 3-D double integrator, built in code.

Joints "x", "y" (and "z" for dim = 3) are prismatic along the world axes, chained, with the
mass on the last one (the intermediate bodies are massless). Gravity is zero (`model.gravity`
is set to zero), so the dynamics are a pure double integrator: a = u / mass. Fully actuated
(B = identity): u is the force (N) along each axis, bounded by +-`force_limit`. No damping.
Frame "mass" at the point mass; reference configuration zeros.
"""

from __future__ import annotations

import numpy as np
import pinocchio

from robots._common import add_body
from robots.base import RobotModel

FRAME = "mass"
"""Default frame, at the point mass."""

_AXES = (
    ("x", pinocchio.JointModelPX),
    ("y", pinocchio.JointModelPY),
    ("z", pinocchio.JointModelPZ),
)


def load(*, dim: int = 2, mass: float = 1.0, force_limit: float = 10.0) -> RobotModel:
    """Builds the point mass.

    Args:
        dim: Number of axes, 2 (x, y) or 3 (x, y, z).
        mass: Mass (kg), positive.
        force_limit: Bound on the force along each axis (N), positive.

    Returns:
        The robot: nq = nv = nu = dim, frame "mass".

    Raises:
        ValueError: If `dim` is not 2 or 3, or `mass` or `force_limit` is not positive.
    """
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3; got {dim}")
    if mass <= 0.0 or force_limit <= 0.0:
        raise ValueError(f"mass and force_limit must be positive; got {mass} and {force_limit}")

    model = pinocchio.Model()
    model.name = "point_mass"
    model.gravity = pinocchio.Motion.Zero()
    massless = pinocchio.Inertia.Zero()
    point = pinocchio.Inertia(mass, np.zeros(3), np.zeros((3, 3)))
    body = 0  # the world frame
    for i, (axis, joint_model) in enumerate(_AXES[:dim]):
        last = i == dim - 1
        _, body = add_body(
            model,
            body,
            joint_model(),
            pinocchio.SE3.Identity(),
            axis,
            FRAME if last else f"carriage_{axis}",
            point if last else massless,
        )
    return RobotModel(
        name="point_mass",
        model=model,
        frame=FRAME,
        q0=np.zeros(dim),
        actuation=np.eye(dim),
        damping=np.zeros(dim),
        u_lower=np.full(dim, -force_limit),
        u_upper=np.full(dim, force_limit),
        description=f"{dim}-D point mass of {mass} kg, force actuated, no gravity",
    )
