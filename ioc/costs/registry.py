"""Features by name, so that configuration files (TOML) can refer to them.

    feature = build("frame_position", robot=robot, dynamics=dynamics, target=[0.4, 0.1, 0.3])
    names()   # every registry name, sorted

Each builder takes the robot (a ``robots.RobotModel``: ``model``, ``frame``, ``q0``, ``nu``) and the
dynamics (a ``MultibodyDynamics``, or None where a feature does not need it) and the feature's own
keyword parameters, with defaults taken from the robot: the default frame, ``q0`` as the posture
reference, the dynamics' state space. Parameters are plain values (lists for vectors, strings for
reference frames) as a TOML file gives them.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from ioc.costs.base import Feature
from ioc.costs.basic import ControlEffort, JointAcceleration, JointVelocity
from ioc.costs.frames import (
    FrameOrientation,
    FramePlacement,
    FramePosition,
    FrameVelocity,
    SphereObstacle,
)
from ioc.costs.motion import (
    ApproachLine,
    ChordProfile,
    GoalProgress,
    Lift,
    LineDeviation,
    ViaRegion,
)
from ioc.costs.state import JointLimits, Posture, StateRegularization
from ioc.spaces.multibody import MultibodySpace

Vector = npt.ArrayLike | None


def _space(robot: Any, dynamics: Any) -> Any:
    return dynamics.space if dynamics is not None else MultibodySpace(robot.model)


def _control_effort(
    robot: Any, dynamics: Any, *, reference: Vector = None, weights: Vector = None, name=None
) -> Feature:
    nu = dynamics.nu if dynamics is not None else robot.nu
    ndx = _space(robot, dynamics).ndx
    return ControlEffort(nu, reference, weights, ndx=ndx, name=name)


def _state_regularization(
    robot: Any,
    dynamics: Any,
    *,
    reference: Vector = None,
    weights: Vector = None,
    terminal: bool = False,
    name=None,
) -> Feature:
    if reference is None:
        reference = np.concatenate((robot.q0, np.zeros(robot.nv)))
    space = _space(robot, dynamics)
    return StateRegularization(space, reference, weights, terminal=terminal, name=name)


def _joint_velocity(
    robot: Any, dynamics: Any, *, weights: Vector = None, terminal: bool = False, name=None
) -> Feature:
    return JointVelocity(_space(robot, dynamics), weights=weights, terminal=terminal, name=name)


def _joint_acceleration(robot: Any, dynamics: Any, *, weights: Vector = None, name=None) -> Feature:
    if dynamics is None:
        raise ValueError("joint_acceleration needs the dynamics; got dynamics=None")
    return JointAcceleration(dynamics, weights=weights, name=name)


def _posture(
    robot: Any,
    dynamics: Any,
    *,
    reference: Vector = None,
    weights: Vector = None,
    terminal: bool = False,
    name=None,
) -> Feature:
    reference = robot.q0 if reference is None else reference
    return Posture(_space(robot, dynamics), reference, weights, terminal=terminal, name=name)


def _frame_target(cls: type) -> Callable[..., Feature]:
    """The builder of a frame feature ``cls(model, frame, target, weights, terminal, name)``."""

    def build(
        robot: Any,
        dynamics: Any,
        *,
        target: Any,
        frame: str | None = None,
        weights: Vector = None,
        terminal: bool = False,
        name=None,
    ) -> Feature:
        frame = robot.frame if frame is None else frame
        return cls(robot.model, frame, target, weights, terminal=terminal, name=name)

    return build


def _frame_velocity(
    robot: Any,
    dynamics: Any,
    *,
    frame: str | None = None,
    reference: Vector = None,
    reference_frame: str = "local",
    weights: Vector = None,
    terminal: bool = False,
    name=None,
) -> Feature:
    frame = robot.frame if frame is None else frame
    return FrameVelocity(
        robot.model, frame, reference, reference_frame, weights, terminal=terminal, name=name
    )


def _joint_limits(
    robot: Any,
    dynamics: Any,
    *,
    margin: float = 0.0,
    weights: Vector = None,
    terminal: bool = False,
    name=None,
) -> Feature:
    return JointLimits(robot.model, margin, weights, terminal=terminal, name=name)


def _sphere_obstacle(
    robot: Any,
    dynamics: Any,
    *,
    center: npt.ArrayLike,
    radius: float,
    frames: Any = None,
    margin: float = 0.0,
    smoothing: float = 0.02,
    weights: Vector = None,
    terminal: bool = False,
    name=None,
) -> Feature:
    frames = (robot.frame,) if frames is None else frames
    return SphereObstacle(
        robot.model,
        frames,
        center,
        radius,
        margin=margin,
        smoothing=smoothing,
        weights=weights,
        terminal=terminal,
        name=name,
    )


def _motion(cls: type) -> Callable[..., Feature]:
    """The builder of a motion feature of :mod:`ioc.costs.motion` on the robot's frame."""

    def build(robot: Any, dynamics: Any, *, frame: str | None = None, **params: Any) -> Feature:
        frame = robot.frame if frame is None else frame
        if "window" in params:
            params["window"] = tuple(params["window"])
        return cls(robot.model, frame, **params)

    build.__signature__ = _motion_signature(cls)
    return build


def _motion_signature(cls: type) -> inspect.Signature:
    """``(robot, dynamics, *, frame=None, <the class's own parameters>)``."""
    own = list(inspect.signature(cls).parameters.values())[2:]  # after model and frame
    keyword = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own]
    positional = inspect.Parameter.POSITIONAL_OR_KEYWORD
    head = [inspect.Parameter("robot", positional), inspect.Parameter("dynamics", positional)]
    frame = inspect.Parameter("frame", inspect.Parameter.KEYWORD_ONLY, default=None)
    return inspect.Signature([*head, frame, *keyword])


_BUILDERS: MappingProxyType[str, Callable[..., Feature]] = MappingProxyType(
    {
        "control_effort": _control_effort,
        "state_regularization": _state_regularization,
        "joint_velocity": _joint_velocity,
        "joint_acceleration": _joint_acceleration,
        "posture": _posture,
        "frame_position": _frame_target(FramePosition),
        "frame_orientation": _frame_target(FrameOrientation),
        "frame_placement": _frame_target(FramePlacement),
        "frame_velocity": _frame_velocity,
        "joint_limits": _joint_limits,
        "sphere_obstacle": _sphere_obstacle,
        "goal_progress": _motion(GoalProgress),
        "line_deviation": _motion(LineDeviation),
        "approach_line": _motion(ApproachLine),
        "via_region": _motion(ViaRegion),
        "lift": _motion(Lift),
        "chord_profile": _motion(ChordProfile),
    }
)


def names() -> tuple[str, ...]:
    """Names of every feature in the registry, sorted."""
    return tuple(sorted(_BUILDERS))


def parameters(name: str, /) -> tuple[str, ...]:
    """The keyword parameters of a registry feature (after ``robot`` and ``dynamics``).

    Raises:
        ValueError: If ``name`` is not in the registry.
    """
    return tuple(_parameters(_builder(name)))


def build(name: str, /, *, robot: Any, dynamics: Any = None, **params: Any) -> Feature:
    """Builds a feature from the registry.

    Args:
        name: Registry name, one of :func:`names`.
        robot: A ``robots.RobotModel``.
        dynamics: The problem's dynamics (``MultibodyDynamics``); needed by
            ``joint_acceleration``, else used for its state space and ``nu`` when given.
        **params: The feature's parameters (see :func:`parameters`); ``name`` renames it.

    Returns:
        The feature.

    Raises:
        ValueError: If ``name`` is unknown; the message lists the known names.
        TypeError: If a parameter is unknown (the message names it and the allowed ones) or a
            required one is missing.
    """
    builder = _builder(name)
    allowed = _parameters(builder)
    unknown = [key for key in params if key not in allowed]
    if unknown:
        raise TypeError(
            f"feature {name!r} has no parameter {unknown[0]!r}; its parameters are: "
            f"{', '.join(allowed)}"
        )
    missing = [key for key, p in allowed.items() if p.default is p.empty and key not in params]
    if missing:
        raise TypeError(f"feature {name!r} needs the parameter {missing[0]!r}")
    for key, value in params.items():
        _check_type(name, key, value, allowed[key].default)
    return builder(robot, dynamics, **params)


def _check_type(feature: str, key: str, value: Any, default: Any) -> None:
    """A flag, number or string parameter (by the type of its default) gets a value of its type."""
    if isinstance(default, bool):
        expected, ok = "true or false", isinstance(value, bool | np.bool_)
    elif isinstance(default, int | float):
        expected = "a number"
        ok = isinstance(value, int | float | np.number) and not isinstance(value, bool)
    elif isinstance(default, str):
        expected, ok = "a string", isinstance(value, str)
    else:
        return
    if not ok:
        raise TypeError(
            f"feature {feature!r} parameter {key!r}: expected {expected}; got "
            f"{type(value).__name__} {value!r}"
        )


def _builder(name: str) -> Callable[..., Feature]:
    if name not in _BUILDERS:
        raise ValueError(f"unknown feature {name!r}; known features: {', '.join(names())}")
    return _BUILDERS[name]


def _parameters(builder: Callable[..., Feature]) -> dict[str, inspect.Parameter]:
    return {
        key: p
        for key, p in inspect.signature(builder).parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    }
