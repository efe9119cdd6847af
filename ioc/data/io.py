"""The demonstration-set file: an ``.npz`` archive in the format of DESIGN.md section 4.

Layout (readable with ``numpy.load(path, allow_pickle=False)``: no entry may hold Python objects):

- ``meta``: a string holding a JSON object ``{"format": "ioc-demos", "version": 1, "robot":
  "<registry name>"}`` with the optional keys ``frame`` (str), ``dt`` (seconds, > 0), ``units``
  (str, or an object of str) and ``source`` (str); no other keys;
- ``names``: 1-D string array of the demonstration names, unique, in order;
- for each name ``N``: ``N/t`` and ``N/q`` and/or ``N/p``; optionally ``N/v`` and ``N/u``; no
  other keys.

This module checks the container (read by :class:`ioc.npz.Archive`: regular files only, stored
or deflated entries, every ``.npy`` header checked before its data, inflation bounded, no
pickle): ``meta`` and ``names`` first, so that a file that is not a demo set is refused before
its other entries are read, then the format string and version, the types in ``meta``, the
names, which keys exist and that every entry is a real numeric array. Shapes, finiteness and
monotone time are the business of :class:`~ioc.data.base.Demonstration`, which names the demo
and key.
Writing is atomic: the archive goes to a temporary file in the target's directory, is flushed
to disk and renamed over the target, so a failure midway leaves any previous file intact.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ioc.errors import IOCError
from ioc.files import write_atomic
from ioc.npz import Archive

FORMAT = "ioc-demos"
"""Value of ``meta["format"]``."""
VERSION = 1
"""The format version this module reads and writes."""
KEYS = ("t", "q", "v", "u", "p")
"""Per-demo keys, in the order they are written."""
META_KEYS = ("format", "version", "robot", "frame", "dt", "units", "source")
"""Every key allowed in ``meta``; the first three are required."""


class DemoFileError(IOCError, ValueError):
    """A file is not a valid demonstration set (wrong format, version or layout)."""


@dataclass(frozen=True)
class DemoFile:
    """The checked content of a demonstration-set file."""

    meta: dict
    """The parsed ``meta`` object (format, version, robot and the optional keys present)."""
    names: tuple[str, ...]
    """Demo names, in file order."""
    arrays: dict[str, dict[str, np.ndarray]]
    """Per demo name, its arrays by key (``"t"``, ``"q"``, ...), as stored."""


def check_meta(meta: Mapping, where: str = "meta") -> dict:
    """Checks a ``meta`` mapping against the format.

    Args:
        meta: The mapping (as parsed from JSON or about to be written).
        where: Prefix of error messages (the file name when reading).

    Returns:
        A new dict without the optional keys whose value is None.

    Raises:
        DemoFileError: If the format or version differ, a required key is missing, a key is
            unknown or a value has the wrong type.
    """
    if not isinstance(meta, Mapping):
        raise DemoFileError(f"{where}: meta is a JSON {type(meta).__name__}; expected an object")
    fmt = meta.get("format")
    if fmt != FORMAT:
        raise DemoFileError(
            f"{where}: meta format is {fmt!r}; expected {FORMAT!r} (not a demonstration set)"
        )
    version = meta.get("version")
    if type(version) is not int or version != VERSION:
        raise DemoFileError(
            f"{where}: meta version is {version!r}; this reader supports version {VERSION}"
        )
    unknown = [key for key in meta if key not in META_KEYS]
    if unknown:
        raise DemoFileError(
            f"{where}: unknown meta key {unknown[0]!r}; allowed keys: {', '.join(META_KEYS)}"
        )
    out = {key: value for key, value in meta.items() if value is not None}
    robot = out.get("robot")
    if not isinstance(robot, str) or not robot:
        raise DemoFileError(f"{where}: meta robot is {robot!r}; expected a robot name (str)")
    for key in ("frame", "source"):
        if key in out and not isinstance(out[key], str):
            raise DemoFileError(f"{where}: meta {key} is {out[key]!r}; expected a string")
    if "dt" in out:
        dt = out["dt"]
        if not (_is_number(dt) and math.isfinite(float(dt)) and dt > 0):
            raise DemoFileError(f"{where}: meta dt is {dt!r}; expected a positive number (s)")
    if "units" in out:
        units = out["units"]
        if not (
            isinstance(units, str)
            or (
                isinstance(units, Mapping)
                and all(isinstance(k, str) and isinstance(v, str) for k, v in units.items())
            )
        ):
            raise DemoFileError(
                f"{where}: meta units is {units!r}; expected a string or an object of strings"
            )
    return out


def read_npz(path: str | os.PathLike) -> DemoFile:
    """Reads and checks the container of a demonstration-set file.

    Args:
        path: The ``.npz`` file.

    Returns:
        The checked :class:`DemoFile`.

    Raises:
        FileNotFoundError: If there is no such file.
        DemoFileError: If the file is not an ``.npz`` archive or is truncated or corrupt, an
            entry holds Python objects or declares more data than it holds, ``meta`` or
            ``names`` are malformed, or a demo's keys are missing or unknown.
    """
    where = os.fspath(path)
    meta, names, stored = _read_entries(path, where)
    arrays: dict[str, dict[str, np.ndarray]] = {}
    for name in names:
        demo = {key: stored.pop(f"{name}/{key}") for key in KEYS if f"{name}/{key}" in stored}
        if "t" not in demo:
            raise DemoFileError(f"{where}: demo {name!r}: missing key {name + '/t'!r}")
        if "q" not in demo and "p" not in demo:
            raise DemoFileError(
                f"{where}: demo {name!r}: missing key {name + '/q'!r} "
                f"(a demo needs q, or p for task-space positions)"
            )
        for key, value in demo.items():
            if value.dtype.kind not in "fiu":
                raise DemoFileError(
                    f"{where}: demo {name!r}: key {key!r} has dtype {value.dtype}; "
                    "expected a real numeric array"
                )
        arrays[name] = demo
    return DemoFile(meta=meta, names=names, arrays=arrays)


def write_npz(
    path: str | os.PathLike,
    meta: Mapping,
    names: Sequence[str],
    arrays: Mapping[str, Mapping[str, np.ndarray]],
) -> None:
    """Writes a demonstration-set file atomically.

    The archive is written to a temporary file next to ``path``, flushed and ``fsync``-ed, then
    renamed over ``path`` with ``os.replace``; on any error the temporary file is removed and a
    previous file at ``path`` is left as it was. The file is written exactly at ``path`` (no
    ``.npz`` suffix is appended, unlike ``numpy.savez``).

    Args:
        path: Target file.
        meta: Checked with :func:`check_meta`; None values are dropped.
        names: Demo names, unique.
        arrays: Per name, arrays by key (``t`` and ``q`` or ``p`` required).

    Raises:
        DemoFileError: If ``meta``, the names or the keys do not follow the format.
    """
    meta = check_meta(meta, "meta to write")
    names = tuple(names)
    _check_names(names, "names to write")
    entries: dict[str, np.ndarray] = {
        "meta": np.array(json.dumps(meta, sort_keys=True)),
        "names": np.array(names, dtype=str) if names else np.zeros(0, dtype="<U1"),
    }
    for name in names:
        demo = arrays[name]
        unknown = [key for key in demo if key not in KEYS]
        if unknown:
            raise DemoFileError(f"demo {name!r}: unknown key {unknown[0]!r}; keys are {KEYS}")
        if "t" not in demo or ("q" not in demo and "p" not in demo):
            raise DemoFileError(f"demo {name!r}: needs key 't' and key 'q' or 'p'")
        for key in KEYS:
            if key in demo:
                entries[f"{name}/{key}"] = np.asarray(demo[key])
    write_atomic(path, lambda handle: np.savez(handle, **entries))


def _is_number(value: object) -> bool:
    """Whether ``value`` is an int or float (not a bool) that converts to a float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        float(value)
    except OverflowError:  # an int beyond the float range
        return False
    return True


def _parse_meta(stored: dict[str, np.ndarray], where: str) -> object:
    if "meta" not in stored:
        raise DemoFileError(f"{where}: missing entry 'meta' (not a demonstration set)")
    raw = stored.pop("meta")
    if raw.shape not in ((), (1,)) or raw.dtype.kind != "U":
        raise DemoFileError(
            f"{where}: entry 'meta' has dtype {raw.dtype} and shape {raw.shape}; expected a "
            "JSON string"
        )
    try:
        return json.loads(str(raw.reshape(())[()]))
    except (ValueError, RecursionError) as error:  # JSONDecodeError, too many digits, nesting
        raise DemoFileError(f"{where}: entry 'meta' is not valid JSON ({error})") from None


def _parse_names(stored: dict[str, np.ndarray], where: str) -> tuple[str, ...]:
    if "names" not in stored:
        raise DemoFileError(f"{where}: missing entry 'names'")
    raw = stored.pop("names")
    if raw.ndim != 1 or (raw.size and raw.dtype.kind != "U"):
        raise DemoFileError(
            f"{where}: entry 'names' has dtype {raw.dtype} and shape {raw.shape}; expected a "
            "1-D array of strings"
        )
    names = tuple(str(name) for name in raw)
    _check_names(names, where)
    return names


def _check_names(names: tuple[str, ...], where: str) -> None:
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if not isinstance(name, str) or not name:
            raise DemoFileError(f"{where}: demo name at position {i} is {name!r}; expected text")
        if name in seen:
            raise DemoFileError(
                f"{where}: duplicate demo name {name!r} (positions {seen[name]} and {i})"
            )
        seen[name] = i


def _read_entries(path: str | os.PathLike, where: str) -> tuple[dict, tuple, dict]:
    """The checked meta, the names and every other entry by name (without ``.npy``).

    ``meta`` and ``names`` are read and checked first, so that a file that is not a demo set,
    or holds entries the names do not explain, is refused before anything else is read.
    """
    with Archive(path, DemoFileError) as archive:
        stored = {key: archive.read(key) for key in ("meta", "names") if key in archive.members}
        meta = check_meta(_parse_meta(stored, where), where)
        names = _parse_names(stored, where)
        expected = {f"{name}/{key}" for name in names for key in KEYS} | {"meta", "names"}
        extra = [key for key in archive.members if key not in expected]
        if extra:
            raise DemoFileError(
                f"{where}: unexpected entry {extra[0]!r}; entries are meta, names and "
                f"N/{{{','.join(KEYS)}}} for each name N in names"
            )
        for key in archive.members:
            if key not in stored:
                stored[key] = archive.read(key)
    return meta, names, stored
