"""Task-general features of a point-to-point motion of a frame: progress, approach, via regions.

Their parameters are the task's, given when the motion is planned (its start ``s`` and goal
``g``, a via region, an approach direction), never a recorded path. They depend on the phase
``phi_t = t / T`` of knot ``t`` of a horizon of ``T`` steps, so one feature serves every
horizon ("time-scaled"). Each is a residual feature (see :mod:`ioc.costs.base`) on the running
knots ``t = 0..T-1``,

    r_t = sqrt(b(phi_t)) A (p(q_t) - c(phi_t)),    phi = 0.5 sum_t ||r_t||^2_W,

with ``p(q)`` the world position of the frame, a constant matrix ``A`` (m, 3), a reference
point ``c(phi)`` and the box window ``b(phi) = 1`` for ``phi`` in ``[begin, end]``, else 0:

==================== =========================== ================================ ===========
feature              ``A``                       ``c(phi)``                       ``m``
==================== =========================== ================================ ===========
GoalProgress         ``e^T / L``                 ``s + sigma(phi) (g - s)``       1
LineDeviation        ``I - e e^T``               ``s``                            3
ApproachLine         ``I - d d^T``               ``g``                            3
ViaRegion            ``I``                       ``c``                            3
Lift                 ``u^T``                     ``s + sigma(phi) (g - s)``       1
                                                 ``+ h 4 phi (1 - phi) u``
ChordProfile         ``a^T / L``                 ``s + [a = e] sigma(phi) (g - s)``  1
                                                 ``+ L h beta(phi) a``
==================== =========================== ================================ ===========

with ``L = ||g - s||``, ``e = (g - s) / L``, the minimum-jerk profile
``sigma(phi) = 10 z^3 - 15 z^4 + 6 z^5`` of ``z = (phi - onset) / (offset - onset)`` clipped to
[0, 1] (Flash & Hogan 1985), the unit approach direction ``d`` and the unit "up" direction
``u``. ``GoalProgress`` is the time-scaled progress along the motion: the fraction of the
start-goal distance covered, against the minimum-jerk timing or a given one (``sigma`` sampled
at even phases, e.g. the demonstrations' mean progress). ``LineDeviation`` measures how far
the path strays from the straight line, ``ApproachLine`` how far it is from the line through the
goal along ``d`` near the end, ``ViaRegion`` how far from a via point during a phase window,
``Lift`` how far its height over the start-goal line is from a bump of height ``h``.
``ChordProfile`` measures one coordinate of the frame in the start-goal frame, in units of
``L`` (along ``a = e``: the progress; across, ``a = n`` or ``m``: the excursion), against the
minimum-jerk progress or zero, offset by a smooth bump ``h beta(phi)``; pairs of them with
opposite heights learn, through their weights, the timing and the shape of a motion relative to
its start and goal (see the class). The
residuals are linear in ``p``: the gradient ``J^T W r`` is exact and the Gauss-Newton Hessian is
exact in ``p`` (``J = sqrt(b) A dp/dq``, the frame's LOCAL_WORLD_ALIGNED linear Jacobian). The
frame kinematics are shared with the other kinematic features of the cost
(:class:`~ioc.costs.kinematics.KinematicsRequirement`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ioc.costs.kinematics import KinematicsRequirement, frame_index
from ioc.costs.residual import ResidualFeature, feature_weights
from ioc.errors import ValidationError
from ioc.types import Array, as_vector

MIN_LENGTH = 1e-9
"""Shortest start-goal distance or direction norm (m) that defines a direction."""


def minimum_jerk_profile(phases: npt.ArrayLike, onset: float = 0.0, offset: float = 1.0) -> Array:
    """``sigma = 10 z^3 - 15 z^4 + 6 z^5`` of ``z = (phi - onset) / (offset - onset)`` in [0, 1].

    Args:
        phases: Phases ``phi`` in [0, 1], any shape.
        onset: Phase at which the profile leaves 0.
        offset: Phase at which it reaches 1 (``> onset``).

    Returns:
        The profile, same shape as ``phases``.
    """
    z = np.clip((np.asarray(phases, dtype=float) - onset) / (offset - onset), 0.0, 1.0)
    return z**3 * (10.0 - 15.0 * z + 6.0 * z**2)


class _PhaseFeature(ResidualFeature):
    """``r_t = sqrt(b(phi_t)) A (p(q_t) - c(phi_t))`` at the running knots (module docstring).

    Subclasses call :meth:`_setup` and implement :meth:`_reference`.
    """

    def _setup(self, model: pin.Model, frame: str | int, A: Array, window, name: str) -> None:
        begin, end = (float(v) for v in window)
        if not (0.0 <= begin < end <= 1.0):
            raise ValidationError(f"window must satisfy 0 <= begin < end <= 1; got {window}")
        self.model, self.frame_id = model, frame_index(model, frame)
        self.window = (begin, end)
        self._A = np.array(A, dtype=float).reshape(-1, 3)
        self._A.setflags(write=False)
        self.weights = feature_weights(None, self._A.shape[0])
        self.name = name
        self.nx, self.ndx = model.nq + model.nv, 2 * model.nv
        self._x_columns = slice(0, model.nv)
        self._requirement = KinematicsRequirement(model, frozenset({self.frame_id}))
        self.requirements = (self._requirement,)

    def _reference(self, phases: Array) -> Array:
        """``c(phi)`` at the given phases, (n, 3)."""
        raise NotImplementedError

    def _grid(self, T: int) -> tuple[Array, Array]:
        """``sqrt(b)`` (T,) and ``c`` (T, 3) at the running knots of a horizon of ``T`` steps.

        They depend on ``T`` only, and a solver evaluates one horizon many times: the last
        horizon's are kept.
        """
        cached = getattr(self, "_grid_cache", None)
        if cached is None or cached[0] != T:
            phases = np.arange(T) / T
            begin, end = self.window
            root_b = ((phases >= begin) & (phases <= end)).astype(float)
            cached = (T, root_b, np.array(self._reference(phases), dtype=float))
            self._grid_cache = cached
        return cached[1], cached[2]

    def _residual(self, xs, us, rows, cache, jacobians):
        root_b, reference = self._grid(us.shape[0])
        root_b, reference = root_b[rows], reference[rows]
        kin = cache.get(self._requirement.key)
        r = root_b[:, None] * ((kin.position(self.frame_id)[rows] - reference) @ self._A.T)
        if not jacobians:
            return r, None, None
        Jp = kin.jacobian(self.frame_id)[rows, :3]  # (n, 3, nv)
        return r, root_b[:, None, None] * (self._A @ Jp), None


class GoalProgress(_PhaseFeature):
    """Progress along the start-goal line against the minimum-jerk timing or a given one.

    ``r_t = e . (p_t - s) / L - sigma(phi_t)`` in the phase window (module docstring).

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        start: ``s`` (3,), world coordinates (m).
        goal: ``g`` (3,), at least ``MIN_LENGTH`` from ``s``.
        onset: Phase at which the reference timing starts to move.
        offset: Phase at which it arrives (``> onset``).
        window: Phase interval ``(begin, end)`` where the feature is active.
        timing: The reference progress ``sigma`` at ``n >= 2`` even phases ``0, 1 / (n - 1),
            ..., 1``, linear in between (for example the demonstrations' mean progress, the
            fraction of their own start-goal distance covered); None: the minimum-jerk profile
            from ``onset`` to ``offset``.
        name: Feature name; ``"goal_progress"`` by default.

    Raises:
        ValidationError: If the start and goal coincide, a phase is out of range, or ``timing``
            is not a finite vector of at least 2 samples or comes with an onset or offset.
        ValueError: If the model has no such frame.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str | int,
        start: npt.ArrayLike,
        goal: npt.ArrayLike,
        *,
        onset: float = 0.0,
        offset: float = 1.0,
        window: tuple[float, float] = (0.0, 1.0),
        timing: npt.ArrayLike | None = None,
        name: str | None = None,
    ) -> None:
        self.start, self.goal = _point(start, "start"), _point(goal, "goal")
        self.timing = None if timing is None else _timing(timing)
        if self.timing is not None and (onset, offset) != (0.0, 1.0):
            raise ValidationError("give GoalProgress a timing or an onset and offset, not both")
        chord = self.goal - self.start
        length = float(np.linalg.norm(chord))
        if length < MIN_LENGTH:
            raise ValidationError(f"start and goal coincide ({self.start}); progress is undefined")
        if not (0.0 <= onset < offset <= 1.0):
            raise ValidationError(f"need 0 <= onset < offset <= 1; got {onset}, {offset}")
        self.onset, self.offset = float(onset), float(offset)
        self._setup(model, frame, chord / length**2, window, name or "goal_progress")

    def _reference(self, phases: Array) -> Array:
        if self.timing is None:
            sigma = minimum_jerk_profile(phases, self.onset, self.offset)
        else:
            sigma = np.interp(phases, np.linspace(0.0, 1.0, self.timing.size), self.timing)
        return self.start + sigma[:, None] * (self.goal - self.start)


class LineDeviation(_PhaseFeature):
    """Distance of the frame from the straight start-goal line, ``r_t = (I - e e^T)(p_t - s)``.

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        start: ``s`` (3,) (m).
        goal: ``g`` (3,), at least ``MIN_LENGTH`` from ``s``.
        window: Phase interval ``(begin, end)`` where the feature is active.
        name: Feature name; ``"line_deviation"`` by default.

    Raises:
        ValidationError: If the start and goal coincide or the window is out of range.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str | int,
        start: npt.ArrayLike,
        goal: npt.ArrayLike,
        *,
        window: tuple[float, float] = (0.0, 1.0),
        name: str | None = None,
    ) -> None:
        self.start, self.goal = _point(start, "start"), _point(goal, "goal")
        e = _unit(self.goal - self.start, "goal - start")
        self._setup(model, frame, np.eye(3) - np.outer(e, e), window, name or "line_deviation")

    def _reference(self, phases: Array) -> Array:
        return np.broadcast_to(self.start, (phases.size, 3))


class ApproachLine(_PhaseFeature):
    """Distance from the line through the goal along the approach direction, near the end.

    ``r_t = (I - d d^T)(p_t - g)`` in the window, by default the last 30% of the motion.

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        goal: ``g`` (3,) (m).
        direction: Approach direction (3,), normalised here (the sign does not matter).
        window: Phase interval ``(begin, end)`` where the feature is active.
        name: Feature name; ``"approach_line"`` by default.

    Raises:
        ValidationError: If ``direction`` is zero or the window is out of range.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str | int,
        goal: npt.ArrayLike,
        direction: npt.ArrayLike,
        *,
        window: tuple[float, float] = (0.7, 1.0),
        name: str | None = None,
    ) -> None:
        self.goal = _point(goal, "goal")
        self.direction = _unit(_point(direction, "direction"), "direction")
        d = self.direction
        self._setup(model, frame, np.eye(3) - np.outer(d, d), window, name or "approach_line")

    def _reference(self, phases: Array) -> Array:
        return np.broadcast_to(self.goal, (phases.size, 3))


class ViaRegion(_PhaseFeature):
    """Distance to a via point during a phase window, ``r_t = p_t - c``.

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        center: ``c`` (3,) (m).
        window: Phase interval ``(begin, end)`` in which the frame should be near ``c``.
        name: Feature name; ``"via_region"`` by default.

    Raises:
        ValidationError: If the window is out of range.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str | int,
        center: npt.ArrayLike,
        *,
        window: tuple[float, float],
        name: str | None = None,
    ) -> None:
        self.center = _point(center, "center")
        self._setup(model, frame, np.eye(3), window, name or "via_region")

    def _reference(self, phases: Array) -> Array:
        return np.broadcast_to(self.center, (phases.size, 3))


class Lift(_PhaseFeature):
    """Height over the start-goal line against a bump of height ``h``.

    ``r_t = u . (p_t - s - sigma(phi_t)(g - s)) - h 4 phi_t (1 - phi_t)``: with ``h = 0`` it
    keeps the height on the minimum-jerk line, with ``h > 0`` it lifts the frame by up to ``h``
    in mid-motion. Two of them with heights ``h_1``, ``h_2`` and weights ``w_1``, ``w_2`` sum to
    one of height ``(w_1 h_1 + w_2 h_2) / (w_1 + w_2)`` (plus a constant): learning their weights
    learns the lift.

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        start: ``s`` (3,) (m).
        goal: ``g`` (3,) (m).
        height: ``h`` (m).
        up: The "up" direction ``u`` (3,), normalised here; world z by default.
        window: Phase interval ``(begin, end)`` where the feature is active.
        name: Feature name; ``"lift"`` by default.

    Raises:
        ValidationError: If ``up`` is zero or the window is out of range.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str | int,
        start: npt.ArrayLike,
        goal: npt.ArrayLike,
        *,
        height: float,
        up: npt.ArrayLike = (0.0, 0.0, 1.0),
        window: tuple[float, float] = (0.0, 1.0),
        name: str | None = None,
    ) -> None:
        self.start, self.goal = _point(start, "start"), _point(goal, "goal")
        if not np.isfinite(height):
            raise ValidationError(f"height must be finite; got {height!r}")
        self.height = float(height)
        self.up = _unit(_point(up, "up"), "up")
        self._setup(model, frame, self.up, window, name or "lift")

    def _reference(self, phases: Array) -> Array:
        sigma = minimum_jerk_profile(phases)[:, None]
        bump = (4.0 * self.height * phases * (1.0 - phases))[:, None]
        return self.start + sigma * (self.goal - self.start) + bump * self.up


CHORD_AXES = ("along", "normal", "side")
"""The axes of the start-goal frame: ``e``, ``n`` (``up`` made normal to ``e``), ``m = e x n``."""


class ChordProfile(_PhaseFeature):
    """One coordinate of the frame in the start-goal frame, against a reference bump.

    With ``L = ||g - s||``, ``e = (g - s) / L``, ``n`` the part of ``up`` normal to ``e``
    (normalised) and ``m = e x n``, the residual on axis ``a`` (one of them) is

        r_t = a . (p_t - s) / L - ref(phi_t),  ref = [a = e] sigma(phi) + h beta(phi),

    with the minimum-jerk profile ``sigma`` and the bump ``beta(phi) = cos^2(pi (phi - c) / (2
    w))`` for ``|phi - c| < w`` (0 elsewhere; 1 at its centre ``c``). Along the chord it compares
    the progress with the minimum-jerk timing advanced by ``h`` at phase ``c``; across, the
    excursion (a fraction of ``L``) with a bump of height ``h``. Everything is relative to the
    start and goal, so the feature means the same for every task. Two of them with heights
    ``+h`` and ``-h`` and weights ``w_+``, ``w_-`` sum (up to a constant) to one of height
    ``h (w_+ - w_-) / (w_+ + w_-)``: learning the weights of such pairs at several centres learns
    a timing and a shape, as a sum of bumps, that transfer to a new start and goal.

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        start: ``s`` (3,) (m).
        goal: ``g`` (3,), at least ``MIN_LENGTH`` from ``s``.
        axis: ``"along"``, ``"normal"`` or ``"side"`` (:data:`CHORD_AXES`).
        height: ``h``, a fraction of ``L`` (along: of the progress).
        center: ``c``, the phase of the bump's top.
        width: ``w > 0``, its half-width in phase.
        up: The direction ``n`` is taken from (3,); world z by default. For planar motions in
            the plane z = 0, ``"side"`` is the in-plane normal.
        window: Phase interval ``(begin, end)`` where the feature is active.
        name: Feature name; ``"chord_<axis>"`` by default.

    Raises:
        ValidationError: If the start and goal coincide, ``up`` is along the chord, the axis is
            unknown, the height is not finite, the width not positive, or the window is out of
            range.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str | int,
        start: npt.ArrayLike,
        goal: npt.ArrayLike,
        *,
        axis: str = "along",
        height: float = 0.0,
        center: float = 0.5,
        width: float = 0.5,
        up: npt.ArrayLike = (0.0, 0.0, 1.0),
        window: tuple[float, float] = (0.0, 1.0),
        name: str | None = None,
    ) -> None:
        self.start, self.goal = _point(start, "start"), _point(goal, "goal")
        if axis not in CHORD_AXES:
            raise ValidationError(f"axis must be one of {', '.join(CHORD_AXES)}; got {axis!r}")
        if not (np.isfinite(height) and np.isfinite(center)):
            raise ValidationError(f"height and center must be finite; got {height!r}, {center!r}")
        if not (np.isfinite(width) and width > 0):
            raise ValidationError(f"width must be positive; got {width!r}")
        chord = self.goal - self.start
        self.length = float(np.linalg.norm(chord))
        e = _unit(chord, "goal - start")
        up = _unit(_point(up, "up"), "up")
        n = _unit(up - (up @ e) * e, "the part of up normal to goal - start")
        self.axis, self.height = axis, float(height)
        self.center, self.width = float(center), float(width)
        self.direction = {"along": e, "normal": n, "side": np.cross(e, n)}[axis]
        self.direction.setflags(write=False)
        self._setup(model, frame, self.direction / self.length, window, name or f"chord_{axis}")

    def bump(self, phases: npt.ArrayLike) -> Array:
        """``beta(phi)`` at the given phases (class docstring)."""
        z = (np.asarray(phases, dtype=float) - self.center) / self.width
        return np.where(np.abs(z) < 1.0, np.cos(0.5 * np.pi * z) ** 2, 0.0)

    def _reference(self, phases: Array) -> Array:
        offset = self.length * self.height * self.bump(phases)[:, None] * self.direction
        if self.axis == "along":
            offset = offset + minimum_jerk_profile(phases)[:, None] * (self.goal - self.start)
        return self.start + offset


def _timing(value: npt.ArrayLike) -> Array:
    try:
        timing = np.array(value, dtype=float)
    except (TypeError, ValueError):
        timing = None
    if timing is None or timing.ndim != 1 or timing.size < 2 or not np.all(np.isfinite(timing)):
        raise ValidationError(f"timing must be a finite vector of >= 2 samples; got {value!r:.80}")
    timing.setflags(write=False)
    return timing


def _point(value: npt.ArrayLike, name: str) -> Array:
    point = as_vector(value, 3, name)
    point.setflags(write=False)
    return point


def _unit(vector: Array, name: str) -> Array:
    norm = float(np.linalg.norm(vector))
    if norm < MIN_LENGTH:
        raise ValidationError(f"{name} has norm {norm:.3g}; expected a direction")
    return vector / norm
