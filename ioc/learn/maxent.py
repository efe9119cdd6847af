"""Maximum-entropy IOC with locally optimal examples (the Laplace approximation).

Levine & Koltun, "Continuous inverse optimal control with locally optimal examples", ICML 2012.
The demonstrated controls ``u`` (all ``T nu`` of them, the states implied by the dynamics) are
modelled as ``p(u | w) ∝ exp(-J(u; w))`` with the cost ``J = w . Phi`` (a cost: planning
minimises it). The second-order expansion of ``J`` around the demonstration, with
``g = grad_u J`` and ``H = d^2 J / du^2`` (both through the dynamics), gives the Laplace
approximation (the paper's eq. (3) with the cost's sign)

    log p(u | w) ~ -0.5 g' H^-1 g + 0.5 log det H - (T nu / 2) log 2 pi,

and the learner minimises the negative sum over the demonstrations. Both ``g`` and ``H`` are
linear in ``w``: ``g = sum_k w_k g_k``, ``H = sum_k w_k H_k``.

Hessian variant: *linearized dynamics* (the paper's cheaper variant): ``H`` is the Hessian of
``J`` with the dynamics replaced by their linearization along the demonstration, i.e. the cost
Hessians ``lxx, lux, luu`` of the features (Gauss-Newton for residual features) chained through
``fx, fu``, without the dynamics' second-order terms. With non-negative weights and PSD feature
Hessians, ``H`` is positive definite as soon as one weighted feature has a PD ``luu`` (a control
effort), so the likelihood is defined on the whole feasible set.

Evaluation in O(T): ``H`` and ``g`` are the Hessian and gradient of the time-varying LQR with the
demonstration's linearization and the cost's derivatives as stage terms (``dx_0 = 0``, no gaps).
One Riccati sweep (:func:`ioc.solvers.lq.riccati`) gives per knot ``Qu_t``, ``k_t =
Quu_t^-1 Qu_t`` and ``Quu_t``, and

    0.5 g' H^-1 g = 0.5 sum_t Qu_t' Quu_t^-1 Qu_t     (minus the LQR's expected improvement),
    log det H     = sum_t log det Quu_t               (the Schur complements of the backward
                                                       block elimination of H).

Gradient, exact in O(T K): with ``z = H^-1 g`` (the rollout of the LQR's policy, ``z = -du*``),

    d(0.5 g' H^-1 g) / dw_k = z' g_k - 0.5 z' H_k z,
    d log det H / dw_k      = tr(H^-1 H_k) = sum_t tr(Quu_t^-1 dQuu_t / dw_k),

the last by differentiating the Riccati recursion (a forward-mode sweep of ``Vxx`` per weight).

Indefinite ``H`` (possible with negative weights or non-convex features; the paper notes the
likelihood is then undefined): a failed Cholesky of some ``Quu_t`` makes the learner add
``mu I`` to ``H`` (to every ``luu``, which is exactly ``H + mu I``), ``mu`` growing tenfold from
:data:`REG_MIN` (relative to the largest ``|luu|``) until the sweep succeeds; the objective and
gradient are then those of the regularised Hessian and the number of such evaluations is
reported in the result's message.

Temperature. Scaling the weights by ``beta`` scales ``0.5 g' H^-1 g`` by ``beta`` and adds
``-(n / 2) log beta`` to ``-0.5 log det H`` (``n = sum T nu``): the scale of the weights is the
likelihood's inverse temperature, and its maximum-likelihood value is ``beta* = n / (2 Q)``,
``Q = sum_i 0.5 g_i' H_i^-1 g_i``, which grows like the inverse square of the demonstrations'
noise. With the scale pinned by a fixed weight (:class:`FixedTemperature`) far from ``beta*``, the
``log det`` term pushes every free weight up (on the two-link arm with the control weight at
0.02, ``beta*`` is 2e3-2e4 and the cosine to the true weights 0.78). The default
:class:`FittedTemperature` minimises the profile objective instead, the negative log-likelihood at
``beta* w``,

    P(w) = n / 2 - (n / 2) log beta*(w) - 0.5 sum_i log det H_i(w) + const,
    grad P = beta* grad Q - 0.5 grad log det H      (beta* is optimal: no term through it),

a function of the direction of ``w`` only; ``fixed`` then sets the reported scale alone, and the
message gives ``beta*``.

One weight (``fixed``) keeps its initial value, the others are optimised with L-BFGS-B over
their logarithms, bounded within :data:`ioc.learn.fit.WEIGHT_RANGE` of the fixed weight (every
weight stays positive and on scale), from the better of ``weights_init`` and the ``init``
learner's estimate. An abnormal line search ends the fit with ``Status.LINE_SEARCH_FAILED``.
:meth:`MaxEntIOC.weight_covariance` gives the Laplace posterior covariance of the free weights
(inverse Hessian of the objective, by central differences of its exact gradient).

Noisy demonstrations. Everything above takes the demonstrations as trajectories of the model:
exact states, the controls alone deviating from the optimum. Recorded (or ``ioc generate
--noise``) demonstrations have noise on their states too, which biased this likelihood to 1/12
recoveries at noise 0.01 on the development zoo. By default, demonstrations off their dynamics
(:data:`EXACT_DEFECTS`) are fitted with :mod:`ioc.learn.maxent_noise` instead: the same Laplace
prior observed through white noise on the states and controls, the two noise levels and the
temperature fitted with the weights, and the weights' standard errors reported (a fit known to
worse than 2 % says so among its doubts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ioc.learn.base import (
    FitStopped,
    Status,
    demo_problems,
    iteration_limit,
    split_weights,
    template_problem,
)
from ioc.learn.fit import BaseLearner, Fit, dynamics_defects, lbfgs_status, projected_norm
from ioc.learn.inverse_kkt import InverseKKT
from ioc.learn.maxent_noise import DEFAULT_RESTART, NoisyRestart, NoisyRun
from ioc.solvers import Problem
from ioc.solvers.lq import LQProblem, RiccatiSolution, riccati
from ioc.types import Array, Trajectory, as_vector

REG_MIN = 1e-9
"""First Hessian regularisation tried after a failed Cholesky, relative to the size of the
Hessian's entries (the larger of max |luu| and max |lxx| max |fu|^2)."""
REG_SCALE_FLOOR = 1e-12
"""Smallest size of the Hessian's entries the regularisation is relative to: with every weight
near zero, a scale of max |luu| alone once started the schedule at 1e-289."""
REG_MAX_TRIES = 20
"""Tenfold increases of the regularisation before giving up (1e-9 .. 1e11 relative)."""
QUAD_FLOOR = 1e-12
"""``floor`` of the fitted temperature relative to ``Q`` at the initial weights, ``beta* = n /
(2 (Q + floor))``: exact demonstrations make ``Q`` vanish at the true weights, where the profile
objective would tend to minus infinity; the floor bounds the precision they are credited with
(1e12 times that of the initial weights), which keeps the objective smooth and bounded below
and moves its minimiser by a relative 1e-12."""
DEFAULT_INIT = InverseKKT()
"""The default initialisation: inverse KKT, no inner solve (Englert et al. 2017)."""
EXACT_DEFECTS = 1e-8
"""Demonstrations off their dynamics by at most this (RMS, :func:`ioc.learn.fit.dynamics_defects`)
are rollouts of their controls, what the Laplace likelihood assumes: with
``observation_noise=None`` they are fitted without the noise model, the others with it."""
COVARIANCE_STEP = 1e-6
"""Relative central-difference step on the weights for the covariance (gradient is exact)."""


@dataclass(frozen=True)
class _Terms:
    """One demonstration's Laplace terms: ``nll = quad - 0.5 logdet + (n / 2) log 2 pi``."""

    quad: float
    """``0.5 g' H^-1 g``."""
    dquad: Array
    """Its gradient with respect to the weights (K,)."""
    logdet: float
    """``log det H``."""
    dlogdet: Array
    """Its gradient (K,)."""
    n: int
    """Number of controls ``T nu``."""
    mu: float
    """Regularisation added to ``H`` (0 when positive definite)."""


class _Demo:
    """The weight-independent part of one demonstration: linearization and feature terms."""

    def __init__(self, problem: Problem, demo: Trajectory) -> None:
        self.problem, self.demo = problem, demo
        d = problem.dynamics.linearize(demo.xs, demo.us)
        self.fx, self.fu = np.ascontiguousarray(d.fx), np.ascontiguousarray(d.fu)
        f = problem.cost.features.derivatives(demo.xs, demo.us)
        self.lx = np.array([a.lx for a in f])  # (K, T + 1, ndx)
        self.lu = np.array([a.lu for a in f])  # (K, T, nu)
        self.lxx = np.array([a.lxx for a in f])  # (K, T + 1, ndx, ndx)
        self.lux = np.array([a.lux for a in f])  # (K, T, nu, ndx)
        self.luu = np.array([a.luu for a in f])  # (K, T, nu, nu)
        self.T, self.nu = demo.us.shape
        self.ndx = self.fx.shape[1]

    def terms(self, w: Array) -> _Terms:
        """The likelihood's parts at ``w`` and their gradients."""
        T, nu, ndx = self.T, self.nu, self.ndx
        lx = np.ascontiguousarray(np.tensordot(w, self.lx, 1))
        lu = np.ascontiguousarray(np.tensordot(w, self.lu, 1))
        lxx = np.ascontiguousarray(np.tensordot(w, self.lxx, 1))
        lux = np.ascontiguousarray(np.tensordot(w, self.lux, 1))
        luu0 = np.tensordot(w, self.luu, 1)
        sweep = RiccatiSolution.zeros(T, ndx, nu)
        K, k, Vxx, Qu = sweep.K, sweep.k, sweep.Vxx, sweep.Qu
        mu, scale = 0.0, self._hessian_scale(luu0, lxx)
        for attempt in range(REG_MAX_TRIES + 1):
            luu = np.ascontiguousarray(luu0 + mu * np.eye(nu))
            failed = riccati(LQProblem(self.fx, self.fu, lx, lu, lxx, lux, luu), 0.0, sweep)
            if failed < 0:
                break
            mu = REG_MIN * scale * 10.0**attempt
        else:
            raise FitStopped(
                Status.NUMERICAL_ERROR,
                f"the Laplace Hessian stays indefinite with regularisation {mu:.1e} at w = {w}",
            )
        # Quu_t = luu_t + fu' Vxx_{t+1} fu (reg 0): the Schur complements of H.
        Quu = luu + np.einsum("tia,tij,tjb->tab", self.fu, Vxx[1:], self.fu)
        chol = np.linalg.cholesky(Quu)
        logdet = 2.0 * float(np.log(np.diagonal(chol, axis1=1, axis2=2)).sum())
        quad = 0.5 * float(np.sum(Qu * k))  # 0.5 g' H^-1 g
        # z = H^-1 g = -du*, du* the LQR minimiser of 0.5 du' H du + g' du.
        dxs, dus = np.zeros((T + 1, ndx)), np.zeros((T, nu))
        for t in range(T):
            dus[t] = -k[t] - K[t] @ dxs[t]
            dxs[t + 1] = self.fx[t] @ dxs[t] + self.fu[t] @ dus[t]
        gz = -(np.einsum("ktj,tj->k", self.lx, dxs) + np.einsum("ktj,tj->k", self.lu, dus))
        zHz = (
            np.einsum("ti,ktij,tj->k", dxs, self.lxx, dxs)
            + 2 * np.einsum("ta,ktaj,tj->k", dus, self.lux, dxs[:-1])
            + np.einsum("ta,ktab,tb->k", dus, self.luu, dus)
        )
        dlogdet = self._logdet_gradient(K, Vxx, Quu)
        return _Terms(quad, gz - 0.5 * zHz, logdet, dlogdet, T * nu, mu)

    def _hessian_scale(self, luu: Array, lxx: Array) -> float:
        """The size of the Hessian's entries, from which the regularisation starts: the
        controls' own curvature and the states' curvature seen through ``fu`` (a cost without a
        control term still has a Hessian), never below :data:`REG_SCALE_FLOOR`.
        """
        through_states = float(np.abs(lxx).max()) * float(np.abs(self.fu).max()) ** 2
        return max(float(np.abs(luu).max()), through_states, REG_SCALE_FLOOR)

    def _logdet_gradient(self, K: Array, Vxx: Array, Quu: Array) -> Array:
        """``tr(H^-1 H_k)`` for every k: the forward-mode derivative of the Riccati sweep."""
        dV = self.lxx[:, -1].copy()  # (K, ndx, ndx)
        out = np.zeros(self.lx.shape[0])
        Quu_inv = np.linalg.inv(Quu)
        for t in range(self.T - 1, -1, -1):
            A, B, Kt = self.fx[t], self.fu[t], K[t]
            dVA = dV @ A
            dQxx = self.lxx[:, t] + A.T @ dVA
            dQux = self.lux[:, t] + B.T @ dVA
            dQuu = self.luu[:, t] + B.T @ dV @ B
            out += np.einsum("ab,kba->k", Quu_inv[t], dQuu)
            # V = Qxx - Qux' Quu^-1 Qux  =>  dV = dQxx - dQux'K - K'dQux + K'dQuu K.
            cross = dQux.transpose(0, 2, 1) @ Kt
            dV = dQxx - cross - cross.transpose(0, 2, 1) + Kt.T @ dQuu @ Kt
        return out


@dataclass(frozen=True)
class FittedTemperature:
    """The likelihood's scale (inverse temperature) fitted in closed form: the profile objective
    ``P(w)``, a function of the direction of ``w`` only (module docstring).

    Args:
        floor: Added to ``Q`` in ``beta* = n / (2 (Q + floor))``, relative to ``Q`` at the
            initial weights (:data:`QUAD_FLOOR`).
    """

    floor: float = QUAD_FLOOR

    def combine(self, quad, dquad, logdet, dlogdet, n, floor) -> tuple[float, Array, float]:
        """The objective, its gradient (K,) and the scale ``beta*`` it implies."""
        constant = 0.5 * n * np.log(2 * np.pi)
        beta = 0.5 * n / (quad + floor)
        value = 0.5 * n - 0.5 * n * np.log(beta) - 0.5 * logdet + constant
        return value, beta * dquad - 0.5 * dlogdet, beta


@dataclass(frozen=True)
class FixedTemperature:
    """The weights enter the likelihood as they are: the fixed weight sets the temperature (the
    paper's formulation; biased towards large weights unless that scale matches the noise).
    """

    floor: float = 0.0

    def combine(self, quad, dquad, logdet, dlogdet, n, floor) -> tuple[float, Array, float]:
        """The negative log-likelihood at ``w``, its gradient (K,) and ``beta = 1``."""
        constant = 0.5 * n * np.log(2 * np.pi)
        return quad - 0.5 * logdet + constant, dquad - 0.5 * dlogdet, 1.0


class _Run(Fit):
    """One MaxEnt fit: the demonstrations' weight-independent terms, counters."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.demo_terms = [_Demo(self.template.for_demonstration(d), d) for d in self.demos]
        self.floor = self.learner.temperature.floor * sum(
            d.terms(self.w0).quad for d in self.demo_terms
        )
        self.regularised = 0

    def objective(self, w: Array) -> float:
        try:
            return float(_total(self.demo_terms, w, self.learner.temperature, self.floor)[0])
        except FitStopped as stop:
            self.failure = stop.message
            return np.inf

    def _fun(self, theta: Array) -> tuple[float, Array]:
        w = self.weights(theta)
        value, grad, mus, _ = _total(self.demo_terms, w, self.learner.temperature, self.floor)
        self.regularised += int(any(m > 0 for m in mus))
        return value, self.chain(w, grad[self.free])

    def learn(self) -> tuple[Array, Status, str]:
        def record(theta):
            value, grad = self._fun(theta)
            self.record(self.weights(theta), value, projected_norm(theta, grad, bounds))

        learner = self.learner
        start, note = self.start_weights()
        bounds = self.theta_bounds(self.free.size)
        out = scipy.optimize.minimize(
            self._fun, self.parameters(start), jac=True, method="L-BFGS-B",
            bounds=None if bounds is None else [tuple(b) for b in bounds], callback=record,
            options={"maxiter": learner.max_iter, "ftol": learner.tol, "gtol": learner.tol},
        )  # fmt: skip
        w = self.weights(out.x)
        message = "; ".join(m for m in (f"L-BFGS-B: {out.message}", note) if m)
        return w, lbfgs_status(out), self._summary(w, message)

    def stopped(self, stop: FitStopped) -> tuple[Array, Status, str]:
        w, status, message = super().stopped(stop)
        return w, status, self._summary(w, message)

    def _summary(self, w: Array, message: str) -> str:
        message += f"; {self.regularised} evaluations with a regularised Hessian"
        if isinstance(self.learner.temperature, FittedTemperature):
            try:
                beta = _total(self.demo_terms, w, self.learner.temperature, self.floor)[3]
            except FitStopped:  # no likelihood at w (the fit stopped for that reason)
                return message
            message += f"; maximum-likelihood scale {beta:.4g} x the weights"
        return message


class MaxEntIOC(BaseLearner):
    """Learns weights maximising the Laplace-approximated likelihood of the demonstrations.

    Levine & Koltun (ICML 2012), linearized-dynamics variant (see the module docstring).

    Args:
        solver: Inner solver used only to report the plans and losses under the learned weights
            (``None`` skips them: no inner solve is needed to learn).
        fixed: Index or name of the weight held at its initial value (it fixes the scale of
            the reported weights); the last feature by default.
        temperature: :class:`FittedTemperature` (default): the scale of the weights in the
            likelihood, its inverse temperature, is fitted too, in closed form (module
            docstring), so the fixed weight only sets the reported scale;
            :class:`FixedTemperature`: the weights enter the likelihood as they are.
        max_iter: L-BFGS-B iterations.
        tol: L-BFGS-B tolerance on the objective and the projected gradient.
        nonnegative: Keep the weights positive, through their logarithms, within
            :data:`ioc.learn.fit.WEIGHT_RANGE` of the fixed weight (without it the weights
            are free and the Hessian may need regularising).
        init: A learner whose estimate may start the fit (the lower negative log-likelihood
            wins): :class:`~ioc.learn.inverse_kkt.InverseKKT` by default;
            ``DirectLossMinimization(solver)`` (``init = "dlm"``) costs a DLM fit and recovered
            15/30 of the development zoo at noise 0.01 against 11/30, all among DLM's own
            recoveries; None starts from ``weights_init``.
        observation_noise: Model the demonstrations as noisy observations (white noise on the
            states, the start included, and the controls) of trajectories drawn from the
            Laplace model, the noise levels fitted (:mod:`ioc.learn.maxent_noise`); False:
            the demonstrations are the model's trajectories (the paper's likelihood). None
            (default): from the data, True when the demonstrations are off their dynamics
            (:data:`EXACT_DEFECTS`), False for exact rollouts or with a fixed temperature.
        restart: What a fit under observation noise that ends doubtful (not converged, plans
            far above the noise, a degenerate noise level) tries next, keeping only a lower
            objective (:class:`~ioc.learn.maxent_noise.NoisyRestart`); None: nothing.
        verbose: 0 silent, 1 a summary line, 2 a line per iteration.
    """

    name = "maxent"

    def Run(self, learner, demos, template, *rest) -> Fit:  # noqa: N802 (BaseLearner.run's)
        """The fit: under observation noise (:mod:`ioc.learn.maxent_noise`) or of exact
        demonstrations, as ``observation_noise`` says or, when None, the demonstrations'
        dynamics defects (:data:`EXACT_DEFECTS`).
        """
        noisy = self.observation_noise
        if noisy is None:
            problem = template_problem(template)
            defects = dynamics_defects(problem, [d for _, d in demo_problems(problem, demos)])
            noisy = defects > EXACT_DEFECTS
        return (NoisyRun if noisy else _Run)(learner, demos, template, *rest)

    def __init__(
        self,
        solver=None,
        *,
        fixed: int | str = -1,
        temperature=None,
        max_iter: int = 200,
        tol: float = 1e-12,
        nonnegative: bool = True,
        init=DEFAULT_INIT,
        observation_noise: bool | None = None,
        restart: NoisyRestart | None = DEFAULT_RESTART,
        verbose: int = 0,
    ) -> None:
        self.nonnegative, self.init = bool(nonnegative), init
        if restart is not None and not callable(getattr(restart, "rescue", None)):
            raise TypeError(f"restart must be NoisyRestart(...) or None; got {restart!r}")
        self.restart = restart
        self.temperature = FittedTemperature() if temperature is None else temperature
        if not callable(getattr(self.temperature, "combine", None)):
            raise TypeError(
                f"temperature must be FittedTemperature() or FixedTemperature(); got {temperature!r}"
            )
        if observation_noise and not isinstance(self.temperature, FittedTemperature):
            raise ValueError(
                "observation_noise=True fits the temperature with the noise levels; got "
                f"temperature={self.temperature!r} (use FittedTemperature() or "
                "observation_noise=False)"
            )
        if observation_noise is None and isinstance(self.temperature, FixedTemperature):
            observation_noise = False
        self.observation_noise = None if observation_noise is None else bool(observation_noise)
        self.solver, self.fixed = solver, fixed
        self.max_iter, self.tol = iteration_limit(max_iter), float(tol)
        self.verbose = int(verbose)

    def evaluate(self, demos, template: Problem, weights) -> tuple[float, Array]:
        """The negative log-likelihood ``-sum_i log p(u_i | w)`` and its gradient (n_features,).

        Args:
            demos: Demonstrations on the template's grid (``Trajectory`` objects or anything
                with ``to_trajectory``).
            template: A problem with a ``LinearCost``.
            weights: Weights (n_features,).

        Raises:
            ValueError: If the Hessian cannot be regularised to positive definite.
        """
        w = as_vector(weights, len(template.cost.weights), "weights")
        try:
            value, grad, _, _ = _total(_prepare(demos, template), w, self.temperature)
        except FitStopped as stop:
            raise ValueError(stop.message) from None
        return value, grad

    def weight_covariance(self, demos, template: Problem, weights) -> Array:
        """Laplace posterior covariance of the free weights at ``weights`` (usually the fit's).

        The inverse of the Hessian of the negative log-likelihood with respect to the free
        weights (all but ``fixed``), by central differences of the exact gradient.

        Returns:
            Covariance (n_features - 1, n_features - 1), rows in feature order without ``fixed``.
        """
        w = as_vector(weights, len(template.cost.weights), "weights")
        _, free = split_weights(template.cost, self.fixed)
        demo_terms = _prepare(demos, template)
        hessian = np.empty((free.size, free.size))
        for a, k in enumerate(free):
            h = COVARIANCE_STEP * max(abs(w[k]), 1e-3)
            plus, minus = w.copy(), w.copy()
            plus[k] += h
            minus[k] -= h
            difference = (
                _total(demo_terms, plus, self.temperature)[1]
                - _total(demo_terms, minus, self.temperature)[1]
            )
            hessian[:, a] = difference[free]
            hessian[:, a] /= 2 * h
        return np.linalg.inv(0.5 * (hessian + hessian.T))

    def __repr__(self) -> str:
        return (
            f"MaxEntIOC(fixed={self.fixed!r}, temperature={self.temperature!r}, "
            f"observation_noise={self.observation_noise}, max_iter={self.max_iter})"
        )


def _prepare(demos, template: Problem) -> list[_Demo]:
    return [_Demo(p, d) for p, d in demo_problems(template, demos)]


def _total(
    demo_terms: list[_Demo], w: Array, temperature, floor: float = 0.0
) -> tuple[float, Array, list[float], float]:
    """Objective, gradient (K,), regularisations and the temperature ``beta`` it implies.

    :class:`FixedTemperature`: the negative log-likelihood at ``w`` (``beta = 1``).
    :class:`FittedTemperature`: the negative log-likelihood at ``beta* w``, ``beta* = n / (2 (Q
    + floor))`` maximising it in closed form (module docstring); the gradient is that of this
    profile objective.
    """
    parts = [d.terms(w) for d in demo_terms]
    n = sum(p.n for p in parts)
    quad = sum(p.quad for p in parts)
    logdet = sum(p.logdet for p in parts)
    dquad = np.sum([p.dquad for p in parts], axis=0)
    dlogdet = np.sum([p.dlogdet for p in parts], axis=0)
    value, grad, beta = temperature.combine(quad, dquad, logdet, dlogdet, n, floor)
    return value, grad, [p.mu for p in parts], beta

