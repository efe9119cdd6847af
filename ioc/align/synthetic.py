"""Synthetic demonstrations for alignment: an intended trajectory seen by a noisy, warped "pilot".

:func:`warped_demonstrations` turns one intended trajectory ``xs`` (M, nx), on any state space
(free-flyers included), into demonstrations that each follow it at their own, locally varying
speed (phase ``s(t)`` with ``ds/dt`` between about 0.7x and 1.4x of the mean), with velocities
scaled by that local speed, a drifting bias (a tangent random walk, zero mean over the demos,
the identifiability assumption of :func:`ioc.align.align_demonstrations`), white noise and
different lengths.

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
