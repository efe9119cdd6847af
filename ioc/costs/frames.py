"""Frame features of Pinocchio models: position, orientation, placement, velocity, obstacles.

Notation as in :mod:`ioc.costs.kinematics`: ``p(q)``, ``R(q)``, ``M(q) = (R, p)`` a frame's world
position, rotation and placement, ``J(q)`` its LOCAL_WORLD_ALIGNED Jacobian and ``J_l = R^T J``
(blockwise) its LOCAL one, so that ``M(q (+) dq) = M(q) exp6(J_l dq)`` to first order. Every
feature is ``phi = 0.5 ||r||^2_W`` with a diagonal ``W`` (ones by default), exact gradient
``J_r^T W r`` and Gauss-Newton Hessian ``J_r^T W J_r``:

=================== ============================================== ===========================
feature             residual ``r``                                 Jacobian ``J_r`` (on ``q``)
=================== ============================================== ===========================
FramePosition       ``p(q) - p_target`` (3,)                       ``J[:3]``
FrameOrientation    ``log3(R_target^T R(q))`` (3,)                 ``Jlog3 J_l[3:]``
FramePlacement      ``log6(M_target^-1 M(q))`` (6,)                ``Jlog6 J_l``
FrameVelocity       ``v_frame(q, v) - v_ref`` (6,)                 Pinocchio's derivatives
SphereObstacle      ``rho(radius + margin - ||p_f - c||)`` (F,)    chain rule through ``rho``
=================== ============================================== ===========================

``FramePlacement``, ``FrameOrientation`` and ``FrameVelocity`` follow Crocoddyl's
``ResidualModelFramePlacement``, ``ResidualModelFrameRotation`` and ``ResidualModelFrameVelocity``.
The log maps come from :mod:`ioc.lie`; the kinematics from one shared pass per knot
(:mod:`ioc.costs.kinematics`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ioc.costs.base import EvaluationCache
from ioc.costs.fused import FRAME_POSITION, FusedTerm
from ioc.costs.kinematics import Kinematics, KinematicsRequirement, frame_index
from ioc.costs.residual import (
    ResidualFeature,
    default_name,
    feature_weights,
    frozen,
)
from ioc.lie import jlog3, jlog6, log3, log6, skew
from ioc.types import Array, as_matrix, as_vector

__all__ = [
    "FrameOrientation",
    "FramePlacement",
    "FramePosition",
    "FrameVelocity",
    "SphereObstacle",
]

_MIN_DISTANCE = 1e-12
"""Distance below which a frame is taken to sit at an obstacle centre (direction undefined)."""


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
        self.target = frozen(as_vector(target, 3, "target"))
        self.weights = feature_weights(weights, 3)
        self.name = name or default_name("frame_position", terminal)
        self._setup(model, (self.frame_id,), terminal)

    def fused_term(self) -> FusedTerm:
        """This feature in the fused evaluation of :mod:`ioc.costs.fused`."""
        return FusedTerm(
            FRAME_POSITION, self.terminal, self.weights, self.target, frame=self.frame_id,
            requirement=self._requirement,
        )  # fmt: skip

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
        self.target = frozen(_rotation(target, "target"))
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
        self.reference = frozen(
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
                (R @ (dq[:, :3] - skew(V[:, :3]) @ Ja), R @ (dq[:, 3:] - skew(V[:, 3:]) @ Ja)),
                axis=1,
            )
            dv = np.concatenate((R @ dv[:, :3], R @ dv[:, 3:]), axis=1)
        return r, np.concatenate((dq, dv), axis=2), None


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
        self.center = frozen(as_vector(center, 3, "center"))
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


def _smooth_hinge(s: Array, eps: float) -> tuple[Array, Array]:
    """The C2 hinge ``rho(s)`` of :class:`SphereObstacle` and its derivative."""
    z = np.clip(s / eps, 0.0, 1.0)
    inside = s >= eps
    rho = np.where(inside, s - 0.5 * eps, eps * z**3 * (1.0 - 0.5 * z))
    return rho, z * z * (3.0 - 2.0 * z)


def _rotation(value: npt.ArrayLike, name: str) -> Array:
    R = as_matrix(value, (3, 3), name)
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
        raise ValueError(f"{name} must be a rotation matrix (orthonormal, determinant 1)")
    return R
