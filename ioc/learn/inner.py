"""The learners' inner solves as small tasks, run in order on any executor.

A learner's work per demonstration at given weights -- the plan, plain or loss-augmented, and
the plan's derivatives with respect to the weights -- is an :class:`InnerTask`: the template
(a ``Problem``, or a picklable spec whose ``build()`` returns it, e.g.
:class:`ioc.app.specs.ProblemSpec`), the solver, the demonstration, the weights and the warm start.
A worker rebuilds the demonstration's problem and loss from it (the spec caches the model per
process), so nothing large travels per task, and returns plain arrays. :class:`Runner` maps the
task functions over a batch, serially or on a ``concurrent.futures.Executor`` (a process pool,
``dask.distributed.Client(...).get_executor()``), keeps the order, and records or replays every
batch in an optional checkpoint :class:`ioc.checkpoint.Journal`. The serial run goes through the
same functions, so the outputs do not depend on where they ran.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ioc.checkpoint import Journal, fingerprint
from ioc.costs import FeatureSet, LinearCost
from ioc.learn.base import FitStopped, LearnResult
from ioc.solvers import Problem, SolutionSensitivity, SolveResult, Status
from ioc.types import Array, Trajectory

Record = dict[str, np.ndarray]


@dataclass(frozen=True)
class InnerTask:
    """One demonstration's inner problem at given weights.

    Args:
        template: The template ``Problem`` or a spec with ``build() -> Problem``.
        solver: The inner solver.
        demo: The demonstration (on the template's grid).
        weights: Weights of the template's features (K,).
        us_init: Warm start (T, nu), or None.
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
        return (self.demo.xs, self.demo.us, self.weights, self.us_init, self.augment_weight,
                self.x0)  # fmt: skip


def as_feature(loss):
    """The loss itself as the appended feature (``augment`` of a ``w . Phi + eps L`` plan)."""
    return loss


def plan(task: InnerTask) -> Record:
    """Solves the task's problem (with the appended feature, if any).

    Returns:
        The solution (``xs``, ``us``, ``K``, ``k``, ``gaps``, ``cost``, ``status``, ``message``,
        ``iterations``), ``counts`` of the solved cost's features, ``time`` of the solve and,
        with a loss, its ``loss`` value and, in residual form, its ``residual``.
    """
    problem, loss, cost = task.build()
    start = time.perf_counter()
    result = task.solver.solve(problem.with_cost(cost), us_init=task.us_init)
    elapsed = time.perf_counter() - start
    record = {
        "xs": result.xs, "us": result.us, "K": result.K, "k": result.k, "gaps": result.gaps,
        "cost": np.float64(result.cost), "status": np.str_(result.status.name),
        "message": np.str_(result.message), "iterations": np.int64(result.iterations),
        "time": np.float64(elapsed),
    }  # fmt: skip
    ok = finite(record)
    record["counts"] = (
        cost.features.counts(result.xs, result.us) if ok else np.full(len(cost.weights), np.nan)
    )
    if loss is not None:
        record["loss"] = np.float64(loss.value(result.xs, result.us) if ok else np.nan)
        if hasattr(loss, "residual_jacobian"):
            record["residual"] = loss.residual(result.xs)
    return record


def solve_result(record: Record) -> SolveResult:
    """The :class:`SolveResult` of a :func:`plan` record (without the iteration history)."""
    return SolveResult(
        trajectory=Trajectory(record["xs"], record["us"]), K=record["K"], k=record["k"],
        cost=float(record["cost"]), status=Status[str(record["status"])],
        message=str(record["message"]), iterations=int(record["iterations"]), history=(),
        gaps=record["gaps"],
    )  # fmt: skip


def succeeded(record: Record) -> bool:
    """Whether the plan's solve converged."""
    return str(record["status"]) == Status.CONVERGED.name


def finite(record: Record) -> bool:
    """Whether the plan's states and controls are finite."""
    return bool(np.all(np.isfinite(record["xs"])) and np.all(np.isfinite(record["us"])))


def residual_jacobian(task: InnerTask, record: Record, starts: bool = False) -> Record:
    """The loss residual's Jacobian at a converged plan.

    Returns:
        ``weights``: d residual / d w, ((T + 1) * r, K); with ``starts``, also ``start``:
        d residual / d x0 in the start's tangent space, ((T + 1) * r, ndx).
    """
    problem, loss, _ = task.build()
    sensitivity = SolutionSensitivity(problem, solve_result(record))
    xs = record["xs"]
    J = loss.residual_jacobian(xs)  # (T + 1, r, ndx)
    dxs, _ = sensitivity.jacobian()  # (K, T + 1, ndx)
    out = {"weights": np.einsum("tij,ktj->tik", J, dxs).reshape(-1, dxs.shape[0])}
    if starts:
        dx0, _ = sensitivity.start_jacobian()  # (T + 1, ndx, ndx)
        out["start"] = np.einsum("tij,tjk->tik", J, dx0).reshape(-1, dx0.shape[-1])
    return out


def loss_gradient(task: InnerTask, record: Record) -> Record:
    """``dL/dw`` (K,) of the task's loss at a converged plan (one adjoint sweep)."""
    problem, loss, _ = task.build()
    lx, lu = loss.gradient(record["xs"], record["us"])
    return {"gradient": SolutionSensitivity(problem, solve_result(record)).gradient(lx, lu)}


class Runner:
    """Runs batches of task functions, serially or on an executor, through an optional journal.

    Args:
        executor: A ``concurrent.futures.Executor`` (or anything with ``submit``), or None.
        journal: A checkpoint :class:`~ioc.checkpoint.Journal`, or None.
    """

    def __init__(self, executor=None, journal: Journal | None = None) -> None:
        self.executor, self.journal = executor, journal
        self.solves = 0
        """Number of :func:`plan` tasks run or replayed."""
        self.solve_time = 0.0
        """Their summed solve times (as measured where they ran)."""

    def map(self, function: Callable, *columns) -> list[Record]:
        """``[function(*args) for args in zip(*columns)]``, in order."""
        calls = list(zip(*columns, strict=True))

        def compute() -> list[Record]:
            if self.executor is None:
                return [function(*args) for args in calls]
            futures = [self.executor.submit(function, *args) for args in calls]
            return [future.result() for future in futures]

        if self.journal is None:
            out = compute()
        else:
            inputs = fingerprint([[_digest(a) for a in args] for args in calls])
            out = self.journal.batch(function.__name__, inputs, compute)
        if function is plan:
            self.solves += len(out)
            self.solve_time += float(sum(r["time"] for r in out))
        return out


def _digest(value) -> object:
    if isinstance(value, InnerTask):
        return value.digest()
    if isinstance(value, dict):
        return {k: v for k, v in value.items() if k != "time"}
    return value


def tasks_for(template, solver, demos, weights, **fields) -> list[InnerTask]:
    """One task per demonstration; ``fields`` of lists are per demonstration, others shared."""
    base = InnerTask(template, solver, demos[0], np.asarray(weights, dtype=float))
    out = []
    for i, demo in enumerate(demos):
        values = {k: (v[i] if isinstance(v, list) else v) for k, v in fields.items()}
        out.append(replace(base, demo=demo, **values))
    return out


def learn_result(fit, w: Array, status, message: str, plans: Callable[[], list[Record]],
                 start: float) -> LearnResult:  # fmt: skip
    """The :class:`LearnResult` of a fit at ``w``, with the plans that ``plans()`` returns.

    ``fit`` has ``template``, ``demos``, ``history`` and ``runner``. A failing final solve ends
    the result with its status, NaN losses and no plans.
    """
    try:
        records = plans()
    except FitStopped as stop:
        status, message, records = stop.status, f"{message}; {stop.message}", []
    losses = [float(r["loss"]) for r in records] if records else [np.nan] * len(fit.demos)
    return LearnResult(
        weights=w.copy(),
        cost=fit.template.cost.with_weights(w),
        demo_losses=np.array(losses),
        status=status,
        message=message,
        iterations=len(fit.history),
        history=tuple(fit.history),
        inner_solves=fit.runner.solves,
        timing={"total": time.perf_counter() - start, "inner": fit.runner.solve_time},
        plans=tuple(Trajectory(r["xs"], r["us"]) for r in records),
    )
