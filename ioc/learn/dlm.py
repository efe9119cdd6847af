"""Direct loss minimization: weights whose plans reproduce the demonstrations.

Doerr, Ratliff, Bohg, Toussaint & Schaal, "Direct loss minimization inverse optimal control",
RSS 2015: minimise over the weights ``w`` the imitation loss between each demonstration and the
plan ``xi*(w)`` from the demonstration's start,

    F(w) = sum_i L_i(xi_i*(w)),    xi_i*(w) = argmin_xi  w . Phi(xi)   (from x0_i, horizon T_i).

Gradient routes:

- ``"exact"``: the implicit-function-theorem gradient of :class:`ioc.solvers.SolutionSensitivity`
  (one adjoint LQR sweep per demonstration); losses in residual form (:class:`TrajectoryLoss`)
  use the solution Jacobian in a bounded Gauss-Newton / trust-region least-squares solver
  (``scipy.optimize.least_squares``), other losses L-BFGS-B;
- ``"perturbation"``: the direct-loss estimate of McAllester, Hazan & Keshet (NIPS 2010),
  ``dF/dw ~ (Phi(xi_eps) - Phi(xi*)) / eps`` with ``xi_eps = argmin w . Phi + eps L`` (one
  loss-augmented solve), which tends to the exact gradient as ``eps -> 0``; used in L-BFGS-B;
- ``"blackbox"``: CMA-ES (``cmaes``) on the logarithms of the free weights, for losses that are
  not differentiable.

The weights are identifiable only up to scale: one weight (``fixed``) keeps its initial value.
Weights stay non-negative (bounds, or the log parametrisation). Every inner solve starts from the
demonstration's controls (``warm_start="demo"``), so that ``F`` is a function of ``w`` alone;
starting from the previous plan of the same demonstration (``"previous"``) makes the solves
follow the optimiser's path, and on the UR5 reaching task (3 exact demonstrations) that path led
into a worse local optimum of the inner problem: relative weight error 0.99 against 6e-4.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import scipy.optimize

from ioc.learn.base import (
    FitStopped,
    LearnIterationInfo,
    LearnResult,
    Status,
    demo_problems,
    notify,
    open_journal,
    record_iteration,
    split_weights,
    template_problem,
)
from ioc.learn.inner import (
    InnerTask,
    Runner,
    as_feature,
    finite,
    learn_result,
    loss_gradient,
    plan,
    residual_jacobian,
    succeeded,
    tasks_for,
)
from ioc.learn.losses import TrajectoryLoss
from ioc.solvers import Problem
from ioc.types import Array, as_vector

GRADIENTS = ("exact", "perturbation", "blackbox")
WARM_STARTS = ("previous", "demo")


def trajectory_loss(problem: Problem, demo) -> TrajectoryLoss:
    """The default loss: squared tangent-space distance to every demonstrated state."""
    return TrajectoryLoss(problem.dynamics.space, demo.xs)


class DirectLossMinimization:
    """Learns cost weights by minimising the imitation loss of the plans (Doerr et al. 2015).

    Args:
        solver: Inner optimal-control solver (e.g. ``ILQR(max_iter=200)``); its tolerance
            bounds the accuracy of the gradients.
        loss: ``loss(problem, demo_trajectory) -> loss object`` (see :mod:`ioc.learn.losses`),
            a function of its arguments (it is called for every inner task, maybe on a worker);
            :func:`trajectory_loss` by default.
        gradient: ``"exact"``, ``"perturbation"`` or ``"blackbox"`` (see the module docstring).
        fixed: Index or name of the weight held at its initial value (fixes the scale); the last
            feature by default.
        nonnegative: Keep the weights >= 0.
        max_iter: Outer iterations (least-squares/L-BFGS iterations, CMA-ES generations).
        tol: Relative tolerance of the outer optimiser on the loss and the weights.
        epsilon: Loss multiplier of the perturbation route, relative to ``F(w)`` over the cost.
        population: CMA-ES population size (default ``4 + 3 ln n``).
        sigma: Initial CMA-ES step on the log-weights.
        seed: CMA-ES seed.
        refine_starts: Also estimate each demonstration's start state (errors in variables): a
            noisy recorded start otherwise biases the weights, since every plan starts from it.
            Needs ``gradient="exact"`` and a residual-form loss; the plans in the result start
            from the refined states.
        warm_start: Initial controls of the inner solves: ``"demo"``, the demonstration's, or
            ``"previous"``, the last plan of the same demonstration (see the module docstring).
        verbose: 0 silent, 1 a summary line, 2 a line per iteration (never reaches the solver).
    """

    def __init__(
        self,
        solver,
        *,
        loss: Callable = trajectory_loss,
        gradient: str = "exact",
        fixed: int | str = -1,
        nonnegative: bool = True,
        max_iter: int = 100,
        tol: float = 1e-10,
        epsilon: float = 1e-4,
        population: int | None = None,
        sigma: float = 0.3,
        seed: int = 0,
        refine_starts: bool = False,
        warm_start: str = "demo",
        verbose: int = 0,
    ) -> None:
        if gradient not in GRADIENTS:
            raise ValueError(f"gradient must be one of {GRADIENTS}; got {gradient!r}")
        if warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start must be one of {WARM_STARTS}; got {warm_start!r}")
        self.warm_start = warm_start
        self.solver, self.loss, self.gradient = solver, loss, gradient
        self.fixed, self.nonnegative = fixed, bool(nonnegative)
        self.max_iter, self.tol, self.epsilon = int(max_iter), float(tol), float(epsilon)
        self.population, self.sigma, self.seed = population, float(sigma), int(seed)
        self.refine_starts = bool(refine_starts)
        self.verbose = int(verbose)

    def fit(
        self, demos, template: Problem, *, weights_init=None, callback=None, executor=None,
        checkpoint=None, resume: bool = False,
    ) -> LearnResult:  # fmt: skip
        """Fits the weights of ``template.cost`` to the demonstrations.

        Args:
            demos: Demonstrations on the template's time grid (``Trajectory`` objects, or
                ``ioc.data.Demonstration`` / a ``DemoSet`` with ``to_trajectory``).
            template: A problem with a ``LinearCost``, or a spec that builds one
                (:class:`ioc.app.specs.ProblemSpec`); each demonstration sets ``x0`` and the horizon.
            weights_init: Initial weights (n_features,); the template's when omitted.
            callback: Called with a :class:`LearnIterationInfo` after each outer iteration;
                raising ``StopIteration`` ends the fit.
            executor: A ``concurrent.futures.Executor`` for the per-demonstration solves and
                derivatives (``template`` must then be a spec); serial when None. The result
                does not depend on it.
            checkpoint: Folder of a checkpoint (:mod:`ioc.checkpoint`) written as the fit goes.
            resume: Continue the checkpoint in ``checkpoint``: the result equals the
                uninterrupted fit's.

        Returns:
            The :class:`LearnResult`.

        Raises:
            ShapeError: If a demonstration does not match the problem, or the weights' size.
            ValueError: If all weights are zero, or ``fixed`` names no feature.
            CheckpointError: If the checkpoint folder holds another run's checkpoint, or one
                when not resuming, or a corrupt one.
        """
        run = _Fit(self, demos, template, weights_init, callback, executor=executor,
                   checkpoint=checkpoint, resume=resume)  # fmt: skip
        result = run.run()
        if self.verbose >= 1:
            print(f"DirectLossMinimization[{self.gradient}]: {result!r}")
        return result

    def evaluate(self, demos, template: Problem, weights) -> tuple[float, Array]:
        """The objective ``F(w)`` and its gradient with respect to all weights, by this route.

        Args:
            demos: As in :meth:`fit`.
            template: As in :meth:`fit`.
            weights: Weights (n_features,).

        Returns:
            ``F(w)`` and ``dF/dw`` (n_features,): exact (``"exact"`` and ``"blackbox"``) or the
            direct-loss estimate (``"perturbation"``).
        """
        fit = _Fit(self, demos, template, weights, None)
        w = fit.w0
        try:
            if self.gradient == "perturbation":
                g = fit.perturbation_gradient(w)
            else:
                g = fit.exact_gradient(w)
        except FitStopped as stop:
            raise ValueError(stop.message) from None
        return fit.objective(w), g

    def __repr__(self) -> str:
        return f"DirectLossMinimization(gradient={self.gradient!r}, max_iter={self.max_iter})"


class _Fit:
    """State of one fit: per-demo tasks, warm starts, counters."""

    def __init__(self, learner, demos, template, weights_init, callback, *, executor=None,
                 checkpoint=None, resume=False) -> None:  # fmt: skip
        self.learner, self.callback = learner, callback
        self.source, self.template = template, template_problem(template, executor)
        cost = self.template.cost
        K = len(cost.weights)
        w0 = cost.weights if weights_init is None else weights_init
        w0 = as_vector(w0, K, "weights_init")
        if not np.any(w0):
            raise ValueError("weights_init is all zeros; the cost would not define a plan")
        if learner.nonnegative and np.any(w0 < 0):
            raise ValueError(f"weights_init has negative entries {w0} with nonnegative=True")
        self.fixed, self.free = split_weights(cost, learner.fixed)
        self.w0 = w0
        self.demos = [d for _, d in demo_problems(self.template, demos)]
        self.residual_form = all(
            hasattr(learner.loss(self.template.for_demonstration(d), d), "residual_jacobian")
            for d in self.demos
        )
        self.refine = learner.refine_starts
        self.space = self.template.dynamics.space
        self.deltas = np.zeros((len(self.demos), self.space.ndx))
        if self.refine and not (learner.gradient == "exact" and self.residual_form):
            raise ValueError(
                "refine_starts needs gradient='exact' and losses in residual form (TrajectoryLoss)"
            )
        journal = open_journal(checkpoint, resume, learner, template, self.demos, w0)
        self.runner = Runner(executor, journal)
        self.warm = [None] * len(self.demos)
        self._demo_controls = [d.us for d in self.demos]
        self.history: list[LearnIterationInfo] = []
        self._cache_key, self._cache = None, None

    # -- evaluation -----------------------------------------------------------------------------

    def weights(self, theta: Array) -> Array:
        w = self.w0.copy()
        w[self.free] = theta[: len(self.free)]
        return w

    def tasks(self, w: Array, **fields) -> list[InnerTask]:
        if self.refine:
            fields["x0"] = [
                self.space.integrate(d.xs[0], delta)
                for d, delta in zip(self.demos, self.deltas, strict=True)
            ]
        return tasks_for(self.source, self.learner.solver, self.demos, w,
                         loss=self.learner.loss, **fields)  # fmt: skip

    def plans(self, w: Array) -> list[tuple[InnerTask, dict]]:
        """Solves every demonstration's problem at ``w`` (cached for the last w and starts)."""
        key = w.tobytes() + self.deltas.tobytes()
        if key != self._cache_key:
            warm = self.warm if self.learner.warm_start == "previous" else self._demo_controls
            tasks = self.tasks(w, us_init=list(warm))
            records = self.runner.map(plan, tasks)
            for i, record in enumerate(records):
                if not finite(record):
                    raise FitStopped(
                        Status.NUMERICAL_ERROR, f"inner solve {i} diverged: {record['message']}"
                    )
                self.warm[i] = record["us"]
            self._cache_key, self._cache = key, list(zip(tasks, records, strict=True))
        return self._cache

    def objective(self, w: Array) -> float:
        return float(sum(record["loss"] for _, record in self.plans(w)))

    def _converged(self, w: Array) -> list[tuple[InnerTask, dict]]:
        solved = self.plans(w)
        for _, record in solved:
            if not succeeded(record):
                raise FitStopped(
                    Status.NUMERICAL_ERROR,
                    f"an inner solve did not converge ({record['message']}); the gradient needs "
                    "optima",
                )
        return solved

    def exact_gradient(self, w: Array) -> Array:
        tasks, records = zip(*self._converged(w), strict=True)
        return np.sum([g["gradient"] for g in self.runner.map(loss_gradient, tasks, records)],
                      axis=0)  # fmt: skip

    def residuals(self, w: Array) -> Array:
        return np.concatenate([record["residual"].ravel() for _, record in self.plans(w)])

    def residual_jacobian(self, w: Array) -> Array:
        tasks, records = zip(*self._converged(w), strict=True)
        flags = [self.refine] * len(tasks)
        blocks = self.runner.map(residual_jacobian, tasks, records, flags)
        jacobian = np.concatenate([b["weights"] for b in blocks])[:, self.free]
        if not self.refine:
            return jacobian
        starts = np.zeros((jacobian.shape[0], self.deltas.size))
        row, ndx = 0, self.space.ndx
        for i, (block, demo) in enumerate(zip(blocks, self.demos, strict=True)):
            _, dstart = self.space.integrate_jacobians(demo.xs[0], self.deltas[i])
            rows = block["start"].shape[0]
            starts[row : row + rows, i * ndx : (i + 1) * ndx] = block["start"] @ dstart
            row += rows
        return np.hstack((jacobian, starts))

    def perturbation_gradient(self, w: Array) -> Array:
        solved = self.plans(w)
        F = self.objective(w)
        total_cost = sum(float(record["cost"]) for _, record in solved)
        eps = self.learner.epsilon * max(total_cost, 1e-12) / max(F, 1e-12)
        K = len(w)
        tasks = self.tasks(w, us_init=[r["us"] for _, r in solved], augment=as_feature,
                           augment_weight=eps)  # fmt: skip
        perturbed = self.runner.map(plan, tasks)
        return np.sum(
            [(p["counts"][:K] - r["counts"]) / eps for p, (_, r) in zip(perturbed, solved,
                                                                        strict=True)],
            axis=0,
        )  # fmt: skip

    # -- outer loops ----------------------------------------------------------------------------

    def record(self, theta: Array, grad_norm: float) -> None:
        w = self.weights(theta)
        info = LearnIterationInfo(len(self.history) + 1, w, self.objective(w), float(grad_norm))
        self.history.append(info)
        if self.learner.verbose >= 2:
            print(f"{info.iteration:4d} loss {info.loss:.6e} |g| {info.grad_norm:.3e} w {w}")
        record_iteration(self.runner.journal, info)
        notify(self.callback, info)

    def run(self) -> LearnResult:
        start = time.perf_counter()
        theta0 = self.w0[self.free]
        method = self.learner.gradient
        try:
            if method == "exact" and self.residual_form:
                theta, status, message = self._least_squares(theta0)
            elif method == "blackbox":
                theta, status, message = self._cma(theta0)
            else:
                theta, status, message = self._lbfgs(theta0, method)
        except FitStopped as stop:
            theta = self.history[-1].weights[self.free] if self.history else theta0
            status, message = stop.status, stop.message
        w = self.weights(theta)
        return learn_result(
            self, w, status, message, lambda: [record for _, record in self.plans(w)], start
        )

    def _bounds(self):
        n = len(self.free)
        return (np.zeros(n), np.full(n, np.inf)) if self.learner.nonnegative else (-np.inf, np.inf)

    def _least_squares(self, theta0):
        def fun(theta):
            self._set_starts(theta)
            return self.residuals(self.weights(theta))

        def jac(theta):
            self._set_starts(theta)
            J = self.residual_jacobian(self.weights(theta))
            self.record(theta, float(np.linalg.norm(J.T @ fun(theta))))
            return J

        lower, upper = self._bounds()
        theta0 = np.clip(theta0, lower, upper)
        if self.refine:  # the start corrections are free, unbounded parameters
            n = self.deltas.size
            theta0 = np.concatenate((theta0, np.zeros(n)))
            lower = np.concatenate((np.broadcast_to(lower, len(self.free)), np.full(n, -np.inf)))
            upper = np.concatenate((np.broadcast_to(upper, len(self.free)), np.full(n, np.inf)))
        out = scipy.optimize.least_squares(
            fun, theta0, jac=jac, bounds=(lower, upper), method="trf", x_scale="jac",
            ftol=self.learner.tol, xtol=self.learner.tol, gtol=self.learner.tol,
            max_nfev=self.learner.max_iter,
        )  # fmt: skip
        self._set_starts(out.x)
        status = Status.CONVERGED if out.status > 0 else Status.MAX_ITER
        return out.x[: len(self.free)], status, f"least squares: {out.message}"

    def _set_starts(self, theta: Array) -> None:
        if self.refine:
            self.deltas = theta[len(self.free) :].reshape(self.deltas.shape).copy()

    def _lbfgs(self, theta0, method):
        def fun(theta):
            w = self.weights(theta)
            if method == "exact":
                g = self.exact_gradient(w)
            else:
                g = self.perturbation_gradient(w)
            return self.objective(w), g[self.free]

        def record(theta):
            self.record(theta, float(np.linalg.norm(fun(theta)[1])))

        lower, upper = self._bounds()
        bounds = list(
            zip(
                np.broadcast_to(lower, theta0.shape),
                np.broadcast_to(upper, theta0.shape),
                strict=True,
            )
        )
        out = scipy.optimize.minimize(
            fun, theta0, jac=True, method="L-BFGS-B", bounds=bounds, callback=record,
            options={
                "maxiter": self.learner.max_iter,
                "ftol": self.learner.tol,
                "gtol": self.learner.tol,
            },
        )  # fmt: skip
        status = Status.CONVERGED if out.success else Status.MAX_ITER
        return out.x, status, f"L-BFGS-B: {out.message}"

    def _cma(self, theta0):
        import cmaes

        positive = np.maximum(theta0, 1e-12)
        optimizer = cmaes.CMA(
            mean=np.log(positive), sigma=self.learner.sigma, seed=self.learner.seed,
            population_size=self.learner.population,
        )  # fmt: skip
        best, best_value = np.log(positive), self.objective(self.weights(positive))
        for _ in range(self.learner.max_iter):
            samples = []
            for _ in range(optimizer.population_size):
                z = optimizer.ask()
                value = self.objective(self.weights(np.exp(z)))
                samples.append((z, value))
                if value < best_value:
                    best, best_value = z, value
            optimizer.tell(samples)
            self.record(np.exp(best), float("nan"))
            if optimizer.should_stop():
                return np.exp(best), Status.CONVERGED, "CMA-ES: converged"
        return np.exp(best), Status.MAX_ITER, "CMA-ES: maximum number of generations"
