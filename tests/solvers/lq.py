"""A linear-quadratic problem and its backward Riccati solution, built independently of ioc."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ioc.dynamics import DynamicsBase
from ioc.spaces import EuclideanSpace


class LinearDynamics(DynamicsBase):
    def __init__(self, A, B, c=None):
        self.A, self.B = np.asarray(A, float), np.asarray(B, float)
        self.c = np.zeros(self.A.shape[0]) if c is None else np.asarray(c, float)
        self.space = EuclideanSpace(self.A.shape[0])
        self.nu = self.B.shape[1]
        self.dt = 0.1

    def _step(self, x, u, data):
        return self.A @ x + self.B @ u + self.c

    def _derivatives(self, x, u, data):
        return self.A.copy(), self.B.copy()


class QuadraticCost:
    """sum_t 0.5 (x - xr)'Q(x - xr) + 0.5 u'Ru + x'N'u ... + 0.5 (x_T - xr)'Qf(x_T - xr)."""

    def __init__(self, Q, R, Qf, N=None, x_ref=None):
        self.Q, self.R, self.Qf = Q, R, Qf
        self.N = np.zeros((R.shape[0], Q.shape[0])) if N is None else N
        self.x_ref = np.zeros(Q.shape[0]) if x_ref is None else x_ref

    def value(self, xs, us, check=True):
        dx = xs - self.x_ref
        run = 0.5 * np.einsum("ti,ij,tj->", dx[:-1], self.Q, dx[:-1])
        run += 0.5 * np.einsum("ti,ij,tj->", us, self.R, us)
        run += np.einsum("ti,ij,tj->", us, self.N, dx[:-1])
        return run + 0.5 * dx[-1] @ self.Qf @ dx[-1]

    def derivatives(self, xs, us, check=True):
        T = us.shape[0]
        dx = xs - self.x_ref
        lx = np.vstack((dx[:-1] @ self.Q + us @ self.N, dx[-1:] @ self.Qf))
        lxx = np.concatenate((np.tile(self.Q, (T, 1, 1)), self.Qf[None]))
        return SimpleNamespace(
            lx=lx,
            lu=us @ self.R + dx[:-1] @ self.N.T,
            lxx=lxx,
            lux=np.tile(self.N, (T, 1, 1)),
            luu=np.tile(self.R, (T, 1, 1)),
        )


def random_lq(rng, n=4, m=2, T=20):
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    B = 0.3 * rng.standard_normal((n, m))
    c = 0.05 * rng.standard_normal(n)
    M = rng.standard_normal((n, n))
    Q = M @ M.T / n + 0.1 * np.eye(n)
    R = np.eye(m) * 0.5
    N = 0.05 * rng.standard_normal((m, n))
    Qf = 10 * np.eye(n)
    x_ref = rng.standard_normal(n)
    return LinearDynamics(A, B, c), QuadraticCost(Q, R, Qf, N, x_ref), rng.standard_normal(n), T


def riccati_solution(dynamics, cost, x0, T):
    """Optimal feedback u_t = -K_t x_t - k_t (affine LQR) and the optimal trajectory."""
    A, B, c = dynamics.A, dynamics.B, dynamics.c
    Q, R, N, Qf, xr = cost.Q, cost.R, cost.N, cost.Qf, cost.x_ref
    P, p = Qf, -Qf @ xr
    Ks, ks = [None] * T, [None] * T
    for t in reversed(range(T)):
        # Value V(x) = 0.5 x'Px + p'x; stage in absolute coordinates x.
        Quu = R + B.T @ P @ B
        Qux = N + B.T @ P @ A
        qu = -N @ xr + B.T @ (P @ c + p)
        qx = -Q @ xr + A.T @ (P @ c + p)
        Ks[t] = np.linalg.solve(Quu, Qux)
        ks[t] = np.linalg.solve(Quu, qu)
        P = Q + A.T @ P @ A - Qux.T @ Ks[t]
        p = qx - Qux.T @ ks[t]
    xs, us = [x0], []
    for t in range(T):
        us.append(-Ks[t] @ xs[-1] - ks[t])
        xs.append(A @ xs[-1] + B @ us[-1] + c)
    return np.array(xs), np.array(us), np.array(Ks)
