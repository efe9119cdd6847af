"""Recorded joint trajectories from HDF5 files (h5py): ``load_hdf5(path, robot, ...) -> DemoSet``.

    /demo_0/t        (K,)      seconds
    /demo_0/q        (K, n)    attribute joint_names = ["shoulder", "elbow", ...]
    /demo_0/v        (K, n)    optional
    /demo_0/u        (K, n)    optional (efforts)
    /demo_1/...

Every group under ``group`` (the file's root by default; ``"data"`` for a robomimic-style
``/data/demo_0/obs/...`` file) is one demonstration, named after it. In a demo group each
channel is either one 2-D dataset (a path such as ``"q"`` or ``"obs/joint_pos"``, one column
per joint, joint names in a ``joint_names`` attribute of the dataset, the demo group or the
file, else the robot's joints in model order) or several 1-D datasets given by a one-``*``
pattern (``"q_*"``: ``q_shoulder``, ``q_elbow``). By default ``q`` is the dataset ``q`` or else
the datasets ``q_*``, and likewise ``v`` and ``u``, which may be absent. Time is the dataset
``time`` names (by default the first of ``t``, ``time``, ``timestamp``, ``timestamps``,
``stamp``), else ``dt`` is the period of the samples.

Untrusted files: datasets are checked before they are read (real numbers, at most
:data:`~ioc.data.recording.MAX_SAMPLES` rows, no virtual datasets), external links are not
followed, and h5py reads no pickled objects. Joint mapping, resampling and errors are
:func:`ioc.data.recording.to_demo_set`. Needs ``h5py`` (the ``data`` extra).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ioc.data.demoset import DemoSet
from ioc.data.io import DemoFileError
from ioc.data.recording import (
    CHANNELS,
    MAX_SAMPLES,
    Recording,
    match,
    time_name,
    to_demo_set,
)

__all__ = ["load_hdf5"]

MAX_DEMOS = 100_000
"""Most demo groups read from one file."""
MAX_VALUES = 50_000_000
"""Most values of one dataset read (400 MB of float64)."""
NAMES_ATTRIBUTE = "joint_names"


def load_hdf5(
    path: str | os.PathLike,
    robot: Any,
    *,
    group: str = "/",
    dt: float | None = None,
    time: str | None = None,
    patterns: Mapping[str, str] | None = None,
    joint_map: Mapping[str, str] | None = None,
    split_gap: float | None = None,
    estimate_controls: bool = False,
) -> DemoSet:
    """Reads an HDF5 file of recordings, one group per demonstration (module docstring).

    Args:
        path: The file.
        robot: A ``robots.RobotModel``; its joint names select the columns.
        group: The group whose subgroups are the demonstrations.
        dt: Resampling step (s), and the period of demos without a time dataset.
        time: Path of the time dataset in each demo group.
        patterns: Channel datasets by channel (``{"q": "obs/joint_pos"}`` or ``{"q": "pos_*"}``).
        joint_map: Renames of recorded joints onto the robot's.
        split_gap: Cut demonstrations at pauses longer than this (s).
        estimate_controls: Controls by inverse dynamics for recordings without efforts
            (:func:`~ioc.data.recording.to_demo_set`).

    Returns:
        The demonstration set.

    Raises:
        ImportError: If h5py is not installed.
        FileNotFoundError: If there is no such file.
        DemoFileError: If the file is not HDF5, ``group`` is missing or holds no demo group, a
            dataset is missing, not real, too large, virtual or an external link (the message
            names the file, group and dataset); and as
            :func:`~ioc.data.recording.to_demo_set`.
    """
    try:
        import h5py
    except ImportError:
        raise ImportError("reading HDF5 files needs h5py: pip install 'ioc[data]'") from None
    path = Path(path)
    if not path.is_file():  # no size limit: datasets are bounded one by one, before reading
        raise FileNotFoundError(f"{path}: no such file")
    try:
        handle = h5py.File(path, "r")
    except OSError as error:
        raise DemoFileError(f"{path}: not a readable HDF5 file ({error})") from None
    with handle:
        parent = _member(handle, group, f"{path}", h5py)
        if not isinstance(parent, h5py.Group):
            raise DemoFileError(f"{path}: {group!r} is a dataset; expected a group of demo groups")
        names = [name for name in parent if _link(parent, name, f"{path}:{group}", h5py)]
        demos = [name for name in names if isinstance(parent[name], h5py.Group)]
        if not demos:
            raise DemoFileError(
                f"{path}: group {group!r} holds no demo group (one group per demonstration, "
                f"e.g. /demo_0/t, /demo_0/q); it holds: {', '.join(names) or 'nothing'}"
            )
        if len(demos) > MAX_DEMOS:
            raise DemoFileError(f"{path}: {len(demos)} demo groups; at most {MAX_DEMOS} are read")
        file_names = handle.attrs.get(NAMES_ATTRIBUTE)
        recordings = [
            _recording(
                parent[name],
                name,
                f"{path}:{parent[name].name}",
                dt,
                time,
                {**(patterns or {})},
                file_names,
                h5py,
            )  # fmt: skip
            for name in demos
        ]
    return to_demo_set(recordings, robot, dt=dt, joint_map=joint_map, split_gap=split_gap,
                       estimate_controls=estimate_controls,
                       source=f"HDF5 {path.name}")  # fmt: skip


def _recording(demo, name, where, dt, time, patterns, file_names, h5py) -> Recording:
    members = [m for m in demo if _link(demo, m, where, h5py)]
    if time is None or "/" not in time:
        time = time_name(members, time, dt, where, "dataset")
    t = None if time is None else _read(_member(demo, time, where, h5py), where, h5py, ndim=1)
    channels = {}
    for key in CHANNELS:
        pattern = patterns.get(key)
        if pattern is None:  # the dataset named like the channel, else the datasets key_*
            pattern = key if key in members else f"{key}_*"
        channel = _channel(demo, pattern, where, file_names, h5py)
        if channel is not None:
            channels[key] = channel
        elif key == "q":
            raise DemoFileError(
                f"{where}: no position dataset {pattern!r}; the group holds: {', '.join(members)}"
            )
    K = channels["q"][1].shape[0]
    if t is None:
        t = dt * np.arange(K)
    for key, (_, values) in channels.items():
        if values.shape[0] != t.shape[0]:
            raise DemoFileError(
                f"{where}: {key} has {values.shape[0]} samples; the time dataset has {t.shape[0]}"
            )
    return Recording(name, where, t, channels)


def _channel(demo, pattern, where, file_names, h5py):
    """(joint names, values (K, n)) of a channel, or None when nothing matches."""
    if "*" not in pattern:
        if pattern not in demo:
            return None
        dataset = _member(demo, pattern, where, h5py)
        values = _read(dataset, where, h5py, ndim=2)
        names = dataset.attrs.get(NAMES_ATTRIBUTE, demo.attrs.get(NAMES_ATTRIBUTE, file_names))
        if names is None:
            return tuple(str(i) for i in range(values.shape[1])), values  # model order
        names = tuple(n.decode() if isinstance(n, bytes) else str(n) for n in np.ravel(names))
        if len(names) != values.shape[1]:
            raise DemoFileError(
                f"{where}/{pattern}: {values.shape[1]} columns but {len(names)} joint names"
            )
        return names, values
    folder, _, leaf = pattern.rpartition("/")
    group = _member(demo, folder, where, h5py) if folder else demo
    found = match([m for m in group if _link(group, m, where, h5py)], leaf, where)
    if not found:
        return None
    columns = [_read(_member(group, m, where, h5py), where, h5py, ndim=1) for m in found.values()]
    if len({c.shape for c in columns}) != 1:
        raise DemoFileError(f"{where}: the datasets {pattern!r} differ in length")
    return tuple(found), np.stack(columns, axis=1)


def _member(group, name: str, where: str, h5py):
    """``group[name]``, refusing missing members and external links."""
    parts = [p for p in name.split("/") if p]
    node = group
    for part in parts:
        if part not in node or not _link(node, part, where, h5py):
            raise DemoFileError(f"{where}: no member {name!r}")
        node = node[part]
    return node


def _link(group, name: str, where: str, h5py) -> bool:
    """True for a member stored in this file; raises for an external link."""
    link = group.get(name, getlink=True)
    if isinstance(link, h5py.ExternalLink):
        raise DemoFileError(
            f"{where}: {name!r} is an external link to {link.filename!r}; links to other files "
            "are not followed"
        )
    return link is not None


def _read(dataset, where: str, h5py, *, ndim: int) -> np.ndarray:
    """The values of a real dataset of ``ndim`` dimensions (1-D accepted as one column)."""
    label = f"{where}: dataset {dataset.name!r}"
    if not isinstance(dataset, h5py.Dataset):
        raise DemoFileError(f"{label} is a group; expected a dataset")
    if dataset.is_virtual:
        raise DemoFileError(f"{label} is a virtual dataset (data in other files); not read")
    if dataset.dtype.kind not in "fiu":
        raise DemoFileError(f"{label} has dtype {dataset.dtype}; expected real numbers")
    shape = dataset.shape
    if shape is None or len(shape) not in (1, ndim) or (ndim == 1 and len(shape) != 1):
        expected = "(K,)" if ndim == 1 else "(K, n) or (K,)"
        raise DemoFileError(f"{label} has shape {shape}; expected {expected}")
    if shape[0] > MAX_SAMPLES or dataset.size > MAX_VALUES:
        raise DemoFileError(
            f"{label} has shape {shape}; at most {MAX_SAMPLES} samples and {MAX_VALUES} values "
            "are read"
        )
    try:
        values = np.asarray(dataset[()], dtype=float)
    except (OSError, ValueError) as error:
        raise DemoFileError(f"{label} cannot be read ({error})") from None
    return values if values.ndim == ndim else values.reshape(-1, 1)
