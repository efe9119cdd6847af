"""Recorded joint trajectories onto a robot: joint-name mapping, splitting and resampling.

The readers of recorded files (:mod:`ioc.data.csvfile`, :mod:`ioc.data.hdf5file`,
:mod:`ioc.data.rosbag`) each produce :class:`Recording` objects: sample times and, per channel
(``"q"`` positions, ``"v"`` velocities, ``"u"`` efforts), a matrix whose columns are named by
joint. :func:`to_demo_set` turns them into a :class:`~ioc.data.DemoSet` of one robot:

- **Joint names.** ``joint_map`` renames recorded joints first (``{"joint_a1": "shoulder"}``).
  Every joint of the robot with one velocity coordinate (revolute, prismatic, continuous) must
  then be recorded under its name; recorded joints the robot does not have (a gripper, another
  arm, locked joints) are left out, and the set's ``source`` says which. Columns named by
  number instead (``q_0 ... q_5`` or ``q1 ... q6``: all of ``0..n-1`` or all of ``1..n``, n the
  robot's joint count) are the robot's joints in model order. A continuous joint's angle
  becomes Pinocchio's ``(cos, sin)``; robots with other joints (a free-flyer base) cannot be
  mapped from joint recordings.
- **Efforts** become the controls when the robot's actuation selects joints (every column of
  B a unit vector: fully actuated arms, or the joints of a URDF free-flyer). They are measured
  signals: interpolated linearly onto the new grid (not held, which would turn timing jitter
  into whole-step errors), then sample ``k`` gives ``u[k]`` on ``[t_k, t_{k+1})`` and the last
  sample's effort is dropped.
- **No efforts.** With ``estimate_controls``, a recording without efforts gets the controls
  that reproduce its velocities under the robot's dynamics and the solvers' default
  integrator (semi-implicit Euler): ``a_k = (v_{k+1} - v_k) / dt``,
  ``tau_k = rnea(q_k, v_k, a_k) + damping v_k`` and ``u_k`` the least-squares solution of
  ``B u_k = tau_k`` (velocities estimated from ``q`` when not recorded). Learners need controls
  (their warm starts and feature counts); on motions of the model itself they are exact.
- **Splitting.** With ``split_gap``, a pause longer than ``split_gap`` seconds between two
  samples starts a new demonstration (``<name>_0``, ``<name>_1``, ...).
- **Resampling.** Each demonstration's times start at 0 and it is resampled on the uniform
  grid of step ``dt`` (:meth:`~ioc.data.Demonstration.resample`: positions interpolated on the
  robot's configuration space, velocities linearly; efforts as above). Without ``dt`` the step is
  the median sampling step of all recordings, rounded to 6 significant digits.

Errors name the file (and demo, channel, joint or row) and what was expected: a
:class:`~ioc.data.DemoFileError` for the file's content, a :class:`~ioc.errors.ValidationError`
for an argument.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ioc.data.base import Demonstration
from ioc.data.demoset import DemoSet
from ioc.data.io import DemoFileError
from ioc.errors import IOCError, ValidationError
from ioc.types import Array

CHANNELS = ("q", "v", "u")
"""Recorded channels: joint positions, velocities and efforts."""
MAX_FILE_BYTES = 1 << 30
"""Largest recorded file read into memory (1 GiB), checked before reading."""
MAX_SAMPLES = 10_000_000
"""Most samples (rows, messages) of one file: ten million, 28 hours at 100 Hz."""
TIME_NAMES = ("t", "time", "timestamp", "timestamps", "stamp")
"""Names searched for the time column or dataset when none is given."""


@dataclass(frozen=True)
class Recording:
    """One recorded motion as read from a file: times and named joint columns per channel."""

    name: str
    """Demo name."""
    where: str
    """File (and group, topic) for error messages."""
    t: Array
    """Sample times (K,) in seconds, as recorded."""
    channels: dict[str, tuple[tuple[str, ...], Array]] = field(default_factory=dict)
    """Per channel ``"q"``, ``"v"``, ``"u"``: the recorded joint names and values (K, n)."""


def check_size(path: str | os.PathLike) -> Path:
    """The path of an existing file no larger than :data:`MAX_FILE_BYTES`.

    Raises:
        FileNotFoundError: If there is no such file.
        DemoFileError: If it is larger.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    size, limit = path.stat().st_size if path.is_file() else 0, MAX_FILE_BYTES
    if size > limit:
        raise DemoFileError(f"{path}: {size} bytes; recorded files are read up to {limit} bytes")
    return path


def match(names: Sequence[str], pattern: str, where: str) -> dict[str, str]:
    """The names matching a pattern with one ``*``, by the part the ``*`` stands for.

    Args:
        names: Candidate column or dataset names.
        pattern: e.g. ``"q_*"``: ``"q_elbow"`` gives joint ``"elbow"``.
        where: For error messages.

    Returns:
        ``{joint: name}`` in the order of ``names``.

    Raises:
        ValidationError: If the pattern has no ``*`` or more than one.
    """
    if pattern.count("*") != 1:
        raise ValidationError(
            f"{where}: pattern {pattern!r} must hold one '*' standing for the joint name "
            "(e.g. 'q_*')"
        )
    prefix, suffix = pattern.split("*")
    out = {}
    for name in names:
        if name.startswith(prefix) and name.endswith(suffix) and len(name) > len(pattern) - 1:
            out[name[len(prefix) : len(name) - len(suffix)]] = name
    return out


def time_name(names: Sequence[str], time: str | None, dt: float | None, where: str, kind: str):
    """The name of the time column or dataset among ``names``, or None to use ``dt``.

    Args:
        names: The columns or datasets.
        time: The name given, if any; else the first of :data:`TIME_NAMES` present.
        dt: The sample period given, if any (needed when there is no time).
        where: For error messages.
        kind: ``"column"`` or ``"dataset"``.

    Raises:
        DemoFileError: If ``time`` is not among ``names``, or none is and ``dt`` is None.
    """
    if time is not None and time not in names:
        raise DemoFileError(f"{where}: no time {kind} {time!r}; {kind}s: {', '.join(names)}")
    found = time or next((name for name in TIME_NAMES if name in names), None)
    if found is None and dt is None:
        raise DemoFileError(
            f"{where}: no time {kind} ({', '.join(TIME_NAMES)}); name it (time) or give the "
            f"period of the samples (dt); {kind}s: {', '.join(names)}"
        )
    return found


def median_step(recordings: Sequence[Recording]) -> float:
    """The median sampling step of recordings, rounded to 6 significant digits (s)."""
    steps = np.concatenate([np.diff(r.t) for r in recordings])
    step = float(np.median(steps))
    if not (math.isfinite(step) and step > 0):
        raise DemoFileError(f"{recordings[0].where}: the sampling step is not positive")
    return float(f"{step:.6g}")


def split(recording: Recording, gap: float) -> list[Recording]:
    """The recording cut at every pause longer than ``gap`` seconds (``<name>_<i>``)."""
    cuts = np.flatnonzero(np.diff(recording.t) > gap) + 1
    if not cuts.size:
        return [recording]
    pieces = np.split(np.arange(recording.t.size), cuts)
    return [
        Recording(
            f"{recording.name}_{i}",
            f"{recording.where} (piece {i})",
            recording.t[rows],
            {key: (names, values[rows]) for key, (names, values) in recording.channels.items()},
        )
        for i, rows in enumerate(pieces)
    ]


def to_demo_set(
    recordings: Sequence[Recording],
    robot: Any,
    *,
    dt: float | None = None,
    joint_map: Mapping[str, str] | None = None,
    split_gap: float | None = None,
    estimate_controls: bool = False,
    source: str = "",
) -> DemoSet:
    """Recordings as uniformly sampled demonstrations of one robot (module docstring).

    Args:
        recordings: The motions read from the files.
        robot: A ``robots.RobotModel``.
        dt: Sampling step of the demonstrations (s); the recordings' median step when None.
        joint_map: Renames of recorded joints, ``{recorded name: robot joint name}``.
        split_gap: Cut a recording at pauses longer than this (s); never when None.
        estimate_controls: Give recordings without efforts the controls of inverse dynamics.
        source: Start of the set's ``source`` text (the file).

    Returns:
        The set, robot ``robot.name``, ``dt`` set.

    Raises:
        DemoFileError: If a robot joint is not recorded, a value is not finite, the times do
            not increase, or a demonstration is shorter than two steps.
        ValidationError: If ``dt`` or ``split_gap`` is not a positive number.
    """
    if split_gap is not None:
        split_gap = _positive(split_gap, "split_gap")
        recordings = [piece for r in recordings for piece in split(r, split_gap)]
    if not recordings:
        raise DemoFileError(f"{source or 'the input'}: no recording to convert")
    for recording in recordings:
        _check_times(recording)
    dt = median_step(recordings) if dt is None else _positive(dt, "dt")
    mapper = _JointMap(robot, dict(joint_map or {}))
    demos = []
    for recording in recordings:
        arrays = {key: mapper(recording, key) for key in recording.channels}
        effort = arrays.pop("u", None)
        t = recording.t - recording.t[0]
        try:
            demo = Demonstration(recording.name, t, **arrays, robot=robot.name)
            demo = demo.resample(dt, robot.model)
            if effort is not None:  # a measured signal: linear, then u[k] from sample k
                u = np.stack([np.interp(demo.t, t, column) for column in effort.T], axis=1)
                demo = replace(demo, u=u[:-1])
            elif estimate_controls:
                demo = replace(demo, u=inverse_dynamics(demo, robot))
        except IOCError as error:
            raise DemoFileError(f"{recording.where}: {error}") from None
        demos.append(demo)
    ignored = sorted(mapper.ignored)
    note = f"; ignored recorded joints: {', '.join(ignored)}" if ignored else ""
    units = {"t": "s", "q": "rad, m", "v": "rad/s, m/s", "u": "N m, N"}
    return DemoSet(demos, robot=robot.name, dt=dt, units=units, source=f"{source}{note}")


def inverse_dynamics(demo: Demonstration, robot: Any) -> Array:
    """The controls (K - 1, nu) that reproduce a demonstration's velocities (module docstring)."""
    model = robot.model
    xs = demo.states(model)
    q, v = xs[:, : model.nq], xs[:, model.nq :]
    a = np.diff(v, axis=0) / np.diff(demo.t)[:, None]
    data = model.createData()
    tau = np.array([pin.rnea(model, data, q[k], v[k], a[k]) for k in range(a.shape[0])])
    tau += np.asarray(robot.damping) * v[:-1]
    u, *_ = np.linalg.lstsq(np.asarray(robot.actuation), tau.T, rcond=None)
    return u.T


class _JointMap:
    """Recorded joint columns -> the robot's ``q`` (nq), ``v`` (nv) and ``u`` (nu) columns."""

    def __init__(self, robot: Any, renames: dict[str, str]) -> None:
        model = robot.model
        self.robot, self.renames, self.ignored = robot, renames, set()
        self.unmappable = None  # a joint of more than one coordinate, if the robot has one
        self.joints = []  # (name, idx_q, nq, idx_v) of every robot joint, in model order
        for joint_id in range(1, model.njoints):
            joint, name = model.joints[joint_id], model.names[joint_id]
            if joint.nv != 1:
                self.unmappable = f"joint {name!r} ({joint.shortname()}, nv = {joint.nv})"
                continue
            self.joints.append((name, joint.idx_q, joint.nq, joint.idx_v))
        B = np.asarray(robot.actuation)
        unit = (np.count_nonzero(B, axis=0) == 1) & np.isclose(np.abs(B).sum(axis=0), 1.0)
        self.controls = np.argmax(B != 0, axis=0) if unit.all() else None

    def __call__(self, recording: Recording, key: str) -> Array:
        names, values = recording.channels[key]
        where = f"{recording.where}: {key}"
        if self.unmappable:
            raise DemoFileError(
                f"{where}: robot {self.robot.name!r} has {self.unmappable}; recorded joint "
                "values map onto joints of one coordinate only"
            )
        columns = self._columns(names, where)
        bad = ~np.isfinite(values)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise DemoFileError(
                f"{where}: joint {names[col]!r} is not finite at sample {row} ({values[row, col]})"
            )
        K, model = values.shape[0], self.robot.model
        if key == "q":
            q = np.zeros((K, model.nq))
            for name, iq, nq, _ in self.joints:
                angle = values[:, columns[name]]
                if nq == 2:  # continuous joint: (cos, sin)
                    q[:, iq], q[:, iq + 1] = np.cos(angle), np.sin(angle)
                else:
                    q[:, iq] = angle
            return q
        v = np.zeros((K, model.nv))
        for name, _, _, iv in self.joints:
            v[:, iv] = values[:, columns[name]]
        if key == "v":
            return v
        if self.controls is None:
            raise DemoFileError(
                f"{where}: robot {self.robot.name!r} has controls that are not joint efforts "
                "(its actuation is not a selection of joints); record without efforts"
            )
        return v[:, self.controls]

    def _columns(self, names: tuple[str, ...], where: str) -> dict[str, int]:
        """The column of each robot joint."""
        robot_names = [name for name, *_ in self.joints]
        renamed = [self.renames.get(n, n) for n in names]
        if all(n.isdigit() for n in renamed) and renamed:
            numbers = sorted(int(n) for n in renamed)
            n = len(robot_names)
            base = (
                0 if numbers == list(range(n)) else 1 if numbers == list(range(1, n + 1)) else None
            )
            if base is None:
                raise DemoFileError(
                    f"{where}: columns numbered {numbers}; numbered columns must be 0..{n - 1} "
                    f"or 1..{n}, the {n} joints of robot {self.robot.name!r} in order"
                )
            renamed = [robot_names[int(k) - base] for k in renamed]
        columns = {name: i for i, name in enumerate(renamed)}
        missing = [name for name in robot_names if name not in columns]
        if missing:
            raise DemoFileError(
                f"{where}: no recorded values for joint(s) {', '.join(missing)} of robot "
                f"{self.robot.name!r}; recorded joints: {', '.join(renamed) or 'none'} (rename "
                "them with a joint map)"
            )
        self.ignored.update(set(renamed) - set(robot_names))
        return columns


def _check_times(recording: Recording) -> None:
    t, where = recording.t, recording.where
    if t.size < 2:
        raise DemoFileError(f"{where}: {t.size} sample(s); a demonstration needs at least 2")
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise DemoFileError(f"{where}: time is not finite at sample {k}")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise DemoFileError(
            f"{where}: time does not increase at sample {k} (t = {t[k - 1]!r} then {t[k]!r})"
        )


def _positive(value: Any, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not (math.isfinite(number) and number > 0):
        raise ValidationError(f"{name} must be a positive number of seconds; got {value!r}")
    return number
