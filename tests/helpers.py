"""Shared test utilities: derivative checks that report the worst entry."""

from __future__ import annotations

import numpy as np


def assert_jacobian_close(analytic, numeric, *, rtol=1e-6, label=""):
    """Asserts |analytic - numeric| <= rtol * max(1, max|numeric|), naming the worst entry."""
    analytic, numeric = np.asarray(analytic), np.asarray(numeric)
    assert analytic.shape == numeric.shape, f"{label}: shapes {analytic.shape} vs {numeric.shape}"
    tol = rtol * max(1.0, float(np.abs(numeric).max(initial=0.0)))
    err = np.abs(analytic - numeric)
    worst = np.unravel_index(int(err.argmax()), err.shape) if err.size else ()
    assert err.max(initial=0.0) <= tol, (
        f"{label}: worst entry {worst}: analytic {analytic[worst]:.9g} vs finite differences "
        f"{numeric[worst]:.9g} (error {err[worst]:.3g} > tol {tol:.3g})"
    )


def random_knots(space, nu, rng, n=3, u_scale=1.0):
    """Random (x, u) pairs: states from the space, Gaussian controls."""
    return [(space.random(rng), u_scale * rng.standard_normal(nu)) for _ in range(n)]


def central_gradient(f, w, relative_step):
    """Central differences of a scalar function, each step relative to its weight."""
    numeric = np.empty_like(w)
    for k in range(w.size):
        h = relative_step * w[k]
        plus, minus = w.copy(), w.copy()
        plus[k] += h
        minus[k] -= h
        numeric[k] = (f(plus) - f(minus)) / (2 * h)
    return numeric
