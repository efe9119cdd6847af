"""The time-index model of the alignment and its banded dynamic program (Coates et al. 2008, 3.2).

Sample ``j`` of demo ``k`` sits at the hidden step ``tau^k_j``, with ``tau^k_0 = 0``,
``tau^k_{N_k - 1} = H - 1`` and steps ``tau^k_{j+1} - tau^k_j`` in {0, .., 4} (0: a pause, 3
and 4: fast segments; Coates et al. use 0-3 with a hidden clock as fine as the samples, here
it is twice as fine: ``checks.HORIZON_RATIO``), drawn with probabilities that depend on the
demo and on the phase: the hidden steps are cut into ``S`` equal segments and ``d^k_s`` is the
step distribution of demo ``k`` in segment ``s`` (the segment of the step's landing point),
under a Dirichlet prior. Real pacing changes along a maneuver (slow in a tight turn, fast on a
straight), which one distribution per demo cannot follow. Given the observation log-likelihood
of every sample at every hidden step of a band around the previous indices,
:func:`time_index_dp` finds the best monotone indices in O(N_k * band).
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

from ioc.types import Array

STEPS = 5
"""Time-index steps are 0 to 4 hidden steps."""
SEGMENTS = 6
"""Number of phase segments with their own step distribution (about two per maneuver phase)."""
RATE_WIDTH = 7
"""Samples over which :func:`local_rates` measures the slope of a time map (a box of 7 beat
Gaussians of std 3 and 5 and boxes of 11 and 15 on the bench's development seeds)."""
_DIRICHLET_PSEUDO_COUNT = 1.0
"""Pseudo-count per step of the Dirichlet prior on d^k_s: keeps every step possible."""


def segments(H: int, S: int = SEGMENTS) -> npt.NDArray[np.int64]:
    """The segment (0 .. S - 1) of every hidden step (H,)."""
    return np.minimum(np.arange(H) * S // H, S - 1).astype(np.int64)


def linear_time_indices(lengths: npt.NDArray[np.int64], H: int) -> list[npt.NDArray[np.int64]]:
    """The initial indices: every demo at its own constant pace from step 0 to H - 1."""
    return [np.rint(np.arange(N) * (H - 1) / (N - 1)).astype(np.int64) for N in lengths]


def _counts(tk: npt.NDArray[np.int64], segment: npt.NDArray[np.int64], S: int) -> Array:
    """Number of steps of each size (S, STEPS) per segment of their landing step."""
    flat = segment[tk[1:]] * STEPS + np.diff(tk)
    return np.bincount(flat, minlength=S * STEPS).reshape(S, STEPS).astype(float)


def step_probabilities(tau: list[npt.NDArray[np.int64]], segment: npt.NDArray[np.int64]) -> Array:
    """MAP d^k_s under Dirichlet(1 + pseudo-count) from the step counts, (K, S, STEPS)."""
    S = int(segment.max()) + 1
    out = np.empty((len(tau), S, STEPS))
    for k, tk in enumerate(tau):
        counts = _counts(tk, segment, S) + _DIRICHLET_PSEUDO_COUNT
        out[k] = counts / counts.sum(axis=1, keepdims=True)
    return out


def log_prior(tau: list[npt.NDArray[np.int64]], steps: Array, segment) -> float:
    """Returns log p(tau | d) + log p(d) (the Dirichlet prior up to a constant)."""
    total = 0.0
    for tk, dk in zip(tau, steps, strict=True):
        counts = _counts(tk, segment, dk.shape[0])
        total += float(((counts + _DIRICHLET_PSEUDO_COUNT) * np.log(dk)).sum())
    return total


def local_rates(tau_k: npt.NDArray[np.int64], width: int = RATE_WIDTH) -> Array:
    """The slope of a time map, hidden steps per sample (N_k,), over ``width`` samples.

    The steps are whole hidden steps (0-4): the slope is that of the map smoothed by a box of
    ``width`` samples, the ends extended by point reflection (linearly).
    """
    N = tau_k.shape[0]
    half = min(width // 2, N - 1)
    t = tau_k.astype(float)
    padded = np.concatenate([2 * t[0] - t[half:0:-1], t, 2 * t[-1] - t[-2 : -half - 2 : -1]])
    total = np.concatenate([np.zeros(1), np.cumsum(padded)])
    smooth = (total[2 * half + 1 :] - total[: -2 * half - 1]) / (2 * half + 1)
    # np.gradient's: central differences inside, one-sided at the ends
    slope = np.empty(N)
    slope[1:-1] = 0.5 * (smooth[2:] - smooth[:-2])
    slope[0], slope[-1] = smooth[1] - smooth[0], smooth[-1] - smooth[-2]
    return slope


def band_log_likelihoods(y, pred, var, lo, B, scale=None):
    """Gaussian log-likelihoods, up to a constant, of the samples in the band of the DP.

    ``ll[j, c] = -0.5 sum_i (y[j, i] - scale[j, i] pred[t, i])^2 / var[i]`` at the hidden step
    ``t = lo[j] + c``, for ``y`` (N, m), ``pred`` (H, m), ``var`` (m,) and ``scale`` (N, m)
    (default ones); -inf at steps outside [0, H) and, for the first and last sample, at steps
    other than 0 and H - 1. Returns ``ll`` (N, B).
    """
    scale = np.ones_like(y) if scale is None else np.ascontiguousarray(scale, dtype=float)
    return _band_kernel(y, pred, var, lo, B, scale)


@numba.njit(cache=True)
def _band_kernel(y, pred, var, lo, B, scale):
    """:func:`band_log_likelihoods` compiled (the loops over samples and band cells)."""
    N, m = y.shape
    H = pred.shape[0]
    ll = np.full((N, B), -np.inf)
    for j in range(N):
        for c in range(B):
            t = lo[j] + c
            if t < 0 or t >= H or (j == 0 and t != 0) or (j == N - 1 and t != H - 1):
                continue
            total = 0.0
            for i in range(m):
                e = y[j, i] - scale[j, i] * pred[t, i]
                total += e * e / var[i]
            ll[j, c] = -0.5 * total
    return ll


@numba.njit(cache=True)
def time_index_dp(ll, lo, logd, segment):
    """Maximises sum_j ll[j, tau_j - lo[j]] + logd[seg(tau_j), tau_j - tau_{j-1}] over tau.

    ``ll`` (N, B) is the observation log-likelihood of sample j at hidden step ``lo[j] + c``
    (-inf outside the band or the end constraints), ``logd`` (S, STEPS) the log step
    probabilities per segment, ``segment`` (H,) the segment of each step; O(N B) time. A
    compiled kernel: its loops over samples, band cells and steps are the alignment's inner
    loop (its branching is inherent).
    """
    N, B = ll.shape
    V = np.full((N, B), -np.inf)
    back = np.zeros((N, B), dtype=np.int64)
    V[0] = ll[0]
    for j in range(1, N):
        for c in range(B):
            if ll[j, c] == -np.inf:
                continue
            t = lo[j] + c
            best, best_s = -np.inf, -1
            for s in range(logd.shape[1]):
                cp = t - s - lo[j - 1]
                if 0 <= cp < B and V[j - 1, cp] > -np.inf:
                    value = V[j - 1, cp] + logd[segment[t], s]
                    if value > best:
                        best, best_s = value, s
            if best_s >= 0:
                V[j, c] = best + ll[j, c]
                back[j, c] = best_s
    tau = np.empty(N, dtype=np.int64)
    c = int(np.argmax(V[N - 1]))
    tau[N - 1] = lo[N - 1] + c
    for j in range(N - 1, 0, -1):
        tau[j - 1] = tau[j] - back[j, c]
        c = tau[j - 1] - lo[j - 1]
    return tau
