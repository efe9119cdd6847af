"""Kalman filter and RTS smoother for linear-Gaussian chains with sparse observations.

Model, for ``t = 0 .. H - 1`` with state ``x_t`` (d,):

    x_0 ~ N(m0, P0),    x_{t+1} = diag(A_t, I) x_t + c_t + w_t,   w_t ~ N(0, Q),
    y_t = C_t x_t + e_t,  e_t ~ N(0, diag(r_t)),

where ``A_t`` (k, k) moves the first ``k <= d`` coordinates and the others are random walks
(biases, hidden controls), and ``y_t`` stacks the (possibly zero) observations made at step
``t``. The filter is the usual
covariance form, the smoother the RTS recursion, both O(H d^3); the marginal log-likelihood
``log p(y_0, .., y_{H-1})`` is the sum of the innovation log-densities. For the EM M-step
(Shumway & Stoffer 1982) the smoother returns, instead of the H covariances, what the M-step
reads of them: the posterior variance of every observation row and the mean second moment of
the transition residuals. The memory is then O(H d^2) for the filtered covariances alone
(the predicted ones are recomputed on the way back) plus O(R) for R observation rows.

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
    """Posterior moments given all observations, as far as the EM reads them."""

    means: Array
    """Smoothed means (H, d)."""
    row_variances: Array
    """Posterior variance ``C[i] Cov(x_{steps[i]} | y) C[i]^T`` of every observation row (R,),
    in the order of the observations."""
    moment: Array
    """``mean_t E[e_t e_t^T | y]`` of the transition residuals ``e_t = x_{t+1} - A_t x_t - c_t``
    of the first k (moving) coordinates, (k, k)."""
    random_walk_moment: Array
    """The same of the other (random-walk) coordinates, ``e_t = x_{t+1} - x_t - c_t``,
    (d - k, d - k)."""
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
        Smoothed means, row variances, the transition moment and the log-likelihood.
    """
    H = A.shape[0] + 1
    order = np.argsort(obs.steps, kind="stable")
    offsets = np.searchsorted(obs.steps[order], np.arange(H + 1))
    means, sorted_variances, moment, walk_moment, loglik = _smooth_kernel(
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
    row_variances = np.empty_like(sorted_variances)
    row_variances[order] = sorted_variances
    return Smoothed(means, row_variances, moment, walk_moment, float(loglik))


@numba.njit(cache=True)
def _smooth_kernel(A, c, Q, m0, P0, offsets, C, y, r):
    """Filter and RTS smoother; the rows of step t are ``offsets[t]:offsets[t + 1]``.

    A compiled kernel (the whole recursion, so that no Python runs per step); its loops are
    the recursions' own.
    """
    H, d, k = offsets.shape[0] - 1, m0.shape[0], A.shape[1]
    mf = np.empty((H, d))
    Pf = np.empty((H, d, d))
    mp = np.empty((H, d))
    loglik = 0.0
    m, P = m0.copy(), P0.copy()
    PC = np.empty(d)
    nz = np.empty(d, dtype=np.int64)
    for t in range(H):
        if t > 0:
            m[:k] = A[t - 1] @ m[:k]
            m += c[t - 1]
            P = _predict(A[t - 1], P, Q)
        mp[t] = m
        if offsets[t + 1] > offsets[t]:
            for i in range(offsets[t], offsets[t + 1]):
                # scalar update in place: PC = P C_i^T, S = C_i P C_i^T + r_i; the rows are
                # sparse (a position and a bias), so PC sums over the nonzeros only
                nnz = 0
                for a in range(d):
                    if C[i, a] != 0.0:
                        nz[nnz] = a
                        nnz += 1
                PC[:] = 0.0
                innovation = y[i]
                for q in range(nnz):
                    a = nz[q]
                    innovation -= C[i, a] * m[a]
                    for b in range(d):
                        PC[b] += P[b, a] * C[i, a]
                S = r[i]
                for q in range(nnz):
                    S += C[i, nz[q]] * PC[nz[q]]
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
    variances = np.empty(C.shape[0])
    Ps_next = Pf[H - 1].copy()
    _row_variances(C, Ps_next, offsets[H - 1], offsets[H], variances)
    moment = np.zeros((k, k))
    walk_moment = np.zeros((d - k, d - k))
    AP = np.empty((d, d))
    for t in range(H - 2, -1, -1):
        AP[:k] = A[t] @ Pf[t, :k]
        AP[k:] = Pf[t, k:]
        # G_t^T = Pp_{t+1}^-1 A_t Pf_t (Pp symmetric), Pp_{t+1} recomputed from Pf_t
        Gt = _solve_positive_definite(_predict(A[t], Pf[t], Q), AP)
        ms[t] = mf[t] + Gt.T @ (ms[t + 1] - mp[t + 1])
        cross = Ps_next @ Gt
        # Pf + G (Ps_{t+1} - Pp_{t+1}) G^T, where Pp_{t+1} G^T = A_t Pf_t
        Ps = Pf[t] + Gt.T @ (cross - AP)
        Ps = 0.5 * (Ps + Ps.T)
        _row_variances(C, Ps, offsets[t], offsets[t + 1], variances)
        _add_transition_moment(moment, A[t], c[t], ms[t], ms[t + 1], Ps, Ps_next, cross)
        _add_walk_moment(walk_moment, k, c[t], ms[t], ms[t + 1], Ps, Ps_next, cross)
        Ps_next = Ps
    steps = max(H - 1, 1)
    return ms, variances, moment / steps, walk_moment / steps, loglik


@numba.njit(cache=True)
def _predict(F, P, Q):
    """``diag(F, I) P diag(F, I)^T + Q``: only the first k rows and columns move."""
    k = F.shape[0]
    out = P.copy()
    FP = F @ P[:k]
    out[:k, k:] = FP[:, k:]
    out[k:, :k] = FP[:, k:].T
    out[:k, :k] = np.ascontiguousarray(FP[:, :k]) @ F.T
    return out + Q


@numba.njit(cache=True)
def _row_variances(C, P, begin, end, out):
    """``out[i] = C[i] P C[i]^T`` for the rows ``begin:end``."""
    for i in range(begin, end):
        out[i] = C[i] @ (P @ C[i])


@numba.njit(cache=True)
def _add_transition_moment(moment, F, c, m_t, m_next, P_t, P_next, cross):
    """Adds ``E[e e^T]`` of ``e = x_{t+1}[:k] - F x_t[:k] - c[:k]`` to ``moment`` (k, k).

    ``E[e e^T] = ebar ebar^T + P_{t+1} - X F^T - F X^T + F P_t F^T`` on the first k
    coordinates, with ``X = Cov(x_{t+1}, x_t | y)``.
    """
    k = F.shape[0]
    e = m_next[:k] - F @ m_t[:k] - c[:k]
    X = np.ascontiguousarray(cross[:k, :k])
    XF = X @ F.T
    moment += (
        np.outer(e, e) + P_next[:k, :k] - XF - XF.T + F @ np.ascontiguousarray(P_t[:k, :k]) @ F.T
    )


@numba.njit(cache=True)
def _add_walk_moment(moment, k, c, m_t, m_next, P_t, P_next, cross):
    """Adds ``E[e e^T]`` of ``e = x_{t+1}[k:] - x_t[k:] - c[k:]`` to ``moment`` (d - k, d - k).

    ``E[e e^T] = ebar ebar^T + P_{t+1} - X - X^T + P_t`` on those coordinates, with ``X =
    Cov(x_{t+1}, x_t | y)``.
    """
    d = m_t.shape[0]
    e = m_next[k:] - m_t[k:] - c[k:]
    for a in range(k, d):
        for b in range(a, d):
            value = e[a - k] * e[b - k] + P_next[a, b] - cross[a, b] - cross[b, a] + P_t[a, b]
            moment[a - k, b - k] += value
            if b > a:
                moment[b - k, a - k] += value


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
