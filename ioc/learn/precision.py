"""How precisely noisy demonstrations determine the weights: Gauss-Newton standard errors (and
those of a likelihood's curvature, :func:`curvature_errors`).

At the solution ``theta`` of a least-squares fit ``min 0.5 |r(theta)|^2`` of ``m`` residuals in
``p`` parameters, with residuals that are independent noise of one variance ``sigma^2`` (what
the default loss of :mod:`ioc.learn.dlm` makes them: the controls are weighted by the ratio of
the state and control noise variances), the estimate's covariance is, to first order,

    Cov(theta) = sigma^2 (J^T J)^-1,    sigma^2 = |r|^2 / (m - p),

with ``J = dr/dtheta`` at the solution (the Gauss-Newton approximation of the loss's Hessian;
e.g. Seber & Wild, *Nonlinear Regression*, 1989, section 2.1). In the log-weight coordinates of
the learners (:meth:`ioc.learn.fit.Fit.weights`) a standard error is the relative standard error
of a weight. The start corrections that DLM estimates with the weights are parameters too: the
weights' block of the covariance is the marginal one, their uncertainty included.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ioc.types import Array

PRECISION_BAR = 0.02
"""A weight whose relative standard error exceeds this cannot be recovered to the zoo's 2 %
(``scripts/bench_zoo.py``) from these demonstrations: the fit says so among its doubts."""
RCOND = 1e-14
"""Singular values of ``J`` below this fraction of the largest are treated as this fraction:
a direction the residuals do not see gets a huge, finite variance."""

CURVATURE_RCOND = 1e-10
"""Curvatures below this fraction of the largest are raised to it in :func:`curvature_errors`:
the central differences of a gradient exact to about 1e-10 of its size resolve no less."""

__all__ = ["PRECISION_BAR", "Precision", "covariance", "curvature_errors", "gauss_newton_errors",
           "imprecise"]  # fmt: skip


@dataclass(frozen=True)
class Precision:
    """How precisely demonstrations determine the weights before any fit: the covariance of an
    efficient estimate at given weights and noise
    (:meth:`ioc.learn.DirectLossMinimization.precision`).
    """

    names: tuple[str, ...]
    """Feature names."""
    free: Array
    """Indices of the free weights (all but the fixed one)."""
    covariance: Array
    """Covariance (n_free, n_free) of the free weights' logarithms: relative errors."""

    @property
    def standard_errors(self) -> Array:
        """Relative standard error of every weight (K,); 0 for the fixed weight."""
        out = np.zeros(len(self.names))
        out[self.free] = np.sqrt(np.diag(self.covariance))
        return out

    def recovery_chance(
        self, weights: Array, tol: float, samples: int = 4000, seed: int = 0
    ) -> float:
        """The probability that an estimate with this covariance about ``weights`` has the
        relative error ``|w - weights| / |weights| <= tol`` (the fixed weight exact; Monte Carlo
        over ``samples`` draws of the log-weights, seeded).
        """
        w = np.asarray(weights, dtype=float)
        values, vectors = np.linalg.eigh(0.5 * (self.covariance + self.covariance.T))
        if not np.all(np.isfinite(values)):
            return float("nan")
        root = vectors * np.sqrt(np.maximum(values, 0.0))
        draws = np.random.default_rng(seed).standard_normal((samples, len(self.free))) @ root.T
        W = np.tile(w, (samples, 1))
        with np.errstate(over="ignore", invalid="ignore"):
            W[:, self.free] *= np.exp(draws)
            errors = np.linalg.norm(W - w, axis=1) / np.linalg.norm(w)
        return float(np.mean(errors <= tol))


def covariance(jacobian: Array, n: int) -> Array:
    """The leading ``n x n`` block of ``(J^T J)^-1`` (singular values below :data:`RCOND` of the
    largest raised to it): the covariance of the first ``n`` parameters of a least-squares fit
    with unit residual noise, the others' uncertainty included.
    """
    J = np.asarray(jacobian, dtype=float)
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    s = np.maximum(s, RCOND * s[0]) if s[0] > 0 else np.full_like(s, np.inf)
    v = vt[:, :n] / s[:, None]
    return v.T @ v


def gauss_newton_errors(jacobian: Array, residuals: Array, n: int) -> tuple[Array, float]:
    """Standard errors of the first ``n`` parameters of a least-squares solution.

    Args:
        jacobian: ``dr/dtheta`` at the solution (m, p).
        residuals: ``r`` at the solution (m,).
        n: How many leading parameters to report (the free log-weights).

    Returns:
        The standard errors (n,) and the noise ``sigma`` the residuals show; NaN standard errors
        when there are no more residuals than parameters.
    """
    J, r = np.asarray(jacobian, dtype=float), np.asarray(residuals, dtype=float)
    m, p = J.shape
    if m <= p or not np.all(np.isfinite(J)) or not np.all(np.isfinite(r)):
        return np.full(n, np.nan), float("nan")
    sigma2 = float(r @ r) / (m - p)
    return np.sqrt(sigma2 * np.diag(covariance(J, n))), float(np.sqrt(sigma2))


def curvature_errors(hessian: Array, n: int, rcond: float = CURVATURE_RCOND) -> Array:
    """Standard errors of the first ``n`` parameters of a likelihood's minimum from the Hessian
    of its negative logarithm (the Laplace posterior, or the observed information).

    While the Hessian has a curvature below ``rcond`` times its largest (flat or negative: a
    parameter the likelihood does not see, a stop short of the minimum), the parameter that
    direction moves most is undetermined (an infinite error) and left out; the others get the
    errors of the positive-definite rest, conditional on the undetermined ones (a Cholesky of
    the whole Hessian gives none at all).

    Returns:
        The standard errors (n,): infinite for the undetermined parameters; NaN if the
        Hessian is not finite or has no positive curvature.
    """
    H = np.asarray(hessian, dtype=float)
    if not np.all(np.isfinite(H)):
        return np.full(n, np.nan)
    H = 0.5 * (H + H.T)
    kept = list(range(H.shape[0]))
    while kept:
        curvatures, vectors = np.linalg.eigh(H[np.ix_(kept, kept)])
        if curvatures[0] > rcond * curvatures[-1]:
            break
        kept.pop(int(np.argmax(np.abs(vectors[:, 0]))))
    if not kept or not curvatures[-1] > 0:
        return np.full(n, np.nan)
    errors = np.full(n, np.inf)
    variances = np.diag(np.linalg.inv(H[np.ix_(kept, kept)]))
    for i, variance in zip(kept, variances, strict=True):
        if i < n:
            errors[i] = np.sqrt(variance)
    return errors


def imprecise(
    names,
    errors: Array,
    bar: float = PRECISION_BAR,
    source: str = "Gauss-Newton standard errors at the noise of the residuals",
) -> str:
    """The doubt for weights known to worse than ``bar`` (relative), or an empty string.

    ``source`` says where the standard errors come from (DLM's Gauss-Newton ones by default).
    """
    bad = [(k, e) for k, e in zip(names, errors, strict=True) if not e <= bar]
    if not bad:
        return ""
    listed = ", ".join(f"{k!r} +/-{100 * e:.2g}%" for k, e in bad)
    return f"the demonstrations determine {listed} only to worse than +/-{100 * bar:g}% ({source})"
