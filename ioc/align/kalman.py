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
time spent in Python being the same for any ``H``. A chain made of independent sub-chains
(the alignment's kinematic model, one per dimension) is smoothed one sub-chain at a time
(:func:`smooth_independent`).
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


def smooth_independent(
    A: Array, c: Array, Q: Array, m0: Array, P0: Array, obs: Observations,
    groups: Sequence[npt.NDArray[np.int64]],
) -> Smoothed:  # fmt: skip
    """:func:`smooth` of a chain made of independent sub-chains, one at a time.

    When the coordinates fall into groups that neither the transitions, the process noise, the
    prior nor any observation row couple, the posterior is the product of the groups' own
    posteriors: smoothing each group alone gives the same moments and log-likelihood at
    O(H sum_g d_g^3) instead of O(H d^3) (the kinematic model of the alignment is independent
    per dimension: n chains of ``3 + K`` coordinates instead of one of ``n (3 + K)``).

    Args:
        A: Transition matrices of the first k coordinates (H - 1, k, k), as for :func:`smooth`.
        c: Transition offsets (H - 1, d).
        Q: Process noise covariance (d, d).
        m0: Prior mean of x_0 (d,).
        P0: Prior covariance of x_0 (d, d).
        obs: The observations of all H steps.
        groups: Coordinate indices of each group (d_g,), each increasing, together every
            coordinate once; an observation row must touch one group only (a row of zeros may
            go to any).

    Returns:
        What :func:`smooth` returns for the whole chain.
    """
    H, d, k = A.shape[0] + 1, m0.shape[0], A.shape[1]
    owner = np.empty(d, dtype=np.int64)
    for g, idx in enumerate(groups):
        owner[idx] = g
    row_group = owner[np.argmax(obs.C != 0.0, axis=1)]
    apart = owner[:, None] != owner[None, :]
    assert not (np.any(Q[apart]) or np.any(P0[apart]) or np.any(A[:, apart[:k, :k]])), "coupled"
    means = np.empty((H, d))
    row_variances = np.empty(obs.y.shape[0])
    moment, walk_moment, loglik = np.zeros((k, k)), np.zeros((d - k, d - k)), 0.0
    outside = np.count_nonzero(obs.C)  # the entries of no group's rows and columns
    for g, idx in enumerate(groups):
        moving, walk = idx[idx < k], idx[idx >= k]
        rows = np.flatnonzero(row_group == g)
        sub = Observations(obs.steps[rows], obs.C[np.ix_(rows, idx)], obs.y[rows], obs.r[rows])
        outside -= np.count_nonzero(sub.C)
        part = smooth(
            A[:, moving][:, :, moving], c[:, idx], Q[np.ix_(idx, idx)], m0[idx],
            P0[np.ix_(idx, idx)], sub,
        )  # fmt: skip
        means[:, idx] = part.means
        row_variances[rows] = part.row_variances
        moment[np.ix_(moving, moving)] = part.moment
        walk_moment[np.ix_(walk - k, walk - k)] = part.random_walk_moment
        loglik += part.loglik
    assert outside == 0, "an observation row couples groups"
    # between groups the residuals are uncorrelated: their moment is that of the means
    steps = max(H - 1, 1)
    e = means[1:, :k] - np.einsum("tij,tj->ti", A, means[:-1, :k]) - c[:, :k]
    moment[apart[:k, :k]] = (e.T @ e)[apart[:k, :k]] / steps
    e = means[1:, k:] - means[:-1, k:] - c[:, k:]
    walk_moment[apart[k:, k:]] = (e.T @ e)[apart[k:, k:]] / steps
    return Smoothed(means, row_variances, moment, walk_moment, loglik)


@numba.njit(cache=True)
def _smooth_kernel(A, c, Q, m0, P0, offsets, C, y, r):
    """Filter and RTS smoother; the rows of step t are ``offsets[t]:offsets[t + 1]``.

    A compiled kernel (the whole recursion, so that no Python runs per step). Its loops are the
    recursions' own, written out on buffers allocated once: on these small states (d of 8 to
    30) a call to BLAS or LAPACK per product, and a fresh array per step, cost several times
    the arithmetic.
    """
    H, d, k = offsets.shape[0] - 1, m0.shape[0], A.shape[1]
    mf = np.empty((H, d))
    Pf = np.empty((H, d, d))
    mp = np.empty((H, d))
    loglik = 0.0
    m, P = m0.copy(), P0.copy()
    PC = np.empty(d)
    nz = np.empty(d, dtype=np.int64)
    work = np.empty((k, d))
    for t in range(H):
        if t > 0:
            _predict_mean(A[t - 1], c[t - 1], m, PC)
            _predict(A[t - 1], P, Q, P, work)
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
                    for b in range(d):  # P is symmetric: its row a, read contiguously
                        PC[b] += P[a, b] * C[i, a]
                S = r[i]
                for q in range(nnz):
                    S += C[i, nz[q]] * PC[nz[q]]
                loglik -= 0.5 * (innovation * innovation / S + np.log(S) + _LOG_2PI)
                # m + P C^T S^-1 innovation, P - P C^T S^-1 C P
                for a in range(d):
                    m[a] += PC[a] * (innovation / S)
                    for b in range(d):
                        P[a, b] -= PC[a] * PC[b] / S
            _symmetrise(P)
        mf[t] = m
        Pf[t] = P
    ms = mf.copy()
    variances = np.empty(C.shape[0])
    Ps_next, Ps = Pf[H - 1].copy(), np.empty((d, d))
    _row_variances(C, Ps_next, offsets[H - 1], offsets[H], variances)
    moment = np.zeros((k, k))
    walk_moment = np.zeros((d - k, d - k))
    AP, Pp, Gt = np.empty((d, d)), np.empty((d, d)), np.empty((d, d))
    cross, L = np.empty((d, d)), np.empty((d, d))
    for t in range(H - 2, -1, -1):
        Pt = Pf[t]
        # AP = diag(A_t, I) Pf_t; G_t^T = Pp_{t+1}^-1 AP (Pp symmetric, recomputed from Pf_t)
        _multiply(A[t], Pt[:k], AP[:k])
        AP[k:] = Pt[k:]
        _predict(A[t], Pt, Q, Pp, work)
        _solve_positive_definite(Pp, AP, L, Gt)
        # (the loops run along rows: contiguous, whatever d)
        ms[t] = mf[t]
        for b in range(d):
            step = ms[t + 1, b] - mp[t + 1, b]
            for a in range(d):
                ms[t, a] += Gt[b, a] * step
        _multiply(Ps_next, Gt, cross)
        # Ps_t = Pf_t + G (Ps_{t+1} - Pp_{t+1}) G^T, where Pp_{t+1} G^T = A_t Pf_t
        AP -= cross
        Ps[:] = Pt
        for e in range(d):
            for a in range(d):
                g = Gt[e, a]
                for b in range(d):
                    Ps[a, b] -= g * AP[e, b]
        _symmetrise(Ps)
        _row_variances(C, Ps, offsets[t], offsets[t + 1], variances)
        _add_transition_moment(moment, A[t], c[t], ms[t], ms[t + 1], Ps, Ps_next, cross)
        _add_walk_moment(walk_moment, k, c[t], ms[t], ms[t + 1], Ps, Ps_next, cross)
        Ps_next, Ps = Ps, Ps_next
    steps = max(H - 1, 1)
    return ms, variances, moment / steps, walk_moment / steps, loglik


@numba.njit(cache=True)
def _multiply(X, Y, out):
    """``out = X Y`` (no BLAS call: the matrices are small), along the rows of Y and out."""
    for a in range(X.shape[0]):
        out[a] = 0.0
        for e in range(X.shape[1]):
            x = X[a, e]
            for b in range(Y.shape[1]):
                out[a, b] += x * Y[e, b]


@numba.njit(cache=True)
def _symmetrise(P):
    """``P = (P + P^T) / 2`` in place, against round-off."""
    for a in range(P.shape[0]):
        for b in range(a + 1, P.shape[0]):
            value = 0.5 * (P[a, b] + P[b, a])
            P[a, b] = value
            P[b, a] = value


@numba.njit(cache=True)
def _predict_mean(F, c, m, buffer):
    """``m = diag(F, I) m + c`` in place (``buffer`` of at least k entries)."""
    k = F.shape[0]
    for a in range(k):
        total = 0.0
        for b in range(k):
            total += F[a, b] * m[b]
        buffer[a] = total
    m[:k] = buffer[:k]
    m += c


@numba.njit(cache=True)
def _predict(F, P, Q, out, work):
    """``out = diag(F, I) P diag(F, I)^T + Q`` (``out`` may be ``P``); ``work`` is (k, d).

    Only the first k rows and columns move.
    """
    k, d = F.shape[0], P.shape[0]
    _multiply(F, P[:k], work)  # F P[:k]
    for a in range(k):
        for b in range(k):
            total = 0.0
            for e in range(k):
                total += work[a, e] * F[b, e]
            out[a, b] = total + Q[a, b]
    for a in range(k):
        for b in range(k, d):
            out[a, b] = work[a, b] + Q[a, b]
            out[b, a] = work[a, b] + Q[b, a]
    for a in range(k, d):
        for b in range(k, d):
            out[a, b] = P[a, b] + Q[a, b]


@numba.njit(cache=True)
def _row_variances(C, P, begin, end, out):
    """``out[i] = C[i] P C[i]^T`` for the rows ``begin:end``."""
    d = P.shape[0]
    for i in range(begin, end):
        total = 0.0
        for a in range(d):
            if C[i, a] != 0.0:
                for b in range(d):
                    total += C[i, a] * P[a, b] * C[i, b]
        out[i] = total


@numba.njit(cache=True)
def _add_transition_moment(moment, F, c, m_t, m_next, P_t, P_next, cross):
    """Adds ``E[e e^T]`` of ``e = x_{t+1}[:k] - F x_t[:k] - c[:k]`` to ``moment`` (k, k).

    ``E[e e^T] = ebar ebar^T + P_{t+1} - X F^T - F X^T + F P_t F^T`` on the first k
    coordinates, with ``X = Cov(x_{t+1}, x_t | y)``.
    """
    k = F.shape[0]
    e = np.empty(k)
    for a in range(k):
        total = m_next[a] - c[a]
        for b in range(k):
            total -= F[a, b] * m_t[b]
        e[a] = total
    XF = np.empty((k, k))  # X F^T
    FP = np.empty((k, k))  # F P_t
    for a in range(k):
        for b in range(k):
            x, p = 0.0, 0.0
            for j in range(k):
                x += cross[a, j] * F[b, j]
                p += F[a, j] * P_t[j, b]
            XF[a, b], FP[a, b] = x, p
    for a in range(k):
        for b in range(k):
            FPF = 0.0
            for j in range(k):
                FPF += FP[a, j] * F[b, j]
            moment[a, b] += e[a] * e[b] + P_next[a, b] - XF[a, b] - XF[b, a] + FPF


@numba.njit(cache=True)
def _add_walk_moment(moment, k, c, m_t, m_next, P_t, P_next, cross):
    """Adds ``E[e e^T]`` of ``e = x_{t+1}[k:] - x_t[k:] - c[k:]`` to ``moment`` (d - k, d - k).

    ``E[e e^T] = ebar ebar^T + P_{t+1} - X - X^T + P_t`` on those coordinates, with ``X =
    Cov(x_{t+1}, x_t | y)``.
    """
    d = m_t.shape[0]
    for a in range(k, d):
        ea = m_next[a] - m_t[a] - c[a]
        for b in range(a, d):
            eb = m_next[b] - m_t[b] - c[b]
            value = ea * eb + P_next[a, b] - cross[a, b] - cross[b, a] + P_t[a, b]
            moment[a - k, b - k] += value
            if b > a:
                moment[b - k, a - k] += value


@numba.njit(cache=True)
def _solve_positive_definite(S, B, L, X):
    """``X = S^-1 B`` for ``S`` (n, n) symmetric positive definite, by Cholesky ``S = L L^T``.

    ``L`` (n, n) is a work buffer. LAPACK's solve costs several times more on these small
    systems.
    """
    n, e = B.shape
    for j in range(n):
        total = S[j, j]
        for q in range(j):
            total -= L[j, q] * L[j, q]
        if not total > 0.0:
            raise ValueError("the predicted covariance of the smoother is not positive definite")
        L[j, j] = np.sqrt(total)
        for i in range(j + 1, n):
            total = S[i, j]
            for q in range(j):
                total -= L[i, q] * L[j, q]
            L[i, j] = total / L[j, j]
    for i in range(n):  # L Y = B, along the rows
        X[i] = B[i]
        for q in range(i):
            f = L[i, q]
            for j in range(e):
                X[i, j] -= f * X[q, j]
        X[i] /= L[i, i]
    for i in range(n - 1, -1, -1):  # L^T X = Y
        for q in range(i + 1, n):
            f = L[q, i]
            for j in range(e):
                X[i, j] -= f * X[q, j]
        X[i] /= L[i, i]
