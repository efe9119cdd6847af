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
Weights stay non-negative (bounds, or the log parametrisation). Every inner solve is warm-started
from the previous plan of the same demonstration.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import scipy.optimize

from ioc.costs import FeatureSet, LinearCost
from ioc.learn.base import (
    FitStopped,
    LearnIterationInfo,
    LearnResult,
    Status,
    demo_problems,
    notify,
    split_weights,
)
from ioc.learn.losses import TrajectoryLoss
from ioc.solvers import Problem, SolutionSensitivity
from ioc.types import Array, Trajectory, as_vector

GRADIENTS = ("exact", "perturbation", "blackbox")


def trajectory_loss(problem: Problem, demo) -> TrajectoryLoss:
    """The default loss: squared tangent-space distance to every demonstrated state."""
    return TrajectoryLoss(problem.dynamics.space, demo.xs)


class DirectLossMinimization:
    """Learns cost weights by minimising the imitation loss of the plans (Doerr et al. 2015).

    Args:
        solver: Inner optimal-control solver (e.g. ``ILQR(max_iter=200)``); its tolerance
            bounds the accuracy of the gradients.
        loss: ``loss(problem, demo_trajectory) -> loss object`` (see :mod:`ioc.learn.losses`);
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
        verbose: int = 0,
    ) -> None:
        if gradient not in GRADIENTS:
            raise ValueError(f"gradient must be one of {GRADIENTS}; got {gradient!r}")
        self.solver, self.loss, self.gradient = solver, loss, gradient
        self.fixed, self.nonnegative = fixed, bool(nonnegative)
        self.max_iter, self.tol, self.epsilon = int(max_iter), float(tol), float(epsilon)
        self.population, self.sigma, self.seed = population, float(sigma), int(seed)
        self.refine_starts = bool(refine_starts)
        self.verbose = int(verbose)

    def fit(self, demos, template: Problem, *, weights_init=None, callback=None) -> LearnResult:
        """Fits the weights of ``template.cost`` to the demonstrations.

        Args:
            demos: Demonstrations on the template's time grid (``Trajectory`` objects, or
                ``ioc.demos.Demonstration`` / a ``DemoSet`` with ``to_trajectory``).
            template: A problem with a ``LinearCost``; each demonstration sets ``x0`` and the
                horizon.
            weights_init: Initial weights (n_features,); the template's when omitted.
            callback: Called with a :class:`LearnIterationInfo` after each outer iteration;
                raising ``StopIteration`` ends the fit.

        Returns:
            The :class:`LearnResult`.

        Raises:
            ShapeError: If a demonstration does not match the problem, or the weights' size.
            ValueError: If all weights are zero, or ``fixed`` names no feature.
        """
        run = _Fit(self, demos, template, weights_init, callback)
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
    """State of one fit: per-demo problems, warm starts, counters."""

    def __init__(self, learner, demos, template, weights_init, callback) -> None:
        self.learner, self.template, self.callback = learner, template, callback
        cost = template.cost
        K = len(cost.weights)
        w0 = cost.weights if weights_init is None else weights_init
        w0 = as_vector(w0, K, "weights_init")
        if not np.any(w0):
            raise ValueError("weights_init is all zeros; the cost would not define a plan")
        if learner.nonnegative and np.any(w0 < 0):
            raise ValueError(f"weights_init has negative entries {w0} with nonnegative=True")
        self.fixed, self.free = split_weights(cost, learner.fixed)
        self.w0 = w0
        self.pairs = demo_problems(template, demos)
        self.losses = [learner.loss(p, d) for p, d in self.pairs]
        self.refine = learner.refine_starts
        self.ndx = template.dynamics.space.ndx
        self.deltas = np.zeros((len(self.pairs), self.ndx))
        if self.refine and not (
            learner.gradient == "exact"
            and all(hasattr(L, "residual_jacobian") for L in self.losses)
        ):
            raise ValueError(
                "refine_starts needs gradient='exact' and losses in residual form (TrajectoryLoss)"
            )
        self.warm = [None] * len(self.pairs)
        self.history: list[LearnIterationInfo] = []
        self.inner_solves, self.inner_time = 0, 0.0
        self._cache_key, self._cache = None, None

    # -- evaluation -----------------------------------------------------------------------------

    def weights(self, theta: Array) -> Array:
        w = self.w0.copy()
        w[self.free] = theta[: len(self.free)]
        return w

    def _solve(self, i: int, cost) -> object:
        problem = self.pairs[i][0].with_cost(cost)
        if self.refine:
            space = problem.dynamics.space
            problem = problem.with_x0(space.integrate(self.pairs[i][1].xs[0], self.deltas[i]))
        start = time.perf_counter()
        result = self.learner.solver.solve(problem, us_init=self.warm[i])
        self.inner_time += time.perf_counter() - start
        self.inner_solves += 1
        if not np.all(np.isfinite(result.xs)):
            raise FitStopped(Status.NUMERICAL_ERROR, f"inner solve {i} diverged: {result.message}")
        return problem, result

    def plans(self, w: Array):
        """Solves every demonstration's problem at ``w`` (cached for the last w and starts)."""
        key = w.tobytes() + self.deltas.tobytes()
        if key != self._cache_key:
            cost = self.template.cost.with_weights(w)
            solved = [self._solve(i, cost) for i in range(len(self.pairs))]
            for i, (_, r) in enumerate(solved):
                self.warm[i] = r.us
            self._cache_key, self._cache = key, solved
        return self._cache

    def objective(self, w: Array) -> float:
        return float(
            sum(L.value(r.xs, r.us) for L, (_, r) in zip(self.losses, self.plans(w), strict=True))
        )

    def exact_gradient(self, w: Array) -> Array:
        g = np.zeros(len(w))
        for L, (problem, r) in zip(self.losses, self.plans(w), strict=True):
            lx, lu = L.gradient(r.xs, r.us)
            g += self._sensitivity(problem, r).gradient(lx, lu)
        return g

    def _sensitivity(self, problem, result):
        if not result.success:
            raise FitStopped(
                Status.NUMERICAL_ERROR,
                f"an inner solve did not converge ({result.message}); the gradient needs optima",
            )
        return SolutionSensitivity(problem, result)

    def residuals(self, w: Array) -> Array:
        return np.concatenate(
            [L.residual(r.xs).ravel() for L, (_, r) in zip(self.losses, self.plans(w), strict=True)]
        )

    def residual_jacobian(self, w: Array) -> Array:
        blocks, start_blocks = [], []
        for i, (L, (problem, r)) in enumerate(zip(self.losses, self.plans(w), strict=True)):
            sensitivity = self._sensitivity(problem, r)
            dxs, _ = sensitivity.jacobian()  # (K, T + 1, ndx)
            J = L.residual_jacobian(r.xs)  # (T + 1, ndx, ndx): d residual / d x
            blocks.append(np.einsum("tij,ktj->tik", J, dxs).reshape(-1, len(w)))
            if self.refine:
                space = problem.dynamics.space
                _, dstart = space.integrate_jacobians(self.pairs[i][1].xs[0], self.deltas[i])
                dx0, _ = sensitivity.start_jacobian()  # (T + 1, ndx, ndx)
                start_blocks.append(
                    np.einsum("tij,tjk,kl->til", J, dx0, dstart).reshape(-1, self.ndx)
                )
        jacobian = np.concatenate(blocks)[:, self.free]
        if not self.refine:
            return jacobian
        starts = np.zeros((jacobian.shape[0], self.deltas.size))
        row = 0
        for i, block in enumerate(start_blocks):
            starts[row : row + block.shape[0], i * self.ndx : (i + 1) * self.ndx] = block
            row += block.shape[0]
        return np.hstack((jacobian, starts))

    def perturbation_gradient(self, w: Array) -> Array:
        plans = self.plans(w)
        F = self.objective(w)
        total_cost = sum(p.cost.value(r.xs, r.us) for p, r in plans)
        eps = self.learner.epsilon * max(total_cost, 1e-12) / max(F, 1e-12)
        features = self.template.cost.features
        g = np.zeros(len(w))
        for L, (problem, r) in zip(self.losses, plans, strict=True):
            augmented = _augmented_cost(self.template.cost, w, L, eps)
            start = time.perf_counter()
            r_eps = self.learner.solver.solve(problem.with_cost(augmented), us_init=r.us)
            self.inner_time += time.perf_counter() - start
            self.inner_solves += 1
            g += (features.counts(r_eps.xs, r_eps.us) - features.counts(r.xs, r.us)) / eps
        return g

    # -- outer loops ----------------------------------------------------------------------------

    def record(self, theta: Array, grad_norm: float) -> None:
        w = self.weights(theta)
        info = LearnIterationInfo(len(self.history) + 1, w, self.objective(w), float(grad_norm))
        self.history.append(info)
        if self.learner.verbose >= 2:
            print(f"{info.iteration:4d} loss {info.loss:.6e} |g| {info.grad_norm:.3e} w {w}")
        notify(self.callback, info)

    def run(self) -> LearnResult:
        start = time.perf_counter()
        theta0 = self.w0[self.free]
        method = self.learner.gradient
        try:
            if method == "exact" and all(hasattr(L, "residual_jacobian") for L in self.losses):
                theta, status, message = self._least_squares(theta0)
            elif method == "blackbox":
                theta, status, message = self._cma(theta0)
            else:
                theta, status, message = self._lbfgs(theta0, method)
        except FitStopped as stop:
            theta = self.history[-1].weights[self.free] if self.history else theta0
            status, message = stop.status, stop.message
        w = self.weights(theta)
        plans = self.plans(w)
        demo_losses = np.array(
            [L.value(r.xs, r.us) for L, (_, r) in zip(self.losses, plans, strict=True)]
        )
        return LearnResult(
            weights=w,
            cost=self.template.cost.with_weights(w),
            demo_losses=demo_losses,
            status=status,
            message=message,
            iterations=len(self.history),
            history=tuple(self.history),
            inner_solves=self.inner_solves,
            timing={"total": time.perf_counter() - start, "inner": self.inner_time},
            plans=tuple(Trajectory(r.xs, r.us) for _, r in plans),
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


def _augmented_cost(cost, w: Array, loss, eps: float):
    """``w . Phi + eps L`` as a ``LinearCost`` (the loss is a feature)."""
    features = FeatureSet((*cost.features.features, loss))
    return LinearCost(features, np.concatenate((w, [eps])))
