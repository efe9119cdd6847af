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
    v^k_j = rate^k_j s_{tau^k_j} + e',         e' ~ N(0, diag(r_v)),

with ``tau^k_0 = 0``, ``tau^k_{N_k - 1} = H - 1`` and steps ``tau^k_{j+1} - tau^k_j`` in
{0, .., 4} drawn with probabilities ``d^k_s`` per demo and phase segment (the paper's
time-index model, section 3.2, with pauses, fast segments and pacing that changes along the
maneuver: :mod:`ioc.align.timing`). The biases ``b^k_t`` (n,) are a constant offset plus a slow
drift: random walks, ``b^k_{t+1} = b^k_t + eta``, ``eta ~ N(0, drift^2)``, from
``b^k_0 ~ N(0, bias_std^2)``. The velocities are in the demo's own time: ``rate^k_j`` is the
slope of its time map (hidden seconds per demo second, from the current alignment), so the
velocities are unbiased by the pace and see no bias.

Identifiability. A bias common to every demo cannot be told from the intended trajectory by the
demos alone. The biases' prior holds their mean over the demos near zero, unless a known start
or end (:class:`AlignPriors`) pins it (:mod:`ioc.align.kinematic`). The augmented Kalman state
is ``x_t = (p_t, s_t, a_t, b^1_t, .., b^K_t)`` of size ``d = n (K + 3)``.

Inference (paper, section 4). Alternate
(a) given the time indices, an RTS smoother over ``x`` (:mod:`ioc.align.kalman`, O(H d^3)), then
    an EM M-step for the noise levels ``q_a, r_q, r_v`` (Shumway & Stoffer 1982), over-relaxed
    (Salakhutdinov & Roweis 2003);
(b) given the smoothed trajectory, per demo the banded dynamic program over ``tau^k`` maximising
    ``sum_j log N(y^k_j; C_k x_{tau_j}, R) + sum_j log d^k_s(tau_{j+1} - tau_j)``
    (O(N_k * band)), then the MAP step probabilities ``d^k_s`` under a Dirichlet(2, .., 2)
    prior. Demos of more than 400 samples are first aligned decimated (coarse to fine), so that
    the full alignment starts in a narrow band: memory O(N_k * band), not O(N_k * H).
The objective is ``J = log p(y | tau, theta) + log p(tau | d) + log p(d)``, the Kalman
marginal likelihood plus the time-index priors. The M-step and the ``d`` update cannot decrease
it; the DP step maximises a point-estimate surrogate and can, so a new ``tau`` is kept only when
``J`` does not decrease, otherwise the run stops with the best state (``history`` is therefore
non-decreasing). The run converges when the relative gain of ``J`` is under ``tol`` for two
iterations in a row, or when no time index moves.

Both models implement :class:`AlignModel` and share the one loop :func:`em_loop`: the kinematic
model above (:mod:`ioc.align.kinematic`) and, with ``dynamics=``, the library's dynamics with
hidden controls, smoothed by an extended Kalman smoother on the tangent space (free-flyers,
SE(3)): :mod:`ioc.align.dynamic`. The time-index model and its DP are in
:mod:`ioc.align.timing`, the input checks in :mod:`ioc.align.checks`, the results in
:mod:`ioc.align.results`.

Not implemented from the paper: per-demo observation noise, and priors beyond a known
start/end state (holds, planes).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from ioc.align import checks, timing
from ioc.align.dynamic import DynamicsModel
from ioc.align.kinematic import KinematicModel
from ioc.align.results import AlignPriors, AlignResult, EMIterationInfo
from ioc.errors import ValidationError
from ioc.status import Status
from ioc.types import Array

_COARSE_SAMPLES = 400
"""Demos longer than this on average are first aligned decimated to about this length."""
_MIN_FINE_BAND = 10
"""Half-width of the band after the coarse alignment, plus twice the decimation factor."""
_RELAXATION_GROWTH = 1.5
_MAX_RELAXATION = 4.0
"""Over-relaxed EM (Salakhutdinov & Roweis 2003): the variances move by the EM step to the
power ``relaxation``, which grows by 1.5x per accepted iteration up to 4 and falls back to 1
(plain EM) when a step lowers J. EM on process-noise variances crawls otherwise."""


class AlignModel(Protocol):
    """What :func:`em_loop` needs of a model; ``Params`` and ``Fit`` are the model's own types.

    ``Fit`` has ``loglik``, the marginal log-likelihood ``log p(y | tau, theta)``.
    """

    H: int
    """Number of hidden steps."""

    def evaluate(self, params: Any, tau: list[npt.NDArray[np.int64]]) -> Any:
        """The smoothed posterior (a ``Fit``) given the parameters and the time indices."""

    def m_step(
        self, fit: Any, params: Any, tau: list[npt.NDArray[np.int64]], relaxation: float
    ) -> Any:
        """The parameters that maximise the expected log-likelihood under ``fit``.

        With ``relaxation > 1``, the variances go ``relaxation`` times as far (in log).
        """

    def band(self, iteration: int, last_shift: int) -> int:
        """Half-width of the time-index band at this iteration."""

    def band_log_likelihoods(
        self, fit: Any, params: Any, k: int, tau_k: npt.NDArray[np.int64], W: int
    ) -> tuple[Array, npt.NDArray[np.int64]]:
        """``ll`` (N_k, 2W + 1) of demo k's samples at the steps ``tau_k - W + c``, and ``lo``."""

    def result(
        self, fit: Any, params: Any, tau, steps: Array, status: Status, message: str, history
    ) -> AlignResult:
        """The result of the final state."""


def align_demonstrations(
    demos: Sequence[Any],
    *,
    dynamics: Any = None,
    dt: float | None = None,
    max_iter: int = 30,
    window: int | None = None,
    drift: float | npt.ArrayLike | None = None,
    priors: AlignPriors | None = None,
    horizon: int | None = None,
    tol: float = 1e-3,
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
        max_iter: Maximum number of alternations (a)-(b) (an over-relaxed step that lowers
            J and is retried counts as one).
        window: Half-width of the band of the time-index DP around the previous alignment, in
            hidden steps, in the first iteration; then twice the last largest shift (at least
            10, or 4 with dynamics). None uses ``max(10, H // 8)`` (``max(10, H // 16)`` with
            dynamics), and for demos of more than 400 samples on average a coarse-to-fine
            start: the decimated demos are aligned first, the full ones in a narrow band.
        drift: Std of the bias random-walk increment per hidden step, scalar or (n,), in data
            units, held fixed; None learns it by EM when velocities are observed (kinematic
            model; from 1e-3 times the data's spread per dimension), else uses 1e-4 times the
            spread.
        priors: Known start/end states and the biases' prior (:class:`AlignPriors`): with a
            known start or end the demos' mean bias is free for them to pin, else held near
            zero.
        horizon: Number H of hidden steps; None uses twice the mean demo length, clipped
            to the feasible range ``[ceil(max N_k / 2), 4 (min N_k - 1) + 1]``.
        tol: Convergence when the objective's relative gain ``dJ / max(|J|, 1)`` is under
            ``tol`` for two iterations in a row, or when no time index moves.
        rng: Unused (the algorithm is deterministic); accepted for a uniform interface.
        callback: Called with the :class:`EMIterationInfo` of each accepted iteration (for
            progress reports).

    Returns:
        The intended trajectory, alignments, biases, noise levels and objective history.

    Raises:
        ShapeError: Demos of different dimensions, or of the wrong rank.
        NonFiniteError: NaN or infinite entries (the message names the demo).
        ValidationError: (a ValueError) Fewer than two demos, demos of different robots,
            non-increasing time stamps, lengths that no horizon with steps 0-4 can fit (with
            ``dynamics``: a ``dt`` giving such a horizon), or bad options.
        TypeError: If ``dynamics`` is not a Dynamics.
    """
    del rng
    if int(max_iter) != max_iter or max_iter < 0:
        raise ValidationError(f"max_iter must be a non-negative integer; got {max_iter!r}")
    priors = AlignPriors() if priors is None else priors
    if dynamics is not None:
        checks.check_dynamics(dynamics)
    data = checks.check_demos(demos, dt, checks.velocity_size(dynamics))
    options = dict(window=window, drift=drift, priors=priors, horizon=horizon)
    if dynamics is not None:
        model, params, tau = DynamicsModel.build(dynamics, data, **options)
        return em_loop(model, params, tau, max_iter=max_iter, tol=tol, callback=callback)
    factor = int(np.ceil(data.lengths.mean() / _COARSE_SAMPLES))
    if factor > 1 and window is None:
        # coarse to fine: the time indices of every factor-th sample, from the alignment of the
        # decimated demos, start the full one in a narrow band
        H = checks.horizon(data.lengths, horizon, data.names)
        coarse = _decimated(data, factor)
        options_c = dict(options, horizon=max(int(round((H - 1) / factor)) + 1, 2))
        if drift is not None:
            options_c["drift"] = np.sqrt(factor) * np.asarray(drift, dtype=float)
        model_c, params_c, tau_c = KinematicModel.build(coarse, **options_c)
        rough = em_loop(model_c, params_c, tau_c, max_iter=max_iter, tol=tol)
        options.update(horizon=H, window=_MIN_FINE_BAND + 2 * factor)
        model, params, _ = KinematicModel.build(data, **options)
        tau = _refined(rough.alignments, data.lengths, factor, (H - 1) / (model_c.H - 1))
    else:
        model, params, tau = KinematicModel.build(data, **options)
    return em_loop(model, params, tau, max_iter=max_iter, tol=tol, callback=callback)


def _decimated(data: checks.DemoData, factor: int) -> checks.DemoData:
    """Every factor-th sample of each demo, and its last."""
    rows = [_coarse_rows(q.shape[0], factor) for q in data.q]
    return checks.DemoData(
        q=[q[r] for q, r in zip(data.q, rows, strict=True)],
        v=None if data.v is None else [v[r] for v, r in zip(data.v, rows, strict=True)],
        names=data.names,
        period=data.period * factor,
    )


def _coarse_rows(N: int, factor: int) -> npt.NDArray[np.int64]:
    rows = np.arange(0, N, factor)
    return rows if rows[-1] == N - 1 else np.r_[rows, N - 1]


def _refined(coarse_tau, lengths, factor: int, scale: float) -> list[npt.NDArray[np.int64]]:
    """Time indices of every sample, interpolated from those of the decimated demos."""
    out, largest = [], timing.STEPS - 1
    for tc, N in zip(coarse_tau, lengths, strict=True):
        rows = _coarse_rows(int(N), factor)
        tau = np.rint(np.interp(np.arange(N), rows, tc * scale)).astype(np.int64)
        end = tau[-1]
        for _ in range(N):  # clamp the steps into 0 .. largest, keeping both ends
            steps = np.clip(np.diff(tau), 0, largest)
            tau = np.r_[0, np.cumsum(steps)]
            lower = end - largest * np.arange(N - 1, -1, -1)
            if tau[-1] == end:
                break
            tau = np.maximum(tau, lower)
            tau[-1] = end
        out.append(tau)
    return out


def em_loop(
    model: AlignModel,
    params: Any,
    tau: list[npt.NDArray[np.int64]],
    *,
    max_iter: int,
    tol: float,
    callback: Callable[[EMIterationInfo], None] | None = None,
) -> AlignResult:
    """Alternates the smoother and M-step with the time-index DP (module docstring).

    Args:
        model: The model (kinematic or dynamic).
        params: Its initial parameters.
        tau: Initial time indices per demo (N_k,).
        max_iter: Maximum number of alternations.
        tol: Convergence when the objective's relative gain is under ``tol`` for two
            iterations in a row, or no time index moves (or the time-index step would lower J).
        callback: Called with each accepted iteration; raising ``StopIteration`` ends the run
            with ``Status.STOPPED_BY_CALLBACK``.

    Returns:
        The model's result of the best state.
    """
    segment = timing.segments(model.H)
    steps = timing.step_probabilities(tau, segment)
    fit = model.evaluate(params, tau)
    J = fit.loglik + timing.log_prior(tau, steps, segment)
    history = [EMIterationInfo(0, J, 0)]
    small = 0  # consecutive iterations whose relative gain is under tol
    relaxation = 1.0
    status, message = Status.MAX_ITER, f"{Status.MAX_ITER.value} ({max_iter})"
    for it in range(1, max_iter + 1):
        params_new = model.m_step(fit, params, tau, relaxation)
        band = model.band(len(history), history[-1].max_shift)
        tau_new = _time_indices(model, fit, params_new, tau, steps, segment, band)
        steps_new = timing.step_probabilities(tau_new, segment)
        fit_new = model.evaluate(params_new, tau_new)
        J_new = fit_new.loglik + timing.log_prior(tau_new, steps_new, segment)
        shift = max(int(np.abs(a - b).max()) for a, b in zip(tau_new, tau, strict=True))
        if not J_new >= J and relaxation > 1.0:
            relaxation = 1.0  # the over-relaxed step overshot: the next one is plain EM
            continue
        try:
            if not J_new >= J:
                # the DP surrogate lowered J: keep the time indices, take the M-step if it helps
                fit_alt = model.evaluate(params_new, tau)
                J_alt = fit_alt.loglik + timing.log_prior(tau, steps, segment)
                gain = max(J_alt - J, 0.0)
                status = Status.CONVERGED
                message = (
                    f"{status.value}: the time-index step no longer increases the objective "
                    f"(iteration {it}, last gain {gain:.3e})"
                )
                if J_alt >= J:
                    fit, J, params = fit_alt, J_alt, params_new
                    _record(history, EMIterationInfo(len(history), J, 0), callback)
                break
            gain = J_new - J
            fit, J, params, tau, steps = fit_new, J_new, params_new, tau_new, steps_new
            small = small + 1 if gain <= tol * max(abs(J), 1.0) else 0
            relaxation = min(_RELAXATION_GROWTH * relaxation, _MAX_RELAXATION)
            _record(history, EMIterationInfo(len(history), J, shift), callback)
            if shift == 0 or small >= 2:
                status = Status.CONVERGED
                why = "no time index moved" if shift == 0 else "two small relative gains"
                message = f"{status.value}: {why} (iteration {it}, last gain {gain:.3e})"
                break
        except StopIteration:
            status = Status.STOPPED_BY_CALLBACK
            message = f"{status.value} after iteration {it}"
            break
    return model.result(fit, params, tau, steps, status, message, history)


def _time_indices(model: AlignModel, fit, params, tau, steps, segment, band):
    """The banded DP of every demo about its previous indices (module docstring, (b))."""
    out = []
    for k, tk in enumerate(tau):
        ll, lo = model.band_log_likelihoods(fit, params, k, tk, band)
        new = timing.time_index_dp(ll, lo, np.log(steps[k]), segment)
        assert new[0] == 0 and new[-1] == model.H - 1, "the previous alignment lies in the band"
        out.append(new)
    return out


def _record(history: list, info: EMIterationInfo, callback) -> None:
    history.append(info)
    if callback is not None:
        callback(info)
