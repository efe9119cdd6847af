"""The learners' inner work as small tasks with typed outputs, for any executor and checkpoint.

A learner's work per demonstration at given weights -- the plan, plain or loss-augmented, and
the plan's derivatives with respect to the weights -- is an :class:`InnerTask`: the template
(a ``Problem``, or a picklable spec whose ``build()`` returns it, e.g.
:class:`ioc.app.specs.ProblemSpec`), the solver, the demonstration, the weights and the warm start.
A worker rebuilds the demonstration's problem and loss from it (the spec caches the model per
process), so nothing large travels per task. The task functions (:func:`plan`,
:func:`residual_jacobian`, :func:`loss_gradient`) return frozen records (:class:`PlanRecord`,
:class:`JacobianRecord`, :class:`GradientRecord`) that convert to and from plain arrays, which
is how checkpoints store them and how their inputs are compared by value on resume
(:class:`ioc.learn.runner.Runner`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import ClassVar

import numpy as np

from ioc.costs import FeatureSet, LinearCost
from ioc.learn.base import FitStopped
from ioc.solvers import FDDP, Problem, ShootingSolver, SolutionSensitivity, SolveResult, Status
from ioc.types import Array, Trajectory


class Record:
    """Base of the typed task outputs: frozen dataclasses of arrays and a few scalars.

    ``SCALARS`` maps the scalar fields to their type (``float``, ``int``, ``str`` or
    ``Status``); every other field is an array or None.
    """

    SCALARS: ClassVar[dict[str, type]] = {}

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The record as named arrays (None fields left out): canonical, so equal records give
        equal arrays whether computed or read back from a checkpoint.
        """
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            out[f.name] = np.asarray(value.name if isinstance(value, Status) else value)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]):
        """The record of :meth:`to_arrays`' output."""
        values = {}
        for f in fields(cls):
            if f.name not in arrays:
                values[f.name] = None
                continue
            value, kind = arrays[f.name], cls.SCALARS.get(f.name)
            if kind is Status:
                value = Status[str(value)]
            elif kind is not None:
                value = kind(value[()])
            values[f.name] = value
        return cls(**values)


@dataclass(frozen=True)
class PlanRecord(Record):
    """One inner solve: the solution, its feature counts and, with a loss, the loss."""

    xs: Array
    """States (T + 1, nx)."""
    us: Array
    """Controls (T, nu)."""
    K: Array
    """Feedback gains (T, nu, ndx)."""
    k: Array
    """Feedforward terms (T, nu)."""
    gaps: Array
    """Dynamics gaps (T + 1, ndx)."""
    cost: float
    status: Status
    message: str
    iterations: int
    time: float
    """Wall time of the solve where it ran (s)."""
    counts: Array
    """Feature counts of the solved cost (n_features,), NaN when the plan diverged."""
    loss: float
    """The learner's loss of the plan; NaN without a loss or when the plan diverged."""
    residual: Array | None = None
    """The loss residual (n_r,), for losses in residual form."""

    SCALARS: ClassVar[dict[str, type]] = {
        "cost": float, "status": Status, "message": str, "iterations": int, "time": float,
        "loss": float,
    }  # fmt: skip

    @property
    def finite(self) -> bool:
        """Whether the plan's states and controls are finite."""
        return bool(np.all(np.isfinite(self.xs)) and np.all(np.isfinite(self.us)))

    @property
    def converged(self) -> bool:
        """Whether the solve converged."""
        return self.status is Status.CONVERGED

    @property
    def trajectory(self) -> Trajectory:
        """The plan as a trajectory."""
        return Trajectory(self.xs, self.us)

    def solve_result(self) -> SolveResult:
        """The :class:`SolveResult` of the plan (without the iteration history)."""
        return SolveResult(
            trajectory=self.trajectory, K=self.K, k=self.k, cost=self.cost, status=self.status,
            message=self.message, iterations=self.iterations, history=(), gaps=self.gaps,
        )  # fmt: skip


@dataclass(frozen=True)
class JacobianRecord(Record):
    """The loss residual's Jacobian at a converged plan."""

    weights: Array | None
    """d residual / d w, (n_r, K); None when the sensitivity failed."""
    start: Array | None = None
    """d residual / d x0 in the start's tangent space, (n_r, ndx), when asked for."""
    error: str = ""
    """Why the sensitivity failed (the solution is no strict local minimum), or empty."""

    SCALARS: ClassVar[dict[str, type]] = {"error": str}


@dataclass(frozen=True)
class GradientRecord(Record):
    """The loss gradient at a converged plan."""

    gradient: Array | None
    """dL/dw (K,); None when the sensitivity failed."""
    error: str = ""
    """Why the sensitivity failed, or empty."""

    SCALARS: ClassVar[dict[str, type]] = {"error": str}


@dataclass(frozen=True)
class InnerTask:
    """One demonstration's inner problem at given weights.

    Args:
        template: The template ``Problem`` or a spec with ``build() -> Problem``.
        solver: The inner solver.
        demo: The demonstration (on the template's grid).
        weights: Weights of the template's features (K,).
        us_init: Warm start (T, nu), or None.
        xs_init: States of the warm start (T + 1, nx), or None (the rollout of ``us_init``):
            a demonstration's states make the solver's first pass a closed loop around it.
        loss: ``loss(problem, demo)`` factory of the learner's loss, or None.
        augment: ``augment(loss) -> feature`` appended to the cost with weight
            ``augment_weight`` (a loss-augmented plan), or None.
        augment_weight: Weight of the appended feature.
        x0: Start replacing the demonstration's first state, or None.
    """

    template: object
    solver: object
    demo: Trajectory
    weights: Array
    us_init: Array | None = None
    xs_init: Array | None = None
    loss: Callable | None = None
    augment: Callable | None = None
    augment_weight: float = 0.0
    x0: Array | None = None

    def build(self):
        """The demonstration's problem with the weights, its loss, and the solved cost."""
        template = self.template if isinstance(self.template, Problem) else self.template.build()
        problem = template.for_demonstration(self.demo)
        if self.x0 is not None:
            problem = problem.with_x0(self.x0)
        # The demonstration's own problem carries the features: a template may set them from
        # the demonstration (its goal, say), keeping their names and order.
        problem = problem.with_cost(problem.cost.with_weights(self.weights))
        loss = None if self.loss is None else self.loss(problem, self.demo)
        cost = problem.cost
        if self.augment is not None:
            features = FeatureSet((*cost.features.features, self.augment(loss)))
            cost = LinearCost(features, np.concatenate((self.weights, [self.augment_weight])))
        return problem, loss, cost

    def digest(self) -> tuple:
        """What the outputs depend on, beyond the template, solver and factories."""
        return (self.demo.xs, self.demo.us, self.weights, self.us_init, self.xs_init,
                float(self.augment_weight), self.x0)  # fmt: skip


def as_feature(loss):
    """The loss itself as the appended feature (``augment`` of a ``w . Phi + eps L`` plan)."""
    return loss


PLAN_CONTINUATIONS = 2
"""A solve that ends at its iteration limit is continued from where it stopped this many times:
the learners' gradients need optima, and a plan from a poor warm start may need more
iterations than the solver's limit."""


def _better(a, b):
    """Of two solves of one problem: the finite one, then the converged one, then the cheaper."""
    def rank(result) -> tuple:
        finite = _finite(result)
        return (not finite, result.status is not Status.CONVERGED,
                float(result.cost) if finite else np.inf)  # fmt: skip

    return a if rank(a) <= rank(b) else b


def plan(task: InnerTask) -> PlanRecord:
    """Solves the task's problem (with the appended feature, if any) from ``us_init`` (around
    ``xs_init`` when given), or from the solver's own warm start where that diverges, or, for
    a single-shooting solver that fails from both, by multiple shooting (:class:`FDDP` with its
    options) from ``xs_init``; continues a solve that reached its iteration limit
    (:data:`PLAN_CONTINUATIONS`).
    """
    problem, loss, cost = task.build()
    problem = problem.with_cost(cost)
    start = time.perf_counter()
    around = {} if task.xs_init is None else {"xs_init": task.xs_init}
    result = task.solver.solve(problem, us_init=task.us_init, **around)
    if task.us_init is not None and _failed(result):
        # noisy demonstrated controls can make an unstable robot's open-loop rollout diverge
        # (to 1e58 on a kinova arm of the zoo, where the solve then fails at once): start again
        # from the solver's own warm start (quasi-static by default) and keep the better plan
        result = _better(task.solver.solve(problem), result)
    single = isinstance(task.solver, ShootingSolver) and not task.solver.multiple_shooting
    if task.xs_init is not None and _failed(result) and single:
        # single shooting may diverge from both (a panda of the development zoo, dev-0013 at
        # noise 0.01: its first closed-loop step around the demonstration goes to 1e107, the
        # quasi-static rollout to 1e3 rad/s): multiple shooting from the demonstration's states
        # closes the gaps gradually, and converged there
        fddp = FDDP.like(task.solver)
        result = _better(fddp.solve(problem, us_init=task.us_init, xs_init=task.xs_init), result)
    for _ in range(PLAN_CONTINUATIONS):
        if result.status is not Status.MAX_ITER or not np.all(np.isfinite(result.us)):
            break
        result = task.solver.solve(problem, us_init=result.us)
    elapsed = time.perf_counter() - start
    ok = _finite(result)
    counts = cost.features.counts(result.xs, result.us) if ok else np.full(len(cost.weights), np.nan)
    value, residual = np.nan, None
    if loss is not None:
        value = float(loss.value(result.xs, result.us)) if ok else np.nan
        if hasattr(loss, "residual_jacobian"):
            residual = loss.residual(result.xs, result.us)
    return PlanRecord(
        xs=result.xs, us=result.us, K=result.K, k=result.k, gaps=result.gaps,
        cost=float(result.cost), status=result.status, message=result.message,
        iterations=int(result.iterations), time=float(elapsed), counts=counts, loss=value,
        residual=residual,
    )  # fmt: skip


plan.record = PlanRecord


def _failed(result: SolveResult) -> bool:
    """Whether a solve ended without a usable plan.

    That is, not finite, or stopped before its iteration limit without converging.
    """
    return not _finite(result) or result.status not in (Status.CONVERGED, Status.MAX_ITER)


def _finite(result: SolveResult) -> bool:
    return bool(np.all(np.isfinite(result.xs)) and np.all(np.isfinite(result.us)))


def residual_jacobian(task: InnerTask, record: PlanRecord, starts: bool = False) -> JacobianRecord:
    """The loss residual's Jacobian at a converged plan (one sensitivity sweep per weight).

    With ``starts``, also its Jacobian with respect to the start state.
    """
    problem, loss, _ = task.build()
    try:
        sensitivity = SolutionSensitivity(problem, record.solve_result())
        dxs, dus = sensitivity.jacobian()  # (K, T + 1, ndx), (K, T, nu)
        dx0, du0 = sensitivity.start_jacobian() if starts else (None, None)
    except ValueError as error:  # not a strict local minimum: the fit says so
        return JacobianRecord(None, error=str(error))
    jacobian = loss.residual_jacobian(record.xs, record.us)
    start = None
    if starts:  # (T + 1, ndx, ndx) and (T, nu, ndx): one perturbation per start coordinate
        start = jacobian.apply(np.moveaxis(dx0, -1, 0), np.moveaxis(du0, -1, 0))
    return JacobianRecord(weights=jacobian.apply(dxs, dus), start=start)


residual_jacobian.record = JacobianRecord


def loss_gradient(task: InnerTask, record: PlanRecord) -> GradientRecord:
    """``dL/dw`` (K,) of the task's loss at a converged plan (one adjoint sweep)."""
    problem, loss, _ = task.build()
    lx, lu = loss.gradient(record.xs, record.us)
    try:
        return GradientRecord(SolutionSensitivity(problem, record.solve_result()).gradient(lx, lu))
    except ValueError as error:  # not a strict local minimum: the fit says so
        return GradientRecord(None, error=str(error))


loss_gradient.record = GradientRecord


def tasks_for(template, solver, demos, weights, **fields) -> list[InnerTask]:
    """One task per demonstration; ``fields`` of lists are per demonstration, others shared."""
    base = InnerTask(template, solver, demos[0], np.asarray(weights, dtype=float))
    out = []
    for i, demo in enumerate(demos):
        values = {k: (v[i] if isinstance(v, list) else v) for k, v in fields.items()}
        out.append(replace(base, demo=demo, **values))
    return out


def sensitive(blocks: list) -> list:
    """The sensitivity records of a batch, or :class:`~ioc.learn.base.FitStopped` naming the
    first failure.
    """
    for i, block in enumerate(blocks):
        if block.error:
            raise FitStopped(Status.NUMERICAL_ERROR, f"plan {i}: {block.error}")
    return blocks
