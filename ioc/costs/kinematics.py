"""Frame kinematics of Pinocchio models over whole horizons, shared among features.

Notation: ``p(q)``, ``R(q)``, ``M(q) = (R, p)`` are the world position, rotation and placement of a
frame; ``J(q)`` (6, nv) is its LOCAL_WORLD_ALIGNED frame Jacobian (``dp = J[:3] dq``, world angular
velocity ``J[3:] dq``). Pinocchio's Jacobians are taken with respect to tangent perturbations of
``q``, so free-flyers and continuous joints need no extra chain rule.

Each kinematic feature declares a :class:`KinematicsRequirement` (frames, frame velocities,
running and/or terminal knots); the requirements of one model are merged into one
:class:`KinematicsEvaluator` (part of a feature set's data), which makes ONE Pinocchio call per
needed knot: ``computeJointJacobians``, for values too, and kept for derivatives at the same
configurations (a solver's accepted trial), or, when a frame velocity is needed,
``forwardKinematics(q, v)`` / ``computeForwardKinematicsDerivatives`` followed by
``getFrameVelocity`` / ``getFrameVelocityDerivatives``. It copies the parent-joint placements and
the joint Jacobians into stacked arrays and forms the frames' placements and Jacobians for all
knots at once (a :class:`Kinematics` record).

:func:`frame_positions` is the plain forward map of one frame along a path, for plots, data
conversion and viewers.
"""

from __future__ import annotations

import functools
from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ioc import native
from ioc.costs import _kernels
from ioc.errors import ShapeError
from ioc.types import Array

__all__ = [
    "Kinematics",
    "KinematicsEvaluator",
    "KinematicsRequirement",
    "frame_index",
    "frame_positions",
]


@dataclass(frozen=True, eq=False)
class KinematicsRequirement:
    """Frames (and frame velocities) of one model that a feature needs at some knots.

    Args:
        model: The Pinocchio model.
        frames: Frame indices whose placements (and Jacobians) are needed.
        velocities: ``(frame index, reference frame)`` pairs whose spatial velocities (and their
            derivatives) are needed.
        running: Needed at the running knots ``0..T-1``.
        terminal: Needed at the final knot ``T``.
    """

    model: pin.Model
    frames: frozenset[int] = frozenset()
    velocities: frozenset[tuple[int, pin.ReferenceFrame]] = frozenset()
    running: bool = True
    terminal: bool = False

    @property
    def key(self) -> Hashable:
        """One kinematics pass per model object."""
        return ("kinematics", id(self.model))

    def merge(self, other: KinematicsRequirement) -> KinematicsRequirement:
        """Returns the union of the frames, velocities and knots of both requirements."""
        return KinematicsRequirement(
            self.model,
            self.frames | other.frames,
            self.velocities | other.velocities,
            self.running or other.running,
            self.terminal or other.terminal,
        )

    def build(self) -> KinematicsEvaluator:
        """Returns an evaluator with its own ``pinocchio.Data``."""
        return KinematicsEvaluator(self)

    @functools.cached_property
    def layout(self) -> FrameLayout:
        """The frames' parent joints, placements in them and supporting columns (computed once)."""
        model = self.model
        frames = tuple(sorted(self.frames))
        parents = [model.frames[f].parentJoint for f in frames]
        joints = tuple(sorted(set(parents)))
        placements = [model.frames[f].placement for f in frames]
        # Columns of the joints supporting each frame (others belong to other branches).
        support = np.zeros((len(frames), model.nv))
        for s, joint in enumerate(parents):
            for j in model.supports[joint][1:]:
                start = model.joints[j].idx_v
                support[s, start : start + model.joints[j].nv] = 1.0
        return FrameLayout(
            frames=frames,
            velocities=tuple(sorted(self.velocities, key=lambda p: (p[0], int(p[1])))),
            joints=joints,
            frame_joint=np.array([joints.index(j) for j in parents], dtype=int),
            iRf=np.array([M.rotation for M in placements]).reshape(-1, 3, 3),
            ipf=np.array([M.translation for M in placements]).reshape(-1, 3),
            support=support,
        )


@dataclass(frozen=True, eq=False)
class FrameLayout:
    """What a kinematics pass needs to know of its frames, fixed by the model and the frames."""

    frames: tuple[int, ...]
    velocities: tuple[tuple[int, pin.ReferenceFrame], ...]
    joints: tuple[int, ...]
    """The frames' parent joints, sorted."""
    frame_joint: Array
    """Each frame's slot in ``joints``."""
    iRf: Array
    ipf: Array
    """The frames' placements in their parent joints, (n_frames, 3, 3) and (n_frames, 3)."""
    support: Array
    """1 on the velocity columns of the joints supporting each frame, (n_frames, nv)."""


def _views(data: pin.Data, joints: tuple[int, ...]) -> tuple[Array, list[tuple[int, Array, Array]]]:
    return data.J, [
        (k, data.oMi[j].translation, data.oMi[j].rotation) for k, j in enumerate(joints)
    ]


_LIVE_VIEWS: dict[bool, bool] = {}


def _views_are_live(model: pin.Model, with_joints: bool) -> bool:
    """Whether numpy views of ``data.J`` (and ``data.oMi``) follow later Pinocchio calls.

    A property of the bindings, not of the model: checked once per process (and per whether
    joint placements are viewed), on the first model that needs it.
    """
    if with_joints not in _LIVE_VIEWS:
        data = model.createData()
        joints = (model.njoints - 1,) if with_joints else ()
        J, views = _views(data, joints)
        rng = np.random.default_rng(0)
        live = True
        for _ in range(2):
            q = pin.integrate(model, pin.neutral(model), rng.uniform(-1.0, 1.0, model.nv))
            pin.computeJointJacobians(model, data, q)
            fresh_J, fresh_views = _views(data, joints)
            live = live and np.array_equal(J, fresh_J)
            for (_, p, R), (_, p1, R1) in zip(views, fresh_views, strict=True):
                live = live and np.array_equal(p, p1) and np.array_equal(R, R1)
        _LIVE_VIEWS[with_joints] = live
    return _LIVE_VIEWS[with_joints]


@dataclass(frozen=True)
class Kinematics:
    """Stacked kinematics of one trajectory; rows of knots that were not needed are zero."""

    frame_slot: dict[int, int]
    """Index of each frame in the second axis of the frame arrays."""
    velocity_slot: dict[tuple[int, pin.ReferenceFrame], int]
    """Index of each (frame, reference frame) pair in the velocity arrays."""
    positions: Array
    """World positions of the frames, (T + 1, n_frames, 3)."""
    rotations: Array
    """World rotations of the frames, (T + 1, n_frames, 3, 3)."""
    jacobians: Array | None
    """LOCAL_WORLD_ALIGNED frame Jacobians (linear rows ``dp/dq``, then angular), (T + 1,
    n_frames, 6, nv); None in values-only evaluations (except where they come free)."""
    velocities: Array | None
    """Spatial velocities (linear, angular), (T + 1, n_velocities, 6); None if none needed."""
    velocity_dq: Array | None = None
    """Their derivatives with respect to ``q`` (tangent), (T + 1, n_velocities, 6, nv)."""
    velocity_dv: Array | None = None
    """Their derivatives with respect to ``v``, (T + 1, n_velocities, 6, nv)."""

    def position(self, frame: int) -> Array:
        """World positions of a frame, (T + 1, 3) (a view)."""
        return self.positions[:, self.frame_slot[frame]]

    def rotation(self, frame: int) -> Array:
        """World rotations of a frame, (T + 1, 3, 3) (a view)."""
        return self.rotations[:, self.frame_slot[frame]]

    def jacobian(self, frame: int) -> Array:
        """LOCAL_WORLD_ALIGNED Jacobians of a frame, (T + 1, 6, nv) (a view)."""
        assert self.jacobians is not None, "jacobians of a values-only evaluation"
        return self.jacobians[:, self.frame_slot[frame]]


class KinematicsEvaluator:
    """Runs one Pinocchio kinematics pass per needed knot for the frames of a requirement.

    The per-knot loop makes one Pinocchio call (``forwardKinematics``, ``computeJointJacobians``
    or ``computeForwardKinematicsDerivatives``) and copies the joint placements ``oMi`` of the
    frames' parent joints and the joint Jacobians ``data.J`` (WORLD) through numpy views of the
    Pinocchio data, which stay valid across calls (checked once at construction; per-knot getters
    otherwise). Frame placements and LOCAL_WORLD_ALIGNED frame Jacobians are then formed for all
    knots at once: ``oMf = oMi iMf``, and the columns of the frame's supporting joints of
    ``[[I, -[p_f]], [0, I]] data.J``. Frame velocities use Pinocchio's getters per knot.
    """

    def __init__(self, requirement: KinematicsRequirement) -> None:
        self.requirement = requirement
        model = self.model = requirement.model
        self._data = model.createData()
        layout = requirement.layout
        self._frames, self._velocities = layout.frames, layout.velocities
        self._joints, self._frame_joint = layout.joints, layout.frame_joint
        self._iRf, self._ipf, self._support = layout.iRf, layout.ipf, layout.support
        self._frame_slot = {f: s for s, f in enumerate(self._frames)}
        self._velocity_slot = {p: s for s, p in enumerate(self._velocities)}
        self._zero = np.zeros(model.nv)
        self._live = _views_are_live(model, bool(self._joints))
        self._last: tuple | None = None  # see _joint_kinematics

    def _views(self) -> tuple[Array, list[tuple[int, Array, Array]]]:
        return _views(self._data, self._joints)

    def _knots(self, T: int) -> range:
        running, terminal = self.requirement.running, self.requirement.terminal
        return range(0 if running else T, T + 1 if terminal else T)

    def evaluate(self, xs: Array, us: Array, *, derivatives: bool) -> Kinematics:
        """Placements (and Jacobians, velocities and their derivatives) at the needed knots."""
        nq, nv = self.model.nq, self.model.nv
        N, G, nj = xs.shape[0], len(self._velocities), len(self._joints)
        knots = self._knots(N - 1)
        qs, vs = xs[:, :nq], xs[:, nq:]
        V = np.zeros((N, G, 6)) if G else None
        dVq = np.zeros((N, G, 6, nv)) if G and derivatives else None
        dVv = np.zeros((N, G, 6, nv)) if G and derivatives else None
        # Only Pinocchio calls and copies into stacked arrays in the per-knot loops.
        if not (G or not self._live or nj != 1):
            return self._joint_kinematics(qs, knots)
        joint_p, joint_R = np.zeros((N, nj, 3)), np.zeros((N, nj, 3, 3))
        J = np.zeros((N, 6, nv)) if derivatives else None
        self._general_loop(knots, qs, vs, derivatives, J, joint_p, joint_R, V, dVq, dVv)
        positions, rotations, jacobians = self._frames_from_joints(knots, joint_p, joint_R, J)
        return Kinematics(
            self._frame_slot, self._velocity_slot, positions, rotations, jacobians, V, dVq, dVv
        )

    def _joint_kinematics(self, qs: Array, knots: range) -> Kinematics:
        """The common case (one parent joint, no velocities) in the tightest loop.

        Placements and Jacobians come from one ``computeJointJacobians`` per knot, Jacobians
        included even for values: a solver evaluates the cost of a trial trajectory and, once it
        accepts it, the derivatives at the same configurations, which then reuse this evaluation
        (kept until the next one).
        """
        # The same bits give the same kinematics: a bytes key is exact and cheaper than a compare.
        needed = np.ascontiguousarray(qs[knots.start : knots.stop]).tobytes()
        last = self._last
        if last is not None and last[0] == qs.shape[0] and last[1] == needed:
            return last[2]
        model, data = self.model, self._data
        N, nv = qs.shape[0], model.nv
        joint_p, joint_R, J = np.zeros((N, 1, 3)), np.zeros((N, 1, 3, 3)), np.zeros((N, 6, nv))
        p_out, R_out = joint_p[:, 0], joint_R[:, 0]
        compiled = native.kernels()
        if compiled is not None:  # the loop below in one call
            compiled.joint_kinematics(
                model, data, np.ascontiguousarray(qs), knots.start, knots.stop, self._joints[0],
                J, p_out, R_out,
            )  # fmt: skip
        else:
            J_view, ((_, p_view, R_view),) = self._views()
            joint_jacobians = pin.computeJointJacobians
            for t in knots:
                joint_jacobians(model, data, qs[t])
                J[t] = J_view
                p_out[t] = p_view
                R_out[t] = R_view
        frames = self._frames_from_joints(knots, joint_p, joint_R, J)
        kinematics = Kinematics(self._frame_slot, self._velocity_slot, *frames, None)
        self._last = (N, needed, kinematics)
        return kinematics

    def _general_loop(
        self,
        knots: range,
        qs: Array,
        vs: Array,
        derivatives: bool,
        J: Array | None,
        joint_p: Array,
        joint_R: Array,
        V: Array | None,
        dVq: Array | None,
        dVv: Array | None,
    ) -> None:
        model, data = self.model, self._data
        velocity_items = tuple(enumerate(self._velocities))
        velocity, velocity_derivatives = pin.getFrameVelocity, pin.getFrameVelocityDerivatives
        J_view, joint_views = self._views()
        for t in knots:
            if velocity_items and derivatives:  # also fills data.J
                pin.computeForwardKinematicsDerivatives(model, data, qs[t], vs[t], self._zero)
            elif velocity_items:
                pin.forwardKinematics(model, data, qs[t], vs[t])
            elif derivatives:
                pin.computeJointJacobians(model, data, qs[t])
            else:
                pin.forwardKinematics(model, data, qs[t])
            if not self._live:
                J_view, joint_views = self._views()
            if J is not None:
                J[t] = J_view
            for k, p, R in joint_views:
                joint_p[t, k] = p
                joint_R[t, k] = R
            for s, (f, rf) in velocity_items:
                V[t, s] = velocity(model, data, f, rf).vector
                if dVq is not None:
                    dVq[t, s], dVv[t, s] = velocity_derivatives(model, data, f, rf)

    def _frames_from_joints(
        self, knots: range, joint_p: Array, joint_R: Array, J: Array | None
    ) -> tuple[Array, Array, Array | None]:
        N, F, nv = joint_p.shape[0], len(self._frames), self.model.nv
        positions, rotations = np.zeros((N, F, 3)), np.zeros((N, F, 3, 3))
        jacobians = np.zeros((N, F, 6, nv)) if J is not None else None
        if F:
            _kernels.frames_from_joints(
                knots.start, knots.stop, joint_p, joint_R,
                J if J is not None else np.zeros((0, 6, nv)), self._frame_joint, self._ipf,
                self._iRf, self._support, positions, rotations,
                jacobians if jacobians is not None else np.zeros((0, F, 6, nv)),
            )  # fmt: skip
        return positions, rotations, jacobians


def frame_index(model: pin.Model, frame: str | int) -> int:
    """The index of a frame given by name or index.

    Raises:
        ValueError: If the model has no such frame; the message lists its frames.
    """
    if isinstance(frame, str):
        if model.existFrame(frame):
            return model.getFrameId(frame)
    elif 0 <= int(frame) < model.nframes:
        return int(frame)
    known = ", ".join(f.name for f in model.frames)
    raise ValueError(f"the model has no frame {frame!r}; its frames are: {known}")


def frame_positions(model: pin.Model, frame: str | int, qs: npt.ArrayLike) -> Array:
    """World positions of a frame along a configuration path (forward kinematics).

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        qs: Configurations (K, nq), or states (K, nq + nv) whose first nq columns are used.

    Returns:
        Positions (K, 3).

    Raises:
        ValueError: If the model has no such frame.
        ShapeError: If ``qs`` has fewer than nq columns.
    """
    frame_id = frame_index(model, frame)
    qs = np.asarray(qs, dtype=float)
    if qs.ndim != 2 or qs.shape[1] < model.nq:
        raise ShapeError(f"qs has shape {qs.shape}; expected (K, nq) with nq = {model.nq}")
    data = model.createData()
    out = np.empty((qs.shape[0], 3))
    for k, q in enumerate(qs[:, : model.nq]):
        pin.framesForwardKinematics(model, data, q)
        out[k] = data.oMf[frame_id].translation
    return out
