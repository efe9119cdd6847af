"""A set of demonstrations: an ordered, immutable collection of one robot's demonstrations
with the metadata of the file format (DESIGN.md section 4, :mod:`ioc.data.io`):
``DemoSet.load(path)`` and ``demo_set.save(path)``. The demonstrations themselves are
:class:`ioc.data.base.Demonstration`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import KW_ONLY, dataclass, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from ioc.data.base import Demonstration
from ioc.data.io import FORMAT, KEYS, VERSION, read_npz, write_npz
from ioc.errors import IOCError, ValidationError


@dataclass(frozen=True, eq=False, repr=False)
class DemoSet:
    """An ordered, immutable set of demonstrations of one robot, with the file metadata.

    Index by position (``demo_set[0]``, slices give a sub-set) or by name (``demo_set["a"]``).
    At construction the demonstrations are checked for consistency and normalised: every demo
    gets the set's ``robot``, and every demo with ``p`` and no frame the set's ``frame``; when
    the set's ``robot`` or ``frame`` is not given it is taken from the demonstrations.

    Raises:
        ValidationError: If names repeat, a demo is from another robot or observes another frame
            than the set's (the message names it), or a demo is not sampled at ``dt``.
        ShapeError: If demos disagree on nq, nv or nu (the message names both demos).
        TypeError: If an item is not a :class:`Demonstration`.
    """

    demos: tuple[Demonstration, ...]
    """The demonstrations, in order."""
    _: KW_ONLY
    robot: str | None = None
    """Registry name of the robot (required to save)."""
    frame: str | None = None
    """Frame whose positions the ``p`` keys are."""
    dt: float | None = None
    """Sampling step in seconds, when every demo is sampled uniformly at it."""
    units: str | Mapping[str, str] | None = None
    """Units of the arrays, e.g. ``"SI"`` (free text, or a mapping key -> unit)."""
    source: str | None = None
    """Where the demonstrations come from (free text)."""

    def __post_init__(self) -> None:
        demos = tuple(self.demos)
        for i, demo in enumerate(demos):
            if not isinstance(demo, Demonstration):
                raise TypeError(f"item {i} is a {type(demo).__name__}; expected a Demonstration")
        index: dict[str, int] = {}
        for i, demo in enumerate(demos):
            if demo.name in index:
                raise ValidationError(
                    f"duplicate demo name {demo.name!r} (positions {index[demo.name]} and {i})"
                )
            index[demo.name] = i
        robot = _common(demos, "robot", self.robot, lambda d: d.robot)
        frame = _common(demos, "frame", self.frame, lambda d: d.frame if d.p is not None else None)
        demos = tuple(
            replace(d, robot=robot, frame=frame if d.p is not None else None)
            if (d.robot != robot or (d.p is not None and d.frame != frame))
            else d
            for d in demos
        )
        for key in ("q", "v", "u"):
            first = next((d for d in demos if getattr(d, key) is not None), None)
            if first is not None:
                expected = getattr(first, key).shape[1]
                for demo in demos:
                    demo._check_columns(key, expected, f" as in demo {first.name!r}")
        dt = self.dt
        if dt is not None:
            dt = float(dt)
            if not (math.isfinite(dt) and dt > 0):
                raise ValidationError(f"dt must be a positive number of seconds; got {self.dt!r}")
            for demo in demos:
                _check_sampling(demo, dt)
        units = self.units
        if units is not None and not isinstance(units, str):
            units = MappingProxyType({str(k): str(v) for k, v in dict(units).items()})
        if self.source is not None and not isinstance(self.source, str):
            raise ValidationError(f"source must be a string; got {self.source!r}")
        object.__setattr__(self, "demos", demos)
        object.__setattr__(self, "robot", robot)
        object.__setattr__(self, "frame", frame)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "units", units)
        object.__setattr__(self, "_index", MappingProxyType(index))

    @classmethod
    def load(cls, path: str | os.PathLike) -> DemoSet:
        """Reads a demonstration set (DESIGN.md section 4) with ``allow_pickle=False``.

        Args:
            path: The ``.npz`` file.

        Returns:
            The set; each demo's robot is the file's robot and, when it has ``p``, its frame
            the file's frame.

        Raises:
            FileNotFoundError: If there is no such file.
            DemoFileError: If the file is not a demonstration set of format version 1 or its
                layout is wrong (a missing key names the demo and key).
            ShapeError, NonFiniteError, ValidationError: If a demo's arrays are invalid (all three
                are ``IOCError`` and ``ValueError``); messages start with the path and name the
                demo and key.
        """
        content = read_npz(path)
        meta, where = content.meta, str(path)
        try:
            demos = []
            for name in content.names:
                arrays = content.arrays[name]
                demos.append(
                    Demonstration(
                        name,
                        **{key: arrays.get(key) for key in KEYS},
                        frame=meta.get("frame") if "p" in arrays else None,
                        robot=meta["robot"],
                    )
                )
            return cls(
                demos,
                robot=meta["robot"],
                frame=meta.get("frame"),
                dt=meta.get("dt"),
                units=meta.get("units"),
                source=meta.get("source"),
            )
        except IOCError as error:  # ShapeError, NonFiniteError, ValidationError: say which file
            raise type(error)(f"{where}: {error}") from error

    def save(self, path: str | os.PathLike) -> None:
        """Writes the set atomically (temporary file, flush, ``fsync``, ``os.replace``).

        Args:
            path: Target file, written exactly there (no suffix is added).

        Raises:
            ValidationError: If the set has no robot name (the format requires one).
        """
        if self.robot is None:
            raise ValidationError(
                "cannot save a DemoSet without a robot name: the file format requires meta "
                "'robot'; build the set with robot=..."
            )
        arrays = {
            demo.name: {key: getattr(demo, key) for key in KEYS if getattr(demo, key) is not None}
            for demo in self.demos
        }
        write_npz(path, self.meta, self.names, arrays)

    @property
    def meta(self) -> dict:
        """The file metadata (a new dict): format, version, robot and the optional keys set."""
        meta: dict = {"format": FORMAT, "version": VERSION, "robot": self.robot}
        for key in ("frame", "dt", "units", "source"):
            value = getattr(self, key)
            if value is not None:
                meta[key] = value if isinstance(value, str | float) else dict(value)
        return meta

    @property
    def names(self) -> tuple[str, ...]:
        """Demo names, in order."""
        return tuple(demo.name for demo in self.demos)

    @property
    def nq(self) -> int | None:
        """Columns of the demos' ``q``, or None."""
        return _first_size(self.demos, "nq")

    @property
    def nv(self) -> int | None:
        """Columns of the demos' ``v``, or None."""
        return _first_size(self.demos, "nv")

    @property
    def nu(self) -> int | None:
        """Columns of the demos' ``u``, or None."""
        return _first_size(self.demos, "nu")

    def check_robot(self, robot: Any) -> DemoSet:
        """Checks that the demonstrations fit a robot.

        Args:
            robot: A ``robots.RobotModel`` (``name``, ``model``, ``nu``).

        Returns:
            self, for chaining (``DemoSet.load(path).check_robot(robot)``).

        Raises:
            ValidationError: If the set is for another robot, or a demo's frame is not in the model.
            ShapeError: If a demo's q, v or u columns differ from the robot's nq, nv or nu.
        """
        if self.robot is not None and self.robot != robot.name:
            same_urdf = self.robot.split("@")[0] == robot.name.split("@")[0]
            hint = (
                " (the same URDF robot with other joints: its locked joints, free_flyer or "
                "joint names differ)"
                if same_urdf and self.robot.startswith("urdf:")
                else ""
            )
            raise ValidationError(
                f"the demonstrations are for robot {self.robot!r}; got robot {robot.name!r}{hint}"
            )
        model = robot.model
        for demo in self.demos:
            for key, size in (("q", model.nq), ("v", model.nv), ("u", robot.nu)):
                demo._check_columns(key, size, f" for robot {robot.name!r}")
            if demo.frame is not None and not model.existFrame(demo.frame):
                raise ValidationError(
                    f"demo {demo.name!r}: frame {demo.frame!r} is not a frame of robot "
                    f"{robot.name!r}"
                )
        return self

    def __len__(self) -> int:
        return len(self.demos)

    def __iter__(self) -> Iterator[Demonstration]:
        return iter(self.demos)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, key: int | str | slice) -> Any:
        """A demo by position or name, or a sub-set (same metadata) for a slice."""
        if isinstance(key, str):
            if key not in self._index:
                raise KeyError(f"no demo named {key!r}; names: {', '.join(self.names)}")
            return self.demos[self._index[key]]
        if isinstance(key, slice):
            return replace(self, demos=self.demos[key])
        if isinstance(key, int | np.integer):
            return self.demos[key]
        raise TypeError(f"index a DemoSet by int, str or slice; got {type(key).__name__}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DemoSet):
            return NotImplemented
        return self.meta == other.meta and self.demos == other.demos

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        extra = "".join(
            f", {key}={getattr(self, key)!r}"
            for key in ("robot", "frame", "dt")
            if getattr(self, key) is not None
        )
        return f"DemoSet({len(self)} demos{extra})"


def _check_sampling(demo: Demonstration, dt: float) -> None:
    """Raises if ``demo.t`` is not a uniform grid of step ``dt`` (to rounding)."""
    steps = np.diff(demo.t)
    tol = 1e-9 * dt + 8 * np.finfo(float).eps * max(1.0, float(np.abs(demo.t).max()))
    off = np.flatnonzero(np.abs(steps - dt) > tol)
    if off.size:
        i = int(off[0])
        raise ValidationError(
            f"demo {demo.name!r}: key 't' is not sampled at dt = {dt} s "
            f"(t[{i + 1}] - t[{i}] = {float(steps[i])!r})"
        )


def _common(demos: tuple[Demonstration, ...], what: str, given: str | None, of: Any) -> str | None:
    """The set-level robot or frame: ``given`` (checked against the demos) or the demos' one."""
    if given is not None and (not isinstance(given, str) or not given):
        raise ValidationError(f"{what} must be a non-empty string; got {given!r}")
    owner = None  # the demo the value was taken from, when not given
    noun = "is from robot" if what == "robot" else "observes frame"
    for demo in demos:
        value = of(demo)
        if value is None:
            continue
        if given is None:
            given, owner = value, demo.name
        elif value != given:
            other = (
                f"the set's {what} is {given!r}"
                if owner is None
                else f"demo {owner!r} {noun} {given!r}"
            )
            raise ValidationError(
                f"demo {demo.name!r} {noun} {value!r} but {other}; a set holds one {what}"
            )
    return given


def _first_size(demos: Iterable[Demonstration], attribute: str) -> int | None:
    return next((getattr(d, attribute) for d in demos if getattr(d, attribute) is not None), None)
