"""Features of Pinocchio models: state and posture regularization, frame tasks, limits, obstacles.

Notation as in :mod:`ioc.costs.base` and :mod:`ioc.dynamics.multibody`: ``x = (q, v)``, tangent
perturbations ``(dq, dv)``, ``ndx = 2 nv``; ``p(q)``, ``R(q)``, ``M(q) = (R, p)`` are the world
position, rotation and placement of a frame; ``J(q)`` (6, nv) is its LOCAL_WORLD_ALIGNED frame
Jacobian (``dp = J[:3] dq``, world angular velocity ``J[3:] dq``) and ``J_l = R^T J`` (blockwise)
its LOCAL one, so that ``M(q (+) dq) = M(q) exp6(J_l dq)`` to first order. Pinocchio's Jacobians
are already taken with respect to tangent perturbations of ``q``, so free-flyers and continuous
joints need no extra chain rule. Every feature is ``phi = 0.5 ||r||^2_W`` with a diagonal ``W``
(ones by default), exact gradient ``J_r^T W r`` and Gauss-Newton Hessian ``J_r^T W J_r``:

=================== ============================================== ===========================
feature             residual ``r``                                 Jacobian ``J_r`` (on ``q``)
=================== ============================================== ===========================
StateRegularization ``x (-) x_ref`` (ndx,)                         ``d difference / d x1``
Posture             ``q (-) q_ref`` (nv,)                          ``dDifference`` on ``q``
FramePosition       ``p(q) - p_target`` (3,)                       ``J[:3]``
FrameOrientation    ``log3(R_target^T R(q))`` (3,)                 ``Jlog3 J_l[3:]``
FramePlacement      ``log6(M_target^-1 M(q))`` (6,)                ``Jlog6 J_l``
FrameVelocity       ``v_frame(q, v) - v_ref`` (6,)                 Pinocchio's derivatives
JointLimits         ``max(0, q - ub') + min(0, q - lb')``          0 or 1 per coordinate
SphereObstacle      ``rho(radius + margin - ||p_f - c||)`` (F,)    chain rule through ``rho``
=================== ============================================== ===========================

``FramePlacement``, ``FrameOrientation`` and ``FrameVelocity`` follow Crocoddyl's
``ResidualModelFramePlacement``, ``ResidualModelFrameRotation`` and ``ResidualModelFrameVelocity``.
``log3``, ``log6`` and their Jacobians are evaluated for the whole horizon at once with Pinocchio's
formulas (:func:`log3`, :func:`jlog3`, :func:`log6`, :func:`jlog6`).

Kinematics are shared: each kinematic feature declares a :class:`KinematicsRequirement` (frames,
frame velocities, running and/or terminal knots); the requirements of one model are merged into
one :class:`KinematicsEvaluator`, which makes ONE Pinocchio call per needed knot:
``computeJointJacobians``, for values too, and kept for derivatives at the same configurations
(a solver's accepted trial), or, when a frame velocity is needed, ``forwardKinematics(q, v)`` /
``computeForwardKinematicsDerivatives`` followed by ``getFrameVelocity`` /
``getFrameVelocityDerivatives``. It copies the parent-joint placements
and the joint Jacobians into stacked arrays and forms the frames' placements and Jacobians for all
knots at once (a :class:`Kinematics` record); all further arithmetic is batched numpy or the
compiled kernels of :mod:`ioc.costs._kernels`.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ioc.costs.base import (
    CostDerivatives,
    EvaluationCache,
    ResidualFeature,
    add_diagonal,
    add_gauss_newton,
    default_name,
    feature_weights,
)
from ioc.spaces.multibody import MultibodySpace
from ioc.spaces import EuclideanSpace, StateSpace
from ioc.types import Array, as_matrix, as_vector

_NO_LIMIT = 1e6
"""Position limits at or beyond this magnitude are "no limit" (URDFs write "none" as huge)."""

_TAYLOR = 1e-2
"""Below this rotation angle (rad) the log maps use Taylor series: their truncation error is
below 1e-13 there, while the closed forms lose about eps / angle^2 to cancellation."""

_NEAR_PI = np.pi - 1e-4
"""Above this angle the rotation axis is recovered by Pinocchio's log3 (per knot, rare)."""

_MIN_DISTANCE = 1e-12
"""Distance below which a frame is taken to sit at an obstacle centre (direction undefined)."""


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
    n_frames, 6, nv); None in values-only evaluations."""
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
        self._frames = tuple(sorted(requirement.frames))
        self._velocities = tuple(sorted(requirement.velocities, key=lambda p: (p[0], int(p[1]))))
        self._frame_slot = {f: s for s, f in enumerate(self._frames)}
        self._velocity_slot = {p: s for s, p in enumerate(self._velocities)}
        self._zero = np.zeros(model.nv)
        parents = [model.frames[f].parentJoint for f in self._frames]
        self._joints = tuple(sorted(set(parents)))
        self._frame_joint = np.array([self._joints.index(j) for j in parents], dtype=int)
        placements = [model.frames[f].placement for f in self._frames]
        self._iRf = np.array([M.rotation for M in placements]).reshape(-1, 3, 3)
        self._ipf = np.array([M.translation for M in placements]).reshape(-1, 3)
        # Columns of the joints supporting each frame (others belong to other branches).
        self._support = np.zeros((len(self._frames), model.nv))
        for s, joint in enumerate(parents):
            for j in model.supports[joint][1:]:
                start = model.joints[j].idx_v
                self._support[s, start : start + model.joints[j].nv] = 1.0
        self._full_support = bool(self._support.all())
        self._live = self._views_are_live()
        self._last: tuple | None = None  # see _joint_kinematics

    def _views(self) -> tuple[Array, list[tuple[int, Array, Array]]]:
        data = self._data
        joints = [
            (k, data.oMi[j].translation, data.oMi[j].rotation) for k, j in enumerate(self._joints)
        ]
        return data.J, joints

    def _views_are_live(self) -> bool:
        """Whether numpy views of ``data.J`` and ``data.oMi`` follow later Pinocchio calls."""
        model, data = self.model, self._data
        J, joints = self._views()
        rng = np.random.default_rng(0)
        for _ in range(2):
            q = pin.integrate(model, pin.neutral(model), rng.uniform(-1.0, 1.0, model.nv))
            pin.computeJointJacobians(model, data, q)
            fresh_J, fresh_joints = self._views()
            if not np.array_equal(J, fresh_J):
                return False
            for (_, p, R), (_, p1, R1) in zip(joints, fresh_joints, strict=True):
                if not (np.array_equal(p, p1) and np.array_equal(R, R1)):
                    return False
        return True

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
        if G or not self._live or nj != 1:
            joint_p, joint_R = np.zeros((N, nj, 3)), np.zeros((N, nj, 3, 3))
            J = np.zeros((N, 6, nv)) if derivatives else None
            self._general_loop(knots, qs, vs, derivatives, J, joint_p, joint_R, V, dVq, dVv)
        else:
            joint_p, joint_R, J = self._joint_kinematics(qs, knots)
            J = J if derivatives else None
        positions, rotations, jacobians = self._frames_from_joints(
            slice(knots.start, knots.stop), joint_p, joint_R, J
        )
        return Kinematics(
            self._frame_slot, self._velocity_slot, positions, rotations, jacobians, V, dVq, dVv
        )

    def _joint_kinematics(self, qs: Array, knots: range) -> tuple[Array, Array, Array]:
        """The common case (one parent joint, no velocities) in the tightest loop.

        Placements of the parent joint (N, 1, 3), (N, 1, 3, 3) and joint Jacobians (N, 6, nv)
        come from one ``computeJointJacobians`` per knot, Jacobians included even for values: a
        solver evaluates the cost of a trial trajectory and, once it accepts it, the derivatives
        at the same configurations, which then reuse this pass (kept until the next one).
        """
        needed = qs[knots.start : knots.stop]
        last = self._last
        if last is not None and last[0] == qs.shape[0] and np.array_equal(last[1], needed):
            return last[2:]
        model, data = self.model, self._data
        N, nv = qs.shape[0], model.nv
        joint_p, joint_R, J = np.zeros((N, 1, 3)), np.zeros((N, 1, 3, 3)), np.zeros((N, 6, nv))
        J_view, ((_, p_view, R_view),) = self._views()
        p_out, R_out = joint_p[:, 0], joint_R[:, 0]
        joint_jacobians = pin.computeJointJacobians
        for t in knots:
            joint_jacobians(model, data, qs[t])
            J[t] = J_view
            p_out[t] = p_view
            R_out[t] = R_view
        self._last = (N, needed.copy(), joint_p, joint_R, J)
        return joint_p, joint_R, J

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
        self, rows: slice, joint_p: Array, joint_R: Array, J: Array | None
    ) -> tuple[Array, Array, Array | None]:
        N, F, nv = joint_p.shape[0], len(self._frames), self.model.nv
        positions, rotations = np.zeros((N, F, 3)), np.zeros((N, F, 3, 3))
        jacobians = np.zeros((N, F, 6, nv)) if J is not None else None
        if F == 0:
            return positions, rotations, jacobians
        Rj = joint_R[rows][:, self._frame_joint]  # (n, F, 3, 3)
        p = (Rj @ self._ipf[..., None])[..., 0] + joint_p[rows][:, self._frame_joint]
        positions[rows] = p
        rotations[rows] = Rj @ self._iRf
        if J is not None:
            Jf = J[rows][:, None]  # (n, 1 or F, 6, nv), WORLD
            if not self._full_support:
                Jf = Jf * self._support[None, :, None, :]
            # The velocity of the point p_f is v_O + w x p_f = v_O - [p_f] w.
            jacobians[rows, :, 3:] = Jf[:, :, 3:]
            jacobians[rows, :, :3] = Jf[:, :, :3] + _skew(-p) @ Jf[:, :, 3:]
        return positions, rotations, jacobians


class _KinematicFeature(ResidualFeature):
    """A residual feature that reads frame kinematics from the shared evaluation."""

    def _setup(
        self,
        model: pin.Model,
        frames: Sequence[int],
        terminal: bool,
        velocities: Sequence[tuple[int, pin.ReferenceFrame]] = (),
    ) -> None:
        self.model = model
        self.terminal = bool(terminal)
        self.nx, self.ndx = model.nq + model.nv, 2 * model.nv
        self._nv = model.nv
        self._x_columns = slice(0, model.nv) if not velocities else None
        self._requirement = KinematicsRequirement(
            model,
            frozenset(frames),
            frozenset(velocities),
            running=not self.terminal,
            terminal=self.terminal,
        )
        self.requirements = (self._requirement,)

    def _kinematics(self, cache: EvaluationCache) -> Kinematics:
        return cache.get(self._requirement.key)


class StateRegularization(ResidualFeature):
    """State regularization ``0.5 ||x (-) x_ref||^2_W``: ``r = space.difference(x_ref, x)``.

    On a Euclidean space (``space.euclidean`` or :class:`~ioc.spaces.EuclideanSpace`) this is
    ``x - x_ref`` with identity Jacobian and no per-knot work; on a ``MultibodySpace`` the
    configuration part is Pinocchio's ``difference`` with ``dDifference`` in one per-knot loop;
    on any other space the space's ``difference`` and ``difference_jacobians`` are called per knot.

    Args:
        space: The state space.
        reference: ``x_ref`` (nx,).
        weights: ``W`` (ndx,); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"state_regularization"`` (``..._terminal``) by default.
    """

    def __init__(
        self,
        space: StateSpace,
        reference: npt.ArrayLike,
        weights: npt.ArrayLike | None = None,
        *,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        self.space = space
        self.nx, self.ndx = space.nx, space.ndx
        self.reference = as_vector(reference, space.nx, "reference")
        self.reference.setflags(write=False)
        self.weights = feature_weights(weights, space.ndx)
        self.terminal = bool(terminal)
        self.name = name or default_name("state_regularization", self.terminal)
        self._euclidean = _is_euclidean(space)
        self._configuration = (
            _ConfigurationDifference(space.model, self.reference[: space.nq])
            if isinstance(space, MultibodySpace) and not self._euclidean
            else None
        )

    def _residual(self, xs, us, rows, cache, jacobians):
        x = xs[rows]
        n = x.shape[0]
        if self._euclidean:
            rx = np.broadcast_to(np.eye(self.ndx), (n, self.ndx, self.ndx)) if jacobians else None
            return x - self.reference, rx, None
        if self._configuration is not None:
            nq, nv = self.space.nq, self.space.nv
            rq, Jq = self._configuration(x[:, :nq], jacobians)
            r = np.concatenate((rq, x[:, nq:] - self.reference[nq:]), axis=1)
            rx = None
            if jacobians:
                rx = np.zeros((n, 2 * nv, 2 * nv))
                rx[:, :nv, :nv] = Jq
                rx[:, np.arange(nv, 2 * nv), np.arange(nv, 2 * nv)] = 1.0
            return r, rx, None
        r = np.array([self.space.difference(self.reference, xt) for xt in x]).reshape(n, self.ndx)
        rx = None
        if jacobians:
            rx = np.array(
                [self.space.difference_jacobians(self.reference, xt)[1] for xt in x]
            ).reshape(n, self.ndx, self.ndx)
        return r, rx, None

    def add_derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache, weight: float, out: CostDerivatives
    ) -> None:
        """Adds ``weight`` times the gradient and Gauss-Newton Hessian to ``out``."""
        rows = self.rows(us.shape[0])
        W = weight * self.weights
        if self._euclidean:
            add_diagonal(out.lx[rows], out.lxx[rows], xs[rows] - self.reference, W)
        elif self._configuration is not None:
            nq, nv = self.space.nq, self.space.nv
            x = xs[rows]
            rq, Jq = self._configuration(x[:, :nq], True)
            add_gauss_newton(out.lx[rows, :nv], out.lxx[rows, :nv, :nv], rq, Jq, W[:nv])
            add_diagonal(
                out.lx[rows, nv:], out.lxx[rows, nv:, nv:], x[:, nq:] - self.reference[nq:], W[nv:]
            )
        else:
            super().add_derivatives(xs, us, cache, weight, out)


class Posture(ResidualFeature):
    """Configuration regularization ``0.5 ||q (-) q_ref||^2_W`` (Pinocchio's ``difference``).

    Args:
        space: A ``MultibodySpace`` (or anything with ``model``, ``nq``, ``nv``).
        reference: ``q_ref`` (nq,).
        weights: ``W`` (nv,); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"posture"`` (``"posture_terminal"``) by default.
    """

    def __init__(
        self,
        space: MultibodySpace,
        reference: npt.ArrayLike,
        weights: npt.ArrayLike | None = None,
        *,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        self.space = space
        nq, nv = space.nq, space.nv
        self.nx, self.ndx = nq + nv, 2 * nv
        self.reference = as_vector(reference, nq, "reference")
        self.reference.setflags(write=False)
        self.weights = feature_weights(weights, nv)
        self.terminal = bool(terminal)
        self.name = name or default_name("posture", self.terminal)
        self._x_columns = slice(0, nv)
        self._configuration = _ConfigurationDifference(space.model, self.reference)

    def _residual(self, xs, us, rows, cache, jacobians):
        rq, Jq = self._configuration(xs[rows, : self.space.nq], jacobians)
        if Jq is not None and Jq.ndim == 2:
            Jq = np.broadcast_to(Jq, (rq.shape[0],) + Jq.shape)
        return rq, Jq, None

    def add_derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache, weight: float, out: CostDerivatives
    ) -> None:
        """Adds ``weight`` times the gradient and Gauss-Newton Hessian to ``out``."""
        rows, nv = self.rows(us.shape[0]), self.space.nv
        rq, Jq = self._configuration(xs[rows, : self.space.nq], True)
        W = weight * self.weights
        if Jq.ndim == 2:  # Euclidean: the identity
            add_diagonal(out.lx[rows, :nv], out.lxx[rows, :nv, :nv], rq, W)
        else:
            add_gauss_newton(out.lx[rows, :nv], out.lxx[rows, :nv, :nv], rq, Jq, W)


class _ConfigurationDifference:
    """``q (-) q_ref`` and its Jacobian with respect to ``q`` for many configurations."""

    def __init__(self, model: pin.Model, reference: Array) -> None:
        self.model, self.reference = model, reference
        self.euclidean = all(j.nq == j.nv for j in model.joints)
        # As MultibodySpace.difference: continuous-joint angles by atan2 (exact near zero).
        circles = [j for j in model.joints[1:] if j.nq == 2 and j.nv == 1]
        self._circle_q = np.array([j.idx_q for j in circles], dtype=int)
        self._circle_v = np.array([j.idx_v for j in circles], dtype=int)

    def __call__(self, qs: Array, jacobians: bool) -> tuple[Array, Array | None]:
        """Returns ``r`` (n, nv) and ``dr/dq`` (n, nv, nv) (the 2-D identity when Euclidean)."""
        model, q0, nv = self.model, self.reference, self.model.nv
        n = qs.shape[0]
        if self.euclidean:
            return qs - q0, (np.eye(nv) if jacobians else None)
        r = np.empty((n, nv))
        J = np.empty((n, nv, nv)) if jacobians else None
        difference, d_difference, ARG1 = pin.difference, pin.dDifference, pin.ARG1
        for t in range(n):
            r[t] = difference(model, q0, qs[t])
            if J is not None:
                J[t] = d_difference(model, q0, qs[t], ARG1)
        if self._circle_q.size:
            i = self._circle_q
            c0, s0, c1, s1 = q0[i], q0[i + 1], qs[:, i], qs[:, i + 1]
            r[:, self._circle_v] = np.arctan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
        return r, J


class FramePosition(_KinematicFeature):
    """Frame position ``0.5 ||p(q) - p_target||^2_W``.

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        target: ``p_target`` (3,), world coordinates (m).
        weights: ``W`` (3,); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"frame_position"`` (``"frame_position_terminal"``) by default.

    Raises:
        ValueError: If the model has no such frame.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str | int,
        target: npt.ArrayLike,
        weights: npt.ArrayLike | None = None,
        *,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        self.frame_id = frame_index(model, frame)
        self.target = _frozen(as_vector(target, 3, "target"))
        self.weights = feature_weights(weights, 3)
        self.name = name or default_name("frame_position", terminal)
        self._setup(model, (self.frame_id,), terminal)

    def _residual(self, xs, us, rows, cache, jacobians):
        kin = self._kinematics(cache)
        r = kin.position(self.frame_id)[rows] - self.target
        if not jacobians:
            return r, None, None
        return r, kin.jacobian(self.frame_id)[rows, :3], None


class FrameOrientation(_KinematicFeature):
    """Frame orientation ``0.5 ||log3(R_target^T R(q))||^2_W``.

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        target: ``R_target`` (3, 3), a rotation matrix (world orientation of the frame).
        weights: ``W`` (3,); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"frame_orientation"`` (``..._terminal``) by default.

    Raises:
        ValueError: If the model has no such frame or ``target`` is not a rotation.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str | int,
        target: npt.ArrayLike,
        weights: npt.ArrayLike | None = None,
        *,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        self.frame_id = frame_index(model, frame)
        self.target = _frozen(_rotation(target, "target"))
        self.weights = feature_weights(weights, 3)
        self.name = name or default_name("frame_orientation", terminal)
        self._setup(model, (self.frame_id,), terminal)

    def _residual(self, xs, us, rows, cache, jacobians):
        kin = self._kinematics(cache)
        R = kin.rotation(self.frame_id)[rows]
        r, theta = log3(self.target.T @ R)
        if not jacobians:
            return r, None, None
        local = np.swapaxes(R, 1, 2) @ kin.jacobian(self.frame_id)[rows, 3:]
        return r, jlog3(r, theta) @ local, None


class FramePlacement(_KinematicFeature):
    """Frame placement ``0.5 ||log6(M_target^-1 M(q))||^2_W`` (Crocoddyl's convention).

    The residual is the 6-D motion (linear, angular) of the error placement in the frame.

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        target: ``M_target``, a ``pinocchio.SE3`` or a homogeneous matrix (4, 4).
        weights: ``W`` (6,); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"frame_placement"`` (``..._terminal``) by default.

    Raises:
        ValueError: If the model has no such frame or ``target`` is not a placement.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str | int,
        target: pin.SE3 | npt.ArrayLike,
        weights: npt.ArrayLike | None = None,
        *,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        self.frame_id = frame_index(model, frame)
        H = target.homogeneous if isinstance(target, pin.SE3) else target
        H = as_matrix(H, (4, 4), "target")
        if not np.allclose(H[3], [0.0, 0.0, 0.0, 1.0]):
            raise ValueError(f"target must be a homogeneous placement; its last row is {H[3]}")
        self.target = pin.SE3(_rotation(H[:3, :3], "target rotation"), H[:3, 3].copy())
        self.weights = feature_weights(weights, 6)
        self.name = name or default_name("frame_placement", terminal)
        self._setup(model, (self.frame_id,), terminal)

    def _residual(self, xs, us, rows, cache, jacobians):
        kin = self._kinematics(cache)
        R, p = kin.rotation(self.frame_id)[rows], kin.position(self.frame_id)[rows]
        Rt, pt = self.target.rotation, self.target.translation
        E_p = (p - pt) @ Rt  # R_target^T (p - p_target), row-wise
        r, theta = log6(Rt.T @ R, E_p)
        if not jacobians:
            return r, None, None
        J, Rl = kin.jacobian(self.frame_id)[rows], np.swapaxes(R, 1, 2)
        local = np.concatenate((Rl @ J[:, :3], Rl @ J[:, 3:]), axis=1)
        return r, jlog6(r, theta, E_p) @ local, None


_REFERENCE_FRAMES = {
    "local": pin.LOCAL,
    "world": pin.WORLD,
    "local_world_aligned": pin.LOCAL_WORLD_ALIGNED,
}


class FrameVelocity(_KinematicFeature):
    """Frame spatial velocity ``0.5 ||v_frame(q, v) - v_ref||^2_W`` (linear then angular).

    Args:
        model: The Pinocchio model.
        frame: Frame name or index.
        reference: ``v_ref`` (6,); zeros when omitted.
        reference_frame: ``pinocchio.LOCAL``, ``WORLD`` or ``LOCAL_WORLD_ALIGNED`` (or their names
            in lower case), the frame the velocity is expressed in.
        weights: ``W`` (6,); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"frame_velocity"`` (``..._terminal``) by default.

    Raises:
        ValueError: If the model has no such frame or the reference frame is unknown.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str | int,
        reference: npt.ArrayLike | None = None,
        reference_frame: pin.ReferenceFrame | str = pin.LOCAL,
        weights: npt.ArrayLike | None = None,
        *,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        self.frame_id = frame_index(model, frame)
        self.reference = _frozen(
            np.zeros(6) if reference is None else as_vector(reference, 6, "reference")
        )
        if isinstance(reference_frame, str):
            if reference_frame.lower() not in _REFERENCE_FRAMES:
                raise ValueError(
                    f"unknown reference_frame {reference_frame!r}; "
                    f"expected one of {', '.join(_REFERENCE_FRAMES)}"
                )
            reference_frame = _REFERENCE_FRAMES[reference_frame.lower()]
        self.reference_frame = pin.ReferenceFrame(int(reference_frame))
        self.weights = feature_weights(weights, 6)
        self.name = name or default_name("frame_velocity", terminal)
        # Pinocchio's q-derivative of LOCAL_WORLD_ALIGNED frame velocities does not match finite
        # differences (pin 4.1): rotate the LOCAL velocity and its derivatives instead.
        self._aligned = self.reference_frame == pin.LOCAL_WORLD_ALIGNED
        rf = pin.LOCAL if self._aligned else self.reference_frame
        self._pair = (self.frame_id, rf)
        frames = (self.frame_id,) if self._aligned else ()
        self._setup(model, frames, terminal, velocities=(self._pair,))

    def _residual(self, xs, us, rows, cache, jacobians):
        kin = self._kinematics(cache)
        s = kin.velocity_slot[self._pair]
        V = kin.velocities[rows, s]
        if self._aligned:
            R = kin.rotation(self.frame_id)[rows]
            r = np.concatenate(((R @ V[:, :3, None])[..., 0], (R @ V[:, 3:, None])[..., 0]), axis=1)
        else:
            r = V
        r = r - self.reference
        if not jacobians:
            return r, None, None
        dq, dv = kin.velocity_dq[rows, s], kin.velocity_dv[rows, s]
        if self._aligned:
            # d(R a)/dq = R (da/dq - [a] J_angular): R moves by exp([J_angular dq]).
            Ja = np.swapaxes(R, 1, 2) @ kin.jacobian(self.frame_id)[rows, 3:]  # LOCAL
            dq = np.concatenate(
                (R @ (dq[:, :3] - _skew(V[:, :3]) @ Ja), R @ (dq[:, 3:] - _skew(V[:, 3:]) @ Ja)),
                axis=1,
            )
            dv = np.concatenate((R @ dv[:, :3], R @ dv[:, 3:]), axis=1)
        return r, np.concatenate((dq, dv), axis=2), None


class JointLimits(ResidualFeature):
    """Smooth joint-limit penalty ``0.5 ||max(0, q - ub') + min(0, q - lb')||^2_W``.

    ``ub' = upper - margin`` and ``lb' = lower + margin``, over the coordinates of vector-space
    joints (revolute, prismatic, ...) with finite limits; continuous joints and free-flyers have
    none. The penalty is C1 (its gradient is continuous), with the Gauss-Newton Hessian
    ``diag(W * active)``.

    Args:
        model: The Pinocchio model (``lowerPositionLimit``, ``upperPositionLimit``).
        margin: Distance inside the limits where the penalty starts (rad or m).
        weights: ``W`` (nv,), indexed by velocity coordinate (entries of unlimited coordinates
            are ignored); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"joint_limits"`` (``"joint_limits_terminal"``) by default.

    Raises:
        ValueError: If no joint of the model has finite limits, or ``margin`` is not finite.
    """

    def __init__(
        self,
        model: pin.Model,
        margin: float = 0.0,
        weights: npt.ArrayLike | None = None,
        *,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        if not np.isfinite(margin):
            raise ValueError(f"margin must be finite; got {margin!r}")
        iq, iv = [], []
        for joint in model.joints[1:]:
            if joint.nq == joint.nv:
                iq.extend(range(joint.idx_q, joint.idx_q + joint.nq))
                iv.extend(range(joint.idx_v, joint.idx_v + joint.nv))
        iq, iv = np.array(iq, dtype=int), np.array(iv, dtype=int)
        lower, upper = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
        finite = (np.abs(lower) < _NO_LIMIT) & (np.abs(upper) < _NO_LIMIT) & (upper > lower)
        if not finite.any():
            raise ValueError("the model has no joint with finite position limits")
        self.model = model
        self.margin = float(margin)
        self.nx, self.ndx = model.nq + model.nv, 2 * model.nv
        self.q_indices, self.v_indices = iq[finite], iv[finite]
        self.lower = _frozen(lower[finite] + self.margin)
        self.upper = _frozen(upper[finite] - self.margin)
        self.weights = feature_weights(weights, model.nv)[self.v_indices]
        self.weights.setflags(write=False)
        self.terminal = bool(terminal)
        self.name = name or default_name("joint_limits", self.terminal)
        self._x_columns = slice(0, model.nv)

    def _violation(self, xs: Array, rows: slice) -> Array:
        q = xs[rows][:, self.q_indices]
        return np.maximum(0.0, q - self.upper) + np.minimum(0.0, q - self.lower)

    def _residual(self, xs, us, rows, cache, jacobians):
        r = self._violation(xs, rows)
        if not jacobians:
            return r, None, None
        rx = np.zeros((r.shape[0], r.shape[1], self.model.nv))
        rx[:, np.arange(r.shape[1]), self.v_indices] = r != 0.0
        return r, rx, None

    def add_derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache, weight: float, out: CostDerivatives
    ) -> None:
        """Adds ``weight W r`` and ``weight diag(W * active)`` on the limited coordinates."""
        rows, i = self.rows(us.shape[0]), self.v_indices
        r = self._violation(xs, rows)
        W = weight * self.weights
        out.lx[rows, i] += W * r
        out.lxx[rows, i, i] += W * (r != 0.0)


class SphereObstacle(_KinematicFeature):
    """Smooth clearance penalty keeping frames out of a sphere.

    For each frame ``f`` with distance ``d_f = ||p_f(q) - c||`` to the centre, the penetration
    ``s_f = radius + margin - d_f`` and the residual ``r_f = rho(s_f)`` with the C2 smoothed hinge

        rho(s) = 0                               for s <= 0,
        rho(s) = eps * (z^3 - z^4 / 2), z = s/eps for 0 < s < eps,
        rho(s) = s - eps / 2                     for s >= eps,

    (``eps`` = ``smoothing``; ``rho' `` is the smoothstep ``3 z^2 - 2 z^3``). So the feature
    ``0.5 sum_f W_f rho(s_f)^2`` is exactly zero beyond ``radius + margin`` from the centre,
    positive inside, C2, and grows quadratically with the penetration depth. Its gradient is exact
    and its Hessian Gauss-Newton. A frame exactly at the centre gets a zero gradient.

    Args:
        model: The Pinocchio model.
        frames: Frame names or indices (one residual entry each).
        center: ``c`` (3,), world coordinates (m).
        radius: Sphere radius (m), positive.
        margin: Extra clearance (m) where the penalty starts, ``radius + margin > 0``.
        smoothing: Width ``eps`` (m) of the smoothed hinge, positive.
        weights: ``W`` (number of frames,); ones when omitted.
        terminal: Evaluate at the final knot only (else at the running knots).
        name: Feature name; ``"sphere_obstacle"`` (``..._terminal``) by default.

    Raises:
        ValueError: If a frame is unknown or a length is out of range.
    """

    def __init__(
        self,
        model: pin.Model,
        frames: Sequence[str | int] | str | int,
        center: npt.ArrayLike,
        radius: float,
        *,
        margin: float = 0.0,
        smoothing: float = 0.02,
        weights: npt.ArrayLike | None = None,
        terminal: bool = False,
        name: str | None = None,
    ) -> None:
        if isinstance(frames, str | int):
            frames = (frames,)
        self.frame_ids = tuple(frame_index(model, f) for f in frames)
        if not self.frame_ids:
            raise ValueError("frames must name at least one frame")
        self.center = _frozen(as_vector(center, 3, "center"))
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be positive; got {radius!r}")
        if not (np.isfinite(margin) and radius + margin > 0):
            raise ValueError(f"radius + margin must be positive; got margin {margin!r}")
        if not (np.isfinite(smoothing) and smoothing > 0):
            raise ValueError(f"smoothing must be positive; got {smoothing!r}")
        self.radius, self.margin, self.smoothing = float(radius), float(margin), float(smoothing)
        self.weights = feature_weights(weights, len(self.frame_ids))
        self.name = name or default_name("sphere_obstacle", terminal)
        self._setup(model, self.frame_ids, terminal)

    def _residual(self, xs, us, rows, cache, jacobians):
        kin = self._kinematics(cache)
        slots = [kin.frame_slot[f] for f in self.frame_ids]
        offset = kin.positions[rows][:, slots] - self.center  # (n, F, 3)
        distance = np.linalg.norm(offset, axis=2)
        r, dr_ds = _smooth_hinge((self.radius + self.margin) - distance, self.smoothing)
        if not jacobians:
            return r, None, None
        direction = offset / np.maximum(distance, _MIN_DISTANCE)[..., None]
        direction[distance < _MIN_DISTANCE] = 0.0
        Jp = kin.jacobians[rows][:, slots, :3]  # (n, F, 3, nv)
        # dr/dq = rho'(s) ds/dq, ds/dq = -(p - c)^T / d  dp/dq.
        rx = -(dr_ds[..., None] * np.einsum("nfk,nfkj->nfj", direction, Jp))
        return r, rx, None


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


def log3(R: Array) -> tuple[Array, Array]:
    """Rotation vectors of stacked rotations, as Pinocchio's ``log3``.

    Args:
        R: Rotations, (n, 3, 3).

    Returns:
        ``w`` (n, 3) with ``exp3(w) = R`` and ``|w| <= pi``, and the angles ``|w|`` (n,).
    """
    axis = 0.5 * np.stack(
        (R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]), axis=1
    )  # sin(theta) * unit axis
    sine = np.linalg.norm(axis, axis=1)
    cosine = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    theta = np.arctan2(sine, cosine)
    small = theta < _TAYLOR
    t2 = theta * theta
    factor = np.where(
        small, 1.0 + t2 / 6.0 + 7.0 * t2 * t2 / 360.0, theta / np.where(small, 1.0, sine)
    )
    w = factor[:, None] * axis
    for i in np.flatnonzero(theta > _NEAR_PI):  # axis lost in the skew part: Pinocchio's branch
        w[i] = pin.log3(R[i])
        theta[i] = np.linalg.norm(w[i])
    return w, theta


def _skew(w: Array) -> Array:
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return S


def _beta(theta: Array) -> Array:
    """``1/theta^2 - (1 + cos) / (2 theta sin) = 1/theta^2 - cot(theta/2) / (2 theta)``."""
    small = theta < _TAYLOR
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    return np.where(
        small,
        1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0,
        1.0 / (t * t) - np.cos(0.5 * t) / (2.0 * t * np.sin(0.5 * t)),
    )


def jlog3(w: Array, theta: Array) -> Array:
    """Jacobians of ``log3`` (Pinocchio's ``Jlog3``): ``I + [w]/2 + beta [w]^2``, (n, 3, 3)."""
    S = _skew(w)
    return np.eye(3) + 0.5 * S + _beta(theta)[:, None, None] * (S @ S)


def log6(R: Array, p: Array) -> tuple[Array, Array]:
    """Twists (linear, angular) of stacked placements, as Pinocchio's ``log6``.

    Args:
        R: Rotations, (n, 3, 3).
        p: Translations, (n, 3).

    Returns:
        ``(V^-1 p, w)`` (n, 6) with ``w = log3(R)``,
        ``V^-1 = alpha I - [w]/2 + beta w w^T``, and the angles (n,).
    """
    w, theta = log3(R)
    small = theta < _TAYLOR
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    half = 0.5 * t
    alpha = np.where(small, 1.0 - t2 / 12.0 - t2 * t2 / 720.0, half * np.cos(half) / np.sin(half))
    beta = _beta(theta)
    wp = np.einsum("ni,ni->n", w, p)
    v = alpha[:, None] * p - 0.5 * np.cross(w, p) + (beta * wp)[:, None] * w
    return np.concatenate((v, w), axis=1), theta


def jlog6(nu: Array, theta: Array, p: Array) -> Array:
    """Jacobians of ``log6`` (Pinocchio's ``Jlog6``), (n, 6, 6).

    Args:
        nu: Twists from :func:`log6`, (n, 6).
        theta: Their rotation angles, (n,).
        p: The translations of the placements, (n, 3).

    Returns:
        ``[[A, C A], [0, A]]`` with ``A = Jlog3(w)`` and ``C`` as in Pinocchio's ``Jlog6``.
    """
    w = nu[:, 3:]
    n = w.shape[0]
    A = jlog3(w, theta)
    small = theta < _TAYLOR
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    beta = _beta(theta)
    # d(beta)/d(theta) / theta, from beta = 1/t^2 - sin t / (2 t (1 - cos t)).
    beta_dot = np.where(
        small,
        1.0 / 360.0 + t2 / 7560.0,
        -2.0 / t**4 + (1.0 + np.sin(t) / t) / (t * t * 2.0 * (1.0 - np.cos(t))),
    )
    wp = np.einsum("ni,ni->n", w, p)
    v3 = (beta_dot * wp)[:, None] * w - (t2 * beta_dot + 2.0 * beta)[:, None] * p
    C = v3[:, :, None] * w[:, None, :] + beta[:, None, None] * (w[:, :, None] * p[:, None, :])
    C[:, np.arange(3), np.arange(3)] += (wp * beta)[:, None]
    C += 0.5 * _skew(p)
    J = np.zeros((n, 6, 6))
    J[:, :3, :3] = A
    J[:, 3:, 3:] = A
    J[:, :3, 3:] = C @ A
    return J


def _smooth_hinge(s: Array, eps: float) -> tuple[Array, Array]:
    """The C2 hinge ``rho(s)`` of :class:`SphereObstacle` and its derivative."""
    z = np.clip(s / eps, 0.0, 1.0)
    inside = s >= eps
    rho = np.where(inside, s - 0.5 * eps, eps * z**3 * (1.0 - 0.5 * z))
    return rho, z * z * (3.0 - 2.0 * z)


def _is_euclidean(space: StateSpace) -> bool:
    return isinstance(space, EuclideanSpace) or bool(getattr(space, "euclidean", False))


def _rotation(value: npt.ArrayLike, name: str) -> Array:
    R = as_matrix(value, (3, 3), name)
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
        raise ValueError(f"{name} must be a rotation matrix (orthonormal, determinant 1)")
    return R


def _frozen(array: Array) -> Array:
    array.setflags(write=False)
    return array


__all__ = [
    "FrameOrientation",
    "FramePlacement",
    "FramePosition",
    "FrameVelocity",
    "JointLimits",
    "Kinematics",
    "KinematicsEvaluator",
    "KinematicsRequirement",
    "Posture",
    "SphereObstacle",
    "StateRegularization",
    "frame_index",
    "jlog3",
    "jlog6",
    "log3",
    "log6",
]
