"""Solver outcomes: status, per-iteration records and the frozen :class:`SolveResult`."""

from __future__ import annotations

from dataclasses import dataclass

from ioc.status import Outcome, Status
from ioc.types import Array, Trajectory

__all__ = ["IterationInfo", "SolveResult", "Status"]


@dataclass(frozen=True)
class IterationInfo:
    """One solver iteration, as passed to callbacks and kept in ``history``."""

    iteration: int
    """Iteration number, from 1."""
    cost: float
    """Total cost after the iteration's step."""
    grad_norm: float
    """Stopping measure: |expected improvement of a full step| (Crocoddyl's ``stop``)."""
    step: float
    """Accepted step length (0 when no step was accepted)."""
    reg: float
    """Regularisation used in the iteration's backward pass."""
    gap: float
    """Largest dynamics gap (infinity norm) after the step; 0 when the trajectory is feasible."""
    trials: int = 0
    """Rollouts the line search made (steps it could reject beforehand are not rolled out)."""


@dataclass(frozen=True)
class SolveResult(Outcome):
    """Everything a solve returns; arrays are fresh copies."""

    trajectory: Trajectory
    """States (T + 1, nx) and controls (T, nu)."""
    K: Array
    """Feedback gains (T, nu, ndx) of the last backward pass: ``u = u* - K (x (-) x*)``."""
    k: Array
    """Feedforward terms (T, nu) of the last backward pass (zero at convergence)."""
    cost: float
    """Total cost of the trajectory."""
    status: Status
    message: str
    """Status text plus specifics."""
    iterations: int
    history: tuple[IterationInfo, ...]
    gaps: Array
    """Dynamics gaps (T + 1, ndx): ``f(x_t, u_t) (-) x_{t+1}``, row 0 is ``x0 (-) xs[0]``."""

    @property
    def xs(self) -> Array:
        """States (T + 1, nx)."""
        return self.trajectory.xs

    @property
    def us(self) -> Array:
        """Controls (T, nu)."""
        return self.trajectory.us

    def __repr__(self) -> str:
        return (
            f"SolveResult({self.status.name}, iterations={self.iterations}, "
            f"cost={self.cost:.6g}, T={len(self.trajectory)})"
        )
