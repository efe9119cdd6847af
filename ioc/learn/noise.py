"""The noise the demonstrations show: white measurement noise on states and controls, estimated
from how far each recorded step is off the dynamics.

A demonstration recorded with noise ``e_t ~ N(0, sigma_x^2 I)`` on its states and
``n_t ~ N(0, sigma_u^2 I)`` on its controls is off its dynamics, to first order, by

    d_t = f(x_t, u_t) (-) x_{t+1} = F_x e_t + F_u n_t - e_{t+1},
    Cov(d_t) = sigma_x^2 (F_x F_x^T + I) + sigma_u^2 F_u F_u^T,

with the Jacobians ``F_x, F_u`` of one step at the recorded knot. The RMS of ``d_t`` alone mixes
the two noises with the robot's inertia: a light link's ``F_u`` is large, and on the kinova arms
of the benchmark zoo the RMS defect was 16 times the state noise. The estimate here maximises
the Gaussian likelihood of the defects, knot by knot, over the two variances (the defects of
neighbouring knots share ``e_{t+1}``; treating them as independent keeps the estimate
consistent). For a ratio ``rho = sigma_u^2 / sigma_x^2`` the state variance has the closed form
``mean_t d_t^T (A_t + rho B_t)^-1 d_t / n``; the ratio is searched on a logarithmic grid and
refined. Knots far off the fitted noise (a glitch or a pause of a recording) are trimmed and the
noise fitted again (:data:`TRIM`). On the 30 problems of the development zoo at noise 0.01 it
gave 0.0093 to 0.0104 (0.0096 to 0.0104 without the trimming).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.stats

from ioc.solvers import Problem
from ioc.types import Array

TRIM = 1e-3
"""A knot whose whitened defect is beyond this upper quantile of its chi-square distribution at
the fitted noise is an outlier (a glitch or a pause in a recording, a start off the manifold):
the noise is fitted again without it (:data:`TRIM_ROUNDS` times at most). White noise loses
0.1% of its knots, and its variance estimate 0.3-0.5% (more for fewer coordinates)."""
TRIM_ROUNDS = 3
RATIO_RANGE = (1e-8, 1e8)
"""The range of ``sigma_u^2 / sigma_x^2`` searched; at its ends one noise is all of it."""
_GRID = 33


@dataclass(frozen=True)
class NoiseEstimate:
    """Standard deviations of the white noise on the demonstrations (0 for exact rollouts)."""

    states: float
    """Per tangent coordinate of the states (rad, rad/s, m, ...)."""
    controls: float
    """Per control."""


def step_defects(problem: Problem, demo) -> Array:
    """How far each recorded step of ``demo`` is off ``problem``'s dynamics:
    ``f(x_t, u_t) (-) x_{t+1}`` (T, ndx), non-finite where the demonstration is too large.
    """
    dynamics, space = problem.dynamics, problem.dynamics.space
    xs, us = np.asarray(demo.xs), np.asarray(demo.us)
    out = np.empty((len(us), space.ndx))
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(len(us)):
            out[t] = space.difference(xs[t + 1], dynamics.step(xs[t], us[t], check=False))
    return out


def demonstration_noise(problem: Problem, demos) -> NoiseEstimate:
    """The maximum-likelihood white noise on states and controls that explains the dynamics
    defects of ``demos`` (trajectories on ``problem``'s grid; the module docstring).

    Demonstrations without defects give zeros; non-finite defects (a demonstration far off
    the dynamics) give infinite noise.
    """
    dynamics, space = problem.dynamics, problem.dynamics.space
    defects, A, B = [], [], []
    with np.errstate(over="ignore", invalid="ignore"):
        for demo in demos:
            xs, us = np.asarray(demo.xs), np.asarray(demo.us)
            steps = step_defects(problem, demo)
            if not np.all(np.isfinite(steps)):
                return NoiseEstimate(np.inf, np.inf)
            defects.append(steps)
            lin = dynamics.linearize(xs, us)
            fx, fu = np.asarray(lin.fx)[: len(us)], np.asarray(lin.fu)[: len(us)]
            A.append(fx @ np.swapaxes(fx, 1, 2) + np.eye(space.ndx))
            B.append(fu @ np.swapaxes(fu, 1, 2))
    d, A, B = np.concatenate(defects), np.concatenate(A), np.concatenate(B)
    if not d.size or not np.any(d):
        return NoiseEstimate(0.0, 0.0)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        return NoiseEstimate(np.inf, np.inf)
    a, log_ratio = _likelihood_fit(d, A, B)
    for _ in range(TRIM_ROUNDS):  # knots far off the fitted noise are outliers, not noise
        S = a * (A + np.exp(log_ratio) * B)
        quad = np.einsum("ti,ti->t", d, np.linalg.solve(S, d[..., None])[..., 0])
        kept = quad <= scipy.stats.chi2.ppf(1.0 - TRIM, d.shape[1])
        if kept.all() or kept.sum() < d.shape[0] // 2:
            break
        d, A, B = d[kept], A[kept], B[kept]
        a, log_ratio = _likelihood_fit(d, A, B)
    return NoiseEstimate(float(np.sqrt(a)), float(np.sqrt(a * np.exp(log_ratio))))


def _likelihood_fit(d: Array, A: Array, B: Array) -> tuple[float, float]:
    """The state variance and the log variance ratio of the maximum likelihood of the defects
    ``d`` (N, n) with covariances ``a (A_t + rho B_t)`` (the module docstring).
    """
    n = d.size

    def profile(log_ratio: float) -> tuple[float, float]:
        """The state variance at this ratio and the negative log-likelihood (up to constants)."""
        S = A + np.exp(log_ratio) * B
        quad = np.einsum("ti,ti->", d, np.linalg.solve(S, d[..., None])[..., 0])
        a = max(quad / n, 1e-300)
        return a, n * np.log(a) + float(np.sum(np.linalg.slogdet(S)[1]))

    grid = np.linspace(*np.log(RATIO_RANGE), _GRID)
    values = [profile(r)[1] for r in grid]
    i = int(np.argmin(values))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, _GRID - 1)]
    best = scipy.optimize.minimize_scalar(lambda r: profile(r)[1], bounds=(lo, hi),
                                          method="bounded", options={"xatol": 1e-3})  # fmt: skip
    log_ratio = float(best.x) if best.fun <= values[i] else float(grid[i])
    return profile(log_ratio)[0], log_ratio
