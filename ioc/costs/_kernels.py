"""Compiled (numba) accumulation kernels of the Gauss-Newton cost derivatives.

Adding ``J^T W r`` and ``J^T W J`` of a small residual into views of the stacked derivative arrays
costs a handful of numpy calls per feature whose overhead dominates at these sizes; one compiled
loop does it in a fraction of the time. Signatures are explicit (any strides, writable arrays),
so each kernel compiles once and is cached on disk.
"""

from __future__ import annotations

import numba

from ioc.types import Array


@numba.njit("void(f8[:, :], f8[:, :, :], f8[:, :], f8[:, :, :], f8[:])", cache=True)
def add_gauss_newton(g: Array, H: Array, r: Array, J: Array, W: Array) -> None:  # pragma: no cover
    """``g[t] += J[t]^T (W r[t])`` and ``H[t] += J[t]^T diag(W) J[t]`` for every knot ``t``.

    Args:
        g: Gradient view, (n, k), updated in place.
        H: Hessian view, (n, k, k), updated in place.
        r: Residuals, (n, m).
        J: Their Jacobians, (n, m, k).
        W: Residual weights (already multiplied by the feature weight), (m,).
    """
    n, m, k = J.shape
    for t in range(n):
        for a in range(m):
            wr = W[a] * r[t, a]
            for i in range(k):
                Jai = J[t, a, i]
                if Jai != 0.0:
                    g[t, i] += Jai * wr
                    wJ = W[a] * Jai
                    for j in range(k):
                        H[t, i, j] += wJ * J[t, a, j]


@numba.njit("void(f8[:, :], f8[:, :, :], f8[:, :], f8[:])", cache=True)
def add_diagonal(g: Array, H: Array, r: Array, W: Array) -> None:  # pragma: no cover
    """``g[t] += W r[t]`` and ``H[t] += diag(W)``: a residual with identity Jacobian.

    Args:
        g: Gradient view, (n, m), updated in place.
        H: Hessian view, (n, m, m), updated in place.
        r: Residuals, (n, m).
        W: Residual weights (already multiplied by the feature weight), (m,).
    """
    n, m = r.shape
    for t in range(n):
        for i in range(m):
            g[t, i] += W[i] * r[t, i]
            H[t, i, i] += W[i]


@numba.njit(cache=True)
def frames_from_joints(
    start, stop, joint_p, joint_R, J, frame_joint, ipf, iRf, support, positions, rotations,
    jacobians,
):  # pragma: no cover  # fmt: skip
    """Frame placements and LOCAL_WORLD_ALIGNED Jacobians from their parent joints'.

    ``p_f = R_j ip_f + p_j``, ``R_f = R_j iR_f``; with the WORLD joint Jacobian ``J = (v; w)``
    masked to the frame's supporting columns, the frame's is ``(v - [p_f] w; w)`` (the velocity
    of the point ``p_f`` is ``v_O + w x p_f``); see
    :class:`ioc.costs.kinematics.KinematicsEvaluator`.

    Args:
        start: First knot.
        stop: One past the last knot.
        joint_p: Joint positions (N, nj, 3).
        joint_R: Joint rotations (N, nj, 3, 3).
        J: Joint Jacobians (N, 6, nv), or (0, 6, nv) for values only.
        frame_joint: Slot of each frame's parent joint (F,).
        ipf: Frame positions in their joints (F, 3).
        iRf: Frame rotations in their joints (F, 3, 3).
        support: 1 on the columns of each frame's supporting joints, else 0 (F, nv).
        positions: Output frame positions (N, F, 3).
        rotations: Output frame rotations (N, F, 3, 3).
        jacobians: Output frame Jacobians (N, F, 6, nv), written when ``J`` has knots.
    """
    F, nv = support.shape
    with_jacobians = J.shape[0] > 0
    for t in range(start, stop):
        for f in range(F):
            j = frame_joint[f]
            for a in range(3):
                s = joint_p[t, j, a]
                for b in range(3):
                    s += joint_R[t, j, a, b] * ipf[f, b]
                positions[t, f, a] = s
                for c in range(3):
                    s = 0.0
                    for b in range(3):
                        s += joint_R[t, j, a, b] * iRf[f, b, c]
                    rotations[t, f, a, c] = s
            if not with_jacobians:
                continue
            p0, p1, p2 = positions[t, f, 0], positions[t, f, 1], positions[t, f, 2]
            for c in range(nv):
                m = support[f, c]
                w0, w1, w2 = m * J[t, 3, c], m * J[t, 4, c], m * J[t, 5, c]
                jacobians[t, f, 0, c] = m * J[t, 0, c] + (p2 * w1 - p1 * w2)
                jacobians[t, f, 1, c] = m * J[t, 1, c] + (p0 * w2 - p2 * w0)
                jacobians[t, f, 2, c] = m * J[t, 2, c] + (p1 * w0 - p0 * w1)
                jacobians[t, f, 3, c] = w0
                jacobians[t, f, 4, c] = w1
                jacobians[t, f, 5, c] = w2
