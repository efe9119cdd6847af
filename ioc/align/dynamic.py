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
and smooths the deviations ``dz_t = (x_t (-) xbar_t, u_t - ubar_t, b_t)`` (``b_t`` the
biases of :mod:`ioc.align.kinematic`, with the same prior), whose transition is linear:

    dx_{t+1} = fx_t dx_t + fu_t du_t + (f(xbar_t, ubar_t) (-) xbar_{t+1}) + G w_t,

(the Jacobian of ``(-) xbar_{t+1}`` is taken as identity: exact on vector spaces, first order
in the gap on Lie groups). The smoothed deviations move the nominal, ``xbar (+) dx``, so states
stay on the manifold (unit quaternions on a free-flyer). The chain is block-tridiagonal and
the smoother O(H d^3), ``d = ndx + nu + nv K``.

The objective and the alternation are those of :mod:`ioc.align.em`; ``J`` is the marginal
likelihood of the model linearized about the current nominal, and a step that lowers it is
rejected, so ``history`` is non-decreasing. The nominal is part of the parameters: the M-step
moves it with the smoothed deviations. :class:`DynamicsModel` implements
:class:`ioc.align.em.AlignModel`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg

from ioc.align import checks, timing
from ioc.align.checks import DemoData
from ioc.align.kalman import Observations, Smoothed, smooth
from ioc.align.kinematic import RELATIVE_FLOOR, bias_shape
from ioc.align.results import AlignPriors, AlignResult, NoiseLevels
from ioc.errors import NonFiniteError, ShapeError, ValidationError
from ioc.types import Array

_CONFIGURATION_SLIP = 1e-4
"""Variance of the configuration noise, relative to ``h^2 q_v``: keeps the prediction
covariance factorizable while tying the configuration to the integrated velocity."""
_CONTROL_STEPS = 3
"""Gauss-Newton iterations of the initial controls (fitting the dynamics to the average)."""
_MIN_BAND = 4
"""Smallest half-width of the time-index band (hidden steps)."""


@dataclass(frozen=True)
class DynamicNoise:
    """The learned variances of the dynamic model (and the fixed drift)."""

    q_v: Array
    """Velocity disturbance variance per hidden step (nv,)."""
    q_u: Array
    """Control random-walk increment variance per hidden step (nu,)."""
    r_q: Array
    """Configuration observation variance (nv,)."""
    r_v: Array | None
    """Velocity observation variance (nv,), or None without velocities."""
    drift2: Array
    """Variance of the bias random-walk increment per hidden step (nv,)."""


@dataclass(frozen=True)
class DynamicParams:
    """The parameters of one EM iteration: the noise levels and the nominal trajectory."""

    noise: DynamicNoise
    xbar: Array
    """Nominal states (H, nx)."""
    ubar: Array
    """Nominal controls (H, nu)."""


@dataclass(frozen=True)
class _Floors:
    q_v: Array
    q_u: Array
    r_q: Array
    r_v: Array


class DynamicsModel:
    """The linearized chain about a nominal trajectory (module docstring), bound to the data."""

    def __init__(self, dynamics: Any, data: DemoData, *, H: int, W: int) -> None:
        space = dynamics.space
        self.dynamics, self.space, self.data = dynamics, space, data
        self.K = K = len(data.q)
        self.H, self.h, self.W = H, float(dynamics.dt), W
        self.use_v = data.v is not None
        self.nx, self.ndx, self.nu = space.nx, space.ndx, dynamics.nu
        self.second_order = hasattr(space, "nq") and hasattr(space, "nv")
        self.nq = space.nq if self.second_order else space.nx
        self.nv = space.nv if self.second_order else space.ndx
        nv, ndx, nu = self.nv, self.ndx, self.nu
        self.n = nv  # observed tangent size, per demo sample (configuration part)
        self.iu = slice(ndx, ndx + nu)
        self.ib = slice(ndx + nu, None)
        self.d = d = ndx + nu + nv * K
        eye = np.eye(nv)
        self.Cq = []
        for k in range(K):
            C = np.zeros((nv, d))
            C[:, :nv] = eye
            C[:, ndx + nu + k * nv : ndx + nu + (k + 1) * nv] = eye
            self.Cq.append(C)
        self.Cv = np.zeros((nv, d))
        if self.second_order:
            self.Cv[:, nv:ndx] = eye
        self.G = np.vstack([self.h * eye, eye]) if self.second_order else np.eye(ndx)
        if self.second_order:
            zeros = [np.zeros((q.shape[0], nv)) for q in data.q]
            vs = data.v if data.v is not None else zeros
            self.x = [np.hstack([q, v]) for q, v in zip(data.q, vs, strict=True)]
        else:
            self.x = list(data.q)
        self.prior_obs: dict[int, list] = {}  # set by build from the priors
        self.shape = bias_shape(K, AlignPriors())  # likewise

    @classmethod
    def build(cls, dynamics, data: DemoData, *, window, drift, priors: AlignPriors, horizon):
        """The model, its initial parameters and time indices (see ``align_demonstrations``)."""
        space = dynamics.space
        second = hasattr(space, "nq") and hasattr(space, "nv")
        nq = space.nq if second else space.nx
        n = data.q[0].shape[1]
        if n != nq:
            what = "configuration size nq" if second else "state size nx"
            raise ShapeError(
                f"demos have q of shape (N_k, {n}); expected (N_k, {nq}), the dynamics' {what}"
            )
        lengths = data.lengths
        h = float(dynamics.dt)
        if horizon is None:
            natural = round(data.period * float(np.mean(lengths - 1)) / h) + 1
            lo, hi = checks.horizon_range(lengths)
            if not lo <= natural <= hi:
                raise ValidationError(
                    f"dynamics.dt = {h} gives {natural} hidden steps over the demos' mean "
                    f"duration; the time-index steps 0-4 need between {lo} and {hi} (pick dt "
                    f"about half the demos' sample period {data.period}, or pass horizon)"
                )
            horizon = natural
        H = checks.horizon(lengths, horizon, data.names)
        model = cls(dynamics, data, H=H, W=checks.window(window, max(10, H // 16)))
        tau = timing.linear_time_indices(lengths, H)
        xbar, ubar, spread = model._initial_nominal()
        drift_std = checks.per_dim(drift, 1e-4 * spread, model.nv, "drift")
        bias_std = (
            spread
            if priors.bias_std is None
            else checks.per_dim(priors.bias_std, None, model.nv, "bias")
        )
        model.drift_std = drift_std
        theta = model._initial_noise(tau, xbar, ubar, spread, drift_std)
        model.prior_obs = model._prior_observations(priors)
        model.shape = bias_shape(model.K, priors)
        model.m0, model.P0 = model._initial_prior(xbar, ubar, spread, bias_std)
        model.x_start, model.u_start = xbar[0].copy(), ubar[0].copy()
        return model, DynamicParams(theta, xbar, ubar), tau

    def linearize(self, xbar: Array, ubar: Array) -> tuple[Array, Array]:
        """``A`` (H - 1, d, d) and ``c`` (H - 1, d) about the nominal (module docstring)."""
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
        return A, c

    def Q(self, theta: DynamicNoise) -> Array:
        """Process noise (d, d): ``G diag(q_v) G^T`` (plus the slip), ``q_u``, the drift."""
        ndx, iu, ib = self.ndx, self.iu, self.ib
        Q = np.zeros((self.d, self.d))
        Q[:ndx, :ndx] = self.G @ np.diag(theta.q_v) @ self.G.T
        if self.second_order:
            Q[: self.nv, : self.nv] += np.diag(_CONFIGURATION_SLIP * self.h**2 * theta.q_v)
        Q[iu, iu] = np.diag(theta.q_u)
        Q[ib, ib] = np.kron(self.shape, np.diag(theta.drift2))
        return Q

    def residuals(self, xbar: Array, k: int, rows: npt.NDArray[np.int64], cols) -> Array:
        """``q^k_j (-) q_t`` (and ``v^k_j - v_t``) for the pairs ``(rows[i], cols[i])``."""
        nv = self.nv
        x_nominal = xbar[cols]
        x_obs = self.x[k][rows]
        if not self.use_v and self.second_order:
            x_obs[:, self.nq :] = x_nominal[:, self.nq :]
        dx = differences(self.space, x_nominal, x_obs)
        return dx[:, : 2 * nv] if self.use_v else dx[:, :nv]

    def _variances(self, theta: DynamicNoise) -> Array:
        return np.concatenate([theta.r_q, theta.r_v]) if self.use_v else theta.r_q

    def _observations(self, xbar, tau, theta: DynamicNoise) -> Observations:
        """The demos' residuals about the nominal at their steps (and the priors)."""
        r = self._variances(theta)
        parts = []
        for k, tk in enumerate(tau):
            C = np.vstack([self.Cq[k], self.Cv]) if self.use_v else self.Cq[k]
            res = self.residuals(xbar, k, np.arange(len(tk)), tk)
            parts.append(Observations.repeated(tk, C, res, r))
        for t, items in self.prior_obs.items():
            for C, target, var in items:
                y = self._prior_residual(xbar[t], target, C.shape[0])
                parts.append(Observations.repeated(np.array([t]), C, y[None], var))
        return Observations.stack(parts)

    def _prior_residual(self, x: Array, target: Array, size: int) -> Array:
        full = x.copy()
        full[: target.shape[0]] = target
        return self.space.difference(x, full)[:size]

    def _prior_observations(self, priors: AlignPriors) -> dict[int, list]:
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

    def evaluate(self, params: DynamicParams, tau) -> Smoothed:
        """Linearizes about the nominal and smooths the deviations."""
        # the prior on the start is fixed in absolute terms: re-expressed about each nominal
        xbar, ubar = params.xbar, params.ubar
        m0 = self.m0.copy()
        m0[: self.ndx] = self.space.difference(xbar[0], self.x_start)
        m0[self.iu] = self.u_start - ubar[0]
        return self.smooth_about(params, tau, m0, self.P0)

    def smooth_about(self, params: DynamicParams, tau, m0: Array, P0: Array) -> Smoothed:
        """The smoothed deviations about the nominal of ``params``, prior ``N(m0, P0)``."""
        A, c = self.linearize(params.xbar, params.ubar)
        moving = self.ndx + self.nu  # the biases are random walks
        sm = smooth(
            A[:, :moving, :moving],
            c,
            self.Q(params.noise),
            m0,
            P0,
            self._observations(params.xbar, tau, params.noise),
        )
        return sm

    def m_step(self, fit: Smoothed, params: DynamicParams, tau, relaxation=1.0) -> DynamicParams:
        """EM update of ``q_v``, ``q_u``, ``r_q``, ``r_v`` (Shumway & Stoffer 1982), new nominal.

        Plain EM whatever ``relaxation``: the nominal moves with the noise levels.
        """
        nv, ndx, sm, floors, theta = self.nv, self.ndx, fit, self.floors, params.noise
        diag = np.diag(sm.moment)[: ndx + self.nu]
        total, count, row = 0.0, 0, 0
        for k, tk in enumerate(tau):
            res = self.residuals(params.xbar, k, np.arange(len(tk)), tk)
            C = np.vstack([self.Cq[k], self.Cv]) if self.use_v else self.Cq[k]
            e = res - sm.means[tk] @ C.T
            var = sm.row_variances[row : row + e.size].reshape(e.shape)
            total = total + (e**2 + var).sum(axis=0)
            count += len(tk)
            row += e.size
        noise = replace(
            theta,
            q_v=np.maximum(diag[ndx - nv : ndx], floors.q_v),
            q_u=np.maximum(diag[ndx:], floors.q_u),
            r_q=np.maximum(total[:nv] / count, floors.r_q),
            r_v=np.maximum(total[nv:] / count, floors.r_v) if self.use_v else theta.r_v,
        )
        xbar, ubar = self.moved(sm, params.xbar, params.ubar)
        return DynamicParams(noise, xbar, ubar)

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
        return sm.means[:, self.ib].reshape(self.H, self.K, self.nv).transpose(1, 0, 2)

    def band(self, iteration: int, last_shift: int) -> int:
        """The band shrinks to twice the last shift: each band cell costs a state difference."""
        return self.W if iteration == 1 else min(self.W, max(_MIN_BAND, 2 * last_shift))

    def band_log_likelihoods(self, fit: Smoothed, params: DynamicParams, k, tau_k, W):
        """``ll`` (N, 2W + 1) of sample j at the hidden steps ``tau_k[j] - W + c``, and ``lo``.

        About the new nominal of ``params``, with the biases of ``fit``.
        """
        H, N, nv = self.H, tau_k.shape[0], self.nv
        lo = tau_k - W
        cols = lo[:, None] + np.arange(2 * W + 1)[None, :]
        valid = (cols >= 0) & (cols <= H - 1)
        rows, cs = np.nonzero(valid)
        res = self.residuals(params.xbar, k, rows, cols[rows, cs])
        res[:, :nv] -= self.biases(fit)[k][cols[rows, cs]]
        scale = self._variances(params.noise)
        ll = np.full(cols.shape, -np.inf)
        ll[rows, cs] = -0.5 * (res**2 / scale).sum(axis=1)
        ll[0, cols[0] != 0] = -np.inf
        ll[N - 1, cols[N - 1] != H - 1] = -np.inf
        return ll, lo

    def result(self, fit: Smoothed, params: DynamicParams, tau, steps, status, message, history):
        """The :class:`AlignResult` of the final state, with states and controls."""
        space, H, nq, nv, h = self.space, self.H, self.nq, self.nv, self.h
        sm, theta = fit, params.noise
        states, controls = self.moved(sm, params.xbar, params.ubar)
        biases = self.biases(sm)
        drifts = tuple(biases[k][tk].copy() for k, tk in enumerate(tau))
        grid = np.arange(H, dtype=float)
        aligned = []
        for k, tk in enumerate(tau):
            res = self.residuals(states, k, np.arange(len(tk)), tk)[:, :nv] - drifts[k]
            dense = np.column_stack([np.interp(grid, tk, res[:, i]) for i in range(nv)])
            out = np.empty((H, nq))
            for t in range(H):
                dx = np.zeros(self.ndx)
                dx[:nv] = dense[t]
                out[t] = space.integrate(states[t], dx)[:nq]
            aligned.append(out)
        intended = states[:, :nq].copy()
        if self.second_order:
            velocities = states[:, nq:].copy()
        else:
            velocities = np.gradient(intended, h, axis=0)
        slip = _CONFIGURATION_SLIP if self.second_order else 0.0
        scale = h**2 * (1.0 + slip) if self.second_order else 1.0
        noise = NoiseLevels(
            process_position=np.sqrt(scale * theta.q_v),
            process_velocity=np.sqrt(theta.q_v),
            observation=np.sqrt(theta.r_q),
            velocity_observation=np.sqrt(theta.r_v) if self.use_v else None,
            drift=self.drift_std.copy(),
            step_probabilities=np.array(steps),
            process_control=np.sqrt(theta.q_u),
        )
        return AlignResult(
            intended=intended,
            velocities=velocities,
            times=h * grid,
            alignments=tuple(t.copy() for t in tau),
            drift=drifts,
            aligned=tuple(aligned),
            noise=noise,
            status=status,
            message=message,
            history=tuple(history),
            states=states,
            controls=controls[:-1].copy(),
        )

    def _initial_nominal(self) -> tuple[Array, Array, Array]:
        """Average of the resampled demos on the manifold, controls fitted to the dynamics.

        Returns:
            ``xbar`` (H, nx), ``ubar`` (H, nu) and the tangent spread of the data (nv,).
        """
        H, h, space, nq, nv = self.H, self.h, self.space, self.nq, self.nv
        resampled = [_resample_manifold(space, x, H) for x in self.x]
        xbar = resampled[0].copy()
        for _ in range(2):  # Karcher-mean iterations from the first demo
            for t in range(H):
                step = np.mean([space.difference(xbar[t], r[t]) for r in resampled], axis=0)
                if not self.use_v and self.second_order:
                    step[nv:] = 0.0
                xbar[t] = space.integrate(xbar[t], step)
        if self.second_order and not self.use_v:
            # semi-implicit Euler: v_{t+1} = (q_{t+1} (-) q_t) / h
            v = np.array([space.difference(xbar[t], xbar[t + 1])[:nv] / h for t in range(H - 1)])
            xbar[1:, nq:] = v
            xbar[0, nq:] = v[0]
        spread = np.std([space.difference(xbar[0], x)[:nv] for x in xbar], axis=0)
        spread = np.where(spread > 1e-9, spread, 1.0)
        ubar = np.zeros((H, self.nu))
        for _ in range(_CONTROL_STEPS):
            lin = self.dynamics.linearize(xbar[:-1], ubar[:-1], check=False)
            for t in range(H - 1):
                gap = space.difference(
                    self.dynamics.step(xbar[t], ubar[t], check=False), xbar[t + 1]
                )
                fu = lin.fu[t]
                ubar[t] += np.linalg.solve(fu.T @ fu + 1e-9 * np.eye(self.nu), fu.T @ gap)
        ubar[-1] = ubar[-2]
        return xbar, ubar, spread

    def _initial_noise(self, tau, xbar, ubar, spread, drift_std) -> DynamicNoise:
        """Noise variances from the residuals of the initial nominal (and the floors)."""
        _, c = self.linearize(xbar, ubar)
        gaps = c[:, : self.ndx]
        h = self.h
        floor = (RELATIVE_FLOOR * spread) ** 2
        u_spread = np.maximum(ubar.std(axis=0), 1e-3)
        self.floors = floors = _Floors(
            q_v=1e-4 * floor / h**2,
            q_u=1e-4 * (RELATIVE_FLOOR * u_spread) ** 2,
            r_q=floor,
            r_v=floor / h**2,
        )
        res = np.concatenate(
            [self.residuals(xbar, k, np.arange(len(tk)), tk) for k, tk in enumerate(tau)]
        )
        nv = self.nv
        return DynamicNoise(
            q_v=np.maximum(np.mean(gaps[:, self.ndx - nv :] ** 2, axis=0), floors.q_v),
            q_u=np.maximum(np.mean(np.diff(ubar, axis=0) ** 2, axis=0), floors.q_u),
            r_q=np.maximum(np.mean(res[:, :nv] ** 2, axis=0), floors.r_q),
            r_v=np.maximum(np.mean(res[:, nv:] ** 2, axis=0), floors.r_v) if self.use_v else None,
            drift2=drift_std**2,
        )

    def _initial_prior(self, xbar, ubar, spread, bias_std) -> tuple[Array, Array]:
        """Deviations start at zero with a wide prior (the nominal's start is the average)."""
        m0 = np.zeros(self.d)
        speed = []
        if self.second_order:
            speed = np.sqrt(np.mean(xbar[:, self.nq :] ** 2, axis=0)) + spread
        state_var = np.concatenate([spread**2, (2.0 * np.asarray(speed)) ** 2])[: self.ndx]
        u_var = (2.0 * np.maximum(np.abs(ubar).max(axis=0), 1.0)) ** 2
        P0 = np.diag(np.concatenate([state_var, u_var]))
        P0 = scipy.linalg.block_diag(P0, np.kron(self.shape, np.diag(bias_std**2)))
        return m0, P0


def differences(space, x0s: Array, x1s: Array) -> Array:
    """Row-wise ``x1s (-) x0s`` (M, ndx): one batched call where the space has ``difference_many``.

    The time-index search takes one difference per cell of its band, too many for a Python loop.
    """
    if hasattr(space, "difference_many"):
        return space.difference_many(x0s, x1s)
    rows = [space.difference(a, b) for a, b in zip(x0s, x1s, strict=True)]
    return np.array(rows).reshape(x0s.shape[0], space.ndx)


def _resample_manifold(space, x: Array, H: int) -> Array:
    """Geodesic interpolation of the rows of x onto H uniformly spaced points."""
    N = x.shape[0]
    pos = np.linspace(0.0, N - 1, H)
    out = np.empty((H, x.shape[1]))
    for t, p in enumerate(pos):
        i = min(int(p), N - 2)
        out[t] = space.integrate(x[i], (p - i) * space.difference(x[i], x[i + 1]))
    return out
