"""``ioc convert``: recorded demonstrations into an ``.npz`` demo set (DESIGN.md section 4).

    ioc convert pbdlib C.mat --out C.npz                        # the two .mat data sets
    ioc convert csv a.csv b.csv --robot arm.urdf --out demos.npz
    ioc convert hdf5 rec.h5 --robot fit.toml --group data --q obs/joint_pos --out demos.npz
    ioc convert rosbag run.mcap --robot ur5 --topic /joint_states --split-gap 1 --out demos.npz

The readers are :mod:`ioc.data.importers` (``.mat``) and :mod:`ioc.data.csvfile`,
:mod:`ioc.data.hdf5file`, :mod:`ioc.data.rosbag` (joint recordings, mapped onto the joints of
``--robot`` and resampled by :mod:`ioc.data.recording`). Only ``argparse`` is imported here at
first, so that ``ioc --help`` stays fast.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from ioc.errors import ValidationError

RECORDED = {
    "csv": {"time", "q", "v", "u", "demo_column", "split_gap"},
    "hdf5": {"time", "q", "v", "u", "group", "split_gap"},
    "rosbag": {"topic", "split_gap"},
}
"""The formats of joint recordings, with the options that apply to each."""
OPTIONS = {"time", "q", "v", "u", "demo_column", "group", "topic", "split_gap"}
"""Every format-specific option (argparse destinations)."""


def add_arguments(p: argparse.ArgumentParser, *, robot_options: Callable) -> None:
    """The arguments of ``ioc convert``; ``robot_options(p)`` adds ``--robot-option``."""
    p.add_argument(
        "format",
        choices=("pbdlib", "ds_opt", *RECORDED),
        help="PbDlib 2Dletters or ds-opt .mat; joint recordings: csv, hdf5 (h5py), rosbag "
        "(ROS 1 .bag, ROS 2 bag folder, .db3 or .mcap)",
    )
    p.add_argument("files", nargs="+", metavar="file", help="input file (several CSV files)")
    p.add_argument(
        "--dt",
        type=float,
        help="sampling period (s): the .mat format's nominal one; for recordings the period "
        "to resample to (their median step by default) and the row period of a CSV without "
        "a time column",
    )
    p.add_argument(
        "--robot",
        help="NAME, PATH.urdf or CONFIG.toml (its robot) of the recorded robot (csv, hdf5, rosbag)",
    )
    robot_options(p)
    p.add_argument("--time", help="time column or dataset (csv, hdf5; t, time, ... by default)")
    for key, what in (("q", "positions"), ("v", "velocities"), ("u", "efforts")):
        p.add_argument(
            f"--{key}", metavar="PATTERN", help=f"{what}: columns or datasets such as "
            f"'{key}_*' ('*' is the joint name) or an HDF5 dataset '{key}' (csv, hdf5)",
        )  # fmt: skip
    p.add_argument("--demo-column", help="CSV column of demo ids (else one demo per file)")
    p.add_argument("--group", help="HDF5 group whose subgroups are the demos (default /)")
    p.add_argument("--topic", help="sensor_msgs/JointState topic (rosbag; the only one by default)")
    p.add_argument(
        "--split-gap", type=float, metavar="SECONDS", help="start a new demo after such a pause"
    )
    p.add_argument(
        "--estimate-controls", action="store_true",
        help="no efforts recorded: controls by inverse dynamics of the robot (learners need them)",
    )  # fmt: skip
    p.add_argument(
        "--joint-map", action="append", default=[], metavar="RECORDED=JOINT",
        help="rename a recorded joint to the robot's joint (repeatable)",
    )  # fmt: skip
    p.add_argument("--out", required=True, help="output .npz demo set")


def convert(args: argparse.Namespace, robot: Any):
    """The demo set of the parsed ``ioc convert`` arguments.

    Args:
        args: The parsed arguments.
        robot: The ``robots.RobotModel`` of ``--robot``, or None.

    Returns:
        The ``DemoSet``.

    Raises:
        ValidationError: If an option does not apply to the format, ``--robot`` is missing
            or given where it does not apply, or the number of files is wrong.
        DemoFileError: As the readers.
    """
    if args.format not in RECORDED:
        from ioc.data.importers import load_ds_opt, load_pbdlib_letter

        if len(args.files) != 1 or robot is not None:
            raise ValidationError(f"convert {args.format} takes one .mat file and no --robot")
        load = load_pbdlib_letter if args.format == "pbdlib" else load_ds_opt
        return load(args.files[0], dt=args.dt)
    allowed = RECORDED[args.format]
    wrong = sorted(key for key in OPTIONS - allowed if getattr(args, key) is not None)
    if wrong:
        flags = ["--" + o.replace("_", "-") for o in (wrong[0], *sorted(allowed))]
        raise ValidationError(
            f"{flags[0]} does not apply to {args.format}; it takes {', '.join(flags[1:])}"
        )
    if robot is None:
        raise ValidationError(
            f"convert {args.format} needs --robot NAME|PATH.urdf: the recorded joints are "
            "mapped onto that robot's joints by name"
        )
    if args.format != "csv" and len(args.files) != 1:
        raise ValidationError(f"convert {args.format} takes one file; got {len(args.files)}")
    options = {"dt": args.dt, "joint_map": _joint_map(args.joint_map), "split_gap": args.split_gap,
               "estimate_controls": args.estimate_controls}  # fmt: skip
    patterns = {key: getattr(args, key) for key in ("q", "v", "u") if getattr(args, key)}
    if args.format == "csv":
        from ioc.data.csvfile import load_csv

        return load_csv(args.files, robot, time=args.time, patterns=patterns,
                        demo_column=args.demo_column, **options)  # fmt: skip
    if args.format == "hdf5":
        from ioc.data.hdf5file import load_hdf5

        return load_hdf5(args.files[0], robot, group=args.group or "/", time=args.time,
                         patterns=patterns, **options)  # fmt: skip
    from ioc.data.rosbag import load_rosbag

    return load_rosbag(args.files[0], robot, topic=args.topic, **options)


def _joint_map(items: list[str]) -> dict[str, str]:
    out = {}
    for text in items:
        recorded, sep, joint = text.partition("=")
        if not (sep and recorded and joint):
            raise ValidationError(f"--joint-map expects RECORDED=JOINT; got {text!r}")
        out[recorded] = joint
    return out
