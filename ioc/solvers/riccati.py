"""Compiled kernels of the shooting solvers: the Riccati backward pass and a box-QP.

Notation (Mastalli et al., "Crocoddyl", ICRA 2020, eqs. (5)-(9); Tassa, Mansard & Todorov, ICRA
2014, for the box QP): along the horizon, ``fx, fu`` are the dynamics Jacobians, ``lx .. luu``
the cost derivatives (Gauss-Newton), ``fs[t]`` the gap ``f(x_{t-1}, u_{t-1}) (-) x_t`` (``fs[0] =
x0 (-) xs[0]``). The backward pass computes, for t = T-1 .. 0,

    Qx  = lx + fx' Vx',           Qu  = lu + fu' Vx',
    Qxx = lxx + fx' Vxx' fx,      Qux = lux + fu' Vxx' fx,      Quu = luu + fu' Vxx' fu + reg I,
    k = Quu^-1 Qu,  K = Quu^-1 Qux            (or the box-QP solution with clamped rows of K zero)
    Vx  = Qx - K' Qu (+ Vxx fs[t] when infeasible),   Vxx = Qxx - Qux' K + reg I,

with the control update ``u = u* - alpha k - K (x (-) x*)``. Everything runs in place on stacked
arrays; the kernels are compiled once by numba and cached on disk.
"""

from __future__ import annotations

import numba
import numpy as np

BOX_QP_MAX_ITER = 100
"""Projected-Newton iterations per knot (Crocoddyl's BoxQP maxiter)."""
BOX_QP_TOL = 1e-5
"""Stop when the free gradient's largest entry is at most this (Crocoddyl's BoxQP th_grad)."""
BOX_QP_ACCEPT = 0.1
"""Acceptance fraction of the projected line search (Crocoddyl's BoxQP th_acceptstep)."""


@numba.njit(cache=True)
def _cholesky(A, L):
    """Lower Cholesky factor of A into L; returns False if A is not positive definite."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = s / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@numba.njit(cache=True)
def _cho_solve(L, B, X):
    """Solves (L L') X = B for the columns of B (n, m) into X."""
    n, m = B.shape
    for c in range(m):
        for i in range(n):
            s = B[i, c]
            for p in range(i):
                s -= L[i, p] * X[p, c]
            X[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = X[i, c]
            for p in range(i + 1, n):
                s -= L[p, i] * X[p, c]
            X[i, c] = s / L[i, i]


@numba.njit(cache=True)
def box_qp(H, q, lb, ub, x, free):
    """Projected Newton for ``min 0.5 x'Hx + q'x`` s.t. ``lb <= x <= ub``, as Crocoddyl's BoxQP.

    Each iteration fixes the clamped variables (at a bound with the gradient pushing outwards),
    takes the Newton step on the free ones and backtracks along the projected path. The free set
    and the inverse of its Hessian block are those of the last iteration (computed before its
    step), which is what the gains use; this follows Crocoddyl 3.2.1's ``BoxQP::solve``,
    including its acceptance test (scripts/reference/CROCODDYL_CONVENTIONS.md, section 6).

    Args:
        H: Hessian (n, n), positive definite on every free block.
        q: Linear term (n,).
        lb: Lower bounds (n,), may be -inf.
        ub: Upper bounds (n,), may be +inf.
        x: Warm start (n,), overwritten with the solution.
        free: (n,) booleans, overwritten: True for the free variables.

    Returns:
        The inverse of the free block of H, embedded in an (n, n) matrix with zeros on clamped
        rows and columns, or an all-NaN matrix if a free block is not positive definite.

    A numba kernel, kept in one piece above the complexity bound of 15: its loops and branches
    (free set, Newton step, projected line search) run per knot and iteration, where a call out
    of the compiled loop costs more than the arithmetic.
    """
    n = q.shape[0]
    for i in range(n):
        x[i] = min(max(x[i], lb[i]), ub[i])
    inv = np.zeros((n, n))
    dx, xn, g = np.zeros(n), np.empty(n), np.empty(n)
    idx = np.empty(n, dtype=np.int64)
    Hff, L, Hff_inv, eye = np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.eye(n)
    # Explicit loops on preallocated buffers: at n <= 10 they are ~3x faster than numba's
    # small BLAS calls and temporaries.
    for _ in range(BOX_QP_MAX_ITER):
        nf = 0
        for i in range(n):
            s = q[i]
            for j in range(n):
                s += H[i, j] * x[j]
            g[i] = s
            free[i] = not ((x[i] == lb[i] and s > 0.0) or (x[i] == ub[i] and s < 0.0))
            if free[i]:
                idx[nf] = i
                nf += 1
        for a in range(nf):
            for b in range(nf):
                Hff[a, b] = H[idx[a], idx[b]]
        if not _cholesky(Hff[:nf, :nf], L[:nf, :nf]):
            return np.full((n, n), np.nan)
        _cho_solve(L[:nf, :nf], eye[:nf, :nf], Hff_inv[:nf, :nf])
        inv[:, :] = 0.0
        dx[:] = 0.0
        gnorm = 0.0
        for a in range(nf):
            s = 0.0
            for b in range(nf):
                inv[idx[a], idx[b]] = Hff_inv[a, b]
                s += Hff_inv[a, b] * g[idx[b]]
            dx[idx[a]] = -s
        for a in range(nf):
            gnorm = max(gnorm, abs(g[idx[a]]))
            g[idx[a]] = -g[idx[a]]  # Crocoddyl's sign on the free gradient
        f_old = _quadratic(H, q, x)
        alpha = 1.0
        for _ls in range(10):
            decrease = 0.0
            for i in range(n):
                xn[i] = min(max(x[i] + alpha * dx[i], lb[i]), ub[i])
                decrease += g[i] * (x[i] - xn[i])
            if f_old - _quadratic(H, q, xn) > BOX_QP_ACCEPT * decrease:
                x[:] = xn
                break
            alpha *= 0.5
        if gnorm <= BOX_QP_TOL:
            break
    return inv


@numba.njit(cache=True)
def _quadratic(H, q, x):
    """``0.5 x'Hx + q'x``."""
    f = 0.0
    for i in range(x.shape[0]):
        s = 0.0
        for j in range(x.shape[0]):
            s += H[i, j] * x[j]
        f += x[i] * (0.5 * s + q[i])
    return f


@numba.njit(cache=True)
def backward_pass(
    fx, fu, lx, lu, lxx, lux, luu, fs, reg, feasible, bounded, du_lb, du_ub,
    second_order, fxx, fux, fuu, K, k, Vx, Vxx, Qu, Quuk,
):  # fmt: skip
    """Riccati recursion with gaps, regularisation and optional control boxes, in place.

    Args:
        fx: Dynamics Jacobians w.r.t. the state (T, ndx, ndx).
        fu: Dynamics Jacobians w.r.t. the controls (T, ndx, nu).
        lx: Cost gradients w.r.t. the states (T + 1, ndx).
        lu: Cost gradients w.r.t. the controls (T, nu).
        lxx: Cost Hessians (T + 1, ndx, ndx).
        lux: Cost cross Hessians (T, nu, ndx).
        luu: Cost control Hessians (T, nu, nu).
        fs: Gaps (T + 1, ndx).
        reg: Regularisation added to Quu and Vxx.
        feasible: Skip the gap terms.
        bounded: On a feasible trajectory, solve box QPs with ``du_lb <= -k <= du_ub``; while
            gaps remain the gains are unconstrained, as in Crocoddyl's BoxFDDP.
        du_lb: Lower control bounds minus the current controls (T, nu).
        du_ub: Upper control bounds minus the current controls (T, nu).
        second_order: Add the dynamics' second-order terms ``sum_i Vx'_i f_i''`` (DDP).
        fxx: Second derivatives (T, ndx, ndx, ndx), [knot, output, first, second argument].
        fux: Second derivatives (T, ndx, nu, ndx).
        fuu: Second derivatives (T, ndx, nu, nu).
        K: Output feedback gains (T, nu, ndx).
        k: Output feedforward terms (T, nu); on input, the box QPs' warm start.
        Vx: Output value gradients (T + 1, ndx).
        Vxx: Output value Hessians (T + 1, ndx, ndx).
        Qu: Output Q gradients (T, nu), zeroed on clamped controls.
        Quuk: Output ``Quu k`` (T, nu).

    Returns:
        -1 on success, else the knot where Quu was not positive definite.

    A numba kernel, kept in one piece above the complexity bound of 15: the gap, box and
    second-order branches sit inside the loop over knots so that one compiled call does the
    whole sweep. Call it through :func:`ioc.solvers.lq.riccati`.
    """
    T, ndx, nu = fu.shape
    Vxx[T] = lxx[T]
    for i in range(ndx):
        Vxx[T, i, i] += reg
    Vx[T] = lx[T]
    if not feasible:
        Vx[T] += Vxx[T] @ fs[T]
    # Work arrays, reused at every knot (allocation dominates at these sizes).
    L = np.empty((nu, nu))
    rhs = np.empty((nu, ndx + 1))
    sol = np.empty((nu, ndx + 1))
    free = np.empty(nu, dtype=np.bool_)
    xqp = np.empty(nu)
    VA = np.empty((ndx, ndx))
    VB = np.empty((ndx, nu))
    Qxx = np.empty((ndx, ndx))
    Qux = np.empty((nu, ndx))
    Quu = np.empty((nu, nu))
    Qx = np.empty(ndx)
    for t in range(T - 1, -1, -1):
        A, B, V, v = fx[t], fu[t], Vxx[t + 1], Vx[t + 1]
        np.dot(V, A, VA)
        np.dot(V, B, VB)
        np.dot(A.T, VA, Qxx)
        Qxx += lxx[t]
        np.dot(B.T, VA, Qux)
        Qux += lux[t]
        np.dot(B.T, VB, Quu)
        Quu += luu[t]
        if second_order:
            for p in range(ndx):
                c = v[p]
                Qxx += c * fxx[t, p]
                Qux += c * fux[t, p]
                Quu += c * fuu[t, p]
        for i in range(nu):
            Quu[i, i] += reg
        for i in range(ndx):
            s = lx[t, i]
            for p in range(ndx):
                s += A[p, i] * v[p]
            Qx[i] = s
        for i in range(nu):
            s = lu[t, i]
            for p in range(ndx):
                s += B[p, i] * v[p]
            Qu[t, i] = s
        if bounded and feasible:
            for i in range(nu):
                xqp[i] = k[t, i]  # Crocoddyl's warm start: the previous k as is
            inv = box_qp(Quu, Qu[t], du_lb[t], du_ub[t], xqp, free)
            if np.isnan(inv[0, 0]):
                return t
            np.dot(inv, Qux, K[t])
            for i in range(nu):
                k[t, i] = -xqp[i]
                if not free[i]:
                    Qu[t, i] = 0.0
        else:
            if not _cholesky(Quu, L):
                return t
            rhs[:, :ndx] = Qux
            rhs[:, ndx] = Qu[t]
            _cho_solve(L, rhs, sol)
            K[t] = sol[:, :ndx]
            k[t] = sol[:, ndx]
        for i in range(nu):
            s = 0.0
            for j in range(nu):
                s += Quu[i, j] * k[t, j]
            Quuk[t, i] = s
        # Vx = Qx - K'Qu ; Vxx = sym(Qxx - Qux'K) + reg I
        for i in range(ndx):
            s = Qx[i]
            for j in range(nu):
                s -= K[t, j, i] * Qu[t, j]
            Vx[t, i] = s
        for i in range(ndx):
            for j in range(i, ndx):
                s = 0.5 * (Qxx[i, j] + Qxx[j, i])
                for p in range(nu):
                    s -= 0.5 * (Qux[p, i] * K[t, p, j] + Qux[p, j] * K[t, p, i])
                Vxx[t, i, j] = s
                Vxx[t, j, i] = s
            Vxx[t, i, i] += reg
        if not feasible:
            for i in range(ndx):
                s = 0.0
                for j in range(ndx):
                    s += Vxx[t, i, j] * fs[t, j]
                Vx[t, i] += s
    return -1
