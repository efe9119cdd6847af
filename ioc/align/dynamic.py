"""Alignment through a ``Dynamics``: the extended Kalman smoother of Coates, Abbeel & Ng (2008).

Notation as in :mod:`ioc.align.em`, with the hidden state ``z_t = (x_t, u_t)``: the state
``x_t`` (nx,) of a :class:`ioc.dynamics.Dynamics` and its control ``u_t`` (nu,), at the
dynamics' time step ``h = dynamics.dt`` (pick it about half the demos' sample period). The
model is

    x_{t+1} = f(x_t, u_t) (+) G w_t,   w_t ~ N(0, diag(q_v)),     u_{t+1} = u_t + w^u_t,

with ``G = (h I, I)`` on a second-order space (``space.nq``, ``space.nv``: the disturbance is
a velocity increment that the configuration integrates, so ``q`` stays tied to ``v``), else
``G = I``; ``w^u ~ N(0, diag(q_u))``. Demo ``k`` observes the configuration (and, when every
demo has them, the velocity) of ``x_{tau^k_j}``, displaced by its bias ``b^k`` (tangent, nv):

    q^k_j (-) q_{tau^k_j} = b^k_{tau^k_j} + e,   v^k_j - v_{tau^k_j} = e'.

Linearization (iterated EKF). Each evaluation linearizes about a nominal ``(xbar_t, ubar_t)``
and smooths the deviations ``dz_t = (x_t (-) xbar_t, u_t - ubar_t, c_t)`` (``c_t`` the zero-sum
bias coordinates of :mod:`ioc.align.em`), whose transition is linear:

    dx_{t+1} = fx_t dx_t + fu_t du_t + (f(xbar_t, ubar_t) (-) xbar_{t+1}) + G w_t,

(the Jacobian of ``(-) xbar_{t+1}`` is taken as identity: exact on vector spaces, first order
in the gap on Lie groups). The smoothed deviations move the nominal, ``xbar (+) dx``, so states
stay on the manifold (unit quaternions on a free-flyer). The chain is block-tridiagonal and
the smoother O(H d^3), ``d = ndx + nu + nv (K - 1)``.

The objective and the alternation are those of :mod:`ioc.align.em`; ``J`` is the marginal
likelihood of the model linearized about the current nominal, and a step that lowers it is
rejected, so ``history`` is non-decreasing.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg

from ioc.align.kalman import Observations, Smoothed, smooth, transition_second_moment
from ioc.errors import NonFiniteError, ShapeError, ValidationError
from ioc.types import Array

_RELATIVE_FLOOR = 1e-4
"""Noise standard deviations are floored at this fraction of the data's spread (as em.py)."""
_CONFIGURATION_SLIP = 1e-4
"""Variance of the configuration noise, relative to ``h^2 q_v``: keeps the prediction
covariance factorizable while tying the configuration to the integrated velocity."""
_CONTROL_STEPS = 3
"""Gauss-Newton iterations of the initial controls (fitting the dynamics to the average)."""


class DynamicsModel:
    """The linearized chain about a nominal trajectory (module docstring)."""

    def __init__(self, dynamics: Any, *, K: int, H: int, use_v: bool) -> None:
        space = dynamics.space
        self.dynamics, self.space = dynamics, space
        self.K, self.H, self.h, self.use_v = K, H, float(dynamics.dt), use_v
        self.nx, self.ndx, self.nu = space.nx, space.ndx, dynamics.nu
        self.second_order = hasattr(space, "nq") and hasattr(space, "nv")
        self.nq = space.nq if self.second_order else space.nx
        self.nv = space.nv if self.second_order else space.ndx
        nv, ndx, nu = self.nv, self.ndx, self.nu
        self.n = nv  # observed tangent size, per demo sample (configuration part)
        self.iu = slice(ndx, ndx + nu)
        self.ib = slice(ndx + nu, None)
        self.d = d = ndx + nu + nv * (K - 1)
        self.basis = scipy.linalg.null_space(np.ones((1, K)))
        eye = np.eye(nv)
        self.Cq = []
        for k in range(K):
            C = np.zeros((nv, d))
            C[:, :nv] = eye
            C[:, self.ib] = np.kron(self.basis[k], eye)
            self.Cq.append(C)
        self.Cv = np.zeros((nv, d))
        if self.second_order:
            self.Cv[:, nv:ndx] = eye
        self.G = np.vstack([self.h * eye, eye]) if self.second_order else np.eye(ndx)
        self.A = np.zeros((H - 1, d, d))
        self.c = np.zeros((H - 1, d))

    def linearize(self, xbar: Array, ubar: Array) -> None:
        """Sets ``A`` (H - 1, d, d) and ``c`` (H - 1, d) about the nominal (module docstring)."""
        H, ndx, iu, ib = self.H, self.ndx, self.iu, self.ib
        lin = self.dynamics.linearize(xbar[:-1], ubar[:-1], check=False)
        A = np.zeros((H - 1, self.d, self.d))
        A[:, :ndx, :ndx] = lin.fx
        A[:, :ndx, iu] = lin.fu
        A[:, iu, iu] = np.eye(self.nu)
        A[:, ib, ib] = np.eye(self.d - ndx - self.nu)
        c = np.zeros((H - 1, self.d))
        step, diff = self.dynamics.step, self.space.difference
        for t in range(H - 1):
            c[t, :ndx] = diff(xbar[t + 1], step(xbar[t], ubar[t], check=False))
        c[:, iu] = ubar[:-1] - ubar[1:]
        self.A, self.c = A, c

    def Q(self, theta: dict[str, Array]) -> Array:
        """Process noise (d, d): ``G diag(q_v) G^T`` (plus the slip), ``q_u``, the drift."""
        ndx, iu, ib = self.ndx, self.iu, self.ib
        Q = np.zeros((self.d, self.d))
        Q[:ndx, :ndx] = self.G @ np.diag(theta["q_v"]) @ self.G.T
        if self.second_order:
            Q[: self.nv, : self.nv] += np.diag(_CONFIGURATION_SLIP * self.h**2 * theta["q_v"])
        Q[iu, iu] = np.diag(theta["q_u"])
        Q[ib, ib] = np.diag(np.tile(theta["drift2"], self.K - 1))
        return Q

    def residuals(self, xbar: Array, data, k: int, rows: npt.NDArray[np.int64], cols) -> Array:
        """``q^k_j (-) q_t`` (and ``v^k_j - v_t``) for the pairs ``(rows[i], cols[i])``."""
        nv = self.nv
        x_nominal = xbar[cols]
        x_obs = data.x[k][rows]
        if not self.use_v and self.second_order:
            x_obs[:, self.nq :] = x_nominal[:, self.nq :]
        dx = differences(self.space, x_nominal, x_obs)
        return dx[:, : 2 * nv] if self.use_v else dx[:, :nv]

    def observations(self, xbar, data, tau, theta, prior_obs) -> Observations:
        """The demos' residuals about the nominal at their steps (and the priors)."""
        if self.use_v:
            r = np.concatenate([theta["r_q"], theta["r_v"]])
        else:
            r = theta["r_q"]
        parts = []
        for k, tk in enumerate(tau):
            C = np.vstack([self.Cq[k], self.Cv]) if self.use_v else self.Cq[k]
            res = self.residuals(xbar, data, k, np.arange(len(tk)), tk)
            parts.append(Observations.repeated(tk, C, res, r))
        for t, items in prior_obs.items():
            for C, target, var in items:
                y = self._prior_residual(xbar[t], target, C.shape[0])
                parts.append(Observations.repeated(np.array([t]), C, y[None], var))
        return Observations.stack(parts)

    def _prior_residual(self, x: Array, target: Array, size: int) -> Array:
        full = x.copy()
        full[: target.shape[0]] = target
        return self.space.difference(x, full)[:size]

    def prior_observations(self, priors) -> dict[int, list]:
        """Known start / end: configuration (nq,) or state (nx,) of the first / last step."""
        out: dict[int, list] = {}
        r = float(priors.std) ** 2
        if not r > 0:
            raise ValidationError(f"priors.std must be positive; got {priors.std!r}")
        for name, value, t in (("start", priors.start, 0), ("end", priors.end, self.H - 1)):
            if value is None:
                continue
            y = np.array(value, dtype=float)
            if y.shape == (self.nq,) and self.second_order:
                size = self.nv
            elif y.shape == (self.nx,):
                size = self.ndx
            else:
                raise ShapeError(
                    f"priors.{name} has shape {y.shape}; expected the configuration (nq,) = "
                    f"({self.nq},) or the state (nx,) = ({self.nx},)"
                )
            if not np.all(np.isfinite(y)):
                raise NonFiniteError(f"priors.{name} has non-finite entries")
            C = np.zeros((size, self.d))
            C[:, :size] = np.eye(size)
            out[t] = [(C, y, np.full(size, r))]
        return out

    def m_step(self, sm: Smoothed, A, c, xbar, data, tau, theta, floors) -> dict[str, Array]:
        """EM update of ``q_v``, ``q_u``, ``r_q``, ``r_v`` (Shumway & Stoffer 1982)."""
        nv, ndx = self.nv, self.ndx
        M = transition_second_moment(sm, A, c, slice(0, ndx + self.nu))
        diag = np.diag(M)
        new = dict(theta)
        new["q_v"] = np.maximum(diag[ndx - nv : ndx], floors["q_v"])
        new["q_u"] = np.maximum(diag[ndx:], floors["q_u"])
        total_q, total_v, count = np.zeros(nv), np.zeros(nv), 0
        for k, tk in enumerate(tau):
            res = self.residuals(xbar, data, k, np.arange(len(tk)), tk)
            for C, block, key in ((self.Cq[k], slice(0, nv), "q"), (self.Cv, slice(nv, None), "v")):
                if key == "v" and not self.use_v:
                    continue
                e = res[:, block] - sm.means[tk] @ C.T
                var = np.einsum("tid,id->ti", C @ sm.covs[tk], C)
                part = (e**2 + var).sum(axis=0)
                if key == "q":
                    total_q += part
                else:
                    total_v += part
            count += len(tk)
        new["r_q"] = np.maximum(total_q / count, floors["r_q"])
        if self.use_v:
            new["r_v"] = np.maximum(total_v / count, floors["r_v"])
        return new

    def moved(self, sm: Smoothed, xbar: Array, ubar: Array) -> tuple[Array, Array]:
        """The nominal moved by the smoothed deviations: ``xbar (+) dx``, ``ubar + du``."""
        xs = np.array(
            [
                self.space.integrate(x, dx)
                for x, dx in zip(xbar, sm.means[:, : self.ndx], strict=True)
            ]
        )
        return xs, ubar + sm.means[:, self.iu]

    def biases(self, sm: Smoothed) -> Array:
        """Per demo and step, the bias ``b^k_t`` (K, H, nv)."""
        c = sm.means[:, self.ib].reshape(self.H, self.K - 1, self.nv)
        return np.einsum("kl,tln->ktn", self.basis, c)


def differences(space, x0s: Array, x1s: Array) -> Array:
    """Row-wise ``x1s (-) x0s`` (M, ndx): one batched call where the space has ``difference_many``.

    The time-index search takes one difference per cell of its band, too many for a Python loop.
    """
    if hasattr(space, "difference_many"):
        return space.difference_many(x0s, x1s)
    rows = [space.difference(a, b) for a, b in zip(x0s, x1s, strict=True)]
    return np.array(rows).reshape(x0s.shape[0], space.ndx)


def initial_nominal(model: DynamicsModel, data) -> tuple[Array, Array, Array]:
    """Average of the resampled demos on the manifold, controls fitted to the dynamics.

    Returns:
        ``xbar`` (H, nx), ``ubar`` (H, nu) and the tangent spread of the data (nv,).
    """
    H, h, space, nq, nv = model.H, model.h, model.space, model.nq, model.nv
    resampled = [_resample_manifold(space, x, H) for x in data.x]
    xbar = resampled[0].copy()
    for _ in range(2):  # Karcher-mean iterations from the first demo
        for t in range(H):
            step = np.mean([space.difference(xbar[t], r[t]) for r in resampled], axis=0)
            if not model.use_v and model.second_order:
                step[nv:] = 0.0
            xbar[t] = space.integrate(xbar[t], step)
    if model.second_order and not model.use_v:
        # semi-implicit Euler: v_{t+1} = (q_{t+1} (-) q_t) / h
        v = np.array([space.difference(xbar[t], xbar[t + 1])[:nv] / h for t in range(H - 1)])
        xbar[1:, nq:] = v
        xbar[0, nq:] = v[0]
    spread = np.std([space.difference(xbar[0], x)[:nv] for x in xbar], axis=0)
    spread = np.where(spread > 1e-9, spread, 1.0)
    ubar = np.zeros((H, model.nu))
    for _ in range(_CONTROL_STEPS):
        lin = model.dynamics.linearize(xbar[:-1], ubar[:-1], check=False)
        for t in range(H - 1):
            gap = space.difference(model.dynamics.step(xbar[t], ubar[t], check=False), xbar[t + 1])
            fu = lin.fu[t]
            ubar[t] += np.linalg.solve(fu.T @ fu + 1e-9 * np.eye(model.nu), fu.T @ gap)
    ubar[-1] = ubar[-2]
    return xbar, ubar, spread


def initial_noise(model: DynamicsModel, data, tau, xbar, ubar, spread, drift_std):
    """Noise variances from the residuals of the initial nominal."""
    model.linearize(xbar, ubar)
    gaps = model.c[:, : model.ndx]
    floors = floors_for(model, spread, ubar)
    theta = {
        "q_v": np.maximum(np.mean(gaps[:, model.ndx - model.nv :] ** 2, axis=0), floors["q_v"]),
        "q_u": np.maximum(np.mean(np.diff(ubar, axis=0) ** 2, axis=0), floors["q_u"]),
        "drift2": drift_std**2,
    }
    res = np.concatenate(
        [model.residuals(xbar, data, k, np.arange(len(tk)), tk) for k, tk in enumerate(tau)]
    )
    nv = model.nv
    theta["r_q"] = np.maximum(np.mean(res[:, :nv] ** 2, axis=0), floors["r_q"])
    if model.use_v:
        theta["r_v"] = np.maximum(np.mean(res[:, nv:] ** 2, axis=0), floors["r_v"])
    return theta, floors


def floors_for(model: DynamicsModel, spread: Array, ubar: Array) -> dict[str, Array]:
    """Variance floors: a fraction of the data's spread (see em.py's ``_RELATIVE_FLOOR``)."""
    h = model.h
    floor = (_RELATIVE_FLOOR * spread) ** 2
    u_spread = np.maximum(ubar.std(axis=0), 1e-3)
    return {
        "q_v": 1e-4 * floor / h**2,
        "q_u": 1e-4 * (_RELATIVE_FLOOR * u_spread) ** 2,
        "r_q": floor,
        "r_v": floor / h**2,
    }


def initial_prior(model: DynamicsModel, xbar, ubar, spread, bias_std) -> tuple[Array, Array]:
    """Deviations start at zero with a wide prior (the nominal's start is the average)."""
    m0 = np.zeros(model.d)
    speed = (
        np.sqrt(np.mean(xbar[:, model.nq :] ** 2, axis=0)) + spread if model.second_order else []
    )
    state_var = np.concatenate([spread**2, (2.0 * np.asarray(speed)) ** 2])[: model.ndx]
    u_var = (2.0 * np.maximum(np.abs(ubar).max(axis=0), 1.0)) ** 2
    P0 = np.diag(np.concatenate([state_var, u_var, np.tile(bias_std**2, model.K - 1)]))
    return m0, P0


def smooth_about(model: DynamicsModel, xbar, ubar, data, tau, theta, prior_obs, m0, P0):
    """Linearizes about the nominal and smooths the deviations."""
    model.linearize(xbar, ubar)
    moving = model.ndx + model.nu  # the biases are random walks
    return smooth(
        model.A[:, :moving, :moving],
        model.c,
        model.Q(theta),
        m0,
        P0,
        model.observations(xbar, data, tau, theta, prior_obs),
    )


def time_index_log_likelihoods(model, xbar, biases, data, k, tau_k, theta, W):
    """``ll`` (N, 2W + 1) of sample j at the hidden steps ``tau_k[j] - W + c`` (em.py's DP)."""
    H, N, nv = model.H, tau_k.shape[0], model.nv
    lo = tau_k - W
    cols = lo[:, None] + np.arange(2 * W + 1)[None, :]
    valid = (cols >= 0) & (cols <= H - 1)
    rows, cs = np.nonzero(valid)
    res = model.residuals(xbar, data, k, rows, cols[rows, cs])
    res[:, :nv] -= biases[k][cols[rows, cs]]
    scale = theta["r_q"] if not model.use_v else np.concatenate([theta["r_q"], theta["r_v"]])
    ll = np.full(cols.shape, -np.inf)
    ll[rows, cs] = -0.5 * (res**2 / scale).sum(axis=1)
    ll[0, cols[0] != 0] = -np.inf
    ll[N - 1, cols[N - 1] != H - 1] = -np.inf
    return ll, lo


def _resample_manifold(space, x: Array, H: int) -> Array:
    """Geodesic interpolation of the rows of x onto H uniformly spaced points."""
    N = x.shape[0]
    pos = np.linspace(0.0, N - 1, H)
    out = np.empty((H, x.shape[1]))
    for t, p in enumerate(pos):
        i = min(int(p), N - 2)
        out[t] = space.integrate(x[i], (p - i) * space.difference(x[i], x[i + 1]))
    return out
