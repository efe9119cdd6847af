"""Robot models for `ioc`: a registry of Pinocchio models with frames, postures and actuation.

    import robots
    robot = robots.load("ur5")               # RobotModel
    arm = robots.load("planar_arm", n_links=3)
    robots.names()                           # every registry name, sorted
    robot = robots.from_urdf("arm.urdf", package_dirs=["~/ws/src"])  # any robot (robots.urdf)

Each robot (or family) has its own module with a `load(...)` taking keyword-only options; the
module docstrings document every parameter (masses, gains, bounds, frames). This package imports
only pinocchio, example_robot_data and numpy, never `ioc`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from types import MappingProxyType

from robots import (
    cartpole,
    double_pendulum,
    helicopter,
    kinova,
    panda,
    planar_arm,
    point_mass,
    quadrotor,
    talos_arm,
    ur5,
)
from robots.base import RobotModel
from robots.urdf import URDFError, from_urdf

__all__ = ["RobotModel", "URDFError", "from_urdf", "load", "names"]

_LOADERS: MappingProxyType[str, Callable[..., RobotModel]] = MappingProxyType(
    {
        "cartpole": cartpole.load,
        "double_pendulum": double_pendulum.load,
        "helicopter": helicopter.load,
        "kinova": kinova.load,
        "panda": panda.load,
        "planar_arm": planar_arm.load,
        "point_mass": point_mass.load,
        "quadrotor": quadrotor.load,
        "talos_arm": talos_arm.load,
        "ur5": ur5.load,
    }
)


def names() -> tuple[str, ...]:
    """Names of every robot in the registry.

    Returns:
        The names, sorted.
    """
    return tuple(sorted(_LOADERS))


def load(name: str, **options: object) -> RobotModel:
    """Builds a robot from the registry.

    Args:
        name: Registry name, one of `names()`.
        **options: Keyword options of that robot's module `load` (e.g. `n_links` for
            "planar_arm"); see the module's docstring.

    Returns:
        A fresh robot (nothing is cached or shared between calls).

    Raises:
        ValueError: If `name` is not in the registry; the message lists the known names.
        TypeError: If an option is not one of that robot's options.
    """
    if name not in _LOADERS:
        raise ValueError(f"unknown robot {name!r}; known robots: {', '.join(names())}")
    loader = _LOADERS[name]
    allowed = inspect.signature(loader).parameters
    unknown = [option for option in options if option not in allowed]
    if unknown:
        known = ", ".join(allowed) or "none"
        raise TypeError(f"robot {name!r} has no option {unknown[0]!r}; its options are: {known}")
    return loader(**options)
