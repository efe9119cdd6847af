"""Helpers shared by the robot modules: bounds from URDF limits, model building, static controls."""

from __future__ import annotations

import numpy as np
import pinocchio

from robots.base import Array, RobotModel

# Pinocchio stores "no limit" as the largest double; anything this large is not a real limit.
_NO_LIMIT = 1e300


def effort_bounds(model: pinocchio.Model, default: float) -> tuple[Array, Array]:
    """Symmetric torque bounds +-effortLimit, with `default` where the URDF gives no limit.

    Args:
        model: Model whose `effortLimit` (nv,) holds the URDF efforts.
        default: Bound used for entries that are zero, negative, infinite or NaN (N m or N).

    Returns:
        Lower and upper bounds, each of shape (nv,).
    """
    effort = np.array(model.effortLimit, dtype=np.float64)
    missing = ~np.isfinite(effort) | (effort <= 0.0) | (effort >= _NO_LIMIT)
    effort[missing] = default
    return -effort, effort


def static_control(robot: RobotModel, q: Array | None = None) -> Array:
    """Control that holds the robot still against gravity at a configuration.

    Solves `actuation @ u = rnea(q, 0, 0)` (the generalized gravity force) in the least-squares
    sense; at zero velocity the damping term vanishes, so the acceleration is then zero.

    Args:
        robot: The robot.
        q: Configuration (nq,); `robot.q0` when None.

    Returns:
        The control, shape (nu,).

    Raises:
        ValueError: If the actuation cannot cancel gravity at `q` (residual above 1e-9 relative).
    """
    q = robot.q0 if q is None else np.asarray(q, dtype=np.float64)
    data = robot.model.createData()
    zero = np.zeros(robot.nv)
    tau = pinocchio.rnea(robot.model, data, q, zero, zero)
    u, *_ = np.linalg.lstsq(robot.actuation, tau, rcond=None)
    residual = np.linalg.norm(robot.actuation @ u - tau)
    if residual > 1e-9 * max(1.0, np.linalg.norm(tau)):
        raise ValueError(
            f"robot {robot.name!r} cannot hold still at q; the actuation leaves a generalized "
            f"force residual of {residual:.3e}"
        )
    return u


def fully_actuated(
    name: str,
    model: pinocchio.Model,
    frame: str,
    q0: Array,
    default_effort: float,
    description: str,
    visual_model: pinocchio.GeometryModel | None = None,
    collision_model: pinocchio.GeometryModel | None = None,
) -> RobotModel:
    """Builds a fully actuated, undamped `RobotModel` (B = identity, u bounds +-effortLimit).

    Args:
        name: Registry name.
        model: Multibody model.
        frame: Default frame.
        q0: Reference configuration (nq,).
        default_effort: Torque bound where the model gives none (see `effort_bounds`).
        description: One-line description.
        visual_model: Visual geometry, if any.
        collision_model: Collision geometry, if any.

    Returns:
        The robot.
    """
    u_lower, u_upper = effort_bounds(model, default_effort)
    return RobotModel(
        name=name,
        model=model,
        frame=frame,
        q0=q0,
        actuation=np.eye(model.nv),
        damping=np.zeros(model.nv),
        u_lower=u_lower,
        u_upper=u_upper,
        description=description,
        visual_model=visual_model,
        collision_model=collision_model,
    )


def add_body(
    model: pinocchio.Model,
    parent_frame: int,
    joint_model: pinocchio.JointModel,
    placement: pinocchio.SE3,
    joint_name: str,
    body_name: str,
    inertia: pinocchio.Inertia,
) -> tuple[int, int]:
    """Adds a joint, its frame, a body rigidly attached to it and the body's frame.

    Args:
        model: Model to extend in place.
        parent_frame: Frame the joint hangs from (0 for the world, else a body frame).
        joint_model: The joint.
        placement: Joint placement in the parent joint's frame.
        joint_name: Name of the joint and its frame.
        body_name: Name of the body frame, coincident with the joint frame.
        inertia: Body inertia in the joint frame.

    Returns:
        The joint index and the body frame index.
    """
    parent_joint = model.frames[parent_frame].parentJoint
    joint = model.addJoint(parent_joint, joint_model, placement, joint_name)
    joint_frame = model.addJointFrame(joint, parent_frame)
    model.appendBodyToJoint(joint, inertia, pinocchio.SE3.Identity())
    body_frame = model.addBodyFrame(body_name, joint, pinocchio.SE3.Identity(), joint_frame)
    return joint, body_frame


def add_point_frame(
    model: pinocchio.Model, name: str, parent_frame: int, translation: tuple[float, float, float]
) -> int:
    """Adds an operational frame at a point of a body, with the body's orientation.

    Args:
        model: Model to extend in place.
        name: Frame name.
        parent_frame: Frame of the body (its joint is the new frame's joint).
        translation: Position of the new frame in `parent_frame` (m).

    Returns:
        The new frame index.
    """
    parent = model.frames[parent_frame]
    offset = pinocchio.SE3(np.eye(3), np.array(translation, dtype=np.float64))
    frame = pinocchio.Frame(
        name,
        parent.parentJoint,
        parent_frame,
        parent.placement * offset,
        pinocchio.FrameType.OP_FRAME,
    )
    return model.addFrame(frame)
