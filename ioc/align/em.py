"""Alignment of several demonstrations to one intended trajectory (Coates, Abbeel & Ng 2008).

Notation. ``K`` demonstrations; demo ``k`` has ``N_k`` samples ``y^k_j`` (positions ``q^k_j``
(n,) and, when every demo has them, velocities ``v^k_j`` (n,)). The hidden intended trajectory
has ``H`` steps of length ``h`` (seconds, or samples when no time information is given) with
state ``z_t = (p_t, s_t, a_t)`` (position, velocity and acceleration, 3n), the exact
discretization of a continuous-time chain driven by white jerk of spectral density ``q_a``
(n,) (the "constant-acceleration" model):

    z_{t+1} = F z_t + w_t,   F = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]] (x) I,
    w_t ~ N(0, Q0 (x) diag(q_a)),   Q0 = [[h^5/20, h^4/8, h^3/6], [h^4/8, h^3/3, h^2/2],
                                          [h^3/6, h^2/2, h]].

Position is the integral of velocity in continuous time (noise enters only through the jerk),
so the smoothed velocity is the derivative of the smoothed position (up to the O(h^2) error of
any finite difference): an Euler chain with independent position and velocity noise, as an
earlier version used, leaves them decoupled by O(h a) (a kinematic residual of 1-2 %).

Sample ``j`` of demo ``k`` observes the hidden state at the unknown step ``tau^k_j``:

    q^k_j = p_{tau^k_j} + b^k_{tau^k_j} + e,   e ~ N(0, diag(r_q)),
    v^k_j = s_{tau^k_j} + e',                  e' ~ N(0, diag(r_v)),

with ``tau^k_0 = 0``, ``tau^k_{N_k - 1} = H - 1`` and steps ``tau^k_{j+1} - tau^k_j`` in
{1, 2, 3} drawn with per-demo probabilities ``d^k`` (the paper's time-index model, section 3.2).
The biases ``b^k_t`` (n,) drift as random walks, ``b^k_{t+1} = b^k_t + eta``,
``eta ~ N(0, drift^2)``, with prior ``b^k_0 ~ N(0, bias_std^2)``.

Identifiability. A bias common to every demo cannot be told from the intended trajectory, so the
biases are constrained to sum to zero over the demos at every step: they are parametrised as
``b_t = B c_t`` with ``B`` (K, K - 1) an orthonormal basis of the zero-sum vectors, which gives
``b`` the prior ``drift^2 (I - 1 1^T / K)`` per step. The augmented Kalman state is
``x_t = (p_t, s_t, a_t, c_t)`` of size ``d = n (K + 2)``.

Inference (paper, section 4). Alternate
(a) given the time indices, an RTS smoother over ``x`` (:mod:`ioc.align.kalman`, O(H d^3)), then
    an EM M-step for the noise levels ``q_a, r_q, r_v`` (Shumway & Stoffer 1982);
(b) given the smoothed trajectory, per demo the banded dynamic program over ``tau^k`` maximising
    ``sum_j log N(y^k_j; C_k x_{tau_j}, R) + sum_j log d^k(tau_{j+1} - tau_j)``
    (O(N_k * band)), then the MAP step probabilities ``d^k`` under a Dirichlet(2, 2, 2) prior.
The objective is ``J = log p(y | tau, theta) + log p(tau | d) + log p(d)``, the Kalman
marginal likelihood plus the time-index priors. The M-step and the ``d`` update cannot decrease
it; the DP step maximises a point-estimate surrogate and can, so a new ``tau`` is kept only when
``J`` does not decrease, otherwise the run stops with the best state (``history`` is therefore
non-decreasing).

With ``dynamics=`` the hidden chain is the library's dynamics with hidden controls, smoothed by
an extended Kalman smoother on the tangent space (free-flyers, SE(3)): :mod:`ioc.align.dynamic`.

Not implemented from the paper: per-demo observation noise, and priors beyond a known
start/end state (holds, planes).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt
import scipy.linalg

from ioc.align import dynamic
from ioc.align.kalman import Observations, Smoothed, smooth, transition_second_moment
from ioc.errors import NonFiniteError, ShapeError, ValidationError
from ioc.types import Array, Trajectory

_ORDER = 3
"""Derivatives in the hidden kinematic state: position, velocity and acceleration (white jerk)."""
_STEPS = 3
_MIN_BAND = 4
"""Smallest half-width of the time-index band with dynamics (hidden steps)."""
"""Time-index steps are 1, 2 or 3 hidden steps (paper, section 3.2)."""
_DIRICHLET_PSEUDO_COUNT = 1.0
"""Pseudo-count per step of the Dirichlet prior on d^k: keeps every step possible (log d > -inf)."""
_RELATIVE_FLOOR = 1e-4
"""Noise standard deviations are floored at this fraction of the data's spread (per dimension),
so that noise-free data cannot drive a variance to zero and the covariances stay factorizable."""


class AlignStatus(enum.Enum):
    """Why :func:`align_demonstrations` stopped."""

    CONVERGED = "converged"
    MAX_ITER = "maximum number of iterations reached"


@dataclass(frozen=True)
class EMIterationInfo:
    """One accepted iteration of the alignment."""

    iteration: int
    """Iteration number, 0 for the initial state."""
    objective: float
    """J = log p(y | tau, theta) + log p(tau | d) + log p(d) (module docstring)."""
    max_shift: int
    """Largest change of a time index in this iteration, in hidden steps."""


@dataclass(frozen=True)
class AlignPriors:
    """Optional priors on the intended trajectory and the biases.

    ``start`` / ``end`` are extra observations of the first / last hidden state with noise
    standard deviation ``std``: positions (n,) or positions and velocities (2n,).
    """

    start: Array | None = None
    """Known start state, (n,) or (2n,), or None."""
    end: Array | None = None
    """Known end state, (n,) or (2n,), or None."""
    std: float = 1e-3
    """Standard deviation of the start/end observations, in data units."""
    bias_std: float | None = None
    """Prior standard deviation of the initial biases; None uses the data's spread per dim."""


@dataclass(frozen=True)
class NoiseLevels:
    """Learned noise standard deviations and step probabilities."""

    process_position: Array
    """Std of w^p per hidden step, (n,)."""
    process_velocity: Array
    """Std of w^s per hidden step, (n,)."""
    observation: Array
    """Std of the position observation noise, (n,)."""
    velocity_observation: Array | None
    """Std of the velocity observation noise, (n,), or None without velocities."""
    drift: Array
    """Std of the bias random-walk increment per hidden step (fixed, not learned), (n,)."""
    step_probabilities: Array
    """d^k: probabilities of the steps 1, 2, 3 per demo, (K, 3)."""
    process_control: Array | None = None
    """With dynamics: std of the control random-walk increment per hidden step, (nu,)."""


@dataclass(frozen=True, repr=False)
class AlignResult:
    """Intended trajectory, per-demo time indices and biases, learned noise, history."""

    intended: Array
    """Intended positions p_t, shape (H, n)."""
    velocities: Array
    """Intended velocities s_t, shape (H, n)."""
    times: Array
    """Times of the hidden steps, ``h * arange(H)``, shape (H,)."""
    alignments: tuple[npt.NDArray[np.int64], ...]
    """Per demo, the hidden step tau^k_j of every sample, shape (N_k,), non-decreasing."""
    drift: tuple[Array, ...]
    """Per demo, the estimated bias at every sample, shape (N_k, n) (zero mean over demos)."""
    aligned: tuple[Array, ...]
    """Per demo, its de-biased positions re-timed onto the hidden steps (linear
    interpolation in tau), shape (H, n)."""
    noise: NoiseLevels
    """Learned noise levels and step probabilities."""
    status: AlignStatus
    """Why the iterations stopped."""
    message: str
    """Status text plus specifics."""
    history: tuple[EMIterationInfo, ...]
    """Accepted iterations; the objective is non-decreasing along it."""
    states: Array | None = None
    """With ``dynamics``: the intended states x_t (H, nx) (valid points of the state space,
    unit quaternions on a free-flyer); else None."""
    controls: Array | None = None
    """With ``dynamics``: the intended controls u_t (H - 1, nu) driving ``states``; else None."""

    @property
    def trajectory(self) -> Trajectory | None:
        """With ``dynamics``: the intended ``Trajectory(states, controls)``; else None."""
        if self.states is None or self.controls is None:
            return None
        return Trajectory(self.states, self.controls)

    @property
    def template(self) -> Array:
        """The intended positions (H, n) (alias of ``intended``)."""
        return self.intended

    @property
    def iterations(self) -> int:
        """Number of accepted iterations after the initial state."""
        return len(self.history) - 1

    @property
    def success(self) -> bool:
        """True when the run converged."""
        return self.status is AlignStatus.CONVERGED

    def __repr__(self) -> str:
        H, n = self.intended.shape
        return (
            f"AlignResult(status={self.status.name}, iterations={self.iterations}, H={H}, n={n}, "
            f"demos={len(self.alignments)}, objective={self.history[-1].objective:.6g})"
        )


@dataclass
class _Data:
    q: list[Array]
    v: list[Array] | None
    names: list[str]
    period: float
    x: list[Array] | None = None
    """With dynamics: per demo, (q, v) stacked as states (N_k, nx) (v zero when not observed)."""


def align_demonstrations(
    demos: Sequence[Any],
    *,
    dynamics: Any = None,
    dt: float | None = None,
    max_iter: int = 20,
    window: int | None = None,
    drift: float | npt.ArrayLike | None = None,
    priors: AlignPriors | None = None,
    horizon: int | None = None,
    tol: float = 1e-7,
    rng: np.random.Generator | None = None,
    callback: Callable[[EMIterationInfo], None] | None = None,
) -> AlignResult:
    """Estimates the intended trajectory of several demonstrations (Coates, Abbeel & Ng 2008).

    See the module docstring for the model and the algorithm.

    Args:
        demos: At least two demonstrations, each an array (N_k, n) of positions sampled at a
            constant period, or an object with ``.q`` (N_k, n), optional ``.v`` (N_k, n) and
            optional ``.t`` (N_k,) (an :class:`ioc.data.Demonstration`). Velocities are
            observed only when every demo has them; ``.t`` sets the time unit (its mean period).
        dynamics: None for the kinematic model (module docstring); or an ioc ``Dynamics``
            for the extended Kalman smoother through it (:mod:`ioc.align.dynamic`): demos then
            give configurations ``q`` (N_k, nq) (and velocities (N_k, nv)) of its state space,
            the hidden step is ``dynamics.dt`` and the result carries ``states``,
            ``controls`` and ``trajectory``; ``drift`` and the biases are tangent (nv,),
            ``priors.start`` / ``end`` are configurations (nq,) or states (nx,).
        dt: Sample period of array demos (default 1: time in samples); ignored for demos with
            ``.t``.
        max_iter: Maximum number of alternations (a)-(b).
        window: Half-width of the band of the time-index DP around the previous alignment, in
            hidden steps; None uses ``max(10, H // 8)`` (``max(10, H // 16)`` with dynamics,
            then twice the last largest shift: each band cell costs a state difference).
        drift: Std of the bias random-walk increment per hidden step, scalar or (n,), in data
            units; None uses 1e-4 times the data's spread per dimension.
        priors: Known start/end states and the initial bias prior (:class:`AlignPriors`).
        horizon: Number H of hidden steps; None uses twice the mean demo length, clipped to the
            feasible range ``[max N_k, 3 (min N_k - 1) + 1]``.
        tol: Convergence when no time index moves and the objective improves by less than
            ``tol * |J|``.
        rng: Unused (the algorithm is deterministic); accepted for a uniform interface.
        callback: Called with the :class:`EMIterationInfo` of each accepted iteration (for
            progress reports).

    Returns:
        The intended trajectory, alignments, biases, noise levels and objective history.

    Raises:
        ShapeError: Demos of different dimensions, or of the wrong rank.
        NonFiniteError: NaN or infinite entries (the message names the demo).
        ValidationError: (a ValueError) Fewer than two demos, demos of different robots,
            non-increasing time stamps, lengths that no horizon with steps 1-3 can fit (with
            ``dynamics``: a ``dt`` giving such a horizon), or bad options.
        TypeError: If ``dynamics`` is not a Dynamics.
    """
    del rng
    if int(max_iter) != max_iter or max_iter < 0:
        raise ValidationError(f"max_iter must be a non-negative integer; got {max_iter!r}")
    priors = AlignPriors() if priors is None else priors
    if dynamics is not None:
        _check_dynamics(dynamics)
    data = _check_demos(demos, dt, _velocity_size(dynamics))
    if dynamics is not None:
        return _align_with_dynamics(
            data,
            dynamics,
            max_iter=max_iter,
            window=window,
            drift=drift,
            priors=priors,
            horizon=horizon,
            tol=tol,
            callback=callback,
        )
    K, n = len(data.q), data.q[0].shape[1]
    lengths = np.array([q.shape[0] for q in data.q])
    H = _horizon(lengths, horizon, data.names)
    W = max(10, H // 8) if window is None else int(window)
    if W < 1:
        raise ValidationError(f"window must be a positive integer or None; got {window!r}")
    h = data.period * float(np.mean(lengths - 1)) / (H - 1)

    allq = np.concatenate(data.q)
    spread = allq.std(axis=0)
    spread = np.where(spread > 1e-12, spread, max(float(np.abs(allq).max()), 1.0))
    drift_std = _per_dim(drift, 1e-4 * spread, n, "drift")
    bias_std = spread if priors.bias_std is None else _per_dim(priors.bias_std, None, n, "bias")

    model = _Model(n=n, K=K, H=H, h=h, use_v=data.v is not None)
    tau = [np.rint(np.arange(N) * (H - 1) / (N - 1)).astype(np.int64) for N in lengths]
    steps = _step_probabilities(tau)
    theta = _initial_noise(data, model, lengths, spread, drift_std)
    prior_obs = _prior_observations(priors, model)
    m0, P0 = _initial_prior(data, model, spread, bias_std)

    def evaluate(tau, theta, steps):
        sm = smooth(
            model.A_z,
            model.c,
            model.Q(theta),
            m0,
            P0,
            model.observations(data, tau, theta, prior_obs),
        )
        return sm, sm.loglik + _log_prior_tau(tau, steps)

    sm, J = evaluate(tau, theta, steps)
    history = [EMIterationInfo(0, J, 0)]
    status, message = AlignStatus.MAX_ITER, f"{AlignStatus.MAX_ITER.value} ({max_iter})"
    floors = _floors(spread, h)
    for it in range(1, max_iter + 1):
        theta_new = model.m_step(sm, data, tau, theta, floors)
        tau_new = [
            model.time_indices(sm, data, k, tau[k], theta_new, steps[k], W) for k in range(K)
        ]
        steps_new = _step_probabilities(tau_new)
        sm_new, J_new = evaluate(tau_new, theta_new, steps_new)
        shift = max(int(np.abs(a - b).max()) for a, b in zip(tau_new, tau, strict=True))
        if not J_new >= J:
            # the DP surrogate lowered J: keep the time indices, take the M-step alone if it helps
            sm_alt, J_alt = evaluate(tau, theta_new, steps)
            if J_alt >= J:
                gain = J_alt - J
                sm, J, theta = sm_alt, J_alt, theta_new
                _record(history, EMIterationInfo(it, J, 0), callback)
            else:
                gain = 0.0
            status = AlignStatus.CONVERGED
            message = (
                f"{status.value}: the time-index step no longer increases the objective "
                f"(iteration {it}, last gain {gain:.3e})"
            )
            break
        gain = J_new - J
        sm, J, theta, tau, steps = sm_new, J_new, theta_new, tau_new, steps_new
        _record(history, EMIterationInfo(it, J, shift), callback)
        if shift == 0 and gain <= tol * abs(J):
            status = AlignStatus.CONVERGED
            message = f"{status.value}: no time index moved and the objective gain {gain:.3e}"
            break
    return model.result(sm, data, tau, theta, steps, drift_std, status, message, history)


def _velocity_size(dynamics: Any) -> int | None:
    space = getattr(dynamics, "space", None)
    return getattr(space, "nv", None) if dynamics is not None else None


def _check_dynamics(dynamics: Any) -> None:
    missing = [
        name for name in ("space", "nu", "dt", "step", "linearize") if not hasattr(dynamics, name)
    ]
    if missing:
        raise TypeError(
            f"dynamics must be an ioc Dynamics (space, nu, dt, step, linearize); "
            f"{type(dynamics).__name__} has no {', '.join(missing)}"
        )
    space = dynamics.space
    for name in ("nx", "ndx", "integrate", "difference"):
        if not hasattr(space, name):
            raise TypeError(f"dynamics.space must be a StateSpace; it has no {name}")
    if not (math.isfinite(dynamics.dt) and dynamics.dt > 0):
        raise ValidationError(f"dynamics.dt must be positive; got {dynamics.dt!r}")


def _record(history: list, info: EMIterationInfo, callback) -> None:
    history.append(info)
    if callback is not None:
        callback(info)


def _align_with_dynamics(
    data, dynamics, *, max_iter, window, drift, priors, horizon, tol, callback
):  # fmt: skip
    """The EM alternation with the extended Kalman smoother (:mod:`ioc.align.dynamic`)."""
    space = dynamics.space
    second = hasattr(space, "nq") and hasattr(space, "nv")
    nq = space.nq if second else space.nx
    K, n = len(data.q), data.q[0].shape[1]
    if n != nq:
        what = "configuration size nq" if second else "state size nx"
        raise ShapeError(
            f"demos have q of shape (N_k, {n}); expected (N_k, {nq}), the dynamics' {what}"
        )
    lengths = np.array([q.shape[0] for q in data.q])
    h = float(dynamics.dt)
    if horizon is None:
        natural = round(data.period * float(np.mean(lengths - 1)) / h) + 1
        lo, hi = int(lengths.max()), int(3 * (lengths.min() - 1) + 1)
        if not lo <= natural <= hi:
            raise ValidationError(
                f"dynamics.dt = {h} gives {natural} hidden steps over the demos' mean duration; "
                f"the time-index steps 1-3 need between {lo} and {hi} (pick dt about half the "
                f"demos' sample period {data.period}, or pass horizon)"
            )
        horizon = natural
    H = _horizon(lengths, horizon, data.names)
    W = max(10, H // 16) if window is None else int(window)
    if W < 1:
        raise ValidationError(f"window must be a positive integer or None; got {window!r}")
    model = dynamic.DynamicsModel(dynamics, K=K, H=H, use_v=data.v is not None)
    nv = model.nv
    if second:
        data.x = [
            np.hstack([q, data.v[k] if data.v is not None else np.zeros((q.shape[0], nv))])
            for k, q in enumerate(data.q)
        ]
    else:
        data.x = list(data.q)
    tau = [np.rint(np.arange(N) * (H - 1) / (N - 1)).astype(np.int64) for N in lengths]
    steps = _step_probabilities(tau)
    xbar, ubar, spread = dynamic.initial_nominal(model, data)
    drift_std = _per_dim(drift, 1e-4 * spread, nv, "drift")
    bias_std = spread if priors.bias_std is None else _per_dim(priors.bias_std, None, nv, "bias")
    theta, floors = dynamic.initial_noise(model, data, tau, xbar, ubar, spread, drift_std)
    prior_obs = model.prior_observations(priors)
    m0, P0 = dynamic.initial_prior(model, xbar, ubar, spread, bias_std)
    x_start, u_start = xbar[0].copy(), ubar[0].copy()

    def evaluate(tau, theta, steps, xbar, ubar):
        # the prior on the start is fixed in absolute terms: re-expressed about each nominal
        m0_t = m0.copy()
        m0_t[: model.ndx] = space.difference(xbar[0], x_start)
        m0_t[model.iu] = u_start - ubar[0]
        sm = dynamic.smooth_about(model, xbar, ubar, data, tau, theta, prior_obs, m0_t, P0)
        J = sm.loglik + _log_prior_tau(tau, steps)
        return {"sm": sm, "J": J, "xbar": xbar, "ubar": ubar, "A": model.A, "c": model.c}

    cur = evaluate(tau, theta, steps, xbar, ubar)
    history = [EMIterationInfo(0, cur["J"], 0)]
    status, message = AlignStatus.MAX_ITER, f"{AlignStatus.MAX_ITER.value} ({max_iter})"
    for it in range(1, max_iter + 1):
        sm, J = cur["sm"], cur["J"]
        theta_new = model.m_step(sm, cur["A"], cur["c"], cur["xbar"], data, tau, theta, floors)
        xbar_new, ubar_new = model.moved(sm, cur["xbar"], cur["ubar"])
        biases = model.biases(sm)
        tau_new = []
        # the band shrinks to twice the last shift: each band cell costs a state difference
        band = W if it == 1 else min(W, max(_MIN_BAND, 2 * history[-1].max_shift))
        for k in range(K):
            ll, lo = dynamic.time_index_log_likelihoods(
                model, xbar_new, biases, data, k, tau[k], theta_new, band
            )
            new = _time_index_dp(ll, lo, np.log(steps[k]))
            assert new[0] == 0 and new[-1] == H - 1, "the previous alignment lies in the band"
            tau_new.append(new)
        steps_new = _step_probabilities(tau_new)
        cand = evaluate(tau_new, theta_new, steps_new, xbar_new, ubar_new)
        shift = max(int(np.abs(a - b).max()) for a, b in zip(tau_new, tau, strict=True))
        if not cand["J"] >= J:
            alt = evaluate(tau, theta_new, steps, xbar_new, ubar_new)
            gain = 0.0
            if alt["J"] >= J:
                gain = alt["J"] - J
                cur, theta = alt, theta_new
                _record(history, EMIterationInfo(it, cur["J"], 0), callback)
            status = AlignStatus.CONVERGED
            message = (
                f"{status.value}: the time-index step no longer increases the objective "
                f"(iteration {it}, last gain {gain:.3e})"
            )
            break
        gain = cand["J"] - J
        cur, theta, tau, steps = cand, theta_new, tau_new, steps_new
        _record(history, EMIterationInfo(it, cur["J"], shift), callback)
        if shift == 0 and gain <= tol * abs(cur["J"]):
            status = AlignStatus.CONVERGED
            message = f"{status.value}: no time index moved and the objective gain {gain:.3e}"
            break
    return _dynamics_result(
        model, cur, data, tau, theta, steps, drift_std, status, message, history
    )


def _dynamics_result(model, cur, data, tau, theta, steps, drift_std, status, message, history):
    space, H, nq, nv, h = model.space, model.H, model.nq, model.nv, model.h
    sm = cur["sm"]
    states, controls = model.moved(sm, cur["xbar"], cur["ubar"])
    biases = model.biases(sm)
    drifts = tuple(biases[k][tk].copy() for k, tk in enumerate(tau))
    grid = np.arange(H, dtype=float)
    aligned = []
    for k, tk in enumerate(tau):
        res = model.residuals(states, data, k, np.arange(len(tk)), tk)[:, :nv] - drifts[k]
        dense = np.column_stack([np.interp(grid, tk, res[:, i]) for i in range(nv)])
        out = np.empty((H, nq))
        for t in range(H):
            dx = np.zeros(model.ndx)
            dx[:nv] = dense[t]
            out[t] = space.integrate(states[t], dx)[:nq]
        aligned.append(out)
    intended = states[:, :nq].copy()
    velocities = states[:, nq:].copy() if model.second_order else np.gradient(intended, h, axis=0)
    slip = dynamic._CONFIGURATION_SLIP if model.second_order else 0.0
    scale = h**2 * (1.0 + slip) if model.second_order else 1.0
    noise = NoiseLevels(
        process_position=np.sqrt(scale * theta["q_v"]),
        process_velocity=np.sqrt(theta["q_v"]),
        observation=np.sqrt(theta["r_q"]),
        velocity_observation=np.sqrt(theta["r_v"]) if model.use_v else None,
        drift=drift_std.copy(),
        step_probabilities=np.array(steps),
        process_control=np.sqrt(theta["q_u"]),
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


class _Model:
    """Matrices of the augmented linear-Gaussian model (module docstring)."""

    def __init__(self, *, n: int, K: int, H: int, h: float, use_v: bool) -> None:
        self.n, self.K, self.H, self.h, self.use_v = n, K, H, h, use_v
        # z = (p, s, a): position, velocity, acceleration, driven by white jerk (module docstring)
        self.order = m = _ORDER
        self.d = d = n * (m + K - 1)
        self.basis = scipy.linalg.null_space(np.ones((1, K)))  # B (K, K - 1)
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
        A = np.eye(d)
        A[: m * n, : m * n] = self.Az
        self.A = np.broadcast_to(A, (H - 1, d, d))
        # the smoother's transitions: Az on z, the biases are random walks
        self.A_z = np.broadcast_to(self.Az, (H - 1, m * n, m * n))
        self.c = np.zeros((H - 1, d))
        self.Cq = []
        for k in range(K):
            C = np.zeros((n, d))
            C[:, :n] = eye
            C[:, m * n :] = np.kron(self.basis[k], eye)
            self.Cq.append(C)
        self.Cv = np.zeros((n, d))
        self.Cv[:, n : 2 * n] = eye

    def Q(self, theta: dict[str, Array]) -> Array:
        """Process noise: ``q_a (x) Q0`` on (p, s) (exact discretization), drift on the biases."""
        n, m = self.n, self.order
        Q = np.zeros((self.d, self.d))
        Q[: m * n, : m * n] = np.kron(self.Q0, np.diag(theta["q_a"]))
        Q[m * n :, m * n :] = np.diag(np.tile(theta["drift2"], self.K - 1))
        return Q

    def observations(self, data, tau, theta, prior_obs) -> Observations:
        """Rows ``Cq[k]`` (and ``Cv``) of every sample at its step tau^k_j, then the priors."""
        parts = []
        for k, tk in enumerate(tau):
            if self.use_v:
                C = np.vstack([self.Cq[k], self.Cv])
                y = np.hstack([data.q[k], data.v[k]])
                r = np.concatenate([theta["r_q"], theta["r_v"]])
            else:
                C, y, r = self.Cq[k], data.q[k], theta["r_q"]
            parts.append(Observations.repeated(tk, C, y, r))
        for t, items in prior_obs.items():
            parts += [Observations.repeated(np.array([t]), C, y[None], r) for C, y, r in items]
        return Observations.stack(parts)

    def m_step(self, sm: Smoothed, data, tau, theta, floors) -> dict[str, Array]:
        """EM update of the noise levels (Shumway & Stoffer 1982, eqs. 12-14).

        With ``Q = q_a (x) Q0`` per dimension the update of the scale is
        ``q_a,i = tr(Q0^-1 M_i) / 2``, ``M_i`` the 2x2 block of (p_i, s_i) in
        ``mean_t E[(z_{t+1} - A z_t)(z_{t+1} - A z_t)^T]``.
        """
        n, m = self.n, self.order
        M = transition_second_moment(sm, self.A, self.c, slice(0, m * n))
        blocks = M.reshape(m, n, m, n)[:, np.arange(n), :, np.arange(n)]  # (n, m, m)
        new = dict(theta)
        q_a = np.einsum("ij,kji->k", self.Q0_inv, blocks) / m
        new["q_a"] = np.maximum(q_a, floors["q_a"])
        new["r_q"] = np.maximum(self._residual(sm, data.q, tau, self.Cq), floors["r_q"])
        if self.use_v:
            Cv = [self.Cv] * self.K
            new["r_v"] = np.maximum(self._residual(sm, data.v, tau, Cv), floors["r_v"])
        return new

    def _residual(self, sm: Smoothed, ys, tau, Cs) -> Array:
        total, count = np.zeros(self.n), 0
        for y, tk, C in zip(ys, tau, Cs, strict=True):
            res = y - sm.means[tk] @ C.T
            var = np.einsum("tid,id->ti", C @ sm.covs[tk], C)
            total += (res**2 + var).sum(axis=0)
            count += y.shape[0]
        return total / count

    def time_indices(self, sm, data, k, tau_k, theta, steps_k, W) -> npt.NDArray[np.int64]:
        """The banded DP over tau^k (paper, section 4.2) around the previous indices."""
        if self.use_v:
            y = np.hstack([data.q[k], data.v[k]])
            C = np.vstack([self.Cq[k], self.Cv])
            var = np.concatenate([theta["r_q"], theta["r_v"]])
        else:
            y, C, var = data.q[k], self.Cq[k], theta["r_q"]
        lo = tau_k - W
        ll = _band_log_likelihoods(y, sm.means @ C.T, var, lo, 2 * W + 1)
        new = _time_index_dp(ll, lo, np.log(steps_k))
        assert new[0] == 0 and new[-1] == self.H - 1, "the previous alignment lies in the band"
        return new

    def result(self, sm, data, tau, theta, steps, drift_std, status, message, history):
        n, K, H = self.n, self.K, self.H
        biases = np.einsum(
            "kl,tln->ktn", self.basis, sm.means[:, self.order * n :].reshape(H, K - 1, n)
        )
        drifts = tuple(biases[k][tau[k]].copy() for k in range(K))
        grid = np.arange(H, dtype=float)
        aligned = tuple(
            np.column_stack(
                [np.interp(grid, tau[k], data.q[k][:, i] - drifts[k][:, i]) for i in range(n)]
            )
            for k in range(K)
        )
        noise = NoiseLevels(
            process_position=np.sqrt(theta["q_a"] * self.Q0[0, 0]),
            process_velocity=np.sqrt(theta["q_a"] * self.Q0[1, 1]),
            observation=np.sqrt(theta["r_q"]),
            velocity_observation=np.sqrt(theta["r_v"]) if self.use_v else None,
            drift=drift_std.copy(),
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


@numba.njit(cache=True)
def _band_log_likelihoods(y, pred, var, lo, B):
    """Gaussian log-likelihoods, up to a constant, of the samples in the band of the DP.

    ``ll[j, c] = -0.5 sum_i (y[j, i] - pred[t, i])^2 / var[i]`` at the hidden step ``t = lo[j] +
    c``, for ``y`` (N, m), ``pred`` (H, m) and ``var`` (m,); -inf at steps outside [0, H) and,
    for the first and last sample, at steps other than 0 and H - 1. Returns ``ll`` (N, B).
    """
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
                e = y[j, i] - pred[t, i]
                total += e * e / var[i]
            ll[j, c] = -0.5 * total
    return ll


@numba.njit(cache=True)
def _time_index_dp(ll, lo, logd):
    """Maximises sum_j ll[j, tau_j - lo[j]] + logd[tau_j - tau_{j-1} - 1] over monotone tau.

    ``ll`` (N, B) is the observation log-likelihood of sample j at hidden step ``lo[j] + c``
    (-inf outside the band or the end constraints); O(N B) time.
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
            best, best_s = -np.inf, 0
            for s in range(1, logd.shape[0] + 1):
                cp = t - s - lo[j - 1]
                if 0 <= cp < B and V[j - 1, cp] > -np.inf:
                    value = V[j - 1, cp] + logd[s - 1]
                    if value > best:
                        best, best_s = value, s
            if best_s > 0:
                V[j, c] = best + ll[j, c]
                back[j, c] = best_s
    tau = np.empty(N, dtype=np.int64)
    c = int(np.argmax(V[N - 1]))
    tau[N - 1] = lo[N - 1] + c
    for j in range(N - 1, 0, -1):
        tau[j - 1] = tau[j] - back[j, c]
        c = tau[j - 1] - lo[j - 1]
    return tau


def _step_probabilities(tau: list[npt.NDArray[np.int64]]) -> Array:
    """MAP d^k under Dirichlet(1 + pseudo-count) from the step counts of each demo."""
    out = np.empty((len(tau), _STEPS))
    for k, tk in enumerate(tau):
        counts = np.bincount(np.diff(tk) - 1, minlength=_STEPS)[:_STEPS].astype(float)
        out[k] = (counts + _DIRICHLET_PSEUDO_COUNT) / (
            counts.sum() + _STEPS * _DIRICHLET_PSEUDO_COUNT
        )
    return out


def _log_prior_tau(tau: list[npt.NDArray[np.int64]], steps: Array) -> float:
    """Returns log p(tau | d) + log p(d) (the Dirichlet prior up to a constant)."""
    total = 0.0
    for tk, dk in zip(tau, steps, strict=True):
        counts = np.bincount(np.diff(tk) - 1, minlength=_STEPS)[:_STEPS]
        total += float(((counts + _DIRICHLET_PSEUDO_COUNT) * np.log(dk)).sum())
    return total


def _floors(spread: Array, h: float) -> dict[str, Array]:
    floor = (_RELATIVE_FLOOR * spread) ** 2
    return {"q_a": 1e-4 * floor / h ** (2 * _ORDER - 1), "r_q": floor, "r_v": floor / h**2}


def _initial_noise(data: _Data, model: _Model, lengths, spread, drift_std) -> dict[str, Array]:
    """Noise variances from the naive resample-and-average of the demos."""
    H, h = model.H, model.h
    resampled = np.stack([_resample(q, H) for q in data.q])
    mean = resampled.mean(axis=0)
    velocity = np.gradient(mean, h, axis=0)
    floors = _floors(spread, h)
    # q_a h is the variance of the increment of the highest derivative over one step
    highest = mean
    for _ in range(_ORDER - 1):
        highest = np.gradient(highest, h, axis=0)
    q_a = np.maximum(np.mean(np.diff(highest, axis=0) ** 2, axis=0) / h, floors["q_a"])
    theta = {
        "q_a": q_a,
        "r_q": np.maximum(((resampled - mean) ** 2).mean(axis=(0, 1)), floors["r_q"]),
        "drift2": drift_std**2,
    }
    if model.use_v:
        rv = np.stack([_resample(v, H) for v in data.v])
        theta["r_v"] = np.maximum(((rv - velocity) ** 2).mean(axis=(0, 1)), floors["r_v"])
    return theta


def _initial_prior(data: _Data, model: _Model, spread, bias_std) -> tuple[Array, Array]:
    n, K, H, h = model.n, model.K, model.H, model.h
    mean = np.stack([_resample(q, H) for q in data.q]).mean(axis=0)
    velocity = np.gradient(mean, h, axis=0)
    acceleration = np.gradient(velocity, h, axis=0)
    m0 = np.zeros(model.d)
    m0[:n] = mean[0]
    m0[n : 2 * n] = velocity[0]
    m0[2 * n : 3 * n] = acceleration[0]
    scale = spread / (h * H)
    speed = np.sqrt((velocity**2).mean(axis=0)) + scale
    accel = np.sqrt((acceleration**2).mean(axis=0)) + scale / (h * H)
    P0 = np.diag(
        np.concatenate(
            [spread**2, (2.0 * speed) ** 2, (2.0 * accel) ** 2, np.tile(bias_std**2, K - 1)]
        )
    )
    return m0, P0


def _prior_observations(priors: AlignPriors, model: _Model) -> dict[int, list]:
    n, out = model.n, {}
    r = float(priors.std) ** 2
    if not r > 0:
        raise ValidationError(f"priors.std must be positive; got {priors.std!r}")
    for name, value, t in (("start", priors.start, 0), ("end", priors.end, model.H - 1)):
        if value is None:
            continue
        y = np.array(value, dtype=float)
        if y.shape not in ((n,), (2 * n,)):
            raise ShapeError(
                f"priors.{name} has shape {y.shape}; expected (n,) or (2n,) = ({n},) or ({2 * n},)"
            )
        if not np.all(np.isfinite(y)):
            raise NonFiniteError(f"priors.{name} has non-finite entries")
        C = np.zeros((y.shape[0], model.d))
        C[:, : y.shape[0]] = np.eye(y.shape[0])
        out[t] = [(C, y, np.full(y.shape[0], r))]
    return out


def _resample(y: Array, H: int) -> Array:
    """Linear interpolation of the rows of y onto H uniformly spaced points."""
    source = np.linspace(0.0, 1.0, y.shape[0])
    target = np.linspace(0.0, 1.0, H)
    return np.column_stack([np.interp(target, source, y[:, i]) for i in range(y.shape[1])])


def _per_dim(value, default, n: int, name: str) -> Array:
    if value is None:
        return np.asarray(default, dtype=float).copy()
    array = (
        np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
        if np.ndim(value) == 0
        else np.asarray(value, dtype=float)
    )
    if array.shape != (n,) or not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValidationError(
            f"{name} must be a non-negative scalar or ({n},) array; got {value!r}"
        )
    return array


def _horizon(lengths, horizon, names) -> int:
    lo, hi = int(lengths.max()), int(3 * (lengths.min() - 1) + 1)
    if lo > hi:
        k_long, k_short = int(lengths.argmax()), int(lengths.argmin())
        raise ValidationError(
            f"{names[k_long]} has {lo} samples and {names[k_short]} {int(lengths.min())}: no "
            "horizon fits both with time-index steps of 1 to 3 (expected lengths within a "
            "factor of about 3)"
        )
    if horizon is None:
        return int(min(max(round(2 * lengths.mean()), lo), hi))
    if int(horizon) != horizon or not lo <= horizon <= hi:
        raise ValidationError(
            f"horizon must be an integer in [{lo}, {hi}] for these demos; got {horizon!r}"
        )
    return int(horizon)


def _check_demos(demos: Sequence[Any], dt: float | None, velocity_size: int | None = None) -> _Data:
    """Validates the demonstrations once (module docstring, STYLE.md section 8).

    ``velocity_size`` is the expected number of velocity columns; None: as many as ``q``.
    """
    if isinstance(demos, np.ndarray) and demos.ndim == 2:
        demos = [demos]
    demos = list(demos)
    if len(demos) < 2:
        raise ValidationError(
            f"align_demonstrations needs at least two demonstrations; got {len(demos)}"
        )
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise ValidationError(f"dt must be a positive number; got {dt!r}")
    qs, vs, names, periods = [], [], [], []
    robots_seen: dict[str, str] = {}
    for k, demo in enumerate(demos):
        label = f"demo {k}" + (
            f" ({demo.name!r})" if isinstance(getattr(demo, "name", None), str) else ""
        )
        names.append(label)
        if hasattr(demo, "q"):
            if demo.q is None:
                raise ValidationError(f"{label} has no joint configurations q")
            q = np.array(demo.q, dtype=float)
            v = None if getattr(demo, "v", None) is None else np.array(demo.v, dtype=float)
            t = getattr(demo, "t", None)
        else:
            q, v, t = np.array(demo, dtype=float), None, None
        if q.ndim != 2 or q.shape[0] < 2:
            raise ShapeError(f"{label} has shape {q.shape}; expected (N_k, n) with N_k >= 2")
        if q.shape[1] != (qs[0].shape[1] if qs else q.shape[1]):
            raise ShapeError(
                f"{label} has shape {q.shape}; expected (N_k, n) with n = {qs[0].shape[1]} "
                f"columns as {names[0]}"
            )
        if not np.all(np.isfinite(q)):
            rows = np.unique(np.nonzero(~np.isfinite(q))[0])
            raise NonFiniteError(f"{label} has non-finite positions in rows {rows}")
        if v is not None:
            expected = (q.shape[0], q.shape[1] if velocity_size is None else velocity_size)
            if v.shape != expected:
                raise ShapeError(f"{label}: v has shape {v.shape}; expected (N_k, nv) = {expected}")
            if not np.all(np.isfinite(v)):
                rows = np.unique(np.nonzero(~np.isfinite(v))[0])
                raise NonFiniteError(f"{label} has non-finite velocities in rows {rows}")
        if t is not None:
            t = np.asarray(t, dtype=float)
            if t.shape != (q.shape[0],):
                raise ShapeError(
                    f"{label}: t has shape {t.shape}; expected (N_k,) = ({q.shape[0]},)"
                )
            if not np.all(np.isfinite(t)):
                raise NonFiniteError(f"{label} has non-finite time stamps")
            bad = np.flatnonzero(np.diff(t) <= 0)
            if bad.size:
                i = int(bad[0]) + 1
                raise ValidationError(
                    f"{label}: time stamps are not strictly increasing at index {i} "
                    f"(t[{i - 1}] = {t[i - 1]!r}, t[{i}] = {t[i]!r})"
                )
            periods.append(float(np.mean(np.diff(t))))
        else:
            periods.append(1.0 if dt is None else float(dt))
        robot = getattr(demo, "robot", None)
        if isinstance(robot, str):
            robots_seen.setdefault(robot, label)
            if len(robots_seen) > 1:
                (first, first_label), *_ = robots_seen.items()
                raise ValidationError(
                    f"{label} is of robot {robot!r} but {first_label} of {first!r}: align "
                    "demonstrations of one robot"
                )
        qs.append(q)
        vs.append(v)
    use_v = all(v is not None for v in vs)
    return _Data(q=qs, v=vs if use_v else None, names=names, period=float(np.mean(periods)))
