"""The run every learner shares: checked inputs, history, notifications, logging and the result.

A learner subclasses :class:`BaseLearner` and its run :class:`Fit`, and writes only its
algorithm, ``Fit.learn() -> (weights, status, message)``:

    class MyLearner(BaseLearner):
        class Run(Fit):
            def learn(self):
                w = ...                                   # from self.w0, self.demos, ...
                self.record(w, loss, grad_norm)           # an outer iteration
                return w, Status.CONVERGED, "my learner: done"

:meth:`BaseLearner.fit` validates the inputs once (:class:`Fit`), opens the runner's session
(its checkpoint), runs ``learn``, turns a :class:`~ioc.learn.base.FitStopped` (a callback's
``StopIteration``, a numerical failure) into the result's status, plans from every
demonstration's start under the learned weights (timed apart from the learning) and returns the
:class:`~ioc.learn.base.LearnResult`. ``verbose`` only installs :class:`PrintLearnIterations`;
debug detail goes to ``logging.getLogger("ioc.learn.fit")``.

Initialisation. A learner with an ``init`` learner (``DirectLossMinimization(solver,
init=InverseKKT())``) starts from whichever explains the demonstrations better by its own
objective: ``weights_init``, or the ``init`` learner's estimate made positive (its zero entries
set to :data:`ZERO_ESTIMATE` of its typical ratio to ``weights_init``) and rescaled so that the
fixed weight keeps its value, each with its free weights at their best multiple
(:data:`SCALE_FACTOR`, :meth:`Fit.start_weights`). DLM gives each of these candidates
(:meth:`Fit.start_candidates`) a short run and goes on from the lowest (its ``screen``), and
restarts a fit that ends far above the noise (:mod:`ioc.learn.dlm_rescue`).
"""

from __future__ import annotations

import copy
import functools
import logging
import sys
import time
from typing import ClassVar, TextIO

import numpy as np

from ioc.checkpoint import fingerprint
from ioc.costs.imitation import TrajectoryLoss
from ioc.learn.base import (
    FitStopped,
    LearnIterationInfo,
    LearnResult,
    Status,
    demo_problems,
    split_weights,
    template_problem,
)
from ioc.learn.inner import PlanRecord, plan, tasks_for
from ioc.learn.noise import NoiseEstimate, demonstration_noise, step_defects
from ioc.learn.runner import Runner
from ioc.solvers import Problem
from ioc.types import Array, as_vector

__all__ = ["BaseLearner", "Fit", "PrintLearnIterations", "trajectory_loss"]

logger = logging.getLogger(__name__)

WEIGHT_RANGE = 1e12
"""Learners that keep the weights positive (``nonnegative=True``) do it through their
logarithms, bounded within this factor of the fixed weight either way: no weight collapses to
1e-200, and one at an end of the range is reported."""
EDGE = 10.0
"""A weight within this factor of an end of :data:`WEIGHT_RANGE` is reported as at the end."""
STATIONARY = 1e-8
"""An abnormal L-BFGS-B line search at a gradient below this, relative to the objective, is
convergence: the objective cannot decrease by more than its rounding there."""
SCALE_FACTOR = 10.0
"""Factor between the scales of the free weights tried for a start: the inverse-KKT estimate
has the right direction but often not the right balance with the fixed weight (7x too small
on a kinova problem of the development zoo, whose control gradient is tiny), and neutral
weights have no balance at all."""
SCALE_STEPS = 4
"""At most this many factors either way: free weights within 1e-4 .. 1e4 of the start's."""
ZERO_ESTIMATE = 0.3
"""The entries an initial estimate sets to zero (inverse KKT does, for weights that noisy
demonstrations determine poorly) start at this fraction of the estimate's typical ratio to
``weights_init`` (the median over its positive entries); the others keep their value. A zero
weight would leave a learner that keeps the weights positive by their logarithms no way back,
and a tiny one no useful gradient: on issue 13's UR5 problem (noise 0.01) an obstacle weight
started at 1e-3 of the typical ratio ended in a local optimum with 20x the loss, started at 0.3
it reached the optimum that neutral weights reach."""


def trajectory_loss(problem: Problem, demo, *, control_weight: float = 0.0) -> TrajectoryLoss:
    """Squared tangent-space distance to every demonstrated state, plus ``control_weight``
    times the squared distance to the demonstrated controls (none by default).
    """
    if control_weight > 0:
        return TrajectoryLoss(problem.dynamics.space, demo.xs, demo.us,
                              control_weight=control_weight)  # fmt: skip
    return TrajectoryLoss(problem.dynamics.space, demo.xs)


class PrintLearnIterations:
    """Prints a learner's iterations (``verbose=2``) and its result (``verbose >= 1``).

    Args:
        rows: Print one row per outer iteration (the header every 20 rows).
        stream: Where to print; standard output by default.
    """

    HEADER = f"{'iter':>5} {'loss':>13} {'|g|':>10}  weights"

    def __init__(self, rows: bool = True, stream: TextIO | None = None) -> None:
        self.rows, self._stream, self._count = rows, stream, 0

    def __call__(self, info: LearnIterationInfo) -> None:
        """Prints one row."""
        if not self.rows:
            return
        stream = self._stream or sys.stdout
        if self._count % 20 == 0:
            print(self.HEADER, file=stream)
        self._count += 1
        weights = " ".join(f"{v:.4e}" for v in info.weights)
        print(f"{info.iteration:5d} {info.loss:13.6e} {info.grad_norm:10.3e}  {weights}",
              file=stream)  # fmt: skip

    def finish(self, result: LearnResult) -> None:
        """Prints the result's summary line."""
        print(f"{result.method}: {result!r}", file=self._stream or sys.stdout)


class Fit:
    """One run of a learner: inputs validated once, history, notifications and the result.

    Args:
        learner: The learner (its ``fixed`` weight, ``solver`` and options).
        demos: Demonstrations on the template's grid.
        template: A ``Problem`` or a spec that builds one.
        weights_init: Initial weights (n_features,); the template's when None.
        callback: Called after each outer iteration with a :class:`LearnIterationInfo`.
        runner: Where the inner work runs and is checkpointed; serial when None.

    Raises:
        ShapeError: If a demonstration does not match the problem, or the weights' size.
        ValueError: If the weights are not finite, all zero, negative where the learner keeps
            them non-negative, or ``fixed`` names no feature or a weight that is not positive
            (for a learner that fixes one).
        TypeError: If ``template`` is neither a problem nor a spec.
    """

    def __init__(self, learner, demos, template, weights_init, callback, runner) -> None:
        self.learner = learner
        self.runner = Runner() if runner is None else runner
        self.source, self.template = template, template_problem(template)
        cost = self.template.cost
        self.fixed, self.free = split_weights(cost, getattr(learner, "fixed", -1))
        self.w0 = _checked_weights(
            cost.weights if weights_init is None else weights_init, len(cost.weights),
            getattr(learner, "nonnegative", True),
        )  # fmt: skip
        if hasattr(learner, "fixed") and not self.w0[self.fixed] > 0:
            raise ValueError(
                f"the fixed weight {cost.names[self.fixed]!r} must be positive: it sets the "
                f"scale of the others; got {self.w0[self.fixed]}"
            )  # fmt: skip
        self.demos = [d for _, d in demo_problems(self.template, demos)]
        self.log = bool(getattr(learner, "nonnegative", True))
        self.history: list[LearnIterationInfo] = []
        printing = _printing(getattr(learner, "verbose", 0))
        self.callbacks = [c for c in (callback, printing) if c is not None]
        self.solver = getattr(learner, "solver", None)
        """The inner solver of the tasks (the learner's; a learner may tighten it)."""
        self.standard_errors: Array | None = None
        """What a learner that estimates them sets (:attr:`LearnResult.standard_errors`)."""
        self.failure: str | None = None
        """Why the objective last could not be evaluated (a diverging plan, an indefinite
        Hessian), for the message of a fit that cannot start anywhere."""
        self.start = time.perf_counter()
        self._solves0, self._solve_time0 = self.runner.solves, self.runner.solve_time

    # -- what the learners call ---------------------------------------------------------------

    def learn(self) -> tuple[Array, Status, str]:
        """The learner's algorithm: returns the weights, the status and the message."""
        raise NotImplementedError

    def record(self, w: Array, loss: float, grad_norm: float) -> LearnIterationInfo:
        """One outer iteration: kept in the history, logged, checkpointed, then notified.

        Raises:
            FitStopped: If a callback raises ``StopIteration``.
        """
        info = LearnIterationInfo(len(self.history) + 1, np.array(w, dtype=float), float(loss),
                                  float(grad_norm))  # fmt: skip
        self.history.append(info)
        logger.debug("%s iteration %d: loss %.6e, |g| %.3e, w %s", self.method, info.iteration,
                     info.loss, info.grad_norm, info.weights)  # fmt: skip
        if self.runner.journal is not None:
            self.runner.journal.update(
                iteration=info.iteration, weights=[float(v) for v in info.weights],
                loss=float(info.loss),
            )  # fmt: skip
        for callback in self.callbacks:
            try:
                callback(info)
            except StopIteration:
                raise FitStopped(Status.STOPPED_BY_CALLBACK, "stopped by callback") from None
        return info

    def weights(self, theta: Array) -> Array:
        """The weights of the parameters ``theta``: the logarithms of the free weights (their
        values without ``nonnegative``); entries past the free weights are the learner's own.
        """
        w = self.w0.copy()
        theta = theta[: len(self.free)]
        w[self.free] = np.exp(theta) if self.log else theta
        return w

    def parameters(self, w: Array) -> Array:
        """The inverse of :meth:`weights` on the free weights.

        Raises:
            ValueError: If a free weight is not positive while the weights are kept positive.
        """
        if not self.log:
            return w[self.free].copy()
        if np.any(w[self.free] <= 0):
            raise ValueError(
                f"weights_init has zero entries {w}; the weights are kept positive by their "
                "logarithms (nonnegative=True): start them positive"
            )
        return np.log(w[self.free])

    def theta_bounds(self, n: int) -> Array | None:
        """Bounds (n, 2) of ``n`` free parameters: :data:`WEIGHT_RANGE` around the fixed weight
        (None without ``nonnegative``).
        """
        if not self.log:
            return None
        center, width = np.log(self.w0[self.fixed]), np.log(WEIGHT_RANGE)
        return np.tile([center - width, center + width], (n, 1))

    def chain(self, w: Array, g: Array) -> Array:
        """A derivative with respect to the free weights (last axis) as one with respect to the
        parameters.
        """
        return g * w[self.free] if self.log else g

    def tasks(self, w: Array, **fields) -> list:
        """One inner task per demonstration at ``w`` with the learner's solver."""
        return tasks_for(self.source, self.solver, self.demos, w, **fields)

    def around_demos(self) -> dict[str, list[Array]]:
        """The warm start of plans from the demonstrations: their controls around their states.

        An open-loop rollout of noisy demonstrated controls drifts away on an unstable robot
        (a panda of the development zoo at noise 0.01: to 1e7 rad, where iLQR then ends at its
        iteration limit at the true weights); with the states too, the solver's first pass is a
        closed loop around the demonstration (``xs_init``), and on that problem every solve
        converged, to the cost of the solve from the solver's own warm start.
        """
        return {"us_init": [d.us for d in self.demos], "xs_init": [d.xs for d in self.demos]}

    def solve_plans(self, w: Array, **fields) -> list[PlanRecord]:
        """Plans at ``w`` from every demonstration's start, through the runner.

        Raises:
            FitStopped: With ``NUMERICAL_ERROR`` if a plan diverged.
        """
        records = self.runner.map(plan, self.tasks(w, **fields))
        for i, record in enumerate(records):
            if not record.finite:
                raise FitStopped(
                    Status.NUMERICAL_ERROR, f"inner solve {i} diverged: {record.message}"
                )
        return records

    # -- what the learners may override --------------------------------------------------------

    def objective(self, w: Array) -> float:
        """The learner's objective at ``w`` (for choosing among starting weights)."""
        raise NotImplementedError

    def start_weights(self) -> tuple[Array, str]:
        """The starting weights: the better by the learner's objective of ``w0`` and the
        ``init`` learner's estimate, each at its best scale (the module docstring), and a
        sentence saying which.

        Raises:
            FitStopped: If the objective cannot be evaluated (diverging plans) at any of them.
        """
        found = self.start_candidates()
        if not found:
            return self.w0, ""
        name, (w, value, scale) = next(iter(found.items()))
        others = ", ".join(f"{k} {v[1]:.3e}" for k, v in found.items() if k != name)
        return w, (f"started from {name} with the free weights x {scale:g} (objective "
                   f"{value:.3e}; {others})")  # fmt: skip

    def start_candidates(self) -> dict[str, tuple[Array, float, float]]:
        """The candidate starts, best first by the learner's objective: ``w0`` and the
        ``init`` learner's estimate made positive, each at its best scale (weights, objective,
        factor); empty without an ``init`` learner.

        Raises:
            FitStopped: If the objective cannot be evaluated (diverging plans) at any of them.
        """
        init = getattr(self.learner, "init", None)
        if init is None:
            return {}
        if hasattr(init, "fixed"):  # the chain shares the weight that fixes the scale
            init = copy.copy(init)
            init.fixed = self.fixed
        estimate = init.fit(self.demos, self.source, weights_init=self.w0, runner=self.runner)
        candidates = {"weights_init": self.w0}
        positive = positive_estimate(estimate.weights, self.w0, self.fixed)
        if positive is not None:
            candidates[f"the {estimate.method} estimate"] = positive
        found = {name: self.best_scale(w) for name, w in candidates.items()}
        if not any(np.isfinite(v[1]) for v in found.values()):
            why = self.failure or "diverging plans, or demonstrations too large to square"
            raise FitStopped(
                Status.NUMERICAL_ERROR,
                f"the objective is not finite at any starting weight ({', '.join(found)}): "
                f"{why}",
            )  # fmt: skip
        return dict(sorted(found.items(), key=lambda item: item[1][1]))

    def scaled_estimate(self, learner, demos) -> tuple[Array, float, float] | None:
        """``learner``'s estimate from ``demos`` as a start: made positive, rescaled to the fixed
        weight and at its best scale (:func:`positive_estimate`, :meth:`best_scale`: weights,
        objective, factor); None if the learner fails, the estimate has no positive weight or
        its objective is not finite.
        """
        try:
            fit = learner.fit(demos, self.source, weights_init=self.w0, runner=self.runner)
        except (FitStopped, ValueError, np.linalg.LinAlgError):
            return None
        w = positive_estimate(fit.weights, self.w0, self.fixed)
        if w is None:
            return None
        found = self.best_scale(w)
        return found if np.isfinite(found[1]) else None

    def best_scale(self, w: Array) -> tuple[Array, float, float]:
        """The multiple ``10^k`` of the free weights with the lowest objective (a coarse search
        of at most :data:`SCALE_STEPS` steps from ``k = 0``): the weights, their objective and
        the factor.
        """
        def value(k: int) -> float:
            if k not in tried:
                try:
                    tried[k] = self.objective(scaled(k))
                except FitStopped as stop:
                    tried[k], self.failure = np.inf, stop.message
            return tried[k]

        def scaled(k: int) -> Array:
            out = w.copy()
            out[self.free] *= SCALE_FACTOR**k
            return out

        tried: dict[int, float] = {}
        best = 0
        for direction in (1, -1):
            k = best
            while abs(k + direction) <= SCALE_STEPS and value(k + direction) < value(k):
                k += direction
            if value(k) < value(best):
                best = k
                break
        return scaled(best), value(best), SCALE_FACTOR**best

    def stopped(self, stop: FitStopped) -> tuple[Array, Status, str]:
        """What a stopped fit returns: the last iteration's weights (or the initial ones) and
        the reason it stopped.
        """
        w = self.history[-1].weights.copy() if self.history else self.w0.copy()
        return w, stop.status, stop.message

    def final_plans(self, w: Array) -> list[PlanRecord]:
        """The plans under the learned weights (from the demonstrations' controls, with the
        default loss); none without a solver.
        """
        if getattr(self.learner, "solver", None) is None:
            return []
        return self.solve_plans(w, loss=trajectory_loss, **self.around_demos())

    @functools.cached_property
    def defects(self) -> float:
        """How far the demonstrations are off the dynamics (:func:`dynamics_defects`)."""
        return dynamics_defects(self.template, self.demos)

    @functools.cached_property
    def noise(self) -> NoiseEstimate:
        """The noise the demonstrations show (:func:`ioc.learn.noise.demonstration_noise`)."""
        return demonstration_noise(self.template, self.demos)

    def doubts(self, w: Array, records: list[PlanRecord]) -> list[str]:
        """Why the result may not be trustworthy: plans far off, weights at an end of their range.

        The final plans are doubtful when they miss the demonstrations far above their noise
        (:func:`miss_doubt`, where the plans have residuals).
        """
        out = []
        if records and all(r.residual is not None for r in records):
            out = [doubt for doubt in [miss_doubt(records, self.noise.states)] if doubt]
        if not self.log or not w[self.fixed] > 0:
            return out
        names = self.template.cost.names
        for k in self.free:
            r = w[k] / w[self.fixed]
            if not EDGE / WEIGHT_RANGE < r < WEIGHT_RANGE / EDGE:
                edge = "floor" if r < 1 else "ceiling"
                out.append(f"weight {names[k]!r} at the {edge} of its range ({r:.1e} x the fixed "
                           "weight): the demonstrations do not determine it")  # fmt: skip
        return out

    # -- the result ----------------------------------------------------------------------------

    @property
    def method(self) -> str:
        """The learner's name in results."""
        return getattr(self.learner, "name", "") or type(self.learner).__name__

    def identity(self) -> str:
        """The fit's checkpoint fingerprint: everything the result depends on, by value."""
        return fingerprint(
            type(self.learner).__name__, describe(self.learner),
            problem_identity(self.template, self.demos), [(d.xs, d.us) for d in self.demos],
            self.w0,
        )  # fmt: skip

    def finish(self, w: Array, status: Status, message: str) -> LearnResult:
        """Plans under ``w`` and assembles the result; a failing plan ends it with its status."""
        learned = time.perf_counter()
        try:
            records = self.final_plans(w)
        except FitStopped as stop:
            status, message, records = stop.status, f"{message}; {stop.message}", []
        plans_time = time.perf_counter() - learned
        doubts = tuple(self.doubts(w, records))
        if doubts:
            message = f"{message}; doubtful: {'; '.join(doubts)}"
        end = time.perf_counter()
        losses = [float(r.loss) for r in records] if records else [np.nan] * len(self.demos)
        result = LearnResult(
            weights=np.array(w, dtype=float), cost=self.template.cost.with_weights(w),
            demo_losses=np.array(losses), status=status, message=message,
            iterations=len(self.history), history=tuple(self.history),
            inner_solves=self.runner.solves - self._solves0,
            timing={"total": end - self.start, "learn": learned - self.start,
                    "plans": plans_time, "inner": self.runner.solve_time - self._solve_time0},
            plans=tuple(r.trajectory for r in records), method=self.method, doubts=doubts,
            standard_errors=self.standard_errors,
        )  # fmt: skip
        logger.info("%s: %r", self.method, result)
        for callback in self.callbacks:
            if callable(getattr(callback, "finish", None)):
                callback.finish(result)
        return result


class BaseLearner:
    """Base of the learners: the shared :meth:`fit` around the learner's :class:`Fit` subclass.

    Subclasses set ``Run`` (their :class:`Fit`) and ``name`` (the name in results).
    """

    Run: ClassVar[type[Fit]] = Fit
    name: ClassVar[str] = ""

    def fit(
        self, demos, template, *, weights_init=None, callback=None, runner: Runner | None = None
    ) -> LearnResult:
        """Fits the weights of ``template.cost`` to the demonstrations.

        Args:
            demos: Demonstrations on the template's time grid (``Trajectory`` objects, or
                ``ioc.data.Demonstration`` / a ``DemoSet`` with ``to_trajectory``).
            template: A problem with a ``LinearCost``, or a spec that builds one
                (:class:`ioc.app.specs.ProblemSpec`); each demonstration sets ``x0`` and the
                horizon.
            weights_init: Initial weights (n_features,); the template's when omitted.
            callback: Called with a :class:`LearnIterationInfo` after each outer iteration;
                raising ``StopIteration`` ends the fit with ``Status.STOPPED_BY_CALLBACK``.
            runner: A :class:`~ioc.learn.runner.Runner`: an executor for the inner solves (the
                template travels to the workers as it is: a problem, or a smaller spec that
                each worker builds once) and a checkpoint to write or resume; serial and
                without a checkpoint when None. The result does not depend on it.

        Returns:
            The :class:`LearnResult`; not converging is a status, never an exception.

        Raises:
            ShapeError: If a demonstration does not match the problem, or the weights' size.
            ValueError: If the initial weights are invalid or ``fixed`` names no feature.
            CheckpointError: If the checkpoint folder holds another run's checkpoint, or one
                when not resuming, or a corrupt one.
        """
        return self.run(demos, template, weights_init=weights_init, callback=callback,
                        runner=runner)[1]  # fmt: skip

    def run(self, demos, template, *, weights_init=None, callback=None, runner=None):
        """Like :meth:`fit`, also returning the finished run (for results beyond the weights).

        Returns:
            The learner's :class:`Fit` and the :class:`LearnResult`.
        """
        run = self.Run(self, demos, template, weights_init, callback, runner)
        with run.runner.session(run.identity()):
            try:
                w, status, message = run.learn()
            except FitStopped as stop:
                w, status, message = run.stopped(stop)
            return run, run.finish(w, status, message)


def problem_identity(problem: Problem, demos) -> list:
    """A problem by value: its cost and grid, and what its features and dynamics give on the
    demonstrations (the same whether it was built here or from a spec on a worker).
    """
    cost, dynamics = problem.cost, problem.dynamics
    bounds = None if problem.u_bounds is None else list(problem.u_bounds)
    return [
        list(cost.names), cost.weights, problem.x0, problem.horizon, float(dynamics.dt), bounds,
        [cost.features.counts(d.xs, d.us) for d in demos],
        [dynamics.step(d.xs[0], d.us[0]) for d in demos],
    ]  # fmt: skip


DESCRIBE_DEPTH = 6
"""Nesting depth :func:`describe` follows (a learner, its initialisation, their solvers)."""
IGNORED_SETTINGS = frozenset({"verbose"})
"""Settings that do not change a result (left out of a fit's identity)."""


def describe(value, depth: int = 0) -> object:
    """A description of a learner's setting that is the same in every process.

    Functions by qualified name, partials by function and arguments, plain objects by their
    class and attributes (``verbose`` left out), so that the description holds no memory
    address.
    """
    if depth > DESCRIBE_DEPTH:
        return repr(type(value))
    if isinstance(value, functools.partial):
        return ["partial", describe(value.func, depth + 1),
                [describe(a, depth + 1) for a in value.args],
                {k: describe(v, depth + 1) for k, v in value.keywords.items()}]  # fmt: skip
    if isinstance(value, (int, float, str, bool, type(None), np.ndarray, np.generic)):
        return value
    if isinstance(value, type) or (callable(value) and hasattr(value, "__qualname__")):
        return f"{getattr(value, '__module__', '')}.{value.__qualname__}"
    if isinstance(value, (list, tuple)):
        return [describe(v, depth + 1) for v in value]
    if isinstance(value, dict):
        return {str(k): describe(v, depth + 1) for k, v in value.items()
                if k not in IGNORED_SETTINGS}  # fmt: skip
    if hasattr(value, "__dict__"):
        return [type(value).__name__, describe(vars(value), depth + 1)]
    return repr(value)


def positive_estimate(estimate, w0: Array, fixed: int) -> Array | None:
    """An estimate of the weights as a start: rescaled to ``w0``'s fixed weight, its zero (or
    negative) entries set to :data:`ZERO_ESTIMATE` of its typical ratio to ``w0``; None if it
    has no positive entry or a non-positive fixed weight.
    """
    w = np.array(estimate, dtype=float)
    if not np.all(np.isfinite(w)) or not w[fixed] > 0:
        return None
    w *= w0[fixed] / w[fixed]
    positive = (w > 0) & (w0 > 0)
    if not positive.any():
        return None
    ratio = float(np.median(w[positive] / w0[positive]))
    return np.where(w > 0, w, ZERO_ESTIMATE * ratio * np.maximum(w0, 0.0))


def finite_counts(counts: Array) -> Array:
    """The demonstrations' feature counts, checked.

    Raises:
        FitStopped: With ``NUMERICAL_ERROR`` if one is not finite (a demonstration sample of
            1e300, controls of 1e200).
    """
    if not np.all(np.isfinite(counts)):
        raise FitStopped(
            Status.NUMERICAL_ERROR,
            "the demonstrations' feature counts are not finite (values too large to square)",
        )
    return counts


def lbfgs_status(out) -> Status:
    """The status of a ``scipy.optimize.minimize(method="L-BFGS-B")`` result: an abnormal line
    search is reported as such, not as an iteration limit, unless it happened at a stationary
    point (gradient below :data:`STATIONARY` of the objective), where rounding alone stops
    the descent.
    """
    if out.success:
        return Status.CONVERGED
    message = str(out.message).upper()
    if "ABNORMAL" in message or "LINE SEARCH" in message or "LNSRCH" in message:
        gradient = np.asarray(getattr(out, "jac", np.inf), dtype=float)
        if np.max(np.abs(gradient), initial=0.0) <= STATIONARY * max(1.0, abs(float(out.fun))):
            return Status.CONVERGED
        return Status.LINE_SEARCH_FAILED
    if not np.isfinite(out.fun):
        return Status.NUMERICAL_ERROR
    return Status.MAX_ITER



def projected_norm(theta: Array, grad: Array, bounds: Array | None) -> float:
    """Norm of the gradient projected on the bounds (n, 2) of ``theta`` (none: the gradient's)."""
    if bounds is None:
        return float(np.linalg.norm(grad))
    lower, upper = bounds[:, 0], bounds[:, 1]
    g = np.where(((theta <= lower) & (grad > 0)) | ((theta >= upper) & (grad < 0)), 0.0, grad)
    return float(np.linalg.norm(g))


DOUBT_RATIO = 2.0
"""A fit whose plans miss the demonstrations by more than this many times the noise the
demonstrations show (:attr:`Fit.noise`, their state noise) is reported as doubtful. At the
weights the demonstrations were made with, the plans miss them by about that noise; on the
development zoos' fits at noise 0.01 that recovered the weights, by up to 1.59 times it (a demo
whose plan from its noisy start finds another optimum), against 2.2 to 720 times for the fits
in other basins."""
MISS_DOUBT = "the plans miss the demonstrations"
"""How that doubt begins (what a benchmark looks for in ``doubts``)."""
DOUBT_FLOOR = 1e-5
"""Noise level below which misses are not doubtful (rad, rad/s): the inner solves' accuracy."""


def plan_miss(records: list[PlanRecord]) -> float:
    """The RMS residual of the plans ``records``."""
    n = sum(r.residual.size for r in records)
    return float(np.sqrt(sum(r.residual @ r.residual for r in records) / n))


def far_above_noise(records: list[PlanRecord], noise: float, floor: float = DOUBT_FLOOR) -> bool:
    """Whether the plans miss the demonstrations by more than :data:`DOUBT_RATIO` times the
    larger of their state ``noise`` and ``floor`` (False without plans).
    """
    if not records:
        return False
    return plan_miss(records) > DOUBT_RATIO * max(noise, floor)


def miss_doubt(records: list[PlanRecord], noise: float) -> str:
    """The doubt of plans far above the state ``noise`` (:func:`far_above_noise`), or ``""``."""
    if not far_above_noise(records, noise):
        return ""
    rms = plan_miss(records)
    return (f"{MISS_DOUBT} by {rms:.1e} RMS, {rms / max(noise, DOUBT_FLOOR):.3g}x the noise they "
            f"show ({noise:.1e}): a local optimum, or features that cannot explain them")


def dynamics_defects(problem: Problem, demos) -> float:
    """How far the demonstrations are off the dynamics: the RMS per tangent coordinate of
    ``f(x_t, u_t) (-) x_{t+1}`` over every step (0 for exact rollouts; about ``sqrt(2)`` times
    the noise for white noise on the states alone, and more with noisy controls: the noise
    itself is :func:`ioc.learn.noise.demonstration_noise`).
    """
    squares, count = 0.0, 0
    with np.errstate(over="ignore", invalid="ignore"):  # demonstrations too large: inf
        for demo in demos:
            for d in step_defects(problem, demo):
                squares += float(d @ d)
                count += d.size
    return float(np.sqrt(squares / max(count, 1)))


def _checked_weights(weights, size: int, nonnegative: bool) -> Array:
    """The initial weights, checked once for every learner."""
    w0 = as_vector(weights, size, "weights_init")
    if not np.all(np.isfinite(w0)):
        raise ValueError(f"weights_init holds non-finite values: {w0}")
    if not np.any(w0):
        raise ValueError("weights_init is all zeros; the cost would not define a plan")
    if nonnegative and np.any(w0 < 0):
        raise ValueError(f"weights_init has negative entries {w0}; expected w >= 0")
    return w0


def _printing(verbose: int) -> PrintLearnIterations | None:
    return PrintLearnIterations(rows=verbose >= 2) if verbose >= 1 else None

