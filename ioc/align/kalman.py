"""Kalman filter and RTS smoother for linear-Gaussian chains with sparse observations.

Model, for ``t = 0 .. H - 1`` with state ``x_t`` (d,):

    x_0 ~ N(m0, P0),    x_{t+1} = A_t x_t + c_t + w_t,   w_t ~ N(0, Q),
    y_t = C_t x_t + e_t,  e_t ~ N(0, diag(r_t)),

where ``y_t`` stacks the (possibly zero) observations made at step ``t``. The filter is the usual
covariance form, the smoother the RTS recursion, both O(H d^3); the marginal log-likelihood
``log p(y_0, .., y_{H-1})`` is the sum of the innovation log-densities. The smoother also returns
the lag-one cross covariances ``Cov(x_{t+1}, x_t | y)`` needed by the EM M-step (Shumway & Stoffer
1982).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ioc.types import Array

_LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class Observation:
    """The observations made at one step: ``y = C x + e``, ``e ~ N(0, diag(r))``."""

    C: Array
    """Observation matrix (r, d)."""
    y: Array
    """Observed values (r,)."""
    r: Array
    """Noise variances (r,)."""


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


def smooth(
    A: Array,
    c: Array,
    Q: Array,
    m0: Array,
    P0: Array,
    observations: list[Observation | None],
) -> Smoothed:
    """Runs the Kalman filter forward and the RTS smoother backward.

    Args:
        A: Transition matrices (H - 1, d, d).
        c: Transition offsets (H - 1, d).
        Q: Process noise covariance (d, d).
        m0: Prior mean of x_0 (d,).
        P0: Prior covariance of x_0 (d, d).
        observations: For each of the H steps, its observations or None.

    Returns:
        Smoothed means, covariances, lag-one cross covariances and the log-likelihood.
    """
    H, d = len(observations), m0.shape[0]
    mf = np.empty((H, d))
    Pf = np.empty((H, d, d))
    mp = np.empty((H, d))
    Pp = np.empty((H, d, d))
    loglik = 0.0
    m, P = m0, P0
    for t in range(H):
        if t > 0:
            m = A[t - 1] @ m + c[t - 1]
            P = A[t - 1] @ P @ A[t - 1].T + Q
        mp[t], Pp[t] = m, P
        obs = observations[t]
        if obs is not None:
            PCt = P @ obs.C.T
            S = obs.C @ PCt
            S[np.diag_indices_from(S)] += obs.r
            # numpy's LAPACK, not scipy's: scipy's threaded potrs is ~50x slower on these small
            # systems when the cores are shared
            L = np.linalg.cholesky(S)
            innovation = obs.y - obs.C @ m
            solved_all = np.linalg.solve(S, np.column_stack((innovation, PCt.T)))
            solved, gain_t = solved_all[:, 0], solved_all[:, 1:]
            logdet = 2.0 * np.log(np.diag(L)).sum()
            loglik -= 0.5 * (innovation @ solved + logdet + obs.y.shape[0] * _LOG_2PI)
            m = m + PCt @ solved
            # P - P C^T S^-1 C P, symmetrised against round-off
            P = P - PCt @ gain_t
            P = 0.5 * (P + P.T)
        mf[t], Pf[t] = m, P
    ms = mf.copy()
    Ps = Pf.copy()
    cross = np.empty((H - 1, d, d))
    for t in range(H - 2, -1, -1):
        # G_t = Pf_t A_t^T Pp_{t+1}^{-1} (Pp symmetric)
        G = np.linalg.solve(Pp[t + 1], A[t] @ Pf[t]).T
        ms[t] = mf[t] + G @ (ms[t + 1] - mp[t + 1])
        Ps[t] = Pf[t] + G @ (Ps[t + 1] - Pp[t + 1]) @ G.T
        Ps[t] = 0.5 * (Ps[t] + Ps[t].T)
        cross[t] = Ps[t + 1] @ G.T
    return Smoothed(ms, Ps, cross, float(loglik))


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
