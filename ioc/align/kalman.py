"""Kalman filter and RTS smoother for linear-Gaussian chains with sparse observations.

Model, for ``t = 0 .. H - 1`` with state ``x_t`` (d,):

    x_0 ~ N(m0, P0),    x_{t+1} = diag(A_t, I) x_t + c_t + w_t,   w_t ~ N(0, Q),
    y_t = C_t x_t + e_t,  e_t ~ N(0, diag(r_t)),

where ``A_t`` (k, k) moves the first ``k <= d`` coordinates and the others are random walks
(biases, hidden controls), and ``y_t`` stacks the (possibly zero) observations made at step
``t``. The filter is the usual
covariance form, the smoother the RTS recursion, both O(H d^3); the marginal log-likelihood
``log p(y_0, .., y_{H-1})`` is the sum of the innovation log-densities. The smoother also returns
the lag-one cross covariances ``Cov(x_{t+1}, x_t | y)`` needed by the EM M-step (Shumway & Stoffer
1982).

The noise of the observations is independent (``diag(r_t)``), so the measurement update takes
the rows of ``y_t`` one at a time (sequential processing, exactly the joint update): a scalar
innovation per row, no matrix to factorize. The recursions run in one compiled kernel, the
time spent in Python being the same for any ``H``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from ioc.types import Array

_LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class Observations:
    """All scalar observations: row ``i`` is ``y[i] = C[i] x_{steps[i]} + e``, ``e ~ N(0, r[i])``.

    Rows of one step are processed in their order here (any order gives the same posterior).
    """

    steps: npt.NDArray[np.int64]
    """Hidden step of each row (R,), in [0, H)."""
    C: Array
    """Observation rows (R, d)."""
    y: Array
    """Observed values (R,)."""
    r: Array
    """Noise variances (R,)."""

    @classmethod
    def repeated(cls, steps: npt.NDArray[np.int64], C: Array, y: Array, r: Array) -> Observations:
        """Rows ``C`` (m, d), variances ``r`` (m,) at every step in ``steps`` (N,); ``y`` (N, m)."""
        N, m = y.shape
        return cls(np.repeat(steps, m), np.tile(C, (N, 1)), y.ravel(), np.tile(r, N))

    @classmethod
    def stack(cls, parts: Sequence[Observations]) -> Observations:
        """All rows of ``parts``, in order."""
        return cls(
            np.concatenate([p.steps for p in parts]),
            np.vstack([p.C for p in parts]),
            np.concatenate([p.y for p in parts]),
            np.concatenate([p.r for p in parts]),
        )


@dataclass(frozen=True)
class Smoothed:
    """Posterior moments of every state given all observations."""

    means: Array
    """Smoothed means (H, d)."""
    covs: Array
    """Smoothed covariances (H, d, d)."""
    cross: Array
    """Cov(x_{t+1}, x_t | y), shape (H - 1, d, d)."""
    loglik: float
    """Marginal log-likelihood of the observations."""


def smooth(A: Array, c: Array, Q: Array, m0: Array, P0: Array, obs: Observations) -> Smoothed:
    """Runs the Kalman filter forward and the RTS smoother backward.

    Args:
        A: Transition matrices of the first k coordinates (H - 1, k, k), k <= d; the others
            keep their value (identity transition).
        c: Transition offsets (H - 1, d).
        Q: Process noise covariance (d, d).
        m0: Prior mean of x_0 (d,).
        P0: Prior covariance of x_0 (d, d).
        obs: The observations of all H steps.

    Returns:
        Smoothed means, covariances, lag-one cross covariances and the log-likelihood.
    """
    H = A.shape[0] + 1
    order = np.argsort(obs.steps, kind="stable")
    offsets = np.searchsorted(obs.steps[order], np.arange(H + 1))
    means, covs, cross, loglik = _smooth_kernel(
        np.ascontiguousarray(A, dtype=float),
        np.ascontiguousarray(c, dtype=float),
        np.ascontiguousarray(Q, dtype=float),
        np.ascontiguousarray(m0, dtype=float),
        np.ascontiguousarray(P0, dtype=float),
        offsets,
        np.ascontiguousarray(obs.C[order], dtype=float),
        np.ascontiguousarray(obs.y[order], dtype=float),
        np.ascontiguousarray(obs.r[order], dtype=float),
    )
    return Smoothed(means, covs, cross, float(loglik))


@numba.njit(cache=True)
def _smooth_kernel(A, c, Q, m0, P0, offsets, C, y, r):
    """Filter and RTS smoother; the rows of step t are ``offsets[t]:offsets[t + 1]``."""
    H, d, k = offsets.shape[0] - 1, m0.shape[0], A.shape[1]
    mf = np.empty((H, d))
    Pf = np.empty((H, d, d))
    mp = np.empty((H, d))
    Pp = np.empty((H, d, d))
    loglik = 0.0
    m, P = m0.copy(), P0.copy()
    PC = np.empty(d)
    for t in range(H):
        if t > 0:
            # A P A^T + Q with A = diag(A_t, I): only the first k rows and columns change
            F = A[t - 1]
            m[:k] = F @ m[:k]
            m += c[t - 1]
            FP = F @ P[:k]
            P[:k, k:] = FP[:, k:]
            P[k:, :k] = FP[:, k:].T
            P[:k, :k] = np.ascontiguousarray(FP[:, :k]) @ F.T
            P += Q
        mp[t], Pp[t] = m, P
        if offsets[t + 1] > offsets[t]:
            for i in range(offsets[t], offsets[t + 1]):
                # scalar update in place: PC = P C_i^T, S = C_i P C_i^T + r_i
                PC[:] = P @ C[i]
                S, innovation = r[i], y[i]
                for a in range(d):
                    S += C[i, a] * PC[a]
                    innovation -= C[i, a] * m[a]
                loglik -= 0.5 * (innovation * innovation / S + np.log(S) + _LOG_2PI)
                # m + P C^T S^-1 innovation, P - P C^T S^-1 C P
                for a in range(d):
                    m[a] += PC[a] * (innovation / S)
                    for b in range(d):
                        P[a, b] -= PC[a] * PC[b] / S
            # symmetrised against round-off
            P = 0.5 * (P + P.T)
        mf[t], Pf[t] = m, P
    ms = mf.copy()
    Ps = Pf.copy()
    cross = np.empty((H - 1, d, d))
    AP = np.empty((d, d))
    for t in range(H - 2, -1, -1):
        AP[:k] = A[t] @ Pf[t, :k]
        AP[k:] = Pf[t, k:]
        # G_t^T = Pp_{t+1}^-1 A_t Pf_t (Pp symmetric)
        Gt = _solve_positive_definite(Pp[t + 1], AP)
        ms[t] = mf[t] + Gt.T @ (ms[t + 1] - mp[t + 1])
        cross[t] = Ps[t + 1] @ Gt
        # Pf + G (Ps_{t+1} - Pp_{t+1}) G^T, where Pp_{t+1} G^T = A_t Pf_t
        P = Pf[t] + Gt.T @ (cross[t] - AP)
        Ps[t] = 0.5 * (P + P.T)
    return ms, Ps, cross, loglik


@numba.njit(cache=True)
def _solve_positive_definite(S, B):
    """``S^-1 B`` for ``S`` (n, n) symmetric positive definite, by Cholesky ``S = L L^T``.

    LAPACK's general solve costs several times more on these small systems.
    """
    L = np.linalg.cholesky(S)
    X = B.copy()
    n, e = B.shape
    for i in range(n):  # L Y = B
        for k in range(i):
            for j in range(e):
                X[i, j] -= L[i, k] * X[k, j]
        for j in range(e):
            X[i, j] /= L[i, i]
    for i in range(n - 1, -1, -1):  # L^T X = Y
        for k in range(i + 1, n):
            for j in range(e):
                X[i, j] -= L[k, i] * X[k, j]
        for j in range(e):
            X[i, j] /= L[i, i]
    return X


def transition_second_moment(sm: Smoothed, A: Array, c: Array, rows: slice) -> Array:
    """``mean_t E[e_t e_t^T]`` of ``e_t = x_{t+1} - A_t x_t - c_t`` restricted to ``rows``.

    Uses the smoothed moments: ``E[e e^T] = ebar ebar^T + P_{t+1} - X_t A_t^T - A_t X_t^T +
    A_t P_t A_t^T`` with ``X_t = Cov(x_{t+1}, x_t | y)``; ``A`` (H - 1, d, d), ``c`` (H - 1, d).
    """
    m, P, X = sm.means, sm.covs, sm.cross
    Ar = A[:, rows, :]
    e = m[1:, rows] - np.einsum("tij,tj->ti", Ar, m[:-1]) - c[:, rows]
    XA = X[:, rows, :] @ Ar.transpose(0, 2, 1)
    second = (
        e[:, :, None] * e[:, None, :]
        + P[1:, rows, rows]
        - XA
        - XA.transpose(0, 2, 1)
        + Ar @ P[:-1] @ Ar.transpose(0, 2, 1)
    )
    return second.mean(axis=0)
