"""What every learner shares: demonstrations on the problem grid, results and iteration records."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ioc.solvers import Problem, Status
from ioc.types import Array, Trajectory

__all__ = [
    "FitStopped",
    "LearnIterationInfo",
    "LearnResult",
    "Status",
    "demo_problems",
    "demo_trajectory",
    "notify",
    "split_weights",
]


@dataclass(frozen=True)
class LearnIterationInfo:
    """One outer iteration of a learner, as passed to callbacks and kept in ``history``."""

    iteration: int
    weights: Array
    """Weights after the iteration (n_features,)."""
    loss: float
    """Learning objective after the iteration."""
    grad_norm: float
    """Norm of the objective's (sub)gradient with respect to the free weights."""


@dataclass(frozen=True)
class LearnResult:
    """The outcome of a fit."""

    weights: Array
    """Learned weights (n_features,)."""
    cost: object
    """The learned ``LinearCost`` (the template's features with the learned weights)."""
    demo_losses: Array
    """Imitation loss of each demonstration's plan under the learned weights (M,)."""
    status: Status
    message: str
    iterations: int
    history: tuple[LearnIterationInfo, ...]
    inner_solves: int
    """Number of inner optimal-control solves."""
    timing: dict = field(default_factory=dict)
    """Wall times in seconds: ``total`` and ``inner`` (solves)."""
    plans: tuple[Trajectory, ...] = ()
    """The plans from each demonstration's start under the learned weights."""

    @property
    def success(self) -> bool:
        """Whether the learner converged."""
        return self.status is Status.CONVERGED

    def __repr__(self) -> str:
        w = ", ".join(f"{v:.4g}" for v in self.weights)
        return (
            f"LearnResult({self.status.name}, iterations={self.iterations}, weights=[{w}], "
            f"loss={float(np.sum(self.demo_losses)):.4g}, inner_solves={self.inner_solves})"
        )


class FitStopped(Exception):
    """Raised inside a learner's outer loop to end the fit (callback or numerical failure)."""

    def __init__(self, status: Status, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


def split_weights(cost, fixed: int | str) -> tuple[int, Array]:
    """The index of the weight that fixes the scale and the indices of the free ones.

    Args:
        cost: The ``LinearCost`` (its ``weights`` and ``names``).
        fixed: Index (negative counts from the end) or feature name.

    Raises:
        ValueError: If ``fixed`` names no feature or is out of range.
    """
    n = len(cost.weights)
    if isinstance(fixed, str):
        if fixed not in cost.names:
            raise ValueError(f"fixed names no feature: {fixed!r}; features are {cost.names}")
        fixed = cost.names.index(fixed)
    if not -n <= fixed < n:
        raise ValueError(f"fixed = {fixed} is out of range for {n} features")
    fixed %= n
    return fixed, np.array([k for k in range(n) if k != fixed])


def notify(callback, info: LearnIterationInfo) -> None:
    """Runs a learner's callback; its ``StopIteration`` becomes :class:`FitStopped`."""
    if callback is None:
        return
    try:
        callback(info)
    except StopIteration:
        raise FitStopped(Status.STOPPED_BY_CALLBACK, "stopped by callback") from None


def demo_trajectory(demo, template: Problem) -> Trajectory:
    """A demonstration as a trajectory on the template's grid.

    Accepts a :class:`~ioc.types.Trajectory` or any object with ``to_trajectory()`` (an
    ``ioc.demos.Demonstration`` sampled at the problem's ``dt``).

    Raises:
        ShapeError: If its state or control size differs from the problem's.
    """
    trajectory = demo if isinstance(demo, Trajectory) else demo.to_trajectory()
    template.for_demonstration(trajectory)  # validates the sizes
    return trajectory


def demo_problems(template: Problem, demos) -> list[tuple[Problem, Trajectory]]:
    """One problem per demonstration: ``template.for_demonstration(demo)`` and the trajectory."""
    out = [
        (template.for_demonstration(t), t) for t in (demo_trajectory(d, template) for d in demos)
    ]
    if not out:
        raise ValueError("demos is empty; expected at least one demonstration")
    return out
