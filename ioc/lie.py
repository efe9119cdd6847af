"""Lie-group log maps of rotations and rigid placements, batched over knots.

``log3(R)`` is the rotation vector ``w`` with ``exp3(w) = R``; ``log6(M)`` the twist (linear,
angular) with ``exp6 = M``; ``jlog3``, ``jlog6`` their Jacobians, all as Pinocchio's ``log3``,
``log6``, ``Jlog3``, ``Jlog6`` but for stacks of (n, 3, 3) rotations at once. Near zero they use
Taylor series; near pi ``log3`` falls back to Pinocchio per knot.
"""

from __future__ import annotations

import numba
import numpy as np
import pinocchio as pin

from ioc.types import Array

__all__ = ["jlog3", "jlog6", "log3", "log6", "log6_quaternions", "skew"]

TAYLOR = 1e-2
"""Below this rotation angle (rad) the log maps use Taylor series: their truncation error is
below 1e-13 there, while the closed forms lose about eps / angle^2 to cancellation."""

NEAR_PI = np.pi - 1e-4
"""Above this angle the rotation axis is recovered by Pinocchio's log3 (per knot, rare)."""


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
    small = theta < TAYLOR
    t2 = theta * theta
    factor = np.where(
        small, 1.0 + t2 / 6.0 + 7.0 * t2 * t2 / 360.0, theta / np.where(small, 1.0, sine)
    )
    w = factor[:, None] * axis
    for i in np.flatnonzero(theta > NEAR_PI):  # axis lost in the skew part: Pinocchio's branch
        w[i] = pin.log3(R[i])
        theta[i] = np.linalg.norm(w[i])
    return w, theta


def skew(w: Array) -> Array:
    """Skew-symmetric matrices ``[w]`` of stacked vectors (..., 3) -> (..., 3, 3)."""
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return S


def _beta(theta: Array) -> Array:
    """``1/theta^2 - (1 + cos) / (2 theta sin) = 1/theta^2 - cot(theta/2) / (2 theta)``."""
    small = theta < TAYLOR
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    return np.where(
        small,
        1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0,
        1.0 / (t * t) - np.cos(0.5 * t) / (2.0 * t * np.sin(0.5 * t)),
    )


def jlog3(w: Array, theta: Array) -> Array:
    """Jacobians of ``log3`` (Pinocchio's ``Jlog3``): ``I + [w]/2 + beta [w]^2``, (n, 3, 3)."""
    S = skew(w)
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
    small = theta < TAYLOR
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
    small = theta < TAYLOR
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
    C += 0.5 * skew(p)
    J = np.zeros((n, 6, 6))
    J[:, :3, :3] = A
    J[:, 3:, 3:] = A
    J[:, :3, 3:] = C @ A
    return J


def log6_quaternions(q0: Array, q1: Array) -> Array:
    """``log6(M0^-1 M1)`` of placements given as (p, quaternion (x, y, z, w)) rows, (n, 7) each.

    Pinocchio's SE(3) ``difference`` of free-flyer configurations: the relative rotation
    ``conj(quat0) quat1`` and ``p1 - p0`` rotated by ``conj(quat0)`` by Eigen's formulas, then the
    log of the relative quaternion (taken with ``w >= 0``) with the Taylor branches of
    ``explog-quaternion.hxx``; :func:`log6` is the same map on rotation matrices.

    Returns:
        Twists (linear, angular), (n, 6).
    """
    q0, q1 = np.ascontiguousarray(q0, dtype=float), np.ascontiguousarray(q1, dtype=float)
    out = np.empty((q0.shape[0], 6))
    _log6_quaternions(q0, q1, out)
    return out


@numba.njit(cache=True)
def _cross(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True)
def _log6_quaternions(q0: Array, q1: Array, out: Array) -> None:  # pragma: no cover - compiled
    """Row by row (numpy's small-array calls cost more than the arithmetic)."""
    eps = np.finfo(np.float64).eps
    small_sq, small_theta = eps ** (1.0 / 3.0), eps**0.25
    for i in range(q0.shape[0]):
        x0, y0, z0, w0 = q0[i, 3], q0[i, 4], q0[i, 5], q0[i, 6]
        x1, y1, z1, w1 = q1[i, 3], q1[i, 4], q1[i, 5], q1[i, 6]
        d0, d1, d2 = q1[i, 0] - q0[i, 0], q1[i, 1] - q0[i, 1], q1[i, 2] - q0[i, 2]
        w = w0 * w1 + (x0 * x1 + y0 * y1 + z0 * z1)
        c0, c1, c2 = _cross(x0, y0, z0, x1, y1, z1)
        u0, u1, u2 = w0 * x1 - w1 * x0 - c0, w0 * y1 - w1 * y0 - c1, w0 * z1 - w1 * z0 - c2
        c0, c1, c2 = _cross(x0, y0, z0, d0, d1, d2)
        t0, t1, t2 = -2.0 * c0, -2.0 * c1, -2.0 * c2
        c0, c1, c2 = _cross(x0, y0, z0, t0, t1, t2)
        p0, p1, p2 = d0 + w0 * t0 - c0, d1 + w0 * t1 - c1, d2 + w0 * t2 - c2
        if w < 0.0:  # the log of the relative quaternion taken with w >= 0
            w, u0, u1, u2 = -w, -u0, -u1, -u2
        norm_sq = u0 * u0 + u1 * u1 + u2 * u2
        norm = np.sqrt(norm_sq + eps * eps)
        half = np.arctan2(norm, w)
        if norm_sq < small_sq:
            theta = 2.0 * (1.0 - norm_sq / (w * w) / 3.0) * norm / w
            th2_2 = theta * theta / 4.0
            inv_sinc = 2.0 * (1.0 + th2_2 / 6.0 + 7.0 / 360.0 * th2_2**2)
        else:
            theta = 2 * half
            inv_sinc = theta / np.sin(half)
        o0, o1, o2 = inv_sinc * u0, inv_sinc * u1, inv_sinc * u2
        sq = o0 * o0 + o1 * o1 + o2 * o2
        if theta <= small_theta:
            beta = (1.0 / 3.0 - sq / 4.0 / 45.0) / 4.0
        else:
            beta = 1.0 / sq - (w / norm) * 0.5 / theta
        v0, v1, v2 = _cross(o0, o1, o2, p0, p1, p2)
        c0, c1, c2 = _cross(o0, o1, o2, v0, v1, v2)
        out[i, 0] = p0 - 0.5 * v0 + beta * c0
        out[i, 1] = p1 - 0.5 * v1 + beta * c1
        out[i, 2] = p2 - 0.5 * v2 + beta * c2
        out[i, 3], out[i, 4], out[i, 5] = o0, o1, o2
