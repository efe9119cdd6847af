"""Command-line arguments shared by several ``ioc`` commands: the robot and its options.

``--robot`` takes a registry name, a ``PATH.urdf`` (``robots.from_urdf``) or a ``CONFIG.toml``
(the configuration's robot, URDF tables included); ``--robot-option KEY=VALUE`` passes keyword
options to ``robots.load`` or ``robots.from_urdf``, values as JSON (else as strings). Only
argparse and json are imported until a robot is built.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ioc.errors import ValidationError


def robot_arguments(p: argparse.ArgumentParser) -> None:
    """Adds ``--robot-option KEY=VALUE`` (repeatable) to a command."""
    p.add_argument(
        "--robot-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="option of robots.load (e.g. n_links=3) or robots.from_urdf (e.g. frame=tool0, "
        "package_dirs='[\"~/ws/src\"]', locked_joints='[\"finger\"]'); values are JSON",
    )


def robot_argument(name: str, options: list[str]) -> Any:
    """The robot of ``--robot NAME|PATH.urdf|CONFIG.toml`` with its ``--robot-option`` values.

    Raises:
        ValidationError: If an option is not ``KEY=VALUE``, or options come with a config.
        ConfigError, URDFError, ValueError, TypeError, OSError: As the loaders.
    """
    import robots

    parsed = dict(option(text) for text in options)
    if name.lower().endswith(".toml"):
        from ioc.app import config

        if parsed:
            raise ValidationError("--robot-option does not apply to --robot CONFIG.toml")
        return config.load_robot(name)
    if name.lower().endswith(".urdf"):
        return robots.from_urdf(name, **parsed)
    return robots.load(name, **parsed)


def option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` as ``(key, value)``, the value parsed as JSON when it is JSON."""
    key, sep, value = text.partition("=")
    if not sep:
        raise ValidationError(f"--robot-option expects KEY=VALUE; got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value
