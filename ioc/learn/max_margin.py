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

The two methods (option ``method``, a strategy object):

- :class:`Subgradient`: projected subgradient descent with the step schedule ``r / sqrt(t)`` of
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
- :class:`ConstraintGeneration`: cutting planes. The augmented plans collected so far (their
  feature counts and losses) define the quadratic program

      min_{w >= 0, zeta >= 0}  (lambda / 2) |w|^2 + (1 / M) sum_i zeta_i
      s.t.  w . (Phi(xi_ij) - Phi_i) >= margin L_i(xi_ij) - zeta_i  for every collected xi_ij,

  solved with CasADi's ``conic`` interface (:data:`QP_PLUGINS`); each iteration re-plans at the
  QP's solution and adds every plan that violates its demonstration's constraint by more than
  its ``tol`` beyond the QP's slack. When none does, the QP value is within ``tol`` of ``c(w)``:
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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ioc.costs import CostDerivatives
from ioc.costs.imitation import BoundedLoss, TrajectoryLoss
from ioc.learn.base import FitStopped, Status, iteration_limit
from ioc.learn.fit import BaseLearner, Fit, finite_counts
from ioc.learn.inner import PlanRecord
from ioc.solvers import Problem
from ioc.types import Array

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


@dataclass(frozen=True)
class Subgradient:
    """Projected subgradient descent with Ratliff et al.'s ``r / sqrt(t)`` steps, scale-free
    (module docstring).

    Args:
        step: ``r`` of the steps ``alpha_t = r |c w_s| / sqrt(t)``, a fraction of the scaled
            weights.
    """

    step: float = 0.1

    def __post_init__(self) -> None:
        if not self.step > 0:
            raise ValueError(f"step must be positive; got {self.step}")

    def minimise(self, run: _Run) -> tuple[Status, str]:
        """The scale search, then the subgradient steps; the best iterate is kept."""
        learner = run.learner
        # Steps are taken in the coordinates w_k c_k, c_k the mean demonstrated count of feature
        # k (each feature's share of the demonstrations' cost): the raw subgradient is dominated
        # by the features with the largest counts (the control effort, here).
        c = np.abs(run.demo_counts).mean(axis=0)
        c = np.where(c > 0, c, c[c > 0].mean() if np.any(c > 0) else 1.0)
        ev = run.scale_search(run.w0)
        scale = self.step * np.linalg.norm(c * ev.w)
        for t in range(1, learner.max_iter - len(run.history) + 1):
            direction = ev.gradient / c
            w = np.maximum(ev.w - scale / np.sqrt(t) * direction / np.linalg.norm(direction) / c, 0)
            if not np.any(w):
                raise FitStopped(
                    Status.NUMERICAL_ERROR,
                    f"the projected step made every weight zero at iteration {t}; reduce step",
                )
            ev = run.evaluate_iteration(w)
        best = 1 + min(range(len(run.history)), key=lambda k: run.history[k].loss)
        return Status.MAX_ITER, (
            f"subgradient: best objective {run.best.objective:.6e} at evaluation {best} of "
            f"{len(run.history)} (the scale search's included)"
        )


@dataclass(frozen=True)
class ConstraintGeneration:
    """Cutting planes: a QP over the augmented plans collected so far (module docstring).

    Args:
        tol: Stop when no augmented plan violates its constraint by more than this
            (objective units).
        qp_plugin: CasADi ``conic`` plugin; by default the available plugins of
            :data:`QP_PLUGINS`, each tried after the previous one fails.

    Raises:
        ValueError: If ``tol`` is negative or the plugin is not available.
    """

    tol: float = 1e-6
    qp_plugin: str | None = None

    def __post_init__(self) -> None:
        if not self.tol >= 0:
            raise ValueError(f"tol must be >= 0; got {self.tol}")
        _qp_plugins(self.qp_plugin)

    def minimise(self, run: _Run) -> tuple[Status, str]:
        """QP rounds until no new plan violates its constraint."""
        learner, plugins = run.learner, _qp_plugins(self.qp_plugin)
        M = len(run.demos)
        ev = run.evaluate_iteration(run.w0)
        # The collected plans: counts Phi(xi_ij) (J, K), losses L_i(xi_ij) (J,), demo i (J,).
        counts, losses, demo = ev.counts, ev.losses, np.arange(M)
        while len(run.history) < learner.max_iter:
            w, zeta_qp, value = _solve_qp(
                counts - run.demo_counts[demo], learner.margin * losses, demo, M, learner.reg,
                plugins,
            )  # fmt: skip
            if not np.any(w > 0):
                raise FitStopped(
                    Status.NUMERICAL_ERROR,
                    "the QP gave all-zero weights; increase margin or decrease reg",
                )
            ev = run.evaluate_iteration(w)
            new = np.flatnonzero(ev.violation > zeta_qp + self.tol)
            if new.size == 0:
                return Status.CONVERGED, (
                    f"constraint generation: no plan violates its constraint by more than "
                    f"tol = {self.tol:g}; QP value {value:.6e}, objective {ev.objective:.6e}"
                )
            counts = np.concatenate((counts, ev.counts[new]))
            losses = np.concatenate((losses, ev.losses[new]))
            demo = np.concatenate((demo, new))
        return Status.MAX_ITER, (
            f"constraint generation: {len(demo)} constraints after {learner.max_iter} "
            f"iterations; objective {ev.objective:.6e}"
        )


class _Evaluation:
    """The loss-augmented plans at one ``w``: counts (M, K), losses (M,), slacks, c, g."""

    def __init__(self, run: _Run, w: Array, counts: Array, losses: Array) -> None:
        self.w, self.counts, self.losses = w, counts, losses
        margin, reg = run.learner.margin, run.learner.reg
        # w . Phi_i - (w . Phi(xi~_i) - margin L_i(xi~_i)): the most violated constraint found
        self.violation = (run.demo_counts - counts) @ w + margin * losses
        self.zeta = np.maximum(self.violation, 0.0)
        self.objective = float(0.5 * reg * w @ w + self.zeta.mean())
        active = self.zeta > 0
        hinge = (run.demo_counts[active] - counts[active]).sum(axis=0)
        self.gradient = reg * w + hinge / len(losses)


class _Run(Fit):
    """One max-margin fit: demonstrated counts, warm starts, the best evaluation."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        features = self.template.cost.features
        self.demo_counts = np.array([features.counts(d.xs, d.us) for d in self.demos])
        self.warm = [d.us for d in self.demos]
        self.best: _Evaluation | None = None

    def evaluate(self, w: Array) -> _Evaluation:
        """Loss-augmented plans at ``w`` (the most violated constraints)."""
        K = len(w)
        records = self.solve_plans(w, loss=self.learner.loss, us_init=list(self.warm),
                                   augment=_Gain, augment_weight=self.learner.margin)  # fmt: skip
        self.warm = [r.us for r in records]
        counts = np.array([r.counts for r in records])
        return _Evaluation(self, w, counts[:, :K], -counts[:, K])

    def evaluate_iteration(self, w: Array) -> _Evaluation:
        """One outer iteration: the augmented plans at ``w``, recorded, and the best kept."""
        ev = self.evaluate(w)
        if self.best is None or ev.objective < self.best.objective:
            self.best = ev
        self.record(ev.w.copy(), ev.objective, float(np.linalg.norm(ev.gradient)))
        return ev

    def scale_search(self, w: Array) -> _Evaluation:
        """The best multiple ``s w`` (``c(s w)`` is convex in ``s``), each trial an iteration.

        Brackets the minimum by factors of ``SCALE_FACTOR`` from ``s = 1``, then narrows the
        bracket by golden sections in ``log s``; uses at most ``SCALE_SEARCH`` evaluations.
        """
        budget = min(SCALE_SEARCH, self.learner.max_iter)
        log_s = {0.0: self.evaluate_iteration(w)}

        def value(x: float) -> float:
            if x not in log_s:
                log_s[x] = self.evaluate_iteration(np.exp(x) * w)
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

    def learn(self) -> tuple[Array, Status, str]:
        finite_counts(self.demo_counts)
        status, message = self.learner.method.minimise(self)
        return self._best_weights(), status, self._with_slacks(message)

    def stopped(self, stop: FitStopped) -> tuple[Array, Status, str]:
        return self._best_weights(), stop.status, self._with_slacks(stop.message)

    def _best_weights(self) -> Array:
        return self.w0 if self.best is None else self.best.w

    def _with_slacks(self, message: str) -> str:
        zeta = np.full(len(self.demos), np.nan) if self.best is None else self.best.zeta
        return f"{message}; slacks at the returned weights: max {zeta.max():.3e}"

    def final_plans(self, w: Array) -> list[PlanRecord]:
        return self.solve_plans(w, loss=self.learner.loss, **self.around_demos())


class MaxMarginPlanning(BaseLearner):
    """Learns cost weights by maximum margin planning (Ratliff, Bagnell & Zinkevich 2006).

    Args:
        solver: Inner optimal-control solver (e.g. ``ILQR(max_iter=200)``) for the
            loss-augmented and the final plans.
        loss: ``loss(problem, demo_trajectory) -> loss feature`` (see :mod:`ioc.costs.imitation`),
            a function of its arguments (called for every inner task, maybe on a worker); it
            must be bounded per step; :func:`bounded_trajectory_loss` by default.
        margin: Multiplier of the loss in the margin constraints (> 0).
        reg: ``lambda``, the weight of ``|w|^2 / 2`` (> 0).
        max_iter: Outer iterations, each one evaluation of the objective (one augmented solve
            per demonstration): the scale search and the subgradient steps, or the QP rounds.
        method: :class:`Subgradient` (default) or :class:`ConstraintGeneration` (see the module
            docstring).
        verbose: 0 silent, 1 a summary line, 2 a line per iteration (never reaches the solver).

    Raises:
        ValueError: On a non-positive option.
    """

    name = "max_margin"
    Run = _Run

    def __init__(
        self,
        solver,
        *,
        loss: Callable = bounded_trajectory_loss,
        margin: float = 1.0,
        reg: float = 1e-3,
        max_iter: int = 100,
        method=None,
        verbose: int = 0,
    ) -> None:
        self.method = Subgradient() if method is None else method
        if not callable(getattr(self.method, "minimise", None)):
            raise TypeError(
                f"method must be Subgradient() or ConstraintGeneration(); got {method!r}"
            )
        for name, value in (("margin", margin), ("reg", reg)):
            if not value > 0:
                raise ValueError(f"{name} must be positive; got {value}")
        self.solver, self.loss = solver, loss
        self.margin, self.reg = float(margin), float(reg)
        self.max_iter, self.verbose = iteration_limit(max_iter), int(verbose)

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
        run = self.Run(self, demos, template, weights, None, None)
        return run.evaluate(run.w0).zeta

    def __repr__(self) -> str:
        return (
            f"MaxMarginPlanning(method={self.method!r}, margin={self.margin}, reg={self.reg}, "
            f"max_iter={self.max_iter})"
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
