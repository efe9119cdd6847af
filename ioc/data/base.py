"""Demonstrations: recorded or synthetic motions, one by one and as a set.

A :class:`Demonstration` holds ``K`` samples at strictly increasing times ``t`` (K,) in seconds:
the joint configuration ``q`` (K, nq) and velocity ``v`` (K, nv) in Pinocchio's conventions, the
controls ``u`` (K - 1, nu), ``u[k]`` applied on ``[t[k], t[k + 1])``, and the positions ``p``
(K, 3) of one frame in the world (a task-space observation, for which ``q`` may be missing).
Every key but ``t`` is optional; a demonstration has ``q`` or ``p``.

Their set, :class:`ioc.data.demoset.DemoSet`, has its own module.

Configurations may live on a manifold (continuous joints store ``(cos, sin)``, free-flyers a
quaternion). Methods that difference or interpolate ``q`` take an optional Pinocchio model and
then work in the tangent space (``pinocchio.difference``, ``pinocchio.interpolate``); without a
model they treat ``q`` as a vector, which is right only when ``nq == nv`` and every joint is
Euclidean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ioc.data.io import KEYS
from ioc.errors import NonFiniteError, ShapeError, ValidationError
from ioc.types import Array, Trajectory

_COLUMNS = {"q": "nq", "v": "nv", "u": "nu", "p": "3"}
"""Symbol of the column count of each 2-D key, for error messages."""


@dataclass(frozen=True, eq=False, repr=False)
class Demonstration:
    """One demonstration: sampled times with joint and/or task-space observations.

    Arrays are stored as read-only float64 copies. Two demonstrations are equal when their names,
    frames, robots and arrays are (exactly) equal.

    Raises:
        ShapeError: If an array does not have the shape of its key (messages name the demo, the
            key and the expected shape).
        NonFiniteError: If an array holds NaN or infinite values.
        ValidationError: If ``t`` is not strictly increasing, there is neither ``q`` nor ``p``,
            ``frame`` is given without ``p``, or the name is empty.
    """

    name: str
    """Name of the demonstration, unique within a :class:`DemoSet`."""
    t: Array
    """Sample times in seconds (K,), strictly increasing, K >= 2."""
    q: Array | None = None
    """Joint configurations (K, nq), or None for a task-space-only demonstration."""
    v: Array | None = None
    """Joint velocities (K, nv), or None."""
    u: Array | None = None
    """Controls (K - 1, nu), ``u[k]`` held on ``[t[k], t[k + 1])``, or None."""
    p: Array | None = None
    """World positions (K, 3) of ``frame``, or None."""
    frame: str | None = None
    """Name of the frame whose positions ``p`` are; only with ``p``."""
    robot: str | None = None
    """Registry name of the robot (``robots.load(robot)``), or None."""

    def __post_init__(self) -> None:
        name = self.name
        if not isinstance(name, str) or not name:
            raise ValidationError(f"a demonstration name must be a non-empty string; got {name!r}")
        t = _as_array(name, "t", self.t, 1, "(K,)")
        K = t.shape[0]
        if K < 2:
            raise ShapeError(
                f"demo {name!r}: key 't' has shape {t.shape}; expected (K,) with K >= 2 samples"
            )
        _check_finite(name, "t", t)
        decreasing = np.flatnonzero(np.diff(t) <= 0)
        if decreasing.size:
            i = int(decreasing[0]) + 1
            raise ValidationError(
                f"demo {name!r}: key 't' is not strictly increasing at index {i} "
                f"(t[{i - 1}] = {float(t[i - 1])!r}, t[{i}] = {float(t[i])!r})"
            )
        object.__setattr__(self, "t", t)
        for key in ("q", "v", "u", "p"):
            value = getattr(self, key)
            if value is None:
                continue
            rows = K - 1 if key == "u" else K
            label = f"({'K - 1' if key == 'u' else 'K'}, {_COLUMNS[key]})"
            array = _as_array(name, key, value, 2, f"{label} = ({rows}, {_COLUMNS[key]})")
            if array.shape[0] != rows or (key == "p" and array.shape[1] != 3):
                columns = 3 if key == "p" else _COLUMNS[key]
                raise ShapeError(
                    f"demo {name!r}: key {key!r} has shape {array.shape}; "
                    f"expected {label} = ({rows}, {columns})"
                )
            _check_finite(name, key, array)
            object.__setattr__(self, key, array)
        if self.q is None and self.p is None:
            raise ValidationError(
                f"demo {name!r}: needs key 'q' (joint configurations) or key 'p' "
                "(task-space positions)"
            )
        if self.frame is not None:
            if not isinstance(self.frame, str) or not self.frame:
                raise ValidationError(
                    f"demo {name!r}: frame must be a frame name; got {self.frame!r}"
                )
            if self.p is None:
                raise ValidationError(
                    f"demo {name!r}: frame {self.frame!r} given without key 'p' (the frame "
                    "names the frame whose positions p are)"
                )
        if self.robot is not None and (not isinstance(self.robot, str) or not self.robot):
            raise ValidationError(
                f"demo {name!r}: robot must be a registry name; got {self.robot!r}"
            )

    @property
    def K(self) -> int:
        """Number of samples."""
        return self.t.shape[0]

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` in seconds."""
        return float(self.t[-1] - self.t[0])

    @property
    def nq(self) -> int | None:
        """Columns of ``q``, or None without ``q``."""
        return None if self.q is None else self.q.shape[1]

    @property
    def nv(self) -> int | None:
        """Columns of ``v``, or None without ``v``."""
        return None if self.v is None else self.v.shape[1]

    @property
    def nu(self) -> int | None:
        """Columns of ``u``, or None without ``u``."""
        return None if self.u is None else self.u.shape[1]

    def states(self, model: Any = None) -> Array:
        """Joint states ``x = (q, v)`` at every sample.

        When ``v`` is missing it is estimated from ``q`` by finite differences in the tangent
        space: with ``d_k = difference(q_k, q_{k+1})`` (``pinocchio.difference`` when a model is
        given, ``q_{k+1} - q_k`` otherwise) and steps ``h_k = t_{k+1} - t_k``, interior samples
        take the three-point derivative of a non-uniform grid (second order),
        ``v_k = (h_{k-1} d_k / h_k + h_k d_{k-1} / h_{k-1}) / (h_{k-1} + h_k)``,
        and the two ends the one-sided ``d_0 / h_0`` and ``d_{K-2} / h_{K-2}``. Without a model
        the estimate has ``nq`` columns.

        Args:
            model: A ``pinocchio.Model``, or an object holding one as ``.model``
                (``robots.RobotModel``, ``MultibodySpace``); optional. When given, the columns
                of ``q`` and ``v`` are checked against its ``nq`` and ``nv``.

        Returns:
            A new array (K, nq + nv).

        Raises:
            ValidationError: If the demonstration has no ``q``.
            ShapeError: If ``q`` or ``v`` do not match the model.
        """
        q = self._require("q", "states need joint configurations")
        pin_model = _pinocchio_model(model)
        if pin_model is not None:
            self._check_columns("q", pin_model.nq, " for the model")
            self._check_columns("v", pin_model.nv, " for the model")
        v = self.v if self.v is not None else self._estimate_velocity(pin_model)
        return np.concatenate((q, v), axis=1)

    def to_trajectory(self, model: Any = None) -> Trajectory:
        """The demonstration as a :class:`~ioc.types.Trajectory` of ``K - 1`` control steps.

        Args:
            model: As in :meth:`states` (used to check sizes and, when ``v`` is missing, to
                estimate it).

        Returns:
            ``Trajectory(xs=states(model), us=u)``: xs (K, nq + nv), us (K - 1, nu).

        Raises:
            ValidationError: If ``q`` or ``u`` is missing.
        """
        us = self._require("u", "a trajectory needs controls")
        return Trajectory(self.states(model), us)

    def resample(self, dt: float, model: Any = None) -> Demonstration:
        """The demonstration on the uniform grid ``t[0], t[0] + dt, ...`` up to ``t[-1]``.

        The grid holds every whole step that fits in the duration (it ends before ``t[-1]``
        when the duration is not a multiple of ``dt``). ``q`` is interpolated linearly in the
        tangent space (``pinocchio.interpolate``) when a model is given, else linearly as a
        vector; ``v`` and ``p`` linearly; ``u`` is held (zero-order hold): the new control of
        ``[s_j, s_j + dt)`` is the old control of the interval containing ``s_j``.

        Args:
            dt: New sampling step in seconds, > 0.
            model: A ``pinocchio.Model`` or an object holding one as ``.model``; optional.

        Returns:
            A new demonstration with the same name, frame and robot.

        Raises:
            ValidationError: If ``dt`` is not positive or exceeds the duration.
        """
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise ValidationError(
                f"demo {self.name!r}: dt must be a positive number of seconds; got {dt!r}"
            )
        t, K = self.t, self.K
        # Tolerate rounding in the number of steps: a duration of 10 dt minus 1 ulp has 10 steps.
        n = int(math.floor(self.duration / dt + 1e-9)) + 1
        if n < 2:
            raise ValidationError(
                f"demo {self.name!r}: dt = {dt} s exceeds the duration {self.duration} s; "
                "the resampled demonstration would have fewer than 2 samples"
            )
        s = t[0] + dt * np.arange(n)
        at = np.minimum(s, t[-1])
        i = np.clip(np.searchsorted(t, at, side="right") - 1, 0, K - 2)
        alpha = np.clip((at - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)

        def linear(a: Array | None) -> Array | None:
            if a is None:
                return None
            return a[i] + alpha[:, None] * (a[i + 1] - a[i])

        pin_model = _pinocchio_model(model)
        if self.q is not None and pin_model is not None:
            self._check_columns("q", pin_model.nq, " for the model")
            q = np.array(
                [
                    pin.interpolate(pin_model, self.q[a], self.q[a + 1], w)
                    for a, w in zip(i, alpha, strict=True)
                ]
            )
        else:
            q = linear(self.q)
        u = None
        if self.u is not None:
            hold = np.clip(np.searchsorted(t, at[:-1], side="right") - 1, 0, K - 2)
            u = self.u[hold]
        return Demonstration(
            self.name, s, q, linear(self.v), u, linear(self.p), frame=self.frame, robot=self.robot
        )

    def _require(self, key: str, why: str) -> Array:
        value = getattr(self, key)
        if value is None:
            raise ValidationError(f"demo {self.name!r}: key {key!r} is missing; {why}")
        return value

    def _check_columns(self, key: str, expected: int, origin: str = "") -> None:
        """Raises a ShapeError if ``key`` is present with other than ``expected`` columns."""
        value = getattr(self, key)
        if value is None or value.shape[1] == expected:
            return
        rows, label = (self.K - 1, "K - 1") if key == "u" else (self.K, "K")
        raise ShapeError(
            f"demo {self.name!r}: key {key!r} has shape {value.shape}; expected "
            f"({label}, {_COLUMNS[key]}) = ({rows}, {expected}){origin}"
        )

    def _estimate_velocity(self, model: pin.Model | None) -> Array:
        q, t = self.q, self.t
        if model is None:
            d = np.diff(q, axis=0)
        else:
            d = np.array([pin.difference(model, q[k], q[k + 1]) for k in range(self.K - 1)])
        h = np.diff(t)[:, None]
        v = np.empty((self.K, d.shape[1]))
        v[0] = d[0] / h[0]
        v[-1] = d[-1] / h[-1]
        hm, hp = h[:-1], h[1:]
        v[1:-1] = (hm * d[1:] / hp + hp * d[:-1] / hm) / (hm + hp)
        return v

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Demonstration):
            return NotImplemented
        same_labels = (self.name, self.frame, self.robot) == (other.name, other.frame, other.robot)
        return same_labels and all(_same(getattr(self, k), getattr(other, k)) for k in KEYS)

    __hash__ = None  # type: ignore[assignment]  # equality compares arrays

    def __repr__(self) -> str:
        parts = [repr(self.name), f"K={self.K}", f"duration={self.duration:.4g} s"]
        parts += [
            f"{key}={getattr(self, key).shape}"
            for key in KEYS[1:]
            if getattr(self, key) is not None
        ]
        parts += [
            f"{key}={getattr(self, key)!r}" for key in ("frame", "robot") if getattr(self, key)
        ]
        return f"Demonstration({', '.join(parts)})"


def _as_array(name: str, key: str, value: npt.ArrayLike, ndim: int, expected: str) -> Array:
    """A read-only float64 copy of ``value`` with ``ndim`` dimensions."""
    try:
        array = np.asarray(value)
        if array.dtype.kind not in "fiuO":  # not bool, complex, str: float() would accept them
            raise TypeError(f"dtype {array.dtype}; expected real numbers")
        array = np.array(array, dtype=float)
    except (TypeError, ValueError, OverflowError) as error:
        raise ValidationError(
            f"demo {name!r}: key {key!r} is not a real numeric array ({error})"
        ) from None
    if array.ndim != ndim:
        raise ShapeError(f"demo {name!r}: key {key!r} has shape {array.shape}; expected {expected}")
    array.setflags(write=False)
    return array


def _check_finite(name: str, key: str, array: Array) -> None:
    if not np.isfinite(array).all():
        rows = np.unique(np.nonzero(~np.isfinite(array))[0])
        raise NonFiniteError(f"demo {name!r}: key {key!r} has non-finite entries in rows {rows}")


def _pinocchio_model(model: Any) -> pin.Model | None:
    if model is None or isinstance(model, pin.Model):
        return model
    inner = getattr(model, "model", None)
    if isinstance(inner, pin.Model):
        return inner
    raise TypeError(
        f"model must be a pinocchio.Model or hold one as .model; got {type(model).__name__}"
    )


def _same(a: Array | None, b: Array | None) -> bool:
    if a is None or b is None:
        return a is b
    return a.shape == b.shape and bool(np.array_equal(a, b))
