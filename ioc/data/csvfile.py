"""Recorded joint trajectories from CSV files: ``load_csv(paths, robot, ...) -> DemoSet``.

    t,q_shoulder,q_elbow,v_shoulder,v_elbow,u_shoulder,u_elbow
    0.00,0.10,-0.20,0.0,0.0,1.5,0.3
    ...

One header row names the columns; every other row is a sample. Columns are chosen by name with
one-``*`` patterns whose ``*`` is the joint name (``q="q_*"``, ``v="v_*"``, ``u="u_*"``; a
``v`` or ``u`` pattern that matches no column means the file has no such channel). Time is the
column ``time`` names (by default the first of ``t``, ``time``, ``timestamp``, ``timestamps``,
``stamp`` present), in seconds; a file without one needs ``dt``, the period of its rows. Each
file is one demonstration named after it, unless ``demo_column`` names a column of demo ids:
then each id's rows (in file order) are one demonstration named by the id (``<file>_<id>``
when there are several files).

Layouts written by other tools are read too: a header behind ``#`` (``numpy.savetxt``),
unnamed or extra columns (a ``pandas`` index), a UTF-8 byte-order mark, CRLF line ends, and
``,``, ``;``, tab or whitespace delimiters (guessed from the header). Files are read with the
standard ``csv`` module after a size check (:data:`~ioc.data.recording.MAX_FILE_BYTES`); the
rest (joint mapping, resampling, errors) is :func:`ioc.data.recording.to_demo_set`.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ioc.data.demoset import DemoSet
from ioc.data.io import DemoFileError
from ioc.data.recording import (
    CHANNELS,
    MAX_SAMPLES,
    Recording,
    check_size,
    match,
    time_name,
    to_demo_set,
)

__all__ = ["load_csv"]

DEFAULT_PATTERNS = {"q": "q_*", "v": "v_*", "u": "u_*"}


def load_csv(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    robot: Any,
    *,
    dt: float | None = None,
    time: str | None = None,
    patterns: Mapping[str, str] | None = None,
    demo_column: str | None = None,
    joint_map: Mapping[str, str] | None = None,
    split_gap: float | None = None,
    estimate_controls: bool = False,
) -> DemoSet:
    """Reads CSV recordings as demonstrations of a robot (module docstring).

    Args:
        paths: One file or several (one demonstration each, or by ``demo_column``).
        robot: A ``robots.RobotModel``; its joint names select the columns.
        dt: Resampling step (s), and the period of the rows of a file without a time column.
        time: Name of the time column; the first of ``TIME_NAMES`` present by default.
        patterns: Column patterns by channel, e.g. ``{"q": "pos_*"}`` (others keep their
            defaults ``q_*``, ``v_*``, ``u_*``).
        demo_column: Column of demo ids splitting a file into demonstrations.
        joint_map: Renames of recorded joints onto the robot's.
        split_gap: Cut demonstrations at pauses longer than this (s).
        estimate_controls: Controls by inverse dynamics for recordings without efforts
            (:func:`~ioc.data.recording.to_demo_set`).

    Returns:
        The demonstration set.

    Raises:
        FileNotFoundError: If a file does not exist.
        DemoFileError: If a file is too large, has no header, lacks the time, demo-id or ``q``
            columns, or holds a value that is not a number (the message names the file, row
            and column); and as :func:`~ioc.data.recording.to_demo_set`.
    """
    paths = [paths] if isinstance(paths, str | os.PathLike) else list(paths)
    patterns = {**DEFAULT_PATTERNS, **(patterns or {})}
    recordings = []
    for path in paths:
        header, rows, where = _read(Path(path))
        prefix = f"{Path(path).stem}_" if len(paths) > 1 else ""  # unique names across files
        recordings += _recordings(header, rows, where, Path(path).stem, dt, time, patterns,
                                  demo_column, prefix)  # fmt: skip
    source = "CSV " + ", ".join(Path(p).name for p in paths)
    return to_demo_set(recordings, robot, dt=dt, joint_map=joint_map, split_gap=split_gap,
                       estimate_controls=estimate_controls, source=source)  # fmt: skip


def _read(path: Path) -> tuple[list[str], list[list[str]], str]:
    """The header and the data rows of a CSV file."""
    where = str(path)
    check_size(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise DemoFileError(
            f"{where}: not a CSV text file: not UTF-8 ({error.reason} at byte {error.start})"
        ) from None
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip()), None)
    if start is None:
        raise DemoFileError(f"{where}: empty file; expected a header row naming the columns")
    first = lines[start].lstrip("#").strip()
    delimiter = next((d for d in (",", ";", "\t") if d in first), None)
    body = [line for line in lines[start + 1 :] if line.strip() and not line.startswith("#")]
    if len(body) > MAX_SAMPLES:
        raise DemoFileError(f"{where}: {len(body)} rows; at most {MAX_SAMPLES} are read")
    try:
        if delimiter is None:  # whitespace-separated, as numpy.savetxt writes by default
            header = first.split()
            rows = [line.split() for line in body]
        else:
            header = [name.strip() for name in next(csv.reader([first], delimiter=delimiter))]
            rows = list(csv.reader(io.StringIO("\n".join(body)), delimiter=delimiter))
    except csv.Error as error:
        raise DemoFileError(f"{where}: not a readable CSV file ({error})") from None
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise DemoFileError(
                f"{where}: data row {i + 1} has {len(row)} fields; the header has {len(header)}"
            )
    return header, rows, where


def _recordings(
    header: list[str],
    rows: list[list[str]],
    where: str,
    stem: str,
    dt: float | None,
    time: str | None,
    patterns: dict[str, str],
    demo_column: str | None,
    prefix: str,
) -> list[Recording]:
    columns = {name: i for i, name in enumerate(header) if name}
    time = time_name(list(columns), time, dt, where, "column")
    selected = {}
    for key in CHANNELS:
        found = match(header, patterns[key], where)
        if found:
            selected[key] = (tuple(found), [columns[name] for name in found.values()])
        elif key == "q":
            raise DemoFileError(
                f"{where}: no column matches the position pattern {patterns['q']!r}; columns: "
                f"{', '.join(header)}"
            )
    numbers = [i for _, indices in selected.values() for i in indices]
    numbers += [columns[time]] if time is not None else []
    values = _numbers(rows, sorted(set(numbers)), header, where)
    if demo_column is None:
        groups = {stem: np.arange(len(rows))}
    elif demo_column not in columns:
        raise DemoFileError(
            f"{where}: no demo-id column {demo_column!r}; columns: {', '.join(header)}"
        )
    else:
        ids = [row[columns[demo_column]].strip() for row in rows]
        groups = {}
        for k, demo in enumerate(ids):
            groups.setdefault(demo, []).append(k)
    recordings = []
    for name, index in groups.items():
        index = np.asarray(index, dtype=int)
        t = values[columns[time]][index] if time is not None else dt * np.arange(index.size)
        channels = {
            key: (joints, np.stack([values[i][index] for i in indices], axis=1))
            for key, (joints, indices) in selected.items()
        }
        label = where if demo_column is None else f"{where}: demo {name!r}"
        recordings.append(Recording(name if demo_column is None else prefix + name, label, t,
                                    channels))  # fmt: skip
    return recordings


def _numbers(rows: list[list[str]], indices: list[int], header: list[str], where: str) -> dict:
    """The numeric columns ``indices`` of the rows, by index."""
    out = {}
    for i in indices:
        column = np.empty(len(rows))
        for k, row in enumerate(rows):
            try:
                column[k] = float(row[i])
            except ValueError:
                raise DemoFileError(
                    f"{where}: data row {k + 1}, column {header[i]!r}: {row[i]!r} is not a number"
                ) from None
        out[i] = column
    return out
