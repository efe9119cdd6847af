"""Maximum margin planning: weights under which every demonstration wins by a margin.

Ratliff, Bagnell & Zinkevich, "Maximum margin planning", ICML 2006. Planning minimises cost, so
each demonstration ``xi_i`` (feature counts ``Phi_i``, start ``x0_i``, ``i = 1..M``) must cost
less than every other trajectory ``xi`` from its start by ``margin * L_i(xi)``, up to a slack
``zeta_i`` (suboptimal or inconsistent demonstrations):

    min_{w >= 0}  c(w) = (lambda / 2) |w|^2 + (1 / M) sum_i zeta_i(w),
    zeta_i(w) = max(0, w . Phi_i - min_xi [w . Phi(xi) - margin L_i(xi)]).

The inner minimum is the *loss-augmented* plan ``xi~_i = argmin_xi w . Phi(xi) - margin L_i(xi)``
(the most violated constraint), solved by the inner solver on the template's features plus
``-L_i`` as one more feature of weight ``margin``, from the demonstration's start and
warm-started from the previous augmented plan of the same demonstration (the demonstration's
controls at first). The default loss is bounded per step (:func:`bounded_trajectory_loss`) so
that the augmented problem stays bounded below. The solver finds a local minimum: ``zeta_i``
is the violation of the most violated constraint it reaches, and the margin is enforced
against the plans near the demonstrations, not globally.

The two methods (option ``method``):

- ``"subgradient"``: projected subgradient descent with the step schedule ``r / sqrt(t)`` of
  Ratliff et al., on ``g = lambda w + (1 / M) sum_{i: zeta_i > 0} (Phi_i - Phi(xi~_i))``.
  Two changes of coordinates make ``r`` (option ``step``) scale-free: (a) the first
  ``SCALE_SEARCH`` iterations search the best multiple ``s w_init`` (``c`` is convex along the
  ray; ``lambda`` and the margin fix the scale, ``weights_init`` only the direction), and (b)
  the steps are taken in the coordinates ``w_k c_k``, ``c_k`` the mean demonstrated count of
  feature ``k``, with the normalised subgradient:

      u = g / c,   w <- max(0, w - alpha_t u / (|u| c)),   alpha_t = step |c w_s| / sqrt(t),

  ``w_s`` the result of the scale search. Without (b) the counts' scales (a control-effort count
  is 100x a joint-error count on the two-link arm) make the raw subgradient bounce the small
  weights between 0 and many times their value. The best iterate (lowest ``c``) is returned;
  there is no optimality certificate, so the run ends with ``Status.MAX_ITER``.
- ``"constraint_generation"``: cutting planes. The augmented plans collected so far (their
  feature counts and losses) define the quadratic program

      min_{w >= 0, zeta >= 0}  (lambda / 2) |w|^2 + (1 / M) sum_i zeta_i
      s.t.  w . (Phi(xi_ij) - Phi_i) >= margin L_i(xi_ij) - zeta_i  for every collected xi_ij,

  solved with CasADi's ``conic`` interface (:data:`QP_PLUGINS`); each iteration re-plans at the
  QP's solution and adds every plan that violates its demonstration's constraint by more than
  ``tol`` beyond the QP's slack. When none does, the QP value is within ``tol`` of ``c(w)``:
  ``Status.CONVERGED``. The first iteration plans at ``weights_init``.

An iteration is one evaluation of ``c`` (one augmented solve per demonstration); ``history``
holds ``c`` as ``loss``. The weights are not normalised: ``margin`` and ``lambda`` fix their
scale (the learned direction depends on ``lambda * margin`` only; the scale is proportional to
``margin``).

CasADi is imported (lazily) only by constraint generation, which the layering of ``learn``
otherwise keeps free of it.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable

import numpy as np

from ioc.costs import CostDerivatives
from ioc.learn.base import (
    FitStopped,
    LearnIterationInfo,
    LearnResult,
    Status,
    demo_problems,
    notify,
    open_journal,
    record_iteration,
    template_problem,
)
from ioc.learn.inner import Runner, finite, learn_result, plan, tasks_for
from ioc.learn.losses import BoundedLoss, TrajectoryLoss
from ioc.solvers import Problem
from ioc.types import Array, as_vector

METHODS = ("subgradient", "constraint_generation")
QP_PLUGINS = ("proxqp", "ipqp", "qpoases", "osqp", "qrqp")
"""CasADi ``conic`` plugins tried in this order (the next after a failure) by default.

Measured on 105 QPs (up to 240 constraints) of the two-link arm tests, against ``qpoases``:
``proxqp`` (eps_abs 1e-8) agrees to 1e-8 within 60 ms a QP, and in one run hit its iteration
limit once; ``ipqp`` (CasADi's interior point method) agrees to 2e-8 within 3 ms but fails on
some QPs with nearly parallel constraints, logging warnings; ``qpoases`` is exact and fast but
prints its copyright notice to stdout whenever a solver is built (once per QP); ``osqp`` missed
1e-9 on 14 of 36 QPs even with 10^6 iterations and ``qrqp`` failed on 33 of 36 (singular KKT
systems: the slacks carry no curvature)."""
SCALE_SEARCH = 10
"""Evaluations of the subgradient method's initial search for the scale of ``weights_init``."""
SCALE_FACTOR = 4.0
"""Factor between the scales tried while bracketing the best scale."""
LOSS_SIGMA = 0.3
"""Saturation distance of the default loss in the state's tangent units (rad, rad/s): a knot
0.3 away from the demonstration costs 63 % of the per-step maximum of 1.

On the two-link arm (five demonstrations, margin 1, lambda 1e-3) sigma = 0.3 leaves the optimum
nearly separable (slacks <= 0.3 of a loss bounded by 36 per demonstration) and subgradient descent
reaches cosine > 0.9999 with the true weights in 100 iterations. With sigma = 0.1 no moderate
scale separates the demonstrations (optimal slacks ~ 20): the optimum is still in the true
direction (constraint generation: cosine 0.9987-0.9997), but subgradient descent stalls at
cosine 0.976-0.996 and the augmented solves take longer."""


def bounded_trajectory_loss(problem: Problem, demo, *, sigma: float = LOSS_SIGMA) -> BoundedLoss:
    """The default loss: ``sum_t (1 - exp(-|x_t (-) xd_t|^2 / sigma^2))`` over every knot.

    Use ``functools.partial(bounded_trajectory_loss, sigma=...)`` for another scale.
    """
    return BoundedLoss(TrajectoryLoss(problem.dynamics.space, demo.xs), sigma)


class _Gain:
    """The negated loss ``-L`` as a feature of the loss-augmented cost.

    For a :class:`BoundedLoss` ``l_t = m_t (1 - e_t)`` the Hessian is the exact one given the
    inner loss's Gauss-Newton Hessian, ``-H_t + g_t g_t' / (m_t - l_t)`` with ``H_t`` and ``g_t``
    the bounded loss's Hessian (its positive part) and gradient at knot ``t``: the inner solver's
    regularisation handles its indefiniteness. Measured on the two-link arm, this takes 2-10x
    fewer iterations than negating the positive part alone, or dropping the loss's curvature.
    For other losses it is the negation of the Hessian they report.
    """

    def __init__(self, loss) -> None:
        self.loss = loss
        self.name = f"negated_{loss.name}"
        self.requirements = getattr(loss, "requirements", ())

    def values(self, xs: Array, us: Array, cache=None) -> Array:
        """Per-knot values of ``-L`` (T + 1,)."""
        return -self.loss.values(xs, us, cache)

    def derivatives(self, xs: Array, us: Array, cache=None) -> CostDerivatives:
        """Derivatives of ``-L``."""
        d = self.loss.derivatives(xs, us, cache)
        out = CostDerivatives(-d.lx, -d.lu, -d.lxx, -d.lux, -d.luu)
        if isinstance(self.loss, BoundedLoss):
            room = self.loss.loss.mask - self.loss.values(xs, us, cache)  # m_t e_t
            k = np.divide(1.0, room, out=np.zeros_like(room), where=room > 1e-300)
            out.lxx[:] += k[:, None, None] * d.lx[:, :, None] * d.lx[:, None, :]
            out.lux[:] += k[:-1, None, None] * d.lu[:, :, None] * d.lx[:-1, None, :]
            out.luu[:] += k[:-1, None, None] * d.lu[:, :, None] * d.lu[:, None, :]
        return out


class MaxMarginPlanning:
    """Learns cost weights by maximum margin planning (Ratliff, Bagnell & Zinkevich 2006).

    Args:
        solver: Inner optimal-control solver (e.g. ``ILQR(max_iter=200)``) for the
            loss-augmented and the final plans.
        loss: ``loss(problem, demo_trajectory) -> loss feature`` (see :mod:`ioc.learn.losses`),
            a function of its arguments (called for every inner task, maybe on a worker); it
            must be bounded per step; :func:`bounded_trajectory_loss` by default.
        margin: Multiplier of the loss in the margin constraints (> 0).
        reg: ``lambda``, the weight of ``|w|^2 / 2`` (> 0).
        max_iter: Outer iterations, each one evaluation of the objective (one augmented solve
            per demonstration): the scale search and the subgradient steps, or the QP rounds.
        method: ``"subgradient"`` or ``"constraint_generation"`` (see the module docstring).
        step: ``r`` of the subgradient steps ``alpha_t = r |c w_s| / sqrt(t)``, a fraction of
            the scaled weights (see the module docstring).
        tol: Constraint generation stops when no augmented plan violates its constraint by
            more than this (objective units).
        qp_plugin: CasADi ``conic`` plugin for constraint generation; by default the available
            plugins of :data:`QP_PLUGINS`, each tried after the previous one fails.
        verbose: 0 silent, 1 a summary line, 2 a line per iteration (never reaches the solver).

    Raises:
        ValueError: On an unknown method or QP plugin, or a non-positive option.
    """

    def __init__(
        self,
        solver,
        *,
        loss: Callable = bounded_trajectory_loss,
        margin: float = 1.0,
        reg: float = 1e-3,
        max_iter: int = 100,
        method: str = "subgradient",
        step: float = 0.1,
        tol: float = 1e-6,
        qp_plugin: str | None = None,
        verbose: int = 0,
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}; got {method!r}")
        for name, value in (("margin", margin), ("reg", reg), ("step", step)):
            if not value > 0:
                raise ValueError(f"{name} must be positive; got {value}")
        if max_iter < 1:
            raise ValueError(f"max_iter must be >= 1; got {max_iter}")
        if tol < 0:
            raise ValueError(f"tol must be >= 0; got {tol}")
        self.solver, self.loss, self.method = solver, loss, method
        self.margin, self.reg, self.step = float(margin), float(reg), float(step)
        self.max_iter, self.tol, self.verbose = int(max_iter), float(tol), int(verbose)
        self.qp_plugin = qp_plugin
        self._qp_plugins = _qp_plugins(qp_plugin) if method == "constraint_generation" else ()

    def fit(
        self, demos, template: Problem, *, weights_init=None, callback=None, executor=None,
        checkpoint=None, resume: bool = False,
    ) -> LearnResult:  # fmt: skip
        """Fits the weights of ``template.cost`` to the demonstrations.

        Args:
            demos: Demonstrations on the template's time grid (``Trajectory`` objects, or
                objects with ``to_trajectory``), each from its own start.
            template: A problem with a ``LinearCost``, or a spec that builds one
                (:class:`ioc.app.specs.ProblemSpec`); each demonstration sets ``x0`` and the horizon.
            weights_init: Initial weights (n_features,), non-negative and not all zero; the
                template's when omitted.
            callback: Called with a :class:`LearnIterationInfo` (``loss`` is ``c(w)``) after
                each outer iteration; raising ``StopIteration`` ends the fit.
            executor: A ``concurrent.futures.Executor`` for the per-demonstration solves
                (``template`` must then be a spec); serial when None. The result does not
                depend on it.
            checkpoint: Folder of a checkpoint (:mod:`ioc.checkpoint`) written as the fit goes.
            resume: Continue the checkpoint in ``checkpoint``: the result equals the
                uninterrupted fit's.

        Returns:
            The :class:`LearnResult` at the best iterate; its ``demo_losses`` and ``plans`` come
            from plans with the learned cost (not loss-augmented).

        Raises:
            ShapeError: If a demonstration does not match the problem, or the weights' size.
            ValueError: If the weights are all zero or have a negative entry.
        """
        run = _Fit(self, demos, template, weights_init, callback, executor=executor,
                   checkpoint=checkpoint, resume=resume)  # fmt: skip
        result = run.run()
        if self.verbose >= 1:
            print(f"MaxMarginPlanning[{self.method}]: {result!r}")
        return result

    def slacks(self, demos, template: Problem, weights) -> Array:
        """The slacks ``zeta_i(w)`` at given weights: one loss-augmented solve per demonstration.

        Each augmented solve starts from the demonstration's controls.

        Args:
            demos: Demonstrations, as for :meth:`fit`.
            template: The template problem, as for :meth:`fit`.
            weights: Weights (n_features,).

        Returns:
            ``max(0, w . Phi_i - [w . Phi(xi~_i) - margin L_i(xi~_i)])`` per demonstration, (M,).
        """
        run = _Fit(self, demos, template, weights, None)
        return run.evaluate(run.w0).zeta

    def __repr__(self) -> str:
        return (
            f"MaxMarginPlanning(method={self.method!r}, margin={self.margin}, reg={self.reg}, "
            f"max_iter={self.max_iter})"
        )


class _Evaluation:
    """The loss-augmented plans at one ``w``: counts (M, K), losses (M,), slacks, c, g."""

    def __init__(self, fit: _Fit, w: Array, counts: Array, losses: Array) -> None:
        self.w, self.counts, self.losses = w, counts, losses
        margin, reg = fit.learner.margin, fit.learner.reg
        # w . Phi_i - (w . Phi(xi~_i) - margin L_i(xi~_i)): the most violated constraint found
        self.violation = (fit.demo_counts - counts) @ w + margin * losses
        self.zeta = np.maximum(self.violation, 0.0)
        self.objective = float(0.5 * reg * w @ w + self.zeta.mean())
        active = self.zeta > 0
        hinge = (fit.demo_counts[active] - counts[active]).sum(axis=0)
        self.gradient = reg * w + hinge / len(losses)


class _Fit:
    """State of one fit: per-demo problems and losses, warm starts, counters."""

    def __init__(self, learner, demos, template, weights_init, callback, *, executor=None,
                 checkpoint=None, resume=False) -> None:  # fmt: skip
        self.learner, self.callback = learner, callback
        self.source, self.template = template, template_problem(template, executor)
        features = self.template.cost.features
        K = len(self.template.cost.weights)
        w0 = self.template.cost.weights if weights_init is None else weights_init
        w0 = as_vector(w0, K, "weights_init")
        if not np.any(w0):
            raise ValueError("weights_init is all zeros; the cost would not define a plan")
        if np.any(w0 < 0):
            raise ValueError(f"weights_init has negative entries {w0}; expected w >= 0")
        self.w0 = w0
        self.demos = [d for _, d in demo_problems(self.template, demos)]
        self.demo_counts = np.array([features.counts(d.xs, d.us) for d in self.demos])
        self.warm = [d.us for d in self.demos]
        journal = open_journal(checkpoint, resume, learner, template, self.demos, w0)
        self.runner = Runner(executor, journal)
        self.history: list[LearnIterationInfo] = []

    def _plans(self, w: Array, us_init: list, **fields) -> list[dict]:
        tasks = tasks_for(self.source, self.learner.solver, self.demos, w,
                          loss=self.learner.loss, us_init=us_init, **fields)  # fmt: skip
        records = self.runner.map(plan, tasks)
        for i, record in enumerate(records):
            if not finite(record):
                raise FitStopped(
                    Status.NUMERICAL_ERROR, f"inner solve {i} diverged: {record['message']}"
                )
        return records

    def evaluate(self, w: Array) -> _Evaluation:
        """Loss-augmented plans at ``w`` (the most violated constraints)."""
        K = len(w)
        records = self._plans(w, list(self.warm), augment=_Gain,
                              augment_weight=self.learner.margin)  # fmt: skip
        self.warm = [r["us"] for r in records]
        counts = np.array([r["counts"] for r in records])
        return _Evaluation(self, w, counts[:, :K], -counts[:, K])

    def record(self, ev: _Evaluation) -> None:
        info = LearnIterationInfo(
            len(self.history) + 1, ev.w.copy(), ev.objective, float(np.linalg.norm(ev.gradient))
        )
        self.history.append(info)
        if self.learner.verbose >= 2:
            print(
                f"{info.iteration:4d} objective {info.loss:.6e} |g| {info.grad_norm:.3e} "
                f"max slack {ev.zeta.max():.3e} w {ev.w}"
            )
        record_iteration(self.runner.journal, info)
        notify(self.callback, info)

    def run(self) -> LearnResult:
        start = time.perf_counter()
        self.best = None
        try:
            if self.learner.method == "subgradient":
                status, message = self._subgradient()
            else:
                status, message = self._constraint_generation()
        except FitStopped as stop:
            status, message = stop.status, stop.message
        if self.best is None:  # stopped before any evaluation finished
            w, zeta = self.w0, np.full(len(self.demos), np.nan)
        else:
            w, zeta = self.best.w, self.best.zeta
        message = f"{message}; slacks at the returned weights: max {zeta.max():.3e}"
        return learn_result(
            self, w, status, message, lambda: self._plans(w, [d.us for d in self.demos]), start
        )

    def _evaluate_iteration(self, w: Array) -> _Evaluation:
        """One outer iteration: the augmented plans at ``w``, recorded, and the best kept."""
        ev = self.evaluate(w)
        if self.best is None or ev.objective < self.best.objective:
            self.best = ev
        self.record(ev)
        return ev

    def _scale_search(self, w: Array) -> _Evaluation:
        """The best multiple ``s w`` (``c(s w)`` is convex in ``s``), each trial an iteration.

        Brackets the minimum by factors of ``SCALE_FACTOR`` from ``s = 1``, then narrows the
        bracket by golden sections in ``log s``; uses at most ``SCALE_SEARCH`` evaluations.
        """
        budget = min(SCALE_SEARCH, self.learner.max_iter)
        log_s = {0.0: self._evaluate_iteration(w)}

        def value(x: float) -> float:
            if x not in log_s:
                log_s[x] = self._evaluate_iteration(np.exp(x) * w)
            return log_s[x].objective

        step = np.log(SCALE_FACTOR)
        if value(step) > value(0.0):
            step = -step
        lo, mid, hi = -step, 0.0, step  # bracket: value(mid) <= value(lo), value(hi)
        while len(log_s) < budget and value(hi) < value(mid):
            lo, mid, hi = mid, hi, hi + step
        lo, hi = min(lo, hi), max(lo, hi)
        ratio = (np.sqrt(5.0) - 1.0) / 2.0
        while len(log_s) < budget:
            a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
            if value(a) < value(b):
                hi = b
            else:
                lo = a
        return min(log_s.values(), key=lambda ev: ev.objective)

    def _subgradient(self) -> tuple[Status, str]:
        learner = self.learner
        # Steps are taken in the coordinates w_k c_k, c_k the mean demonstrated count of feature
        # k (each feature's share of the demonstrations' cost): the raw subgradient is dominated
        # by the features with the largest counts (the control effort, here).
        c = np.abs(self.demo_counts).mean(axis=0)
        c = np.where(c > 0, c, c[c > 0].mean() if np.any(c > 0) else 1.0)
        ev = self._scale_search(self.w0)
        scale = learner.step * np.linalg.norm(c * ev.w)
        for t in range(1, learner.max_iter - len(self.history) + 1):
            direction = ev.gradient / c
            w = np.maximum(ev.w - scale / np.sqrt(t) * direction / np.linalg.norm(direction) / c, 0)
            if not np.any(w):
                raise FitStopped(
                    Status.NUMERICAL_ERROR,
                    f"the projected step made every weight zero at iteration {t}; reduce step",
                )
            ev = self._evaluate_iteration(w)
        best = 1 + min(range(len(self.history)), key=lambda k: self.history[k].loss)
        return Status.MAX_ITER, (
            f"subgradient: best objective {self.best.objective:.6e} at iteration {best} of "
            f"{learner.max_iter}"
        )

    def _constraint_generation(self) -> tuple[Status, str]:
        learner = self.learner
        M = len(self.demos)
        ev = self._evaluate_iteration(self.w0)
        # The collected plans: counts Phi(xi_ij) (J, K), losses L_i(xi_ij) (J,), demo i (J,).
        counts, losses, demo = ev.counts, ev.losses, np.arange(M)
        while len(self.history) < learner.max_iter:
            w, zeta_qp, value = _solve_qp(
                counts - self.demo_counts[demo],
                learner.margin * losses,
                demo,
                M,
                learner.reg,
                learner._qp_plugins,
            )
            if not np.any(w > 0):
                raise FitStopped(
                    Status.NUMERICAL_ERROR,
                    "the QP gave all-zero weights; increase margin or decrease reg",
                )
            ev = self._evaluate_iteration(w)
            new = np.flatnonzero(ev.violation > zeta_qp + learner.tol)
            if new.size == 0:
                return Status.CONVERGED, (
                    f"constraint generation: no plan violates its constraint by more than "
                    f"tol = {learner.tol:g}; QP value {value:.6e}, objective {ev.objective:.6e}"
                )
            counts = np.concatenate((counts, ev.counts[new]))
            losses = np.concatenate((losses, ev.losses[new]))
            demo = np.concatenate((demo, new))
        return Status.MAX_ITER, (
            f"constraint generation: {len(demo)} constraints after {learner.max_iter} "
            f"iterations; objective {ev.objective:.6e}"
        )


@functools.cache
def _qp_plugins(name: str | None) -> tuple[str, ...]:
    import casadi

    if name is not None:
        if not casadi.has_conic(name):
            raise ValueError(f"qp_plugin {name!r} is not available in this CasADi build")
        return (name,)
    plugins = tuple(plugin for plugin in QP_PLUGINS if casadi.has_conic(plugin))
    if not plugins:
        raise ValueError(f"none of the QP plugins {QP_PLUGINS} is available in this CasADi build")
    return plugins


_QP_OPTIONS = {
    "ipqp": {"print_iter": False, "print_header": False, "print_info": False},
    "proxqp": {"proxqp": {"eps_abs": 1e-8, "max_iter": 10000}},
    "qpoases": {"printLevel": "none"},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {
        "osqp": {
            "verbose": False,
            "eps_abs": 1e-9,
            "eps_rel": 1e-9,
            "max_iter": 100000,
            "polish": True,
        }
    },
}


def _solve_qp(D: Array, b: Array, demo: Array, M: int, reg: float, plugins: tuple[str, ...]):
    """The constraint-generation QP over ``z = (w, zeta)``.

    Args:
        D: ``Phi(xi_ij) - Phi_i`` per collected plan (J, K).
        b: ``margin L_i(xi_ij)`` per collected plan (J,).
        demo: The demonstration ``i`` of each collected plan (J,).
        M: Number of demonstrations.
        reg: ``lambda``.
        plugins: CasADi ``conic`` plugins, each tried after the previous one fails.

    Returns:
        ``(w (K,), zeta (M,), optimal value)``.

    Raises:
        FitStopped: If every plugin fails.
    """
    import casadi

    J, K = D.shape
    H = casadi.DM(np.diag(np.concatenate((np.full(K, reg), np.zeros(M)))))
    g = np.concatenate((np.zeros(K), np.full(M, 1.0 / M)))
    A = np.zeros((J, K + M))
    A[:, :K] = D
    A[np.arange(J), K + demo] = 1.0
    A = casadi.DM(A)
    failures = []
    for plugin in plugins:
        options = {**_QP_OPTIONS.get(plugin, {}), "error_on_fail": False}
        solver = casadi.conic(
            "max_margin_qp", plugin, {"h": H.sparsity(), "a": A.sparsity()}, options
        )
        out = solver(h=H, g=g, a=A, lba=b, uba=np.inf, lbx=0.0, ubx=np.inf)
        stats = solver.stats()
        if stats["success"]:
            z = np.maximum(np.asarray(out["x"]).ravel(), 0.0)
            return z[:K], z[K:], float(out["cost"])
        failures.append(f"{plugin}: {stats.get('return_status', 'unknown status')}")
    raise FitStopped(Status.NUMERICAL_ERROR, f"the QP failed ({'; '.join(failures)})")
