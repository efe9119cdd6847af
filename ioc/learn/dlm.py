"""Direct loss minimization: weights whose plans reproduce the demonstrations.

Doerr, Ratliff, Bohg, Toussaint & Schaal, "Direct loss minimization inverse optimal control",
RSS 2015: minimise over the weights ``w`` the imitation loss between each demonstration and the
plan ``xi*(w)`` from the demonstration's start,

    F(w) = sum_i L_i(xi_i*(w)),    xi_i*(w) = argmin_xi  w . Phi(xi)   (from x0_i, horizon T_i).

Gradient routes (option ``gradient``, a strategy object):

- :class:`ExactGradient`: the implicit-function-theorem gradient of
  :class:`ioc.solvers.SolutionSensitivity` (one adjoint LQR sweep per demonstration); losses in
  residual form (:mod:`ioc.costs.imitation`) use the solution Jacobian in a bounded
  Gauss-Newton / trust-region least-squares solver (``scipy.optimize.least_squares``), other
  losses L-BFGS-B;
- :class:`PerturbationGradient`: the direct-loss estimate of McAllester, Hazan & Keshet (NIPS
  2010), ``dF/dw ~ (Phi(xi_eps) - Phi(xi*)) / eps`` with ``xi_eps = argmin w . Phi + eps L``
  (one loss-augmented solve), which tends to the exact gradient as ``eps -> 0``; in L-BFGS-B;
- :class:`BlackBox`: CMA-ES (``cmaes``) on the logarithms of the free weights, for losses that
  are not differentiable.

The default loss compares the plans with the demonstrated states and controls. With white
noise on both (standard deviations ``sigma_x``, ``sigma_u``) and the starts refined, minimising
``|xs - xs_d|^2 + (sigma_x / sigma_u)^2 |us - us_d|^2`` is the maximum-likelihood estimate; the
fit starts with the ratio 1 and, when it ends, re-estimates it from its residuals and goes on
(:data:`REWEIGHTINGS`). The controls carry much of the information on the balance between the
control effort and the other terms: on a UR5 problem of the development zoo (six features,
seven demonstrations, noise 0.01, fitted from the true weights) the relative weight error is
7.5 % with the states alone and 0.1 % with the controls.

The weights are identifiable only up to scale: one weight (``fixed``) keeps its initial value.
Weights stay non-negative (bounds, or the log parametrisation). Every inner solve starts from the
demonstration's controls around its states (``warm_start=DemoControls()``: the solver's first
pass is a closed loop around the demonstration, :meth:`ioc.learn.fit.Fit.around_demos`), so that
``F`` is a function of ``w`` alone; starting from the previous plan of the same demonstration
(:class:`PreviousPlan`) makes the solves follow the optimiser's path, and on the UR5 reaching
task (3 exact demonstrations) that path led into a worse local optimum of the inner problem:
relative weight error 0.99 against 6e-4. The strategies live in :mod:`ioc.learn.dlm_routes`.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable

import numpy as np
import scipy.optimize

from ioc.learn.base import FitStopped, Status, iteration_limit
from ioc.learn.dlm_rescue import Restart, tighten
from ioc.learn.dlm_routes import (
    BlackBox,
    DemoControls,
    ExactGradient,
    PerturbationGradient,
    PreviousPlan,
)
from ioc.learn.fit import (
    DOUBT_FLOOR,
    BaseLearner,
    Fit,
    far_above_noise,
    lbfgs_status,
    trajectory_loss,
)
from ioc.learn.inner import (
    InnerTask,
    PlanRecord,
    loss_gradient,
    plan,
    residual_jacobian,
    sensitive,
)
from ioc.learn.inverse_kkt import InverseKKT
from ioc.learn.precision import Precision, covariance, gauss_newton_errors, imprecise
from ioc.solvers import Problem
from ioc.types import Array

REWEIGHTINGS = 2
"""With the default loss, the fit is repeated (from where it ended) with the controls weighted
by the noise ratio its residuals show, at most this many times, until the weight moves by less
than a third."""
CONTROL_WEIGHT_RANGE = 1e8
"""The estimated control weight stays within this factor of 1, either way."""
REFINE_ABOVE = 1e-6
"""With ``refine_starts=None`` the starts are refined when the demonstrations are off their
dynamics by more than this (RMS per tangent coordinate): exact rollouts are off by round-off,
recordings and noisy demonstrations by their noise."""
STOP_OFFSET = 0.1
"""The least squares stops when its loss falls by less than ``STOP_OFFSET^2 / (m - p)`` of itself
(``m`` residuals, ``p`` parameters): near the optimum ``F - F* = z^2 sigma^2 / 2``, ``sigma^2 =
2 F* / (m - p)``, so the weights are then ``z`` ~ 0.1 standard errors from it."""
SCREEN = 6
"""Evaluations of the short run from each candidate start, best objective first, until one ends
near the noise: the objective at a start ranks the basins poorly (on the development zoo neutral
weights x 0.01 beat the inverse-KKT estimate by it and ended at 34-100 % weight error)."""
DEFAULT_INIT = InverseKKT()
"""The default initialisation: inverse KKT, no inner solve (Englert et al. 2017)."""
DEFAULT_RESTART = Restart()
"""What a fit that ends far above the noise tries next (:mod:`ioc.learn.dlm_rescue`)."""

__all__ = [
    "BlackBox",
    "DemoControls",
    "DirectLossMinimization",
    "ExactGradient",
    "PerturbationGradient",
    "PreviousPlan",
    "Restart",
    "trajectory_loss",
]


class _Run(Fit):
    """One DLM fit: per-demo tasks, warm starts, the start corrections."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        learner = self.learner
        self.auto_loss = learner.loss is None
        self.control_weight = 1.0
        """The weight of the controls in the default loss (reweighted by the noise ratio)."""
        self.loss = learner.loss or functools.partial(
            trajectory_loss, control_weight=self.control_weight
        )
        self.residual_form = all(
            hasattr(self.loss(self.template.for_demonstration(d), d), "residual_jacobian")
            for d in self.demos
        )
        self.space = self.template.dynamics.space
        self.deltas = np.zeros((len(self.demos), self.space.ndx))
        refinable = isinstance(learner.gradient, ExactGradient) and self.residual_form
        if learner.refine_starts and not refinable:
            raise ValueError(
                "refine_starts needs the exact gradient (ExactGradient) and losses in "
                "residual form (ioc.costs.imitation)"
            )
        self.refine, self.noisy = learner.refine_starts, self.defects > REFINE_ABOVE
        if self.refine is None:  # from the data: noisy demonstrations have noisy starts
            self.refine = refinable and self.noisy
        self.warm = [None] * len(self.demos)
        self.screened: dict[str, tuple] | None = None
        """The screen's candidates (parameters, start corrections, loss or None if not run; None
        for the one the fit went on from) for :class:`~ioc.learn.dlm_rescue.Restart`."""
        self._cache: dict[bytes, list] = {}
        self._jacobians: dict[bytes, list] = {}
        """The residual Jacobians' records of the cached plans (:meth:`_sensitivities`)."""
        self._accepted = np.inf
        """The loss at the least squares' current point: a trial point below it is a step
        the trust region takes, so its plans must be strict minima (:meth:`trial_residuals`)."""
        self._size, self.rejected, self.sigma, self.ftol = None, 0, float("nan"), learner.tol
        """The number of residuals (known after the first evaluation), the rejected trials, the
        noise the residuals show at the solution, the loss tolerance (:data:`STOP_OFFSET`)."""

    # -- evaluation -------------------------------------------------------------------------

    def tasks(self, w: Array, **fields) -> list[InnerTask]:
        if self.refine:
            fields["x0"] = [
                self.space.integrate(d.xs[0], delta)
                for d, delta in zip(self.demos, self.deltas, strict=True)
            ]
        return super().tasks(w, loss=self.loss, **fields)

    def plans(self, w: Array) -> list[tuple[InnerTask, PlanRecord]]:
        """Solves every demonstration's problem at ``w`` (cached for the last four w and starts:
        a short run's start, the point before a rejected trial step).
        """
        key = w.tobytes() + self.deltas.tobytes()
        if key not in self._cache:
            tasks = self.tasks(w, **self.learner.warm_start.warm_starts(self))
            records = self.runner.map(plan, tasks)
            for i, record in enumerate(records):
                if not record.finite:
                    raise FitStopped(
                        Status.NUMERICAL_ERROR, f"inner solve {i} diverged: {record.message}"
                    )
                self.warm[i] = record.us
            if len(self._cache) == 4:
                del self._cache[next(iter(self._cache))]
            self._cache[key] = list(zip(tasks, records, strict=True))
        return self._cache[key]

    def objective(self, w: Array) -> float:
        return float(sum(record.loss for _, record in self.plans(w)))

    def _converged(self, w: Array) -> list[tuple[InnerTask, PlanRecord]]:
        solved = self.plans(w)
        for _, record in solved:
            if not record.converged:
                raise FitStopped(
                    Status.NUMERICAL_ERROR,
                    f"an inner solve did not converge ({record.message}); the gradient "
                    "needs optima",
                )
        return solved

    def exact_gradient(self, w: Array) -> Array:
        tasks, records = zip(*self._converged(w), strict=True)
        blocks = sensitive(self.runner.map(loss_gradient, tasks, records))
        return np.sum([g.gradient for g in blocks], axis=0)

    def residuals(self, w: Array) -> Array:
        return np.concatenate([record.residual for _, record in self.plans(w)])

    def _sensitivities(self, w: Array) -> list:
        """The residual Jacobians' records at ``w``, failed ones included (cached as the plans)."""
        key = w.tobytes() + self.deltas.tobytes()
        if key not in self._jacobians:
            tasks, records = zip(*self._converged(w), strict=True)
            flags = [self.refine] * len(tasks)
            if len(self._jacobians) == 4:
                del self._jacobians[next(iter(self._jacobians))]
            self._jacobians[key] = self.runner.map(residual_jacobian, tasks, records, flags)
        return self._jacobians[key]

    def residual_jacobian(self, w: Array) -> Array:
        blocks = sensitive(self._sensitivities(w))
        jacobian = np.concatenate([b.weights for b in blocks])[:, self.free]
        if not self.refine:
            return jacobian
        starts = np.zeros((jacobian.shape[0], self.deltas.size))
        row, ndx = 0, self.space.ndx
        for i, (block, demo) in enumerate(zip(blocks, self.demos, strict=True)):
            _, dstart = self.space.integrate_jacobians(demo.xs[0], self.deltas[i])
            rows = block.start.shape[0]
            starts[row : row + rows, i * ndx : (i + 1) * ndx] = block.start @ dstart
            row += rows
        return np.hstack((jacobian, starts))

    # -- outer loops ------------------------------------------------------------------------

    def record_theta(self, theta: Array, grad_norm: float) -> None:
        w = self.weights(theta)
        self.record(w, self.objective(w), grad_norm)

    def learn(self) -> tuple[Array, Status, str]:
        theta, note = self._screened_start()
        theta, status, message = self.learner.gradient.minimise(self, theta)
        notes = [note, self._starts_note()]
        restart = self.learner.restart
        if restart is not None and self.screened is not None and self.misses(theta, restart.floor):
            theta, status, message, note = restart.rescue(self, theta, status, message)
            notes.append(note)
        theta, status, message = self._reweight(theta, status, message, notes)
        if self._tightenable(status):
            theta = tighten(self, theta, notes)
        if self.auto_loss:
            notes.append(f"controls weighted {self.control_weight:.3g} against the states")
        if self.standard_errors is not None:
            names = self.template.cost.names
            listed = ", ".join(f"{names[k]} +/-{100 * self.standard_errors[k]:.2g}%"
                               for k in self.free)  # fmt: skip
            notes.append(f"standard errors {listed} (residual noise {self.sigma:.2e})")
        return self.weights(theta), status, "; ".join(n for n in [message, *notes] if n)

    def _reweight(self, theta, status, message, notes) -> tuple[Array, Status, str]:
        """With the default loss, goes on with the controls weighted by the noise ratio the
        residuals show (:data:`REWEIGHTINGS`).
        """
        for _ in range(REWEIGHTINGS if self.auto_loss else 0):
            if self.misses(theta):
                notes.append("controls not reweighted (the plans miss far above the noise)")
                break
            ratio = self._noise_ratio(self.weights(theta))
            if ratio is None or abs(np.log(ratio / self.control_weight)) < 0.3:
                break
            self.control_weight = ratio
            self.loss = functools.partial(trajectory_loss, control_weight=ratio)
            self.clear_plans()
            theta, status, message = self.learner.gradient.minimise(self, theta)
        return theta, status, message

    def misses(self, theta: Array, floor: float = DOUBT_FLOOR) -> bool:
        """Whether the plans at ``theta`` miss the demonstrations far above their noise."""
        return far_above_noise([r for _, r in self.plans(self.weights(theta))],
                               self.noise.states, floor)  # fmt: skip

    def snapshot(self) -> tuple:
        """What a rejected restart puts back (:meth:`restore`)."""
        return self.deltas.copy(), self.standard_errors, self.sigma, self.rejected

    def restore(self, kept: tuple) -> None:
        """Puts back a :meth:`snapshot`."""
        self.deltas, self.standard_errors, self.sigma, self.rejected = kept

    def clear_plans(self) -> None:
        """Forgets the cached plans (after the loss or the solver changed)."""
        self._cache.clear()
        self._jacobians.clear()

    def _screened_start(self) -> tuple[Array, str]:
        """The parameters the fit starts from and why: with the exact least squares, the end
        of the lowest short run (:data:`SCREEN`) from :meth:`Fit.start_candidates`.
        """
        screen = self.learner.screen
        if not (screen and self.residual_form and isinstance(self.learner.gradient, ExactGradient)):
            start, note = self.start_weights()
            return self.parameters(start), note
        found, zero = self.start_candidates(), np.zeros_like(self.deltas)
        if not found:  # no init learner: the fit starts from weights_init (the restart may not)
            self.screened = {}
            return self.parameters(self.w0), ""
        self.screened = {name: (self.parameters(w), zero, None) for name, (w, value, _)
                         in found.items() if np.isfinite(value)}  # fmt: skip
        ended = {}
        for name, (w, value, scale) in self._screen_candidates(found):
            if not np.isfinite(value):
                continue
            self.deltas = np.zeros_like(self.deltas)
            try:
                theta, _, _ = self.least_squares(self.parameters(w), screen)
                loss = self.objective(self.weights(theta))
            except FitStopped as stop:  # this start fails; the others may not
                if stop.status is Status.STOPPED_BY_CALLBACK:
                    raise
                continue
            ended[name] = (theta, self.deltas.copy(), loss, value, scale)
            self.screened[name] = ended[name][:3]
            if not self.misses(theta):
                break  # this start explains the demonstrations to their noise: no better basin
        if not ended:  # every start failed: the fit says why from the best one
            self.deltas = np.zeros_like(self.deltas)
            return self.parameters(next(iter(found.values()))[0] if found else self.w0), ""
        name = min(ended, key=lambda k: ended[k][2])
        theta, self.deltas = ended[name][:2]
        self.screened[name] = None  # where the fit starts; the others: the restart's first
        listed = ", ".join(f"{k} x {v[4]:g}: {v[3]:.3e} -> {v[2]:.3e}" for k, v in ended.items())
        return theta, (f"started from {name} (lowest loss after {screen} evaluations from each "
                       f"start: {listed})")  # fmt: skip

    def _screen_candidates(self, found: dict):
        """The screen's candidates, then, lazily (once none of them ends near the noise), the
        restart's estimates (:meth:`~ioc.learn.dlm_rescue.Restart.screen_candidates`).
        """
        yield from found.items()
        if self.learner.restart is not None:
            for name, candidate in self.learner.restart.screen_candidates(self):
                self.screened[name] = (self.parameters(candidate[0]), self.deltas * 0, None)
                yield name, candidate

    def _tightenable(self, status: Status) -> bool:
        """Whether tighter inner solves may help (:func:`~ioc.learn.dlm_rescue.tighten`): the
        least squares converged on demonstrations less noisy than :data:`DOUBT_FLOOR`.
        """
        return (self.noise.states < DOUBT_FLOOR and self.residual_form
                and status is Status.CONVERGED and isinstance(self.learner.gradient, ExactGradient)
                and getattr(self.solver, "tol", None) is not None)  # fmt: skip

    def _noise_ratio(self, w: Array) -> float | None:
        """``sigma_x^2 / sigma_u^2`` of the plans' residuals at ``w``: the weight of the
        controls in the maximum-likelihood loss; None when the plans match the demonstrations
        to :data:`DOUBT_FLOOR` (nothing to weigh).
        """
        xs2 = us2 = nx = nu = 0.0
        for (_, record), demo in zip(self.plans(w), self.demos, strict=True):
            dx = np.array([self.space.difference(a, b)
                           for a, b in zip(demo.xs, record.xs, strict=True)])  # fmt: skip
            xs2, us2 = xs2 + float(np.sum(dx * dx)), us2 + float(np.sum((record.us - demo.us) ** 2))
            nx, nu = nx + dx.size, nu + record.us.size
        sx2, su2 = xs2 / nx, us2 / nu
        if max(sx2, su2) < DOUBT_FLOOR**2 or min(sx2, su2) <= 0:
            return None
        return float(np.clip(sx2 / su2, 1.0 / CONTROL_WEIGHT_RANGE, CONTROL_WEIGHT_RANGE))

    def _starts_note(self) -> str:
        how = "refined" if self.refine else "taken as exact"
        return f"starts {how} (the demonstrations are off their dynamics by {self.defects:.1e} RMS)"

    def doubts(self, w: Array, records: list[PlanRecord]) -> list[str]:
        out = super().doubts(w, records)
        unconverged = sum(not r.converged for r in records)
        if unconverged:
            out.append(f"{unconverged} of {len(records)} final plans did not converge")
        if self.standard_errors is not None:
            names = [self.template.cost.names[k] for k in self.free]
            out.append(imprecise(names, self.standard_errors[self.free]))
        return [doubt for doubt in out if doubt]

    def final_plans(self, w: Array) -> list[PlanRecord]:
        return [record for _, record in self.plans(w)]

    def _bounds(self):
        bounds = self.theta_bounds(len(self.free))
        if bounds is None:
            return -np.inf, np.inf
        return bounds[:, 0], bounds[:, 1]

    def trial_residuals(self, theta: Array) -> Array:
        """The residuals at a trial point of the least squares; infinite where an inner solve
        diverges or does not converge, or where a step the trust region would take (a lower
        loss) reaches a plan that is no strict local minimum (a saddle of the inner problem,
        where the solution sensitivity is undefined), which the trust region treats as a failed
        step (it shrinks and tries again). At the first point they are what they are: the
        Jacobian there then stops the fit and says why.
        """
        self._set_starts(theta)
        w = self.weights(theta)
        first = self._size is None
        try:
            solved = self.plans(w)
        except FitStopped:
            if first:
                raise
            solved = None
        if not first and (solved is None or not all(r.converged for _, r in solved)):
            self.rejected += 1
            return np.full(self._size, np.inf)
        residuals = self.residuals(w)
        self._size = residuals.size
        if not first and 0.5 * residuals @ residuals < self._accepted:
            if any(block.error for block in self._sensitivities(w)):
                self.rejected += 1
                return np.full(self._size, np.inf)
        return residuals

    def least_squares(self, theta0: Array, evaluations: int | None = None):
        """Bounded trust-region least squares from ``theta0`` (at most ``evaluations`` batches
        of plans, ``max_iter`` by default): the parameters, status and message.
        """
        fun, self._size, self._accepted = self.trial_residuals, None, np.inf

        def jac(theta):
            self._set_starts(theta)
            w = self.weights(theta)
            J = self.residual_jacobian(w)
            J[:, : len(self.free)] = self.chain(w, J[:, : len(self.free)])
            f = fun(theta)
            self._accepted = 0.5 * f @ f
            self.record_theta(theta, float(np.linalg.norm(J.T @ f)))
            return J

        lower, upper = self._bounds()
        theta0 = np.clip(theta0, lower, upper)
        if self.refine:  # the start corrections are free, unbounded parameters
            n = self.deltas.size
            theta0 = np.concatenate((theta0, self.deltas.ravel()))
            lower = np.concatenate((np.broadcast_to(lower, len(self.free)),
                                    np.full(n, -np.inf)))  # fmt: skip
            upper = np.concatenate((np.broadcast_to(upper, len(self.free)),
                                    np.full(n, np.inf)))  # fmt: skip
        learner = self.learner
        self.ftol = max(learner.tol, STOP_OFFSET**2 / max(fun(theta0).size - theta0.size, 1))
        self._size = None  # SciPy's first call is still the first point (cached)
        out = scipy.optimize.least_squares(
            fun, theta0, jac=jac, bounds=(lower, upper), method="trf", x_scale="jac",
            ftol=self.ftol, xtol=learner.tol, gtol=learner.tol,
            max_nfev=evaluations or learner.max_iter,
        )  # fmt: skip
        self._set_starts(out.x)
        self._precision(out)
        status = Status.CONVERGED if out.status > 0 else Status.MAX_ITER
        message = f"least squares: {out.message}"
        if self.rejected:
            message += (f" ({self.rejected} trial steps rejected: an inner solve diverged, did "
                        "not converge or reached no strict local minimum)")  # fmt: skip
        return out.x[: len(self.free)], status, message

    def _precision(self, out) -> None:
        """The weights' standard errors at the least-squares solution ``out``
        (:mod:`ioc.learn.precision`), relative, in :attr:`standard_errors`.
        """
        n = len(self.free)
        errors, self.sigma = gauss_newton_errors(out.jac, out.fun, n)
        if not self.log:  # the parameters are the weights themselves
            errors = errors / np.abs(out.x[:n])
        self.standard_errors = np.zeros(len(self.w0))
        self.standard_errors[self.free] = errors

    def _set_starts(self, theta: Array) -> None:
        if self.refine:
            self.deltas = theta[len(self.free) :].reshape(self.deltas.shape).copy()

    def lbfgs(self, theta0: Array, route) -> tuple[Array, Status, str]:
        def fun(theta):
            w = self.weights(theta)
            return self.objective(w), self.chain(w, route.gradient(self, w)[self.free])

        def record(theta):
            self.record_theta(theta, float(np.linalg.norm(fun(theta)[1])))

        lower, upper = self._bounds()
        bounds = list(zip(np.broadcast_to(lower, theta0.shape),
                          np.broadcast_to(upper, theta0.shape), strict=True))  # fmt: skip
        learner = self.learner
        out = scipy.optimize.minimize(
            fun, theta0, jac=True, method="L-BFGS-B", bounds=bounds, callback=record,
            options={"maxiter": learner.max_iter, "ftol": learner.tol, "gtol": learner.tol},
        )  # fmt: skip
        return out.x, lbfgs_status(out), f"L-BFGS-B: {out.message}"


class DirectLossMinimization(BaseLearner):
    """Learns cost weights by minimising the imitation loss of the plans (Doerr et al. 2015).

    Args:
        solver: Inner optimal-control solver (e.g. ``ILQR(max_iter=200)``); its tolerance
            bounds the accuracy of the gradients.
        loss: ``loss(problem, demo_trajectory) -> loss object`` (see :mod:`ioc.costs.imitation`),
            a function of its arguments (it is called for every inner task, maybe on a worker).
            By default (None) the states and the controls, the controls weighted by the ratio
            of the state and control noise variances that the residuals show (the
            maximum-likelihood loss of demonstrations with white noise; see the module
            docstring); :func:`trajectory_loss` for the states alone.
        gradient: :class:`ExactGradient` (default), :class:`PerturbationGradient` or
            :class:`BlackBox` (see the module docstring).
        fixed: Index or name of the weight held at its initial value (fixes the scale); the last
            feature by default.
        nonnegative: Keep the weights positive, through their logarithms, within
            :data:`ioc.learn.fit.WEIGHT_RANGE` of the fixed weight (without it the weights are
            free).
        max_iter: Outer iterations (least-squares/L-BFGS iterations, CMA-ES generations).
        tol: Relative tolerance of the outer optimiser on the loss and the weights (the least
            squares' loss tolerance is at least :data:`STOP_OFFSET`'s).
        refine_starts: Also estimate each demonstration's start state (errors in variables): a
            noisy recorded start otherwise biases the weights, since every plan starts from it.
            Needs the exact gradient and a residual-form loss; the plans in the result start
            from the refined states. None (default): refine when the demonstrations are off
            their dynamics (:data:`REFINE_ABOVE`); the message says which.
        warm_start: Initial controls of the inner solves: :class:`DemoControls` (default) or
            :class:`PreviousPlan` (see the module docstring).
        init: A learner whose estimate may start the fit (:meth:`ioc.learn.fit.Fit.start_weights`):
            :class:`~ioc.learn.inverse_kkt.InverseKKT` by default; None starts from
            ``weights_init``.
        screen: Evaluations of a short run from each candidate start (``w0``, the ``init``
            estimate) before the fit goes on from the lowest (:data:`SCREEN`); 0: none.
        restart: What a screened fit whose plans end far above the noise tries next
            (:class:`~ioc.learn.dlm_rescue.Restart`: the other candidates, the max-margin
            estimate, perturbations); None: nothing.
        verbose: 0 silent, 1 a summary line, 2 a line per iteration (never reaches the solver).

    The result's ``doubts`` (and message) say when it is not to be trusted: the plans miss the
    demonstrations by far more than their noise (:data:`ioc.learn.fit.DOUBT_RATIO`), a weight at
    an end of its range, final plans that did not converge, a weight whose standard error exceeds
    :data:`ioc.learn.precision.PRECISION_BAR`. With a loss in residual form the result has the
    weights' standard errors (``standard_errors``, :mod:`ioc.learn.precision`).
    """

    name = "dlm"
    Run = _Run

    def __init__(
        self,
        solver,
        *,
        loss: Callable | None = None,
        gradient=None,
        fixed: int | str = -1,
        nonnegative: bool = True,
        max_iter: int = 100,
        tol: float = 1e-10,
        refine_starts: bool | None = None,
        warm_start=None,
        init=DEFAULT_INIT,
        screen: int = SCREEN,
        restart: Restart | None = DEFAULT_RESTART,
        verbose: int = 0,
    ) -> None:
        self.solver, self.loss = solver, loss
        self.gradient = ExactGradient() if gradient is None else gradient
        if not callable(getattr(self.gradient, "minimise", None)):
            raise TypeError(
                "gradient must be ExactGradient(), PerturbationGradient(epsilon) or "
                f"BlackBox(sigma, population, seed); got {gradient!r}"
            )
        self.warm_start = DemoControls() if warm_start is None else warm_start
        if not callable(getattr(self.warm_start, "warm_starts", None)):
            raise TypeError(f"warm_start must be DemoControls() or PreviousPlan(); got {warm_start!r}")
        self.fixed, self.nonnegative = fixed, bool(nonnegative)
        self.max_iter, self.tol = iteration_limit(max_iter), float(tol)
        self.refine_starts = None if refine_starts is None else bool(refine_starts)
        self.init, self.verbose = init, int(verbose)
        if int(screen) < 0:
            raise ValueError(f"screen must be >= 0 evaluations; got {screen}")
        self.screen = int(screen)
        if restart is not None and not callable(getattr(restart, "rescue", None)):
            raise TypeError(f"restart must be Restart(...) or None; got {restart!r}")
        self.restart = restart

    def evaluate(self, demos, template: Problem, weights) -> tuple[float, Array]:
        """The objective ``F(w)`` and its gradient with respect to all weights, by this route.

        Args:
            demos: As in :meth:`fit`.
            template: As in :meth:`fit`.
            weights: Weights (n_features,).

        Returns:
            ``F(w)`` and ``dF/dw`` (n_features,): exact (:class:`ExactGradient` and
            :class:`BlackBox`) or the direct-loss estimate (:class:`PerturbationGradient`).

        Raises:
            ValueError: If an inner solve diverges or does not converge.
        """
        run = self.Run(self, demos, template, weights, None, None)
        try:
            g = self.gradient.gradient(run, run.w0)
        except FitStopped as stop:
            raise ValueError(stop.message) from None
        return run.objective(run.w0), g

    def precision(self, demos, template: Problem, weights, noise: float) -> Precision:
        """How precisely demonstrations like ``demos`` would determine the weights if they were
        recorded with white noise ``noise`` on every state coordinate and control (what
        ``ioc generate --noise`` adds): an experiment's design, or a benchmark's bound.

        ``demos`` are the exact optima under ``weights``. The result is the first-order
        covariance of the log-weights of this learner's estimate (the Gauss-Newton one of
        :mod:`ioc.learn.precision` at the noise given, not at the residuals'), with the starts
        refined unless ``refine_starts`` is False. With this loss the estimate is the maximum
        likelihood one of that noise, so the covariance is also the Cramer-Rao bound of any
        unbiased estimator from such data.

        Raises:
            ValueError: If ``noise`` is negative, or a plan at ``weights`` is no strict local
                minimum (the sensitivity is undefined) or does not converge.
        """
        noise = float(noise)
        if not noise >= 0:
            raise ValueError(f"noise must be a non-negative standard deviation; got {noise!r}")
        learner = copy.copy(self)
        learner.refine_starts = noise > 0 and self.refine_starts is not False
        run = self.Run(learner, demos, template, weights, None, None)
        w, n = run.w0, len(run.free)
        try:
            J = run.residual_jacobian(w)
        except FitStopped as stop:
            raise ValueError(stop.message) from None
        J[:, :n] = J[:, :n] * w[run.free]  # with respect to the log-weights
        names = run.template.cost.names
        return Precision(names, run.free, noise**2 * covariance(J, n))

    def __repr__(self) -> str:
        return f"DirectLossMinimization(gradient={self.gradient!r}, max_iter={self.max_iter})"
