"""The kinematic model of the alignment: a white-jerk chain seen through drifting biases.

Notation as in :mod:`ioc.align.em`: ``z_t = (p_t, s_t, a_t)`` (3n), ``z_{t+1} = F z_t + w_t``
with ``w_t ~ N(0, Q0 (x) diag(q_a))``, and the biases ``b^k_t`` (n each): a constant offset
(the prior of ``b^k_0``) plus a slow drift (a random walk). The augmented Kalman state is
``x_t = (z_t, b^1_t, .., b^K_t)`` of size ``d = n (K + 3)``.

The biases' prior. Per dimension, the K offsets have the covariance
``bias_std^2 ((I - 11^T / K) + rho 11^T / K)``: the part common to all demos (their mean) has
the variance ``rho`` times that of independent demos. A common offset cannot be told from the
intended trajectory by the demos' positions alone; with ``rho`` small (the default without
start/end priors) the mean offset is held near zero, as a hard zero-mean constraint would, and
with a known start or end (``rho = 1``) the priors pin it. The drift increments have the same
shape scaled by ``drift^2`` without velocities; with velocities they are independent
(``drift^2 I``): the velocities see no bias, so they pin the slow change of the mean bias, which
the positions alone cannot tell from the intended motion. ``drift^2`` is learned by EM (the
random-walk moment of the smoother) with velocities, unless the caller fixes it.

The velocities are in each demo's own time: sample j observes ``rate^k_j s_{tau_j}``, the rate
of its time map (hidden seconds per demo second, from the current time indices:
:func:`ioc.align.timing.local_rates`), so that a demo flown faster shows larger velocities.
:class:`KinematicModel` implements :class:`ioc.align.em.AlignModel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.ndimage

from ioc.align import checks, timing
from ioc.align.checks import DemoData
from ioc.align.kalman import Observations, Smoothed, smooth_independent
from ioc.align.results import AlignPriors, AlignResult, NoiseLevels
from ioc.errors import NonFiniteError, ShapeError, ValidationError
from ioc.types import Array

_ORDER = 3
"""Derivatives in the hidden kinematic state: position, velocity and acceleration (white jerk)."""
_ZERO_MEAN = 1e-6
"""Default ratio ``rho`` of the mean bias's prior variance without start/end priors: a soft
zero-mean constraint."""
_INITIAL_DRIFT = 1e-3
"""Default initial std of the bias drift per hidden step, relative to the data's spread, when
it is learned (with velocities)."""
_FIXED_DRIFT = 1e-4
"""Default fixed std of the bias drift per hidden step, relative to the data's spread, without
velocities: the mean drift is then held near zero with the mean offset, and a learned drift
trades with the time warps (no gain on the benchmark, offsets recovered less well)."""
_MIN_BAND = 10
"""Smallest half-width of the time-index band after the first iteration (hidden steps)."""
RELATIVE_FLOOR = 1e-4
"""Noise standard deviations are floored at this fraction of the data's spread (per dimension),
so that noise-free data cannot drive a variance to zero and the covariances stay factorizable."""


@dataclass(frozen=True)
class KinematicNoise:
    """The learned variances of the kinematic model."""

    q_a: Array
    """Jerk spectral density per dimension (n,)."""
    r_q: Array
    """Position observation variance (n,)."""
    r_v: Array | None
    """Velocity observation variance (n,), or None without velocities."""
    drift2: Array
    """Variance of the bias random-walk increment per hidden step (n,) (learned unless the
    caller fixed it)."""


@dataclass(frozen=True)
class _Floors:
    q_a: Array
    drift2: Array
    r_q: Array
    r_v: Array


class KinematicModel:
    """Matrices of the augmented linear-Gaussian model (module docstring), bound to the data."""

    def __init__(
        self, data: DemoData, *, H: int, h: float, W: int, spread: Array, bias_std: Array,
        priors: AlignPriors, learn_drift: bool,
    ) -> None:  # fmt: skip
        self.data = data
        self.K, self.n = K, n = len(data.q), data.q[0].shape[1]
        self.H, self.h, self.W, self.use_v = H, h, W, data.v is not None
        # z = (p, s, a): position, velocity, acceleration, driven by white jerk (module docstring)
        self.order = m = _ORDER
        self.d = d = n * (m + K)
        self.shape = bias_shape(K, priors)
        # the velocities see no bias: they pin the slow change of the demos' mean bias, whose
        # drift is then free (the mean offset stays held by ``shape``)
        self.drift_shape = np.eye(K) if self.use_v else self.shape
        self.learn_drift = learn_drift
        eye = np.eye(n)
        chain = np.array(
            [
                [h ** (j - i) / math.factorial(j - i) if j >= i else 0.0 for j in range(m)]
                for i in range(m)
            ]
        )
        self.Az = np.kron(chain, eye)
        # Covariance of the m-chain per unit jerk spectral density over one step (exact)
        self.Q0 = np.array(
            [
                [
                    h ** (2 * m - 1 - i - j)
                    / ((2 * m - 1 - i - j) * math.factorial(m - 1 - i) * math.factorial(m - 1 - j))
                    for j in range(m)
                ]
                for i in range(m)
            ]
        )
        self.Q0_inv = np.linalg.inv(self.Q0)
        # the smoother's transitions: Az on z, the biases are random walks
        self.A_z = np.broadcast_to(self.Az, (H - 1, m * n, m * n))
        self.c = np.zeros((H - 1, d))
        self.Cq = []
        for k in range(K):
            C = np.zeros((n, d))
            C[:, :n] = eye
            C[:, (m + k) * n : (m + k + 1) * n] = eye
            self.Cq.append(C)
        # every matrix is diagonal per dimension: n independent chains of m + K coordinates
        self.dimensions = [i + n * np.arange(m + K) for i in range(n)]
        self.Cv = np.zeros((n, d))
        self.Cv[:, n : 2 * n] = eye
        self.spread = spread
        self.prior_obs = self._prior_observations(priors)
        self.m0, self.P0 = self._initial_prior(bias_std)
        floor = (RELATIVE_FLOOR * spread) ** 2
        self.floors = _Floors(
            q_a=1e-4 * floor / h ** (2 * m - 1), drift2=1e-4 * floor, r_q=floor, r_v=floor / h**2
        )

    @classmethod
    def build(cls, data: DemoData, *, window, drift, priors: AlignPriors, horizon):
        """The model, its initial parameters and time indices (see ``align_demonstrations``)."""
        n = data.q[0].shape[1]
        lengths = data.lengths
        H = checks.horizon(lengths, horizon, data.names)
        W = checks.window(window, max(10, H // 8))
        h = data.period * float(np.mean(lengths - 1)) / (H - 1)
        allq = np.concatenate(data.q)
        spread = allq.std(axis=0)
        spread = np.where(spread > 1e-12, spread, max(float(np.abs(allq).max()), 1.0))
        learn = drift is None and data.v is not None
        initial = (_INITIAL_DRIFT if learn else _FIXED_DRIFT) * spread
        drift_std = checks.per_dim(drift, initial, n, "drift")
        if priors.bias_std is None:
            bias_std = spread
        else:
            bias_std = checks.per_dim(priors.bias_std, None, n, "bias")
        model = cls(
            data, H=H, h=h, W=W, spread=spread, bias_std=bias_std, priors=priors,
            learn_drift=learn,
        )  # fmt: skip
        tau = timing.linear_time_indices(lengths, H)
        return model, model._initial_noise(drift_std), tau

    def _initial_noise(self, drift_std: Array) -> KinematicNoise:
        """Noise variances from the naive resample-and-average of the demos."""
        data, H, h = self.data, self.H, self.h
        resampled = np.stack([resample(q, H) for q in data.q])
        mean = resampled.mean(axis=0)
        velocity = np.gradient(mean, h, axis=0)
        floors = self.floors
        # q_a h is the variance of the increment of the highest derivative over one step, of
        # the average smoothed over 2 % of the horizon: differencing the raw average three
        # times measures its noise, a jerk density orders of magnitude too high for EM to
        # shed in a few iterations
        highest = scipy.ndimage.gaussian_filter1d(mean, max(1.0, 0.02 * H), axis=0, mode="nearest")
        for _ in range(_ORDER - 1):
            highest = np.gradient(highest, h, axis=0)
        q_a = np.maximum(np.mean(np.diff(highest, axis=0) ** 2, axis=0) / h, floors.q_a)
        r_v = None
        if self.use_v:
            rv = np.stack([resample(v, H) for v in data.v])
            r_v = np.maximum(((rv - velocity) ** 2).mean(axis=(0, 1)), floors.r_v)
        return KinematicNoise(
            q_a=q_a,
            r_q=np.maximum(((resampled - mean) ** 2).mean(axis=(0, 1)), floors.r_q),
            r_v=r_v,
            drift2=drift_std**2,
        )

    def _initial_prior(self, bias_std: Array) -> tuple[Array, Array]:
        n, H, h, spread = self.n, self.H, self.h, self.spread
        mean = np.stack([resample(q, H) for q in self.data.q]).mean(axis=0)
        velocity = np.gradient(mean, h, axis=0)
        acceleration = np.gradient(velocity, h, axis=0)
        m0 = np.zeros(self.d)
        m0[:n] = mean[0]
        m0[n : 2 * n] = velocity[0]
        m0[2 * n : 3 * n] = acceleration[0]
        scale = spread / (h * H)
        speed = np.sqrt((velocity**2).mean(axis=0)) + scale
        accel = np.sqrt((acceleration**2).mean(axis=0)) + scale / (h * H)
        P0 = np.diag(np.concatenate([spread**2, (2.0 * speed) ** 2, (2.0 * accel) ** 2]))
        P0 = scipy.linalg.block_diag(P0, np.kron(self.shape, np.diag(bias_std**2)))
        return m0, P0

    def _prior_observations(self, priors: AlignPriors) -> dict[int, list]:
        n, out = self.n, {}
        r = float(priors.std) ** 2
        if not r > 0:
            raise ValidationError(f"priors.std must be positive; got {priors.std!r}")
        for name, value, t in (("start", priors.start, 0), ("end", priors.end, self.H - 1)):
            if value is None:
                continue
            y = np.array(value, dtype=float)
            if y.shape not in ((n,), (2 * n,)):
                raise ShapeError(
                    f"priors.{name} has shape {y.shape}; expected (n,) or (2n,) = ({n},) or "
                    f"({2 * n},)"
                )
            if not np.all(np.isfinite(y)):
                raise NonFiniteError(f"priors.{name} has non-finite entries")
            C = np.zeros((y.shape[0], self.d))
            C[:, : y.shape[0]] = np.eye(y.shape[0])
            out[t] = [(C, y, np.full(y.shape[0], r))]
        return out

    def _Q(self, theta: KinematicNoise) -> Array:
        """Process noise: ``q_a (x) Q0`` on (p, s) (exact discretization), drift on the biases."""
        n, m = self.n, self.order
        Q = np.zeros((self.d, self.d))
        Q[: m * n, : m * n] = np.kron(self.Q0, np.diag(theta.q_a))
        Q[m * n :, m * n :] = np.kron(self.drift_shape, np.diag(theta.drift2))
        return Q

    def _rows(self, k: int, theta: KinematicNoise, tau_k) -> tuple[Array, Array, Array, Array]:
        """Observation rows C (m, d), data y (N_k, m), variances r (m,) and scales (N_k, m).

        Sample j observes ``scale[j] * (C x_{tau_j})``: the positions as they are, the
        velocities (in the demo's time) times the rate of its time map at j, hidden seconds
        per demo second (:func:`ioc.align.timing.local_rates`).
        """
        data = self.data
        if self.use_v:
            C = np.vstack([self.Cq[k], self.Cv])
            y = np.hstack([data.q[k], data.v[k]])
            r = np.concatenate([theta.r_q, theta.r_v])
            rate = timing.local_rates(tau_k) * (self.h / data.period)
            scale = np.ones_like(y)
            scale[:, self.n :] = rate[:, None]
            return C, y, r, scale
        return self.Cq[k], data.q[k], theta.r_q, np.ones_like(data.q[k])

    def _observations(self, tau, theta: KinematicNoise) -> Observations:
        """Rows ``Cq[k]`` (and scaled ``Cv``) of every sample at its step tau^k_j; the priors."""
        parts = []
        for k, tk in enumerate(tau):
            C, y, r, scale = self._rows(k, theta, tk)
            N, m = y.shape
            rows = (scale[:, :, None] * C[None]).reshape(N * m, self.d)
            parts.append(Observations(np.repeat(tk, m), rows, y.ravel(), np.tile(r, N)))
        for t, items in self.prior_obs.items():
            parts += [Observations.repeated(np.array([t]), C, y[None], r) for C, y, r in items]
        return Observations.stack(parts)

    def evaluate(self, theta: KinematicNoise, tau) -> Smoothed:
        """The smoothed posterior given the noise levels and the time indices."""
        obs = self._observations(tau, theta)
        return smooth_independent(
            self.A_z, self.c, self._Q(theta), self.m0, self.P0, obs, self.dimensions
        )

    def m_step(self, sm: Smoothed, theta: KinematicNoise, tau, relaxation=1.0) -> KinematicNoise:
        """EM update of the noise levels (Shumway & Stoffer 1982, eqs. 12-14).

        With ``Q = q_a (x) Q0`` per dimension the update of the scale is
        ``q_a,i = tr(Q0^-1 M_i) / 2``, ``M_i`` the 2x2 block of (p_i, s_i) in
        ``mean_t E[(z_{t+1} - A z_t)(z_{t+1} - A z_t)^T]``.
        """
        n, m, floors = self.n, self.order, self.floors
        M = sm.moment[: m * n, : m * n]
        blocks = M.reshape(m, n, m, n)[:, np.arange(n), :, np.arange(n)]  # (n, m, m)
        q_a = np.einsum("ij,kji->k", self.Q0_inv, blocks) / m
        r = self._residual(sm, tau, theta)
        drift2 = theta.drift2
        if self.learn_drift:  # the same update for ``drift2 (x) drift_shape``
            K = self.K
            walk = sm.random_walk_moment.reshape(K, n, K, n)[:, np.arange(n), :, np.arange(n)]
            drift2 = np.einsum("ij,kji->k", np.linalg.inv(self.drift_shape), walk) / K
        relax = lambda old, new, floor: np.maximum(old * (new / old) ** relaxation, floor)  # noqa: E731
        return replace(
            theta,
            q_a=relax(theta.q_a, np.maximum(q_a, floors.q_a), floors.q_a),
            r_q=relax(theta.r_q, np.maximum(r[:n], floors.r_q), floors.r_q),
            drift2=relax(theta.drift2, np.maximum(drift2, floors.drift2), floors.drift2),
            r_v=relax(theta.r_v, np.maximum(r[n:], floors.r_v), floors.r_v)
            if self.use_v
            else theta.r_v,
        )

    def _residual(self, sm: Smoothed, tau, theta: KinematicNoise) -> Array:
        """Mean ``E[(y - C x)^2 | y]`` per observed column (n,) or (2n,) over all samples."""
        total, count, row = 0.0, 0, 0
        for k, tk in enumerate(tau):
            C, y, _, scale = self._rows(k, theta, tk)
            res = y - scale * (sm.means[tk] @ C.T)
            var = sm.row_variances[row : row + y.size].reshape(y.shape)
            total = total + (res**2 + var).sum(axis=0)
            count += y.shape[0]
            row += y.size
        return total / count

    def band(self, iteration: int, last_shift: int) -> int:
        """Half-width of the band: ``W``, then twice the last shift (at least ``_MIN_BAND``)."""
        return self.W if iteration == 1 else min(self.W, max(_MIN_BAND, 2 * last_shift))

    def band_log_likelihoods(
        self, sm: Smoothed, theta: KinematicNoise, k: int, tau_k, W: int
    ) -> tuple[Array, npt.NDArray[np.int64]]:
        """``ll`` (N_k, 2W + 1) of demo k's samples at the steps ``tau_k - W + c``, and ``lo``."""
        C, y, var, scale = self._rows(k, theta, tau_k)
        lo = tau_k - W
        return timing.band_log_likelihoods(y, sm.means @ C.T, var, lo, 2 * W + 1, scale), lo

    def result(self, sm: Smoothed, theta: KinematicNoise, tau, steps, status, message, history):
        """The :class:`AlignResult` of the final state."""
        n, K, H, data = self.n, self.K, self.H, self.data
        biases = sm.means[:, self.order * n :].reshape(H, K, n).transpose(1, 0, 2)
        drifts = tuple(biases[k][tau[k]].copy() for k in range(K))
        grid = np.arange(H, dtype=float)
        aligned = tuple(
            np.column_stack(
                [np.interp(grid, tau[k], data.q[k][:, i] - drifts[k][:, i]) for i in range(n)]
            )
            for k in range(K)
        )
        noise = NoiseLevels(
            process_position=np.sqrt(theta.q_a * self.Q0[0, 0]),
            process_velocity=np.sqrt(theta.q_a * self.Q0[1, 1]),
            observation=np.sqrt(theta.r_q),
            velocity_observation=np.sqrt(theta.r_v) if self.use_v else None,
            drift=np.sqrt(theta.drift2),
            step_probabilities=np.array(steps),
        )
        return AlignResult(
            intended=sm.means[:, :n].copy(),
            velocities=sm.means[:, n : 2 * n].copy(),
            times=self.h * grid,
            alignments=tuple(t.copy() for t in tau),
            drift=drifts,
            aligned=aligned,
            noise=noise,
            status=status,
            message=message,
            history=tuple(history),
        )


def bias_shape(K: int, priors: AlignPriors) -> Array:
    """The shape of the biases' covariance over the demos, (K, K) (module docstring).

    ``(I - 11^T / K) + rho 11^T / K``, with ``rho`` from ``priors.mean_bias_ratio``.
    """
    rho = priors.mean_bias_ratio
    if rho is None:
        rho = 1.0 if (priors.start is not None or priors.end is not None) else _ZERO_MEAN
    if not (np.isfinite(rho) and rho > 0):
        raise ValidationError(f"priors.mean_bias_ratio must be positive; got {rho!r}")
    return np.eye(K) - (1.0 - rho) * np.ones((K, K)) / K


def resample(y: Array, H: int) -> Array:
    """Linear interpolation of the rows of y onto H uniformly spaced points."""
    source = np.linspace(0.0, 1.0, y.shape[0])
    target = np.linspace(0.0, 1.0, H)
    return np.column_stack([np.interp(target, source, y[:, i]) for i in range(y.shape[1])])
