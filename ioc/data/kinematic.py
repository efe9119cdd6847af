"""Joint trajectories from task-space demonstrations: damped least-squares inverse kinematics.

A task-space demonstration records the positions ``p_k`` (K, 3) of one frame and no joint
angles. :func:`inverse_kinematics` finds configurations ``q_k`` with ``p(q_k) = p_k`` for an arm
by damped least squares (Wampler 1986; Nakamura & Hanafusa 1986), sample after sample, each
solve warm-started from the previous configuration so the joint path is continuous:

    e = p(q) - p_k,   J = dp/dq (3, nv),   J+ = J^T (J J^T + lambda^2 I)^-1,
    dq = -J+ e + (I - pinv(J) J) gain * (q_ref (-) q),   q <- q (+) dq,

where the second term pulls a redundant arm towards the reference posture ``q_ref`` in the
null space of the position task (projected with the undamped pseudo-inverse, so that it does
not perturb the task) (``(-)`` and ``(+)`` are ``pinocchio.difference`` and
``pinocchio.integrate``, so continuous joints work too). Configurations are clipped to the
model's finite position limits when ``nq == nv``. :func:`frame_positions` is the forward map
(:mod:`ioc.costs.kinematics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ioc.costs.kinematics import frame_index, frame_positions
from ioc.errors import ShapeError
from ioc.types import Array

__all__ = ["InverseKinematicsResult", "frame_positions", "inverse_kinematics"]


@dataclass(frozen=True)
class InverseKinematicsResult:
    """Configurations found by :func:`inverse_kinematics` and how well they reach the targets."""

    q: Array
    """Configurations (K, nq)."""
    errors: Array
    """Position error ``|p(q_k) - p_k|`` per sample (K,), metres."""
    iterations: int
    """Damped least-squares steps taken over all samples."""

    @property
    def max_error(self) -> float:
        """The largest position error (m)."""
        return float(self.errors.max())

    def __repr__(self) -> str:
        return (
            f"InverseKinematicsResult(K={self.q.shape[0]}, max_error={self.max_error:.3e} m, "
            f"iterations={self.iterations})"
        )


def inverse_kinematics(
    model: pin.Model,
    frame: str,
    positions: npt.ArrayLike,
    q_init: npt.ArrayLike,
    *,
    q_ref: npt.ArrayLike | None = None,
    damping: float = 1e-3,
    posture_gain: float = 0.1,
    tol: float = 1e-6,
    max_iter: int = 100,
) -> InverseKinematicsResult:
    """Configurations that place ``frame`` at each of ``positions`` (module docstring).

    Args:
        model: The Pinocchio model of the arm.
        frame: Frame name (the end effector).
        positions: Target positions (K, 3), world coordinates (m), or one target (3,).
        q_init: Configuration (nq,) the first solve starts from.
        q_ref: Reference posture of the null-space term; ``q_init`` when omitted.
        damping: ``lambda`` (m): trades accuracy for bounded steps near singularities.
        posture_gain: Gain of the null-space pull towards ``q_ref`` per step (0 turns it off).
        tol: Position error (m) at which a sample's solve stops.
        max_iter: Steps per sample at most.

    Returns:
        The :class:`InverseKinematicsResult`; check ``max_error`` (unreachable targets are
        approached as closely as damping allows, not reported as an exception).

    Raises:
        ShapeError: If ``positions`` is not (K, 3) or ``q_init`` / ``q_ref`` not (nq,).
        ValueError: If the model has no such frame or ``damping``, ``tol`` are not positive.
    """
    frame_id = frame_index(model, frame)
    targets = np.asarray(positions, dtype=float)
    if targets.ndim == 1:
        targets = targets[None, :]
    if targets.ndim != 2 or targets.shape[1] != 3 or targets.shape[0] == 0:
        raise ShapeError(f"positions has shape {np.shape(positions)}; expected (K, 3) or (3,)")
    q = _configuration(q_init, model.nq, "q_init")
    q_ref = q.copy() if q_ref is None else _configuration(q_ref, model.nq, "q_ref")
    if not (damping > 0 and tol > 0):
        raise ValueError(f"damping and tol must be positive; got {damping} and {tol}")
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    clip = model.nq == model.nv and np.all(np.isfinite(lower) & np.isfinite(upper))
    data = model.createData()
    qs, errors, iterations = np.empty((targets.shape[0], model.nq)), np.empty(len(targets)), 0
    eye = np.eye(3)
    for k, target in enumerate(targets):
        for _ in range(max_iter):
            pin.framesForwardKinematics(model, data, q)
            e = data.oMf[frame_id].translation - target
            if np.linalg.norm(e) < tol:
                break
            J = pin.computeFrameJacobian(model, data, q, frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
            J_pinv = J.T @ np.linalg.inv(J @ J.T + damping**2 * eye)
            dq = -J_pinv @ e
            if posture_gain > 0:  # projected on the null space of J (exactly: undamped)
                d = posture_gain * pin.difference(model, q, q_ref)
                dq += d - np.linalg.pinv(J, rcond=1e-6) @ (J @ d)
            q = pin.integrate(model, q, dq)
            if clip:
                q = np.clip(q, lower, upper)
            iterations += 1
        pin.framesForwardKinematics(model, data, q)
        qs[k] = q
        errors[k] = np.linalg.norm(data.oMf[frame_id].translation - target)
    return InverseKinematicsResult(qs, errors, iterations)


def _configuration(q: npt.ArrayLike, nq: int, name: str) -> Array:
    q = np.array(q, dtype=float)
    if q.shape != (nq,):
        raise ShapeError(f"{name} has shape {q.shape}; expected (nq,) = ({nq},)")
    return q
