"""Apprenticeship learning by feature matching, with the planner as the policy.

Feature expectations: ``mu_E`` is the mean over the demonstrations of the feature counts
``template.cost.features.counts(demo.xs, demo.us)``; a "policy" is the planner under weights
``w`` and ``mu(w)`` the mean counts of its plans from the demonstrations' starts (the inner
solver, warm-started per demonstration). A mixture of policies has the mixture of their ``mu``.

Sign convention: our features are *costs* (non-negative, e.g. squared errors) and the planner
*minimises* ``w . Phi``. The reward-form algorithms (Abbeel & Ng 2004; Syed & Schapire 2007;
Zahavy et al. 2020) ask a best response to *maximise* ``r . mu`` with ``r = mu_E - mu_bar``;
in cost form that is planning with the cost weights ``c = mu_bar - mu_E`` (the gradient of
``0.5 |mu_bar - mu_E|^2``): features where the current mixture costs more than the expert get
positive weight. A cost weight must be non-negative for the plan to be defined (a negative
weight on a squared error rewards diverging), so the planner is called with
``max(c, floor max(c))`` (:func:`_planner_weights`): the best response is exact when
``c >= 0`` and otherwise the best response within the non-negative class. The max-margin and
MWAL weights are non-negative by construction (their best responses are exact).

Scaling: every algorithm works in normalised features ``nu = mu / mu_E`` (componentwise, so the
expert is the vector of ones; the papers assume features scaled to [0, 1] and the projection
geometry depends on the scale). Planner weights in the original units are ``c / mu_E``;
returned weights are rescaled so that weight ``fixed`` equals its initial value.

Algorithms (one class each; ``epsilon`` is in normalised units):

- :class:`AbbeelNgProjection` (Abbeel & Ng, ICML 2004, section 3.1, projection method): the
  new ``mu_i`` is planned with ``c = mu_bar - mu_E``, then ``mu_bar`` moves to the orthogonal
  projection of ``mu_E`` onto the segment ``[mu_bar, mu_i]`` (the paper projects onto the line;
  clipping the step to [0, 1] keeps ``mu_bar`` a mixture). ``t = |mu_E - mu_bar|`` is therefore
  non-increasing; stop when ``t <= epsilon``.
- :class:`AbbeelNgMaxMargin` (section 3, max-margin method), cost form: the margin over the
  collected ``mu_j`` is ``t = max_{w >= 0, |w| <= 1} min_j w . (mu_j - mu_E)`` (the expert
  cheaper than every collected policy by ``t``), solved as the QP ``min |w|^2`` s.t.
  ``w . (mu_j - mu_E) >= 1``, ``w >= 0`` with CasADi ``conic`` (``t = 1 / |w|``; an infeasible
  QP is ``t = 0``). Adding a policy adds a constraint, so ``t`` is non-increasing; stop when
  ``t <= epsilon``. The mixture is the point of the collected hull closest to ``mu_E`` (a
  simplex QP, the paper's last step).
- :class:`MWAL` (Syed & Schapire, NIPS 2007, multiplicative weights): ``W`` on the simplex,
  best response planned with ``W / sum W``, then ``W_k <- W_k beta^G_k`` with ``beta = 1 / (1 +
  sqrt(2 ln K / N))`` (``N = max_iter`` iterations) and the gain ``G_k = (1 + a_k / bound) / 2``
  clipped to [0, 1], ``a_k = nu_E,k - nu_k`` the policy's advantage on cost ``k`` (positive when
  it is cheaper than the expert; ``nu_E = 1`` so ``a_k <= 1``). The mixture is uniform over the
  ``N`` policies. Objective: the game value ``max_k (nu_bar_k - 1)`` of the running mixture.
- :class:`FrankWolfeApprenticeship` (Zahavy, Cohen, Kaplan & Mansour, "Apprenticeship learning
  via Frank-Wolfe", AAAI 2020): Frank-Wolfe on ``0.5 |nu - nu_E|^2`` over the hull, oracle the
  planner with ``c = nu - nu_E``, exact line search; with ``away_steps=True`` the away-step
  variant (Guelat & Marcotte; Lacoste-Julien & Jaggi 2015): when moving away from the worst
  active vertex descends faster, step away from it (up to dropping it). Without away steps the
  iterates are exactly those of the projection method.

Results: ``fit`` returns a :class:`~ioc.learn.base.LearnResult` whose weights are those of the
single collected policy with ``mu`` closest to ``mu_E`` (normalised units) and whose plans and
losses are that policy's; ``fit_mixture`` returns a :class:`MixtureResult` holding that
``LearnResult`` plus the collected weights, their feature expectations, the mixture
coefficients and the per-iteration objective. ``history`` holds the objective (distance,
margin or game value) as ``loss``; ``grad_norm`` is NaN. An iteration is one best response
(one solve per demonstration).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ioc.learn.base import FitStopped, LearnResult, Status, iteration_limit
from ioc.learn.fit import BaseLearner, Fit, finite_counts, trajectory_loss
from ioc.learn.inner import PlanRecord
from ioc.solvers import Problem
from ioc.types import Array

FLOOR = 1e-3
"""Smallest planner weight relative to the largest: keeps every plan well posed."""
SCALE_FLOOR = 1e-12
"""Feature expectations below this (relative to the largest) are normalised by it instead."""
QP_PLUGINS = ("proxqp", "osqp", "qrqp", "qpoases")
"""CasADi ``conic`` plugins tried in order (the next after a failure)."""


@dataclass(frozen=True)
class MixtureResult:
    """An apprenticeship fit as a mixture of planners."""

    learn: LearnResult
    """The best single policy (``mu`` closest to ``mu_E``) as a ``LearnResult``."""
    weights: Array
    """Planner weights of every collected policy, original units (J, n_features)."""
    feature_expectations: Array
    """``mu`` of every collected policy (J, n_features)."""
    coefficients: Array
    """Mixture coefficients (J,), non-negative, summing to one."""
    expert: Array
    """``mu_E`` (n_features,)."""
    objective: Array
    """The algorithm's objective after each iteration (distance, margin or game value)."""

    @property
    def mixture_features(self) -> Array:
        """``mu`` of the mixture (n_features,)."""
        return self.coefficients @ self.feature_expectations

    def __repr__(self) -> str:
        return (
            f"MixtureResult({self.learn.status.name}, iterations={self.learn.iterations}, "
            f"policies={len(self.coefficients)}, objective={self.objective[-1]:.3e})"
        )


class _Run(Fit):
    """One apprenticeship fit: expert features, the collected policies."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        cost = self.template.cost
        self.expert = np.mean([cost.features.counts(d.xs, d.us) for d in self.demos], axis=0)
        self.scale = np.maximum(self.expert, SCALE_FLOOR * max(self.expert.max(), 1e-300))
        self.warm = [d.us for d in self.demos]
        self.weights: list[Array] = []
        self.nus: list[Array] = []
        self.records: list[list[PlanRecord]] = []
        self.coefficients = np.zeros(0)
        self.objective: list[float] = []

    def learn(self) -> tuple[Array, Status, str]:
        finite_counts(self.expert)
        status, message = self.learner._loop(self)
        return self.best_weights(), status, self._best_message(message)

    def stopped(self, stop: FitStopped) -> tuple[Array, Status, str]:
        if not self.nus:  # the first plan failed: no policy to report
            return self.w0.copy(), stop.status, f"{stop.message}; no policy was planned"
        return self.best_weights(), stop.status, self._best_message(stop.message)

    def respond(self, c: Array) -> Array:
        """Plans with normalised cost direction ``c``; stores and returns the policy's ``nu``."""
        w = _planner_weights(c, self.learner.floor) / self.scale
        w *= np.linalg.norm(self.w0) / np.linalg.norm(w)
        return self.plan(w)

    def plan(self, w: Array) -> Array:
        records = self.solve_plans(w, loss=trajectory_loss, us_init=list(self.warm))
        self.warm = [r.us for r in records]
        nu = np.mean([r.counts for r in records], axis=0) / self.scale
        self.weights.append(w)
        self.nus.append(nu)
        self.records.append(records)
        return nu

    def record_objective(self, objective: float) -> None:
        self.objective.append(float(objective))
        self.record(self._reported(self.weights[-1]), float(objective), np.nan)

    def _reported(self, w: Array) -> Array:
        w0f, wf = self.w0[self.fixed], w[self.fixed]
        return w * (w0f / wf) if w0f > 0 and wf > 0 else w.copy()

    def _best(self) -> int:
        if not self.nus:
            raise ValueError("the initial policy could not be planned")
        return int(np.argmin(np.linalg.norm(np.array(self.nus) - 1.0, axis=1)))

    def best_weights(self) -> Array:
        return self._reported(self.weights[self._best()])

    def _best_message(self, message: str) -> str:
        return f"{message}; best single policy {self._best()} of {len(self.nus)}"

    def final_plans(self, w: Array) -> list[PlanRecord]:
        return self.records[self._best()] if self.nus else []

    def mixture(self, learn: LearnResult) -> MixtureResult:
        """The :class:`MixtureResult` around the best single policy's result."""
        nus = np.array(self.nus).reshape(-1, len(self.w0))
        coefficients = np.zeros(len(nus))
        coefficients[: len(self.coefficients)] = self.coefficients
        if coefficients.size and coefficients.sum() <= 0:
            coefficients[-1] = 1.0
        return MixtureResult(
            learn=learn,
            weights=np.array([self._reported(w) for w in self.weights]).reshape(nus.shape),
            feature_expectations=nus * self.scale,
            coefficients=coefficients,
            expert=self.expert.copy(),
            objective=np.array(self.objective),
        )


class _Apprenticeship(BaseLearner):
    """Shared options and the mixture result; the algorithms implement ``_loop``."""

    Run = _Run

    def __init__(
        self,
        solver,
        *,
        epsilon: float = 1e-2,
        max_iter: int = 50,
        fixed: int | str = -1,
        floor: float = FLOOR,
        verbose: int = 0,
    ) -> None:
        self.solver, self.epsilon = solver, float(epsilon)
        self.max_iter = iteration_limit(max_iter)
        self.fixed, self.floor, self.verbose = fixed, float(floor), int(verbose)

    def fit_mixture(self, demos, template: Problem, *, weights_init=None, callback=None,
                    runner=None) -> MixtureResult:  # fmt: skip
        """Fits and returns the :class:`MixtureResult`; arguments as :meth:`fit`.

        ``weights_init`` defines the first policy (the template's weights when omitted).
        """
        run, result = self.run(demos, template, weights_init=weights_init, callback=callback,
                               runner=runner)  # fmt: skip
        return run.mixture(result)

    def _loop(self, run: _Run) -> tuple[Status, str]:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(epsilon={self.epsilon:g}, max_iter={self.max_iter})"


class AbbeelNgProjection(_Apprenticeship):
    """Abbeel & Ng's projection method (ICML 2004, section 3.1), cost form.

    Args:
        solver: Inner optimal-control solver (the policy).
        epsilon: Stop when ``|nu_E - nu_bar| <= epsilon`` (normalised features).
        max_iter: Best responses after the initial policy.
        fixed: Index or name of the weight whose initial value fixes the reported scale.
        floor: Smallest planner weight relative to the largest (:data:`FLOOR`).
        verbose: 0 silent, 1 a summary line, 2 a line per iteration.
    """

    name = "projection"

    def _loop(self, run: _Run) -> tuple[Status, str]:
        bar = run.plan(run.w0)
        run.coefficients = np.ones(1)
        for _ in range(self.max_iter):
            t = float(np.linalg.norm(1.0 - bar))
            run.record_objective(t)
            if t <= self.epsilon:
                return Status.CONVERGED, f"projection: t = {t:.3e} <= epsilon"
            nu = run.respond(bar - 1.0)  # cost c = mu_bar - mu_E: maximises (mu_E - mu_bar) . mu
            d = nu - bar
            alpha = float(np.clip(d @ (1.0 - bar) / max(d @ d, 1e-300), 0.0, 1.0))
            bar = bar + alpha * d
            run.coefficients = np.append((1 - alpha) * run.coefficients, alpha)
        t = float(np.linalg.norm(1.0 - bar))
        run.record_objective(t)
        if t <= self.epsilon:
            return Status.CONVERGED, f"projection: t = {t:.3e} <= epsilon"
        return Status.MAX_ITER, f"projection: t = {t:.3e} after {self.max_iter} best responses"


class FrankWolfeApprenticeship(_Apprenticeship):
    """Frank-Wolfe apprenticeship learning (Zahavy et al. 2020), optionally with away steps.

    Args:
        solver: Inner optimal-control solver (the linear-minimisation oracle).
        away_steps: Use the away-step variant (see the module docstring).
        epsilon: Stop when ``|nu - nu_E| <= epsilon`` (normalised features).
        max_iter, fixed, floor, verbose: As :class:`AbbeelNgProjection`.
    """

    name = "frank_wolfe"

    def __init__(self, solver, *, away_steps: bool = True, **options) -> None:
        super().__init__(solver, **options)
        self.away_steps = bool(away_steps)

    def _loop(self, run: _Run) -> tuple[Status, str]:
        x = run.plan(run.w0)
        alpha = np.ones(1)  # coefficients of the collected vertices
        away = 0
        for _ in range(self.max_iter):
            t = float(np.linalg.norm(x - 1.0))
            run.coefficients = alpha
            run.record_objective(t)
            if t <= self.epsilon:
                return Status.CONVERGED, f"Frank-Wolfe: t = {t:.3e} <= epsilon; {away} away steps"
            grad = x - 1.0
            s = run.respond(grad)
            alpha = np.append(alpha, 0.0)
            vertices = np.array(run.nus)
            d_fw, gamma_max, vertex = s - x, 1.0, -1
            if self.away_steps:
                active = np.flatnonzero(alpha > 0)
                v = active[np.argmax(vertices[active] @ grad)]
                d_away = x - vertices[v]
                if -grad @ d_away > -grad @ d_fw and alpha[v] < 1:
                    d_fw, gamma_max, vertex = d_away, alpha[v] / (1 - alpha[v]), v
            gamma = float(np.clip(-grad @ d_fw / max(d_fw @ d_fw, 1e-300), 0.0, gamma_max))
            if vertex < 0:  # toward the new vertex
                alpha = (1 - gamma) * alpha
                alpha[-1] += gamma
            else:  # away from vertex v
                away += 1
                alpha = (1 + gamma) * alpha
                alpha[vertex] -= gamma
                alpha = np.maximum(alpha, 0.0)
                alpha /= alpha.sum()
            x = alpha @ vertices
        t = float(np.linalg.norm(x - 1.0))
        run.coefficients = alpha
        run.record_objective(t)
        if t <= self.epsilon:
            return Status.CONVERGED, f"Frank-Wolfe: t = {t:.3e} <= epsilon; {away} away steps"
        return Status.MAX_ITER, f"Frank-Wolfe: t = {t:.3e} after {self.max_iter} oracle calls"


class AbbeelNgMaxMargin(_Apprenticeship):
    """Abbeel & Ng's max-margin method (ICML 2004, section 3), cost form, QPs with CasADi.

    Args: as :class:`AbbeelNgProjection`; ``epsilon`` bounds the margin ``t``.
    """

    name = "feature_max_margin"

    def _loop(self, run: _Run) -> tuple[Status, str]:
        run.plan(run.w0)
        for _ in range(self.max_iter):
            D = np.array(run.nus) - 1.0  # mu_j - mu_E, normalised
            # the margin is at most the positive part of every row: once a policy matches the
            # expert to rounding, no QP is solved (every plugin fails on it, qpOASES printing
            # its banner to stdout)
            bound = float(np.min(np.linalg.norm(np.maximum(D, 0.0), axis=1)))
            w = _margin_qp(D) if bound > self.epsilon else None
            t = 0.0 if w is None else 1.0 / float(np.linalg.norm(w))
            run.coefficients = _closest_mixture(np.array(run.nus))
            run.record_objective(t)
            if t <= self.epsilon:
                return Status.CONVERGED, f"max-margin: t = {t:.3e} <= epsilon"
            run.respond(w * t)
        run.coefficients = _closest_mixture(np.array(run.nus))
        return Status.MAX_ITER, f"max-margin: {self.max_iter} best responses; t > epsilon"


class MWAL(_Apprenticeship):
    """Multiplicative weights apprenticeship learning (Syed & Schapire 2007), cost form.

    Runs exactly ``max_iter`` best responses (``beta`` depends on it); ``epsilon`` is unused
    except for the status: ``CONVERGED`` when the final game value is ``<= epsilon``.

    Args:
        bound: Advantage mapped to the gain's ends (see the module docstring).
        solver, epsilon, max_iter, fixed, floor, verbose: As :class:`AbbeelNgProjection`.
    """

    name = "mwal"

    def __init__(self, solver, *, bound: float = 1.0, **options) -> None:
        super().__init__(solver, **options)
        self.bound = float(bound)

    def _loop(self, run: _Run) -> tuple[Status, str]:
        K = len(run.w0)
        N = self.max_iter
        beta = 1.0 / (1.0 + np.sqrt(2.0 * np.log(K) / N))
        W = np.ones(K)
        for i in range(N):
            nu = run.respond(W / W.sum())
            gain = np.clip(0.5 * (1.0 + (1.0 - nu) / self.bound), 0.0, 1.0)
            W = W * beta**gain
            W /= W.sum()
            run.coefficients = np.full(i + 1, 1.0 / (i + 1))
            value = float(np.max(np.mean(run.nus, axis=0) - 1.0))
            run.record_objective(value)
        status = Status.CONVERGED if value <= self.epsilon else Status.MAX_ITER
        return status, f"MWAL: game value {value:.3e} after {N} rounds (beta = {beta:.4f})"


_QP_OPTIONS = {
    "proxqp": {"proxqp": {"eps_abs": 1e-10, "max_iter": 10000}},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "polish": True}},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "qpoases": {"printLevel": "none"},
}


def _planner_weights(c: Array, floor: float) -> Array:
    """``max(c, floor max(c))``: the non-negative planner weights of a cost direction."""
    top = float(np.max(c))
    if top <= 0:
        top = float(np.max(np.abs(c))) or 1.0
    return np.maximum(c, floor * top)


def _conic(H: Array, g: Array, A: Array, lba, uba, lbx, ubx):
    """``min 0.5 x'Hx + g'x`` s.t. ``lba <= A x <= uba``, ``lbx <= x <= ubx``; None if it fails."""
    import casadi

    H, A = casadi.DM(H), casadi.DM(A)
    for plugin in (p for p in QP_PLUGINS if casadi.has_conic(p)):
        options = {**_QP_OPTIONS.get(plugin, {}), "error_on_fail": False}
        sparsity = {"h": H.sparsity(), "a": A.sparsity()}
        solver = casadi.conic("apprenticeship_qp", plugin, sparsity, options)
        out = solver(h=H, g=g, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        if solver.stats()["success"]:
            return np.asarray(out["x"]).ravel()
    return None


def _margin_qp(D: Array) -> Array | None:
    """``argmin |w|^2`` s.t. ``D w >= 1``, ``w >= 0``.

    None when infeasible (margin 0) or when ``D`` is not finite.
    """
    J, K = D.shape
    if not np.all(np.isfinite(D)):
        return None  # OSQP raises on such data ('new KKT matrix is not quasidefinite')
    if np.all(D.max(axis=0) <= 0):
        return None  # no w >= 0 separates: every collected policy dominates the expert
    w = _conic(np.eye(K), np.zeros(K), D, 1.0, np.inf, 0.0, np.inf)
    if w is None or np.min(D @ w) < 1 - 1e-6:
        return None
    return np.maximum(w, 0.0)


def _closest_mixture(nus: Array) -> Array:
    """Simplex coefficients of the point of the hull of ``nus`` closest to the expert (ones)."""
    J = len(nus)
    if J == 1:
        return np.ones(1)
    lam = _conic(nus @ nus.T, -nus @ np.ones(nus.shape[1]), np.ones((1, J)), 1.0, 1.0, 0.0, 1.0)
    if lam is None:
        lam = np.zeros(J)
        lam[int(np.argmin(np.linalg.norm(nus - 1.0, axis=1)))] = 1.0
    lam = np.maximum(lam, 0.0)
    return lam / lam.sum()
