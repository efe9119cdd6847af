"""What every learner shares: the contract, results, iteration records and demonstrations.

A learner is any object with

    fit(demos, template, *, weights_init=None, callback=None, runner=None) -> LearnResult

(:class:`Learner`). ``demos`` are demonstrations on the template's grid, ``template`` a
``Problem`` with a ``LinearCost`` (or a spec that builds one), ``weights_init`` the starting
weights, ``callback`` runs after each outer iteration with a :class:`LearnIterationInfo` (raising
``StopIteration`` ends the fit), and ``runner`` (:class:`ioc.learn.runner.Runner`) says where
the inner solves run and where they are checkpointed. :class:`ioc.learn.fit.Fit` is the shared
run that implements the checks, the history, the notifications and the result.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ioc.errors import NonFiniteError
from ioc.solvers import Problem
from ioc.status import Outcome, Status
from ioc.types import Array, Trajectory

__all__ = [
    "FitStopped",
    "LearnIterationInfo",
    "LearnResult",
    "Learner",
    "Status",
    "demo_problems",
    "demo_trajectory",
    "json_values",
    "split_weights",
    "template_problem",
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
class LearnResult(Outcome):
    """The outcome of a fit."""

    weights: Array
    """Learned weights (n_features,)."""
    cost: object
    """The learned ``LinearCost`` (the template's features with the learned weights)."""
    demo_losses: Array
    """Imitation loss of each demonstration's plan under the learned weights (M,); NaN when
    there are no plans (a learner without a solver, or final plans that failed)."""
    status: Status
    message: str
    iterations: int
    history: tuple[LearnIterationInfo, ...]
    inner_solves: int
    """Number of inner optimal-control solves (the final plans included)."""
    timing: dict = field(default_factory=dict)
    """Wall times in seconds: ``total``, ``learn`` (everything but the final plans), ``plans``
    (the final plans under the learned weights) and ``inner`` (the summed inner solve times,
    as measured where they ran)."""
    plans: tuple[Trajectory, ...] = ()
    """The plans from each demonstration's start under the learned weights."""
    method: str = ""
    """The learner (its registry name, or its class name)."""
    doubts: tuple[str, ...] = ()
    """Why the result may not be trustworthy (empty when nothing is suspicious); the message
    repeats them."""
    standard_errors: Array | None = None
    """Standard errors of the logarithms of the weights (n_features,), i.e. the relative
    standard errors of the weights, from the noise the residuals show (0 for the fixed weight);
    None for a learner that does not estimate them (:mod:`ioc.learn.dlm` does, with a loss in
    residual form)."""

    def __post_init__(self) -> None:
        # A loss or weight that is not finite makes the result untrustworthy whatever the outer
        # optimiser reported (a demo sample of 1e300 gives an infinite loss that never moves).
        # Without plans the losses were not measured: only the weights count.
        losses = self.demo_losses if self.plans else np.zeros(0)
        finite = np.all(np.isfinite(self.weights)) and np.all(np.isfinite(losses))
        if not finite and self.status in (Status.CONVERGED, Status.MAX_ITER):
            object.__setattr__(self, "status", Status.NUMERICAL_ERROR)
            object.__setattr__(
                self, "message", f"the loss or the weights are not finite ({self.message})"
            )

    @property
    def loss(self) -> float:
        """Total imitation loss of the final plans."""
        return float(np.sum(self.demo_losses))

    def to_dict(self) -> dict:
        """The fit as JSON values: what ``fit.json`` holds (DESIGN.md section 4).

        Returns:
            ``method``, ``weights`` by feature name, ``status``, ``message``, ``doubts``,
            ``iterations``, ``loss``, ``demo_losses``, ``history`` (iteration, loss, weights),
            ``timing``, ``inner_solves`` and ``standard_errors`` (by feature name, or None);
            non-finite numbers become None.
        """
        names = getattr(self.cost, "names", [f"w{k}" for k in range(len(self.weights))])
        return json_values({
            "method": self.method,
            "weights": dict(zip(names, map(float, self.weights), strict=True)),
            "status": self.status.name.lower(),
            "message": self.message,
            "doubts": list(self.doubts),
            "iterations": self.iterations,
            "loss": self.loss,
            "demo_losses": [float(v) for v in self.demo_losses],
            "history": [
                {"iteration": h.iteration, "loss": float(h.loss),
                 "weights": [float(v) for v in h.weights]}
                for h in self.history
            ],
            "timing": {k: float(v) for k, v in self.timing.items()},
            "inner_solves": self.inner_solves,
            "standard_errors": None if self.standard_errors is None else dict(
                zip(names, map(float, self.standard_errors), strict=True)),
        })  # fmt: skip

    def __repr__(self) -> str:
        w = ", ".join(f"{v:.4g}" for v in self.weights)
        doubt = f", doubts={len(self.doubts)}" if self.doubts else ""
        return (
            f"LearnResult({self.status.name}, iterations={self.iterations}, weights=[{w}], "
            f"loss={self.loss:.4g}, inner_solves={self.inner_solves}{doubt})"
        )


class Learner(Protocol):
    """What the configs, the CLI, the experiments and the learner chains call."""

    def fit(
        self, demos, template, *, weights_init=None, callback=None, runner=None
    ) -> LearnResult:
        """Fits the weights of ``template.cost`` to the demonstrations."""
        ...


class FitStopped(Exception):
    """Raised inside a learner's outer loop to end the fit (callback or numerical failure)."""

    def __init__(self, status: Status, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


def iteration_limit(max_iter) -> int:
    """A learner's ``max_iter``, refused below 1 at its construction (not during a fit)."""
    if not max_iter >= 1:
        raise ValueError(f"max_iter must be >= 1; got {max_iter}")
    return int(max_iter)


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


def demo_trajectory(demo, template: Problem) -> Trajectory:
    """A demonstration as a trajectory on the template's grid.

    Accepts a :class:`~ioc.types.Trajectory` or any object with ``to_trajectory()`` (an
    ``ioc.data.Demonstration`` sampled at the problem's ``dt``).

    Raises:
        ShapeError: If its state or control size differs from the problem's.
        NonFiniteError: If it holds NaN or infinite entries.
    """
    trajectory = demo if isinstance(demo, Trajectory) else demo.to_trajectory()
    template.for_demonstration(trajectory)  # validates the sizes
    for name, values in (("states", trajectory.xs), ("controls", trajectory.us)):
        if not np.all(np.isfinite(values)):
            rows = np.unique(np.nonzero(~np.isfinite(values))[0])
            raise NonFiniteError(
                f"a demonstration's {name} have non-finite entries at steps {rows}; expected "
                "finite values"
            )
    return trajectory


def demo_problems(template: Problem, demos) -> list[tuple[Problem, Trajectory]]:
    """One problem per demonstration: ``template.for_demonstration(demo)`` and the trajectory."""
    out = [
        (template.for_demonstration(t), t) for t in (demo_trajectory(d, template) for d in demos)
    ]
    if not out:
        raise ValueError("demos is empty; expected at least one demonstration")
    return out


def template_problem(template) -> Problem:
    """The template as a problem: itself, or what its spec builds.

    Args:
        template: A ``Problem`` or a spec with ``build() -> Problem`` (``ioc.app.specs.ProblemSpec``).

    Raises:
        TypeError: If ``template`` is neither.
    """
    if isinstance(template, Problem):
        return template
    if not callable(getattr(template, "build", None)):
        raise TypeError(
            f"template must be a Problem or a ProblemSpec; got {type(template).__name__}"
        )
    problem = template.build()
    if not isinstance(problem, Problem):
        raise TypeError(f"template.build() returned {type(problem).__name__}; expected a Problem")
    return problem


def json_values(value):
    """``value`` (dicts, lists, numbers) with non-finite floats as None: JSON has no NaN or
    infinity.
    """
    if isinstance(value, dict):
        return {k: json_values(v) for k, v in value.items()}
    if isinstance(value, list):
        return [json_values(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
