"""What every learner shares: demonstrations on the problem grid, results and iteration records."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ioc.checkpoint import Journal, fingerprint
from ioc.solvers import Problem, Status
from ioc.types import Array, Trajectory

__all__ = [
    "FitStopped",
    "describe",
    "open_journal",
    "record_iteration",
    "template_problem",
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

    def __post_init__(self) -> None:
        # A loss or weight that is not finite makes the result untrustworthy whatever the outer
        # optimiser reported (a demo sample of 1e300 gives an infinite loss that never moves).
        finite = np.all(np.isfinite(self.weights)) and np.all(np.isfinite(self.demo_losses))
        if not finite and self.status in (Status.CONVERGED, Status.MAX_ITER):
            object.__setattr__(self, "status", Status.NUMERICAL_ERROR)
            object.__setattr__(
                self, "message", f"the loss or the weights are not finite ({self.message})"
            )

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
    ``ioc.data.Demonstration`` sampled at the problem's ``dt``).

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


def template_problem(template, executor=None) -> Problem:
    """The template as a problem: itself, or what its spec builds.

    Args:
        template: A ``Problem`` or a spec with ``build() -> Problem`` (``ioc.app.specs.ProblemSpec``).
        executor: The executor the fit runs its inner solves on, or None.

    Raises:
        TypeError: If ``template`` is neither, or is a problem while an executor is given
            (problems travel to workers as specifications).
    """
    if isinstance(template, Problem):
        if executor is not None:
            raise TypeError(
                "template must be a ProblemSpec (ioc.app.specs) when an executor is given: problems "
                "travel to workers as small specifications; got a Problem"
            )
        return template
    if not callable(getattr(template, "build", None)):
        raise TypeError(
            f"template must be a Problem or a ProblemSpec; got {type(template).__name__}"
        )
    problem = template.build()
    if not isinstance(problem, Problem):
        raise TypeError(f"template.build() returned {type(problem).__name__}; expected a Problem")
    return problem


def describe(value) -> object:
    """A description of a learner's setting that is the same in every process.

    Functions by qualified name, partials by function and arguments, objects by their ``repr``
    (``vars`` for plain ones), so that the description does not hold memory addresses.
    """
    import functools

    if isinstance(value, functools.partial):
        return ["partial", describe(value.func), [describe(a) for a in value.args],
                {k: describe(v) for k, v in value.keywords.items()}]  # fmt: skip
    if callable(value) and hasattr(value, "__qualname__"):
        return f"{getattr(value, '__module__', '')}.{value.__qualname__}"
    if isinstance(value, (int, float, str, bool, type(None), np.ndarray)):
        return value
    if isinstance(value, (list, tuple)):
        return [describe(v) for v in value]
    if isinstance(value, dict):
        return {k: describe(v) for k, v in value.items()}
    if type(value).__repr__ is object.__repr__:
        return [type(value).__name__, describe(vars(value))]
    return repr(value)


def _template_identity(template) -> object:
    if isinstance(template, Problem):
        bounds = None if template.u_bounds is None else list(template.u_bounds)
        dynamics = template.dynamics
        return ["problem", list(template.cost.names), template.cost.weights, template.x0,
                template.horizon, dynamics.dt, repr(dynamics), bounds]  # fmt: skip
    return ["spec", getattr(template, "key", repr(template))]


def open_journal(checkpoint, resume: bool, learner, template, demos, weights) -> Journal | None:
    """The checkpoint journal of a fit, identified by everything its result depends on.

    Args:
        checkpoint: A folder, or None for no checkpoint.
        resume: Continue the checkpoint in the folder.
        learner: The learner (its settings).
        template: The template problem or spec.
        demos: The demonstrations as trajectories.
        weights: The initial weights.

    Raises:
        CheckpointError: See :class:`ioc.checkpoint.Journal`.
    """
    if checkpoint is None:
        return None
    identity = fingerprint(
        type(learner).__name__, describe(vars(learner)), _template_identity(template),
        [(d.xs, d.us) for d in demos], np.asarray(weights, dtype=float),
    )  # fmt: skip
    return Journal(checkpoint, identity, resume=resume)


def record_iteration(journal: Journal | None, info: LearnIterationInfo) -> None:
    """Writes an outer iteration's weights and loss into the checkpoint's state."""
    if journal is not None:
        journal.update(
            iteration=info.iteration, weights=[float(v) for v in info.weights],
            loss=float(info.loss),
        )  # fmt: skip
