"""Recorded joint trajectories from ROS bags: ``load_rosbag(path, robot, ...) -> DemoSet``.

Reads ROS 1 bags (``.bag``) and ROS 2 bags (a bag folder with ``metadata.yaml``, or its
``.db3`` / ``.mcap`` file) with the ``rosbags`` package (the ``data`` extra), pure Python and
without a ROS installation. The messages of one ``sensor_msgs/JointState`` topic (``topic``;
by default the bag's only one) become samples: ``position`` the joint positions ``q``,
``velocity`` the velocities ``v`` and ``effort`` the efforts ``u`` when every message has them
(an empty array means "not measured"), each under the joint names of the message's ``name``.
The time of a sample is its ``header.stamp``, or the time it was recorded when the stamp is
zero (drivers that leave it unset). ``split_gap`` cuts the recording into demonstrations at
pauses longer than that many seconds, ``<bag name>_0``, ``<bag name>_1``, ...

Untrusted files: the topic's message count is checked before its messages are read (at most
:data:`~ioc.data.recording.MAX_SAMPLES`), messages naming more than :data:`MAX_JOINTS` joints
or with arrays of other lengths than ``name`` are refused, and ``rosbags`` deserializes
messages by their declared types (no pickle). Every message must name the same joints (several
publishers on one topic, each with part of the joints, are refused). Joint mapping, resampling
and errors are :func:`ioc.data.recording.to_demo_set`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ioc.data.demoset import DemoSet
from ioc.data.io import DemoFileError
from ioc.data.recording import MAX_SAMPLES, Recording, to_demo_set

__all__ = ["load_rosbag"]

JOINT_STATE = "sensor_msgs/msg/JointState"
"""The message type read (``rosbags`` writes ROS 1's ``sensor_msgs/JointState`` so too)."""
MAX_JOINTS = 10_000
"""Most joints named by one message."""


def load_rosbag(
    path: str | os.PathLike,
    robot: Any,
    *,
    topic: str | None = None,
    dt: float | None = None,
    split_gap: float | None = None,
    joint_map: Mapping[str, str] | None = None,
    estimate_controls: bool = False,
) -> DemoSet:
    """Reads the joint states of a ROS 1 or ROS 2 bag as demonstrations (module docstring).

    Args:
        path: A ROS 1 ``.bag`` file, a ROS 2 bag folder, or its ``.db3`` / ``.mcap`` file.
        robot: A ``robots.RobotModel``; its joint names select the joints.
        topic: The ``sensor_msgs/JointState`` topic; the bag's only one by default.
        dt: Resampling step (s); the median step of the messages by default.
        split_gap: Cut the recording at pauses longer than this (s); one demonstration when None.
        estimate_controls: Controls by inverse dynamics for recordings without efforts
            (:func:`~ioc.data.recording.to_demo_set`).
        joint_map: Renames of recorded joints onto the robot's.

    Returns:
        The demonstration set.

    Raises:
        ImportError: If ``rosbags`` is not installed.
        FileNotFoundError: If there is no such file or folder.
        DemoFileError: If the bag cannot be read, the topic is missing or not a JointState
            topic, it holds too many messages, or the messages disagree (the message names the
            bag, topic and message); and as :func:`~ioc.data.recording.to_demo_set`.
    """
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ImportError("reading ROS bags needs rosbags: pip install 'ioc[data]'") from None
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such bag file or folder")
    typestore = get_typestore(Stores.ROS2_HUMBLE)  # ROS 1 bags carry their own definitions
    try:
        with AnyReader([path], default_typestore=typestore) as reader:
            topic, connections = _topic(reader, topic, path)
            where = f"{path}: {topic}"
            stamps, samples = _messages(reader, connections, where)
    except DemoFileError:
        raise
    except Exception as error:  # rosbags raises many types on corrupt or foreign files
        raise DemoFileError(
            f"{path}: not a readable ROS bag ({type(error).__name__}: {error})"
        ) from None
    recording = _recording(path.stem if path.is_file() else path.name, where, stamps, samples)
    source = f"ROS bag {path.name}, topic {topic}"
    return to_demo_set([recording], robot, dt=dt, joint_map=joint_map, split_gap=split_gap,
                       estimate_controls=estimate_controls, source=source)  # fmt: skip


def _topic(reader, topic: str | None, path: Path):
    """The JointState topic and its connections; the message count checked."""
    states = sorted({c.topic for c in reader.connections if c.msgtype == JOINT_STATE})
    if topic is None:
        if len(states) != 1:
            found = ", ".join(states) or "none"
            raise DemoFileError(
                f"{path}: {len(states)} {JOINT_STATE} topics ({found}); choose one with topic"
            )
        topic = states[0]
    connections = [c for c in reader.connections if c.topic == topic]
    if not connections:
        known = ", ".join(f"{c.topic} ({c.msgtype})" for c in reader.connections) or "none"
        raise DemoFileError(f"{path}: no topic {topic!r}; its topics: {known}")
    kinds = {c.msgtype for c in connections}
    if kinds != {JOINT_STATE}:
        raise DemoFileError(
            f"{path}: topic {topic!r} carries {', '.join(sorted(kinds))}; expected {JOINT_STATE}"
        )
    count = sum(c.msgcount for c in connections)
    if count > MAX_SAMPLES:
        raise DemoFileError(f"{path}: topic {topic!r} has {count} messages; at most {MAX_SAMPLES}")
    if count < 2:
        raise DemoFileError(f"{path}: topic {topic!r} has {count} message(s); at least 2 needed")
    return topic, connections


def _messages(reader, connections, where: str) -> tuple[np.ndarray, list]:
    """Times (s) and ``(names, position, velocity, effort)`` per message, in time order."""
    stamps, samples = [], []
    for connection, recorded, raw in reader.messages(connections=connections):
        message = reader.deserialize(raw, connection.msgtype)
        stamp = message.header.stamp
        nanoseconds = stamp.sec * 1_000_000_000 + stamp.nanosec
        names = tuple(message.name)
        k = len(samples)
        if not names or len(names) > MAX_JOINTS:
            raise DemoFileError(f"{where}: message {k} names {len(names)} joints")
        arrays = []
        for field in ("position", "velocity", "effort"):
            values = np.asarray(getattr(message, field), dtype=float)
            if values.size not in (0, len(names)):
                raise DemoFileError(
                    f"{where}: message {k} has {values.size} {field} values for {len(names)} joints"
                )
            arrays.append(values if values.size else None)
        if arrays[0] is None:
            raise DemoFileError(f"{where}: message {k} has no position")
        stamps.append(nanoseconds if nanoseconds > 0 else recorded)
        samples.append((names, *arrays))
    order = np.argsort(stamps, kind="stable")
    # integer nanoseconds from the first sample: float seconds since 1970 keep only 0.2 us
    start = min(stamps)
    return 1e-9 * np.array([stamps[i] - start for i in order], dtype=float), [
        samples[i] for i in order
    ]


def _recording(name: str, where: str, stamps: np.ndarray, samples: list) -> Recording:
    names = samples[0][0]
    column = {joint: i for i, joint in enumerate(names)}
    channels = {}
    for index, key in ((1, "q"), (2, "v"), (3, "u")):
        if any(sample[index] is None for sample in samples):
            if key == "q":
                raise DemoFileError(f"{where}: a message has no position")
            continue
        values = np.empty((len(samples), len(names)))
        for k, sample in enumerate(samples):
            if sample[0] == names:
                values[k] = sample[index]
                continue
            if set(sample[0]) != set(names):
                raise DemoFileError(
                    f"{where}: message {k} names the joints {', '.join(sample[0])} but the "
                    f"first names {', '.join(names)}; joint states in parts (several "
                    "publishers on one topic) are not supported"
                )
            values[k, [column[j] for j in sample[0]]] = sample[index]
        channels[key] = (names, values)
    return Recording(name, where, stamps, channels)
