"""Synthetic demonstrations for alignment: an intended trajectory seen by a noisy, warped "pilot".

Two generators, built differently on purpose (a benchmark on the EM's own model flatters it):

:func:`warped_demonstrations` turns one intended trajectory ``xs`` (M, nx), on any state space
(free-flyers included), into demonstrations that each follow it at their own, locally varying
speed (phase ``s(t)`` with ``ds/dt`` between about 0.7x and 1.4x of the mean), with velocities
scaled by that local speed, a drifting bias (a tangent random walk, zero mean over the demos,
the identifiability assumption of :func:`ioc.align.align_demonstrations`), white noise and
different lengths. It is close to the EM's model (:mod:`ioc.align.em`).

:func:`paced_demonstrations` is written from a description of human pacing instead, not from
the EM's model: each demo flies the maneuver in three phases at its own pace in [0.7, 1.4] with
a smooth jitter, its duration differs by up to +-25 %, the warp rate scales the velocities, and
its bias is a smoothed random walk plus a random offset (not zero mean over the demos).
Variants: one demo pauses for a fraction of its length, or one demo has a burst of outliers.

:func:`airshow_maneuver` builds an intended airshow-like maneuver for a helicopter-like
free-flyer with controls (roll cyclic, pitch cyclic, tail, collective) (``robots.helicopter``):
a climb from hover, a loop (pitch through a full turn under extra collective), an axial roll (a
full turn about the body x axis) and a recovery, as smooth control pulses around hover rolled
out through the dynamics, so the maneuver is dynamically consistent by construction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ioc.errors import ShapeError
from ioc.types import Array


@dataclass(frozen=True)
class WarpedDemo:
    """One synthetic demonstration (accepted by :func:`ioc.align.align_demonstrations`)."""

    name: str
    """Name of the demonstration."""
    t: Array
    """Sample times (N,), seconds."""
    q: Array
    """Observed configurations (N, nq)."""
    v: Array | None
    """Observed velocities (N, nv), or None."""
    phase: Array
    """True phase of every sample on the intended trajectory, in [0, 1] (N,)."""
    bias: Array
    """True tangent bias of every sample (N, nv)."""

    @property
    def K(self) -> int:
        """Number of samples."""
        return self.t.shape[0]


def warped_demonstrations(
    space: Any,
    xs: npt.ArrayLike,
    dt: float,
    rng: np.random.Generator,
    *,
    n_demos: int = 5,
    period: float | None = None,
    noise: float | npt.ArrayLike = 0.01,
    velocity_noise: float | npt.ArrayLike | None = None,
    drift: float | npt.ArrayLike = 0.02,
    offset: float | npt.ArrayLike = 0.05,
    velocities: bool = True,
) -> tuple[WarpedDemo, ...]:
    """Noisy, time-warped, drifting observations of an intended trajectory.

    Args:
        space: The state space of ``xs``; second-order (``nq``, ``nv``) spaces observe the
            configuration and the velocity, others the whole state.
        xs: Intended states (M, nx) sampled every ``dt`` seconds.
        dt: Period of ``xs`` (s).
        rng: Random generator (seeded by the caller).
        n_demos: Number of demonstrations.
        period: Sample period of the demonstrations; default ``2 dt``.
        noise: Std of the white tangent noise on the configuration, scalar or (nv,).
        velocity_noise: Std of the velocity noise, scalar or (nv,); default ``5 * noise``.
        drift: Std of the bias random walk over the whole demonstration, scalar or (nv,).
        offset: Half-range of the uniform constant part of the bias, scalar or (nv,).
        velocities: Whether the demonstrations carry velocities.

    Returns:
        The demonstrations, lengths within about +-15 % of ``duration / period``.
    """
    xs = np.asarray(xs, dtype=float)
    if xs.ndim != 2 or xs.shape[1] != space.nx:
        raise ShapeError(f"xs has shape {xs.shape}; expected (M, nx) = (M, {space.nx})")
    second = hasattr(space, "nq") and hasattr(space, "nv")
    nq = space.nq if second else space.nx
    nv = space.nv if second else space.ndx
    period = 2.0 * dt if period is None else float(period)
    M = xs.shape[0]
    duration = (M - 1) * dt
    noise = np.broadcast_to(np.asarray(noise, dtype=float), (nv,))
    vnoise = 5.0 * noise if velocity_noise is None else velocity_noise
    vnoise = np.broadcast_to(np.asarray(vnoise, dtype=float), (nv,))
    drift = np.broadcast_to(np.asarray(drift, dtype=float), (nv,))
    offset = np.broadcast_to(np.asarray(offset, dtype=float), (nv,))
    grid = np.linspace(0.0, 1.0, 400)
    walks = np.cumsum(rng.standard_normal((n_demos, grid.size, nv)), axis=1)
    walks *= drift / np.sqrt(grid.size)
    walks += rng.uniform(-1.0, 1.0, (n_demos, 1, nv)) * offset
    walks -= walks.mean(axis=0)
    out = []
    for k in range(n_demos):
        N = max(int(round(duration / period * rng.uniform(0.85, 1.15))) + 1, 3)
        u = np.linspace(0.0, 1.0, N)
        speed = 1.05 + 0.33 * np.sin(2 * np.pi * (rng.uniform(0.7, 1.6) * u + rng.uniform()))
        s = np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))]
        s /= s[-1]
        t = period * np.arange(N)
        rate = np.gradient(s, t) * duration  # intended seconds per demo second
        bias = np.column_stack([np.interp(s, grid, walks[k, :, i]) for i in range(nv)])
        q = np.empty((N, nq))
        v = np.empty((N, nv))
        for j in range(N):
            x = _interpolate(space, xs, s[j] * (M - 1))
            dx = np.zeros(space.ndx)
            dx[:nv] = bias[j] + noise * rng.standard_normal(nv)
            q[j] = space.integrate(x, dx)[:nq]
            if second:
                v[j] = rate[j] * x[nq:] + vnoise * rng.standard_normal(nv)
        out.append(
            WarpedDemo(
                name=f"demo{k}",
                t=t,
                q=q,
                v=v if (velocities and second) else None,
                phase=s,
                bias=bias,
            )
        )
    return tuple(out)


def paced_demonstrations(
    space: Any,
    xs: npt.ArrayLike,
    dt: float,
    rng: np.random.Generator,
    *,
    n_demos: int = 5,
    period: float | None = None,
    noise: float | npt.ArrayLike = 0.01,
    velocity_noise: float | npt.ArrayLike | None = None,
    drift: float | npt.ArrayLike = 0.03,
    offset: float | npt.ArrayLike = 0.05,
    pause: float = 0.0,
    outliers: float = 0.0,
    outlier_std: float | npt.ArrayLike | None = None,
    velocities: bool = True,
) -> tuple[WarpedDemo, ...]:
    """Demonstrations paced in three phases, with drifting offsets (module docstring).

    Per demo: three phases split the maneuver at random points (about a third each); phase
    ``p`` is flown at the pace ``r_p ~ U(0.7, 1.4)`` (intended seconds per demo second),
    smoothed over 5 % of the maneuver and multiplied by a smooth jitter of about 5 %; the
    whole demo is then rescaled to a duration ``U(0.75, 1.25)`` times the maneuver's. The
    velocities are the intended ones times the local rate, plus noise. The bias is a random
    walk over 400 points of the demo's own time, smoothed (Gaussian, 4 % of the demo), scaled
    to the std ``drift`` at its end, plus an offset ``U(-offset, offset)``; it is not zero mean
    over the demos. Demo 0 carries the variants: with ``pause > 0`` it holds still (phase
    constant, velocity zero plus noise) for that fraction of its samples, from a random point
    in the middle third; with ``outliers > 0`` a contiguous burst of that fraction of its
    samples gets extra white noise of std ``outlier_std`` (default a quarter of the spread of
    the maneuver's configuration, per dimension).

    Args:
        space: The state space of ``xs`` (as :func:`warped_demonstrations`).
        xs: Intended states (M, nx) sampled every ``dt`` seconds.
        dt: Period of ``xs`` (s).
        rng: Random generator (seeded by the caller).
        n_demos: Number of demonstrations.
        period: Sample period of the demonstrations; default ``2 dt``.
        noise: Std of the white tangent noise on the configuration, scalar or (nv,).
        velocity_noise: Std of the velocity noise, scalar or (nv,); default ``5 * noise``.
        drift: Std of the drift at the end of a demo, scalar or (nv,).
        offset: Half-range of the uniform offset, scalar or (nv,).
        pause: Fraction of demo 0's samples spent paused (0 for none).
        outliers: Fraction of demo 0's samples in the outlier burst (0 for none).
        outlier_std: Std of the outlier noise, scalar or (nv,).
        velocities: Whether the demonstrations carry velocities.

    Returns:
        The demonstrations; ``phase`` is the true phase of every sample, ``bias`` its bias.
    """
    xs = np.asarray(xs, dtype=float)
    if xs.ndim != 2 or xs.shape[1] != space.nx:
        raise ShapeError(f"xs has shape {xs.shape}; expected (M, nx) = (M, {space.nx})")
    if not (0.0 <= pause < 0.5 and 0.0 <= outliers < 0.5):
        raise ValueError(
            f"pause and outliers must be fractions in [0, 0.5); got {pause}, {outliers}"
        )
    second = hasattr(space, "nq") and hasattr(space, "nv")
    nq = space.nq if second else space.nx
    nv = space.nv if second else space.ndx
    period = 2.0 * dt if period is None else float(period)
    M = xs.shape[0]
    duration = (M - 1) * dt
    per_dim = lambda value: np.broadcast_to(np.asarray(value, dtype=float), (nv,))  # noqa: E731
    noise, drift, offset = per_dim(noise), per_dim(drift), per_dim(offset)
    vnoise = per_dim(5.0 * noise if velocity_noise is None else velocity_noise)
    if outlier_std is None:
        outlier_std = 0.25 * np.std(xs[:, :nv], axis=0)
    outlier_std = per_dim(outlier_std)
    out = []
    for k in range(n_demos):
        s, rate = _paced_phase(rng, duration, period)
        if k == 0 and pause > 0:
            s, rate = _with_pause(rng, s, rate, pause)
        N = s.size
        bias = _smoothed_walk(rng, N, nv) * drift + rng.uniform(-1.0, 1.0, nv) * offset
        extra = np.zeros((N, nv))
        if k == 0 and outliers > 0:
            width = max(1, int(round(outliers * N)))
            start = int(rng.integers(N // 5, N - N // 5 - width))
            extra[start : start + width] = outlier_std * rng.standard_normal((width, nv))
        q = np.empty((N, nq))
        v = np.empty((N, nv))
        for j in range(N):
            x = _interpolate(space, xs, s[j] * (M - 1))
            dx = np.zeros(space.ndx)
            dx[:nv] = bias[j] + noise * rng.standard_normal(nv) + extra[j]
            q[j] = space.integrate(x, dx)[:nq]
            if second:
                v[j] = rate[j] * x[nq:] + vnoise * rng.standard_normal(nv)
        out.append(
            WarpedDemo(
                name=f"demo{k}",
                t=period * np.arange(N),
                q=q,
                v=v if (velocities and second) else None,
                phase=s,
                bias=bias,
            )
        )
    return tuple(out)


def _paced_phase(rng: np.random.Generator, duration: float, period: float):
    """Phase s in [0, 1] at the samples of one demo, and the rate (intended s per demo s)."""
    grid = np.linspace(0.0, 1.0, 2001)
    cuts = np.sort(rng.uniform([0.25, 0.58], [0.42, 0.75]))
    pace = rng.uniform(0.7, 1.4, 3)[np.searchsorted(cuts, grid)]
    pace = _gaussian_smooth(pace, 0.05 * grid.size)
    pace *= np.exp(0.05 * _gaussian_smooth(rng.standard_normal(grid.size), 0.03 * grid.size, True))
    # demo time as a function of phase: dt_demo / ds = duration / pace, rescaled
    elapsed = np.r_[0.0, np.cumsum(0.5 * (1 / pace[1:] + 1 / pace[:-1]) * np.diff(grid))]
    length = duration * rng.uniform(0.75, 1.25)
    elapsed *= length / elapsed[-1]
    N = max(int(round(length / period)) + 1, 3)
    t = period * np.arange(N)
    t[-1] = min(t[-1], elapsed[-1])
    s = np.interp(t, elapsed, grid)
    s[-1] = 1.0
    rate = duration * np.interp(s, grid, np.gradient(grid, elapsed))
    return s, rate


def _with_pause(rng: np.random.Generator, s: Array, rate: Array, fraction: float):
    """Inserts a run of ``fraction * N`` samples at one phase, with zero rate."""
    N = s.size
    width = max(1, int(round(fraction * N)))
    at = int(rng.integers(N // 3, 2 * N // 3))
    s = np.concatenate([s[:at], np.full(width, s[at]), s[at:]])
    rate = np.concatenate([rate[:at], np.zeros(width), rate[at:]])
    return s, rate


def _smoothed_walk(rng: np.random.Generator, N: int, n: int) -> Array:
    """A random walk of unit std at its end, smoothed, sampled at N points (N, n)."""
    walk = np.cumsum(rng.standard_normal((400, n)), axis=0) / np.sqrt(400)
    walk = np.column_stack([_gaussian_smooth(w, 0.04 * 400) for w in walk.T])
    source = np.linspace(0.0, 1.0, 400)
    return np.column_stack([np.interp(np.linspace(0.0, 1.0, N), source, w) for w in walk.T])


def _gaussian_smooth(x: Array, width: float, normalise: bool = False) -> Array:
    """Gaussian smoothing (std ``width`` samples, edges reflected); unit std if ``normalise``."""
    half = int(np.ceil(3 * width))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / width) ** 2)
    padded = np.pad(x, half, mode="reflect")
    y = np.convolve(padded, kernel / kernel.sum(), mode="valid")
    return y / max(float(np.std(y)), 1e-300) if normalise else y


def airshow_maneuver(
    dynamics: Any,
    hover_control: npt.ArrayLike,
    *,
    loop_pitch: float = 0.6,
    roll: float = 0.87,
) -> tuple[Array, Array]:
    """Climb, loop, axial roll, recovery: controls around hover rolled out through ``dynamics``.

    Segments (seconds): climb (0.1-0.7, collective + 0.59), loop (0.7-2.2, pitch cyclic
    ``loop_pitch`` and collective + 0.59: one full turn about the body y axis), axial roll
    (2.5-3.55, roll cyclic ``roll`` and collective + 0.3: one full turn about the body x axis),
    recovery (3.6-4.4, collective + 0.55), with smooth ramps; controls stay within [-1, 1] for
    ``robots.helicopter``. It ends upright, about 17 m below the start, still descending.

    Args:
        dynamics: Dynamics of a helicopter-like free-flyer (controls: roll cyclic, pitch
            cyclic, tail, collective); its ``dt`` sets the sampling.
        hover_control: Controls holding the vehicle still (nu,).
        loop_pitch: Pitch cyclic during the loop.
        roll: Roll cyclic during the roll.

    Returns:
        States (M, nx) from rest at the neutral state and controls (M - 1, nu), M - 1 steps of
        ``dynamics.dt`` over 4.4 s.
    """
    dt = dynamics.dt
    hover = np.asarray(hover_control, dtype=float)
    T = int(round(4.4 / dt))
    t = dt * np.arange(T)
    us = np.tile(hover, (T, 1))
    loop = _pulse(t, 0.7, 2.2, 0.2)
    roll_pulse = _pulse(t, 2.5, 3.55, 0.15)
    us[:, 3] += 0.59 * _pulse(t, 0.1, 0.7, 0.15) + 0.59 * loop + 0.3 * roll_pulse
    us[:, 3] += 0.55 * _pulse(t, 3.6, 4.4, 0.2)
    us[:, 1] += loop_pitch * loop
    us[:, 0] += roll * roll_pulse
    return dynamics.rollout(dynamics.space.neutral(), us), us


def _pulse(t: Array, start: float, end: float, ramp: float) -> Array:
    """A smooth window: 0 before ``start``, 1 on (start + ramp, end - ramp), 0 after ``end``."""
    up = np.clip((t - start) / ramp, 0.0, 1.0)
    down = np.clip((end - t) / ramp, 0.0, 1.0)
    smooth = lambda a: a * a * (3.0 - 2.0 * a)  # noqa: E731
    return smooth(up) * smooth(down)


def _interpolate(space: Any, xs: Array, position: float) -> Array:
    i = min(int(position), xs.shape[0] - 2)
    return space.integrate(xs[i], (position - i) * space.difference(xs[i], xs[i + 1]))
