"""What the alignment returns: the intended trajectory, the time indices, noise levels, history.

The model and the algorithm are described in :mod:`ioc.align.em`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ioc.status import Outcome, Status
from ioc.types import Array, Trajectory


@dataclass(frozen=True)
class EMIterationInfo:
    """One accepted iteration of the alignment."""

    iteration: int
    """Iteration number, 0 for the initial state."""
    objective: float
    """J = log p(y | tau, theta) + log p(tau | d) + log p(d) (:mod:`ioc.align.em`)."""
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
    """Prior standard deviation of the demos' offsets; None uses the data's spread per dim."""
    mean_bias_ratio: float | None = None
    """Prior variance of the demos' mean bias relative to independent demos (``rho`` in
    :mod:`ioc.align.kinematic`): 1 leaves the mean free for the start/end to pin, small values
    hold it near zero; None: 1 with a known start or end, else 1e-6 (zero mean)."""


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
    """Std of the bias random-walk increment per hidden step, (n,) (learned with velocities in
    the kinematic model unless the caller fixed it)."""
    step_probabilities: Array
    """d^k_s: probabilities of the steps 0 to 4 per demo and phase segment, (K, S, 5)
    (:mod:`ioc.align.timing`)."""
    process_control: Array | None = None
    """With dynamics: std of the control random-walk increment per hidden step, (nu,)."""


@dataclass(frozen=True, repr=False)
class AlignResult(Outcome):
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
    """Per demo, the estimated bias at every sample, shape (N_k, n) (near zero mean over the
    demos unless a known start or end pins the mean)."""
    aligned: tuple[Array, ...]
    """Per demo, its de-biased positions re-timed onto the hidden steps (linear
    interpolation in tau), shape (H, n)."""
    noise: NoiseLevels
    """Learned noise levels and step probabilities."""
    status: Status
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

    def __repr__(self) -> str:
        H, n = self.intended.shape
        return (
            f"AlignResult(status={self.status.name}, iterations={self.iterations}, H={H}, n={n}, "
            f"demos={len(self.alignments)}, objective={self.history[-1].objective:.6g})"
        )
