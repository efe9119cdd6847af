"""Validation of the alignment's inputs, once at the boundary (STYLE.md section 8).

:func:`check_demos` turns the caller's demonstrations (arrays or objects with ``.q``, ``.v``,
``.t``) into :class:`DemoData`; the other checks read options (horizon, per-dimension scales,
the dynamics). Everything after them trusts the data.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ioc.align import timing
from ioc.errors import NonFiniteError, ShapeError, ValidationError
from ioc.types import Array


@dataclass
class DemoData:
    """The checked demonstrations."""

    q: list[Array]
    """Per demo, positions (N_k, n)."""
    v: list[Array] | None
    """Per demo, velocities (N_k, nv) when every demo has them, else None."""
    names: list[str]
    """Per demo, a label for messages ("demo 2 ('name')")."""
    period: float
    """Mean sample period over the demos (the time unit)."""

    @property
    def lengths(self) -> npt.NDArray[np.int64]:
        """Number of samples per demo (K,)."""
        return np.array([q.shape[0] for q in self.q])


def check_demos(
    demos: Sequence[Any], dt: float | None, velocity_size: int | None = None
) -> DemoData:
    """Validates the demonstrations (see :func:`ioc.align.align_demonstrations`).

    ``velocity_size`` is the expected number of velocity columns; None: as many as ``q``.
    """
    if isinstance(demos, np.ndarray) and demos.ndim == 2:
        demos = [demos]
    demos = list(demos)
    if len(demos) < 2:
        raise ValidationError(
            f"align_demonstrations needs at least two demonstrations; got {len(demos)}"
        )
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise ValidationError(f"dt must be a positive number; got {dt!r}")
    qs, vs, names, periods = [], [], [], []
    robots_seen: dict[str, str] = {}
    for k, demo in enumerate(demos):
        label = f"demo {k}" + (
            f" ({demo.name!r})" if isinstance(getattr(demo, "name", None), str) else ""
        )
        names.append(label)
        q, v, t = _read_demo(demo, label, qs[0].shape[1] if qs else None, names[0], velocity_size)
        periods.append(
            float(np.mean(np.diff(t))) if t is not None else (1.0 if dt is None else float(dt))
        )
        _check_robot(demo, label, robots_seen)
        qs.append(q)
        vs.append(v)
    use_v = all(v is not None for v in vs)
    return DemoData(q=qs, v=vs if use_v else None, names=names, period=float(np.mean(periods)))


def _read_demo(demo: Any, label: str, n: int | None, first: str, velocity_size: int | None):
    """Positions, velocities (or None) and times (or None) of one demo, checked."""
    if hasattr(demo, "q"):
        if demo.q is None:
            raise ValidationError(f"{label} has no joint configurations q")
        q = np.array(demo.q, dtype=float)
        v = None if getattr(demo, "v", None) is None else np.array(demo.v, dtype=float)
        t = getattr(demo, "t", None)
    else:
        q, v, t = np.array(demo, dtype=float), None, None
    if q.ndim != 2 or q.shape[0] < 2:
        raise ShapeError(f"{label} has shape {q.shape}; expected (N_k, n) with N_k >= 2")
    if n is not None and q.shape[1] != n:
        raise ShapeError(
            f"{label} has shape {q.shape}; expected (N_k, n) with n = {n} columns as {first}"
        )
    _check_finite(q, label, "positions")
    if v is not None:
        expected = (q.shape[0], q.shape[1] if velocity_size is None else velocity_size)
        if v.shape != expected:
            raise ShapeError(f"{label}: v has shape {v.shape}; expected (N_k, nv) = {expected}")
        _check_finite(v, label, "velocities")
    if t is not None:
        t = _check_times(np.asarray(t, dtype=float), q.shape[0], label)
    return q, v, t


def _check_finite(x: Array, label: str, what: str) -> None:
    if not np.all(np.isfinite(x)):
        rows = np.unique(np.nonzero(~np.isfinite(x))[0])
        raise NonFiniteError(f"{label} has non-finite {what} in rows {rows}")


def _check_times(t: Array, N: int, label: str) -> Array:
    if t.shape != (N,):
        raise ShapeError(f"{label}: t has shape {t.shape}; expected (N_k,) = ({N},)")
    if not np.all(np.isfinite(t)):
        raise NonFiniteError(f"{label} has non-finite time stamps")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ValidationError(
            f"{label}: time stamps are not strictly increasing at index {i} "
            f"(t[{i - 1}] = {t[i - 1]!r}, t[{i}] = {t[i]!r})"
        )
    return t


def _check_robot(demo: Any, label: str, robots_seen: dict[str, str]) -> None:
    robot = getattr(demo, "robot", None)
    if isinstance(robot, str):
        robots_seen.setdefault(robot, label)
        if len(robots_seen) > 1:
            (first, first_label), *_ = robots_seen.items()
            raise ValidationError(
                f"{label} is of robot {robot!r} but {first_label} of {first!r}: align "
                "demonstrations of one robot"
            )


def check_dynamics(dynamics: Any) -> None:
    """Raises TypeError unless ``dynamics`` looks like an ioc ``Dynamics``."""
    missing = [
        name for name in ("space", "nu", "dt", "step", "linearize") if not hasattr(dynamics, name)
    ]
    if missing:
        raise TypeError(
            f"dynamics must be an ioc Dynamics (space, nu, dt, step, linearize); "
            f"{type(dynamics).__name__} has no {', '.join(missing)}"
        )
    space = dynamics.space
    for name in ("nx", "ndx", "integrate", "difference"):
        if not hasattr(space, name):
            raise TypeError(f"dynamics.space must be a StateSpace; it has no {name}")
    if not (math.isfinite(dynamics.dt) and dynamics.dt > 0):
        raise ValidationError(f"dynamics.dt must be positive; got {dynamics.dt!r}")


def velocity_size(dynamics: Any) -> int | None:
    """Velocity columns expected of the demos: the space's ``nv``, or None (as many as q)."""
    space = getattr(dynamics, "space", None)
    return getattr(space, "nv", None) if dynamics is not None else None


def per_dim(value, default, n: int, name: str) -> Array:
    """``value`` as a non-negative (n,) array (a scalar is broadcast); None gives ``default``."""
    if value is None:
        return np.asarray(default, dtype=float).copy()
    array = (
        np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
        if np.ndim(value) == 0
        else np.asarray(value, dtype=float)
    )
    if array.shape != (n,) or not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValidationError(
            f"{name} must be a non-negative scalar or ({n},) array; got {value!r}"
        )
    return array


HORIZON_RATIO = 2.0
"""Default hidden steps per demo sample: a hidden clock twice as fine as the samples times
them to half a sample, and steps of 0 to 4 follow demos from standing still to twice the mean
pace (1.5 and steps 0-3 cost 30 % more RMSE on the development seeds of the benchmark)."""


def horizon_range(lengths: npt.NDArray[np.int64]) -> tuple[int, int]:
    """Feasible numbers of hidden steps, ``[ceil(max N_k / 2), 4 (min N_k - 1) + 1]``.

    Steps are at most ``timing.STEPS - 1``, and a demo is at most twice as slow as the hidden
    clock on average (it may pause).
    """
    largest = timing.STEPS - 1
    return int(-(-int(lengths.max()) // 2)), int(largest * (lengths.min() - 1) + 1)


def horizon(lengths: npt.NDArray[np.int64], value: int | None, names: list[str]) -> int:
    """The number H of hidden steps: ``value`` checked, or the default.

    The default is ``HORIZON_RATIO`` times the mean demo length, clipped to
    :func:`horizon_range`.
    """
    lo, hi = horizon_range(lengths)
    if lo > hi:
        k_long, k_short = int(lengths.argmax()), int(lengths.argmin())
        raise ValidationError(
            f"{names[k_long]} has {int(lengths.max())} samples and {names[k_short]} "
            f"{int(lengths.min())}: no horizon fits both with time-index steps of 0 to "
            f"{timing.STEPS - 1} (expected lengths within a factor of about "
            f"{2 * (timing.STEPS - 1)})"
        )
    if value is None:
        return int(min(max(round(HORIZON_RATIO * lengths.mean()), lo), hi))
    if int(value) != value or not lo <= value <= hi:
        raise ValidationError(
            f"horizon must be an integer in [{lo}, {hi}] for these demos; got {value!r}"
        )
    return int(value)


def window(value: int | None, default: int) -> int:
    """The half-width of the time-index band: ``value`` checked, or ``default``."""
    W = default if value is None else int(value)
    if W < 1:
        raise ValidationError(f"window must be a positive integer or None; got {value!r}")
    return W
