"""The shooting solvers' forward pass: closed-loop rollouts of an affine feedback policy.

Along a reference ``(xs, us)`` with gains ``K`` (T, nu, ndx) and feedforward terms ``k``
(T, nu), a step of length ``alpha`` applies

    u_t = us[t] - alpha k[t] - K[t] (x_t (-) xs[t]),    clamped to the control bounds,
    x_{t+1} = f(x_t, u_t)                               (single shooting), or
    x_{t+1} = f(x_t, u_t) (+) (alpha - 1) fs[t+1]       (multiple shooting with gaps ``fs``),

from ``x_0 = x0`` (or ``x0 (+) (alpha - 1) fs[0]``): FDDP keeps the fraction ``1 - alpha`` of
each gap (Mastalli et al., ICRA 2020, eq. (14)); a full step closes them all. The gaps
``fs[t+1] = f(x_t, u_t) (-) x_{t+1}`` and ``fs[0] = x0 (-) xs[0]`` come from :func:`gaps`.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from ioc import native
from ioc.types import Array


def feedback_rollout(
    dynamics: Any,
    data: Any,
    x0: Array,
    reference: tuple[Array, Array],
    policy: tuple[Array, Array],
    alpha: float,
    *,
    u_bounds: tuple[Array, Array] | None = None,
    fs: Array | None = None,
) -> tuple[Array, Array]:
    """Simulates the policy of a step ``alpha`` (see the module docstring).

    Inputs are trusted (no validation): this is the solvers' inner loop.

    Args:
        dynamics: The dynamics (``space``, ``step``).
        data: Its workspace (``dynamics.create_data()``).
        x0: Initial state (nx,).
        reference: ``(xs, us)``, (T + 1, nx) and (T, nu).
        policy: ``(K, k)``, (T, nu, ndx) and (T, nu).
        alpha: Step length.
        u_bounds: Optional ``(lower, upper)`` control bounds, each (nu,).
        fs: Gaps (T + 1, ndx) to keep the fraction ``1 - alpha`` of; None for single shooting.

    Returns:
        States (T + 1, nx) and controls (T, nu); non-finite values propagate, never raise.
    """
    xs_ref, us_ref = reference
    K, k = policy
    euler = getattr(dynamics, "euler_step", None)
    if euler is not None:
        return _compiled(euler, data, x0, reference, policy, alpha, u_bounds, fs)
    space, step = dynamics.space, dynamics.step
    difference = _difference(space)
    T = us_ref.shape[0]
    xs = np.empty((T + 1, space.nx))
    us = np.empty((T, us_ref.shape[1]))
    bounded = u_bounds is not None
    lb, ub = u_bounds if bounded else (us_ref[0], us_ref[0])
    x = x0
    with np.errstate(all="ignore"):
        for t in range(T + 1):
            if fs is not None:
                x = space.integrate(x, (alpha - 1.0) * fs[t])
            xs[t] = x
            if t == T:
                break
            u = us[t] = feedback_control(
                us_ref[t], k[t], K[t], difference(xs_ref[t], x), alpha, bounded, lb, ub
            )
            x = step(x, u, check=False, data=data)
    return xs, us


_NO_GAPS = np.zeros(1)
"""Stands for the gaps of a single-shooting rollout in the compiled call (never read)."""


def _compiled(euler, data, x0, reference, policy, alpha, u_bounds, fs) -> tuple[Array, Array]:
    """:func:`feedback_rollout` in one call of the compiled loop (:mod:`ioc.native`)."""
    xs_ref, us_ref, K, k, x0 = map(np.ascontiguousarray, (*reference, *policy, x0))
    xs, us = np.empty_like(xs_ref), np.empty_like(us_ref)
    lb, ub = u_bounds if u_bounds is not None else (us_ref[0], us_ref[0])
    gaps = _NO_GAPS if fs is None else np.ascontiguousarray(fs)
    native.kernels().rollout(
        euler.model, data.pinocchio, *euler[1:], x0, xs_ref, us_ref, K, k, alpha,
        u_bounds is not None, np.ascontiguousarray(lb), np.ascontiguousarray(ub), fs is not None,
        gaps, xs, us,
    )  # fmt: skip
    return xs, us


def gaps(dynamics: Any, data: Any, x0: Array, xs: Array, us: Array, out: Array) -> Array:
    """Writes the gaps ``fs`` (T + 1, ndx) of a multiple-shooting trajectory into ``out``.

    ``fs[0] = x0 (-) xs[0]`` and ``fs[t + 1] = f(xs[t], us[t]) (-) xs[t + 1]``.
    """
    difference, step = _difference(dynamics.space), dynamics.step
    out[0] = difference(xs[0], x0)
    for t in range(us.shape[0]):
        out[t + 1] = difference(xs[t + 1], step(xs[t], us[t], check=False, data=data))
    return out


def differences(space: Any, x0s: Array, x1s: Array) -> Array:
    """Row-wise ``x1s[t] (-) x0s[t]``, (N, ndx)."""
    if getattr(space, "euclidean", False):
        return x1s - x0s
    difference = space.difference
    return np.array([difference(a, b) for a, b in zip(x0s, x1s, strict=True)])


def _difference(space: Any):
    if getattr(space, "euclidean", False):
        return _subtract
    return space.difference


def _subtract(x0: Array, x1: Array) -> Array:
    return x1 - x0


@numba.njit(cache=True)
def feedback_control(u_ref, k, K, dx, alpha, bounded, lb, ub):
    """The control ``u_ref - alpha k - K dx``, clamped to ``[lb, ub]`` when ``bounded``."""
    nu, ndx = K.shape
    u = np.empty(nu)
    for i in range(nu):
        s = u_ref[i] - alpha * k[i]
        for j in range(ndx):
            s -= K[i, j] * dx[j]
        if bounded:
            s = min(max(s, lb[i]), ub[i])
        u[i] = s
    return u
