"""Compiled (numba) accumulation kernels of the Gauss-Newton cost derivatives.

Adding ``J^T W r`` and ``J^T W J`` of a small residual into views of the stacked derivative arrays
costs a handful of numpy calls per feature whose overhead dominates at these sizes; one compiled
loop does it in a fraction of the time. Signatures are explicit (any strides, writable arrays),
so each kernel compiles once and is cached on disk.
"""

from __future__ import annotations

import numba

from ioc.types import Array


@numba.njit("void(f8[:, :], f8[:, :, :], f8[:, :], f8[:, :, :], f8[:])", cache=True)
def add_gauss_newton(g: Array, H: Array, r: Array, J: Array, W: Array) -> None:  # pragma: no cover
    """``g[t] += J[t]^T (W r[t])`` and ``H[t] += J[t]^T diag(W) J[t]`` for every knot ``t``.

    Args:
        g: Gradient view, (n, k), updated in place.
        H: Hessian view, (n, k, k), updated in place.
        r: Residuals, (n, m).
        J: Their Jacobians, (n, m, k).
        W: Residual weights (already multiplied by the feature weight), (m,).
    """
    n, m, k = J.shape
    for t in range(n):
        for a in range(m):
            wr = W[a] * r[t, a]
            for i in range(k):
                Jai = J[t, a, i]
                if Jai != 0.0:
                    g[t, i] += Jai * wr
                    wJ = W[a] * Jai
                    for j in range(k):
                        H[t, i, j] += wJ * J[t, a, j]


@numba.njit("void(f8[:, :], f8[:, :, :], f8[:, :], f8[:])", cache=True)
def add_diagonal(g: Array, H: Array, r: Array, W: Array) -> None:  # pragma: no cover
    """``g[t] += W r[t]`` and ``H[t] += diag(W)``: a residual with identity Jacobian.

    Args:
        g: Gradient view, (n, m), updated in place.
        H: Hessian view, (n, m, m), updated in place.
        r: Residuals, (n, m).
        W: Residual weights (already multiplied by the feature weight), (m,).
    """
    n, m = r.shape
    for t in range(n):
        for i in range(m):
            g[t, i] += W[i] * r[t, i]
            H[t, i, i] += W[i]
