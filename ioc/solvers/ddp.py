"""Shooting solvers: iLQR (Gauss-Newton DDP) and feasibility-driven multiple shooting (FDDP).

Both iterate a Riccati backward pass (:mod:`ioc.solvers.riccati`) and a line search over a
nonlinear forward pass, with Levenberg-Marquardt regularisation, and follow Crocoddyl's
``SolverDDP`` and ``SolverFDDP`` (Mastalli et al., ICRA 2020) step for step so that both reach
the same optimum in the same number of iterations:

- expected improvement of a step ``alpha``: ``alpha (d0 + alpha d1 / 2)`` with
  ``d0 = sum Qu'k``, ``d1 = -sum k'Quu k`` (plus the gap terms of Mastalli et al., eq. (15), for
  FDDP on an infeasible trajectory);
- a step is accepted when the actual decrease is at least ``accept_ratio`` times the expected one;
- the regularisation is divided by ``reg_factor`` after a step longer than ``0.5`` and multiplied
  by it after a step of at most ``0.01`` (or when ``Quu`` is not positive definite);
- convergence when the trajectory is feasible and ``|d0 + d1 / 2| < tol``.

``ILQR`` rolls the dynamics out in full at every trial step (single shooting), so any warm start
becomes feasible after the first accepted step. ``FDDP`` keeps the gaps ``f(x_t, u_t) (-) x_{t+1}``
and closes them by the fraction ``alpha`` per step, so it accepts an infeasible warm start such as
a recorded demonstration. With control bounds in the problem, the backward pass solves a box QP
per knot (projected Newton, Tassa et al., ICRA 2014) and trial controls are clamped: Crocoddyl's
``SolverBoxDDP`` / ``SolverBoxFDDP``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np

from ioc.dynamics.base import feedback_control
from ioc.solvers.callbacks import PrintIterations
from ioc.solvers.problem import Problem
from ioc.solvers.results import IterationInfo, SolveResult, Status
from ioc.solvers.riccati import backward_pass
from ioc.solvers.warm_start import quasi_static
from ioc.types import Array, Trajectory, as_matrix

logger = logging.getLogger(__name__)

Callback = Callable[[IterationInfo], None]

STEP_LENGTHS = tuple(0.5**i for i in range(10))
"""Line-search step lengths, halving from 1 (Crocoddyl's default ``alphas``)."""
STEP_DECREASE_REG = 0.5
"""After a step longer than this, the regularisation decreases (Crocoddyl's th_stepdec)."""
STEP_INCREASE_REG = 0.01
"""After a step of at most this, the regularisation increases (Crocoddyl's th_stepinc)."""
TH_GRAD = 1e-12
"""Below this expected decrease any step is accepted: the gradient vanishes (th_grad)."""


class ShootingSolver:
    """The shared loop of :class:`ILQR` and :class:`FDDP`; use those.

    Args:
        max_iter: Iteration limit.
        tol: Convergence threshold on ``|d0 + d1 / 2|``, the expected decrease of a full step;
            1e-9 is Crocoddyl's ``th_stop``.
        reg_init: Initial regularisation; 1e-9 (Crocoddyl's ``reg_min``) keeps Newton steps exact.
        reg_min: Lower bound of the regularisation.
        reg_max: Upper bound; reaching it ends the solve (the problem is badly conditioned).
        reg_factor: Multiplicative regularisation update (Crocoddyl's 10).
        accept_ratio: Fraction of the expected decrease a step must achieve (Crocoddyl's 0.1).
        initial_controls: ``f(problem) -> us`` (T, nu), the warm start when ``solve`` gets
            none: :func:`~ioc.solvers.warm_start.quasi_static` (hold the start still) by
            default, or :func:`~ioc.solvers.warm_start.zero_controls`.
        verbose: 0 silent, 1 a summary line, 2 an iteration table.
    """

    multiple_shooting = False
    second_order = False

    def __init__(
        self,
        *,
        max_iter: int = 100,
        tol: float = 1e-9,
        reg_init: float = 1e-9,
        reg_min: float = 1e-9,
        reg_max: float = 1e9,
        reg_factor: float = 10.0,
        accept_ratio: float = 0.1,
        initial_controls=quasi_static,
        verbose: int = 0,
    ) -> None:
        if max_iter < 0:
            raise ValueError(f"max_iter must be >= 0; got {max_iter}")
        if not 0 < reg_min <= reg_init <= reg_max:
            raise ValueError(
                f"need 0 < reg_min <= reg_init <= reg_max; got {reg_min}, {reg_init}, {reg_max}"
            )
        if reg_factor <= 1:
            raise ValueError(f"reg_factor must be > 1; got {reg_factor}")
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.reg_init = float(reg_init)
        self.reg_min = float(reg_min)
        self.reg_max = float(reg_max)
        self.reg_factor = float(reg_factor)
        self.accept_ratio = float(accept_ratio)
        self.initial_controls = initial_controls
        self.verbose = int(verbose)

    def solve(
        self,
        problem: Problem,
        us_init: Array | None = None,
        xs_init: Array | None = None,
        *,
        callback: Callback | None = None,
    ) -> SolveResult:
        """Solves the problem from a warm start.

        Args:
            problem: The optimal control problem.
            us_init: Initial controls (T, nu); the solver's ``initial_controls(problem)`` when
                omitted (by default the controls that hold the start still).
            xs_init: Initial states (T + 1, nx); the rollout of ``us_init`` from ``x0`` when
                omitted. A trajectory that does not satisfy the dynamics (a demonstration, say)
                starts the solver with gaps.
            callback: Called with an :class:`IterationInfo` after each iteration; raising
                ``StopIteration`` ends the solve with ``Status.STOPPED_BY_CALLBACK``.

        Returns:
            The :class:`SolveResult`; not converging is a status, never an exception.

        Raises:
            ShapeError: If a warm start has the wrong shape.
            NonFiniteError: If it holds NaN or infinite values.
        """
        run = _Run(self, problem, us_init, xs_init, callback)
        result = run.iterate()
        if self.verbose >= 1:
            print(f"{type(self).__name__}: {result!r}: {result.message}")
        return result

    def __repr__(self) -> str:
        return f"{type(self).__name__}(max_iter={self.max_iter}, tol={self.tol})"


class ILQR(ShootingSolver):
    """Iterative LQR (Gauss-Newton DDP), single shooting; Crocoddyl's ``SolverDDP``.

    Same options as :class:`ShootingSolver`.
    """


class DDP(ShootingSolver):
    """Differential dynamic programming with the dynamics' second-order terms, single shooting.

    The Q-function Hessians gain ``sum_i Vx'_i d^2 f_i`` (Mayne 1966; Tassa et al. 2012): on a
    linear model DDP equals :class:`ILQR`; near an optimum of a nonlinear one it converges
    quadratically where iLQR converges linearly. The second derivatives are central differences
    of the analytic first derivatives (``2 (ndx + nu)`` extra linearizations of the horizon per
    iteration). On manifolds the tensor is taken in the tangent coordinates at each knot without
    transport terms: exact on vector spaces, an approximation elsewhere.

    Args:
        fd_step: Step of the central differences of ``fx`` and ``fu``; the other options are
            those of :class:`ShootingSolver`.
    """

    second_order = True

    def __init__(self, *, fd_step: float = 1e-5, **options) -> None:
        super().__init__(**options)
        self.fd_step = float(fd_step)

    def _second_derivatives(self, dynamics, xs: Array, us: Array) -> tuple[Array, Array, Array]:
        return dynamics_second_derivatives(dynamics, xs, us, step=self.fd_step)


class FDDP(ShootingSolver):
    """Feasibility-driven DDP (multiple shooting); Crocoddyl's ``SolverFDDP``.

    Accepts infeasible warm starts and closes the gaps along the iterations. Same options as
    :class:`ShootingSolver`, plus ``accept_ratio_infeasible``: while gaps remain, a step that
    increases the cost is accepted if the increase stays below this multiple of the (negative)
    expected change (Crocoddyl's th_acceptnegstep = 2).
    """

    multiple_shooting = True

    def __init__(self, *, accept_ratio_infeasible: float = 2.0, **options) -> None:
        super().__init__(**options)
        self.accept_ratio_infeasible = float(accept_ratio_infeasible)


class _Run:
    """The state of one solve: buffers, current trajectory and iteration loop."""

    def __init__(self, solver, problem, us_init, xs_init, callback) -> None:
        self.solver = solver
        self.problem = problem
        self.dynamics = dynamics = problem.dynamics
        self.space = space = dynamics.space
        self.cost_model = problem.cost
        T, nu, nx, ndx = problem.horizon, dynamics.nu, space.nx, space.ndx
        self.T, self.nu, self.ndx = T, nu, ndx
        if us_init is None:
            us_init = solver.initial_controls(problem)
        us = as_matrix(us_init, (T, nu), "us_init", "(horizon, nu)")
        self.bounded = problem.u_bounds is not None
        if self.bounded:
            self.u_lb, self.u_ub = problem.u_bounds
            us = np.clip(us, self.u_lb, self.u_ub)
        else:
            self.u_lb = self.u_ub = None
        if xs_init is None:
            xs = dynamics.rollout(problem.x0, us)
            self.feasible = True
        else:
            xs = as_matrix(xs_init, (T + 1, nx), "xs_init", "(horizon + 1, nx)")
            self.feasible = False
        self.xs, self.us = xs, us
        self.euclidean = getattr(space, "euclidean", False)
        self.callbacks = [c for c in (callback,) if c is not None]
        if solver.verbose >= 2:
            self.callbacks.insert(0, PrintIterations())
        # Backward-pass outputs, reused across iterations.
        self.K = np.zeros((T, nu, ndx))
        self.k = np.zeros((T, nu))
        self.Vx = np.zeros((T + 1, ndx))
        self.Vxx = np.zeros((T + 1, ndx, ndx))
        self.Qu = np.zeros((T, nu))
        self.Quuk = np.zeros((T, nu))
        self.fs = np.zeros((T + 1, ndx))
        self.history: list[IterationInfo] = []
        self.second_order = solver.second_order
        self.trials = self.skipped = 0
        self.fxx = self.fux = self.fuu = np.zeros((1, 1, 1, 1))

    # -- pieces ---------------------------------------------------------------------------------

    def _difference(self, x0: Array, x1: Array) -> Array:
        return x1 - x0 if self.euclidean else self.space.difference(x0, x1)

    def _compute_gaps(self) -> None:
        """Gaps ``fs[t] = f(x_{t-1}, u_{t-1}) (-) x_t`` and ``fs[0] = x0 (-) xs[0]``."""
        xs, us, step = self.xs, self.us, self.dynamics.step
        self.fs[0] = self._difference(xs[0], self.problem.x0)
        for t in range(self.T):
            self.fs[t + 1] = self._difference(xs[t + 1], step(xs[t], us[t], check=False))

    def _linearize(self) -> None:
        d = self.dynamics.linearize(self.xs, self.us, check=False)
        self.fx, self.fu = d.fx, d.fu
        if self.second_order:
            self.fxx, self.fux, self.fuu = self.solver._second_derivatives(
                self.dynamics, self.xs[: self.T], self.us
            )
        self.cd = self.cost_model.derivatives(self.xs, self.us, check=False)
        if not self.feasible:
            self._compute_gaps()

    def _backward(self, reg: float) -> bool:
        cd = self.cd
        if self.bounded:
            du_lb, du_ub = self.u_lb - self.us, self.u_ub - self.us
        else:
            du_lb = du_ub = self.Qu  # unused placeholders of the right type
        failed = backward_pass(
            self.fx, self.fu, cd.lx, cd.lu, cd.lxx, cd.lux, cd.luu, self.fs, reg,
            self.feasible, self.bounded, du_lb, du_ub,
            self.second_order, self.fxx, self.fux, self.fuu,
            self.K, self.k, self.Vx, self.Vxx, self.Qu, self.Quuk,
        )  # fmt: skip
        return failed < 0

    def _expected_terms(self) -> tuple[float, float]:
        """Dg and dq of Crocoddyl's updateExpectedImprovement."""
        dg = float(np.einsum("ti,ti->", self.Qu, self.k))
        dq = -float(np.einsum("ti,ti->", self.k, self.Quuk))
        if not self.feasible:
            fs, Vx, Vxx = self.fs, self.Vx, self.Vxx
            dg -= float(np.einsum("ti,ti->", Vx, fs))
            dq += float(np.einsum("ti,tij,tj->", fs, Vxx, fs))
        return dg, dq

    def _expected(self, dg: float, dq: float, xs_try: Array) -> tuple[float, float]:
        if self.feasible or not self.solver.multiple_shooting:
            return dg, dq
        dx = np.array([self._difference(a, b) for a, b in zip(xs_try, self.xs, strict=True)])
        dv = -float(np.einsum("ti,tij,tj->", self.fs, self.Vxx, dx))
        return dg + dv, dq - 2.0 * dv

    def _forward(self, alpha: float) -> tuple[Array, Array, float]:
        """Trial trajectory for step length alpha and its cost (NaN if it diverged)."""
        bounds = (self.u_lb, self.u_ub) if self.bounded else None
        if self.solver.multiple_shooting and not self.feasible and alpha != 1.0:
            xs_try, us_try = self._forward_closing_gaps(alpha, bounds)
        else:
            xs_try, us_try = self.dynamics.rollout_policy(
                self.problem.x0, self.xs, self.us, self.K, self.k, alpha, u_bounds=bounds
            )
        if not np.all(np.isfinite(xs_try)):
            return xs_try, us_try, math.nan
        with np.errstate(all="ignore"):
            cost = float(self.cost_model.value(xs_try, us_try, check=False))
        return xs_try, us_try, cost

    def _forward_closing_gaps(self, alpha: float, bounds) -> tuple[Array, Array]:
        """FDDP's rollout keeping the fraction 1 - alpha of each gap (Mastalli et al. eq. 14)."""
        T, step, space = self.T, self.dynamics.step, self.space
        xs, us, K, k, fs = self.xs, self.us, self.K, self.k, self.fs
        xs_try, us_try = np.empty_like(xs), np.empty_like(us)
        lb, ub = bounds if bounds is not None else (us[0], us[0])
        x_next = self.problem.x0
        with np.errstate(all="ignore"):
            for t in range(T + 1):
                x_next = xs_try[t] = space.integrate(x_next, (alpha - 1.0) * fs[t])
                if t == T:
                    break
                dx = self._difference(xs[t], x_next)
                u = us_try[t] = feedback_control(
                    us[t], k[t], K[t], dx, alpha, bounds is not None, lb, ub
                )
                x_next = step(x_next, u, check=False)
        return xs_try, us_try

    # -- loop -----------------------------------------------------------------------------------

    def iterate(self) -> SolveResult:
        solver = self.solver
        if not (np.all(np.isfinite(self.xs))):
            return self._result(
                math.nan, Status.NUMERICAL_ERROR, "the initial rollout is not finite"
            )
        cost = float(self.cost_model.value(self.xs, self.us, check=False))
        if not math.isfinite(cost):
            return self._result(cost, Status.NUMERICAL_ERROR, "the initial cost is not finite")
        reg = solver.reg_init
        recalc = True
        was_feasible = False
        stop = math.inf
        for iteration in range(1, solver.max_iter + 1):
            # Backward pass, raising the regularisation until Quu is positive definite.
            while True:
                if recalc:
                    self._linearize()
                    if not self._derivatives_finite():
                        return self._result(
                            cost, Status.NUMERICAL_ERROR,
                            f"non-finite derivatives at iteration {iteration}", iteration - 1,
                        )  # fmt: skip
                    recalc = False
                if self._backward(reg):
                    break
                if reg >= solver.reg_max:
                    return self._result(
                        cost, Status.LINE_SEARCH_FAILED,
                        f"Quu not positive definite at the largest regularisation {reg:.1e}",
                        iteration - 1,
                    )  # fmt: skip
                reg = min(reg * solver.reg_factor, solver.reg_max)
            dg, dq = self._expected_terms()
            used_reg = reg
            accepted = False
            d0, d1 = dg, dq
            alpha = STEP_LENGTHS[-1]
            # Without gaps the expected change does not depend on the trial: a step whose expected
            # change is negative can only be rejected, so its rollout is skipped (Crocoddyl rolls
            # it out and rejects it; the iterations are the same).
            predictable = self.feasible or not solver.multiple_shooting
            trials_before = self.trials
            for alpha in STEP_LENGTHS:
                if predictable and alpha * (dg + 0.5 * alpha * dq) < 0:
                    self.skipped += 1
                    continue
                self.trials += 1
                xs_try, us_try, cost_try = self._forward(alpha)
                if not math.isfinite(cost_try):
                    continue
                d0, d1 = self._expected(dg, dq, xs_try)
                dV = cost - cost_try
                dV_exp = alpha * (d0 + 0.5 * alpha * d1)
                if dV_exp >= 0:
                    accept = (
                        abs(d0) < TH_GRAD
                        or dV > solver.accept_ratio * dV_exp
                        or (not solver.multiple_shooting and not self.feasible)
                    )
                else:
                    accept = (
                        solver.multiple_shooting
                        and not self.feasible
                        and dV > solver.accept_ratio_infeasible * dV_exp
                    )
                if accept:
                    was_feasible = self.feasible
                    self.xs, self.us, cost = xs_try, us_try, cost_try
                    self.feasible = was_feasible or alpha == 1.0 or not solver.multiple_shooting
                    if self.feasible:
                        self.fs[:] = 0.0
                    recalc = accepted = True
                    break
            step = alpha if accepted else 0.0
            if alpha > STEP_DECREASE_REG:
                reg = max(reg / solver.reg_factor, solver.reg_min)
            if alpha <= STEP_INCREASE_REG:
                reg = min(reg * solver.reg_factor, solver.reg_max)
            stop = abs(d0 + 0.5 * d1)
            gap = 0.0 if self.feasible else self._max_gap(accepted)
            info = IterationInfo(
                iteration, cost, stop, step, used_reg, gap, self.trials - trials_before
            )
            self.history.append(info)
            try:
                for callback in self.callbacks:
                    callback(info)
            except StopIteration:
                return self._result(
                    cost, Status.STOPPED_BY_CALLBACK, "stopped by callback", iteration
                )
            if was_feasible and stop < solver.tol:
                return self._result(
                    cost,
                    Status.CONVERGED,
                    f"converged: expected decrease {stop:.2e} < tol",
                    iteration,
                )
            if not accepted and reg >= solver.reg_max:
                return self._result(
                    cost, Status.LINE_SEARCH_FAILED,
                    f"no step decreased the cost at iteration {iteration} "
                    f"(regularisation at its maximum {reg:.1e})", iteration,
                )  # fmt: skip
        return self._result(
            cost, Status.MAX_ITER,
            f"maximum number of iterations ({solver.max_iter}) reached; "
            f"expected decrease {stop:.2e}",
            solver.max_iter,
        )  # fmt: skip

    def _max_gap(self, recompute: bool) -> float:
        if recompute:
            self._compute_gaps()
        return float(np.abs(self.fs).max())

    def _derivatives_finite(self) -> bool:
        cd = self.cd
        arrays = (self.fx, self.fu, cd.lx, cd.lu, cd.lxx, cd.lux, cd.luu)
        return all(np.all(np.isfinite(a)) for a in arrays)

    def _result(
        self, cost: float, status: Status, message: str, iterations: int = 0
    ) -> SolveResult:
        if not self.feasible:
            self._compute_gaps()
        return SolveResult(
            trajectory=Trajectory(self.xs.copy(), self.us.copy()),
            K=self.K.copy(),
            k=self.k.copy(),
            cost=cost,
            status=status,
            message=f"{status.value}: {message}" if status is not Status.CONVERGED else message,
            iterations=iterations,
            history=tuple(self.history),
            gaps=self.fs.copy(),
        )


def dynamics_second_derivatives(
    dynamics, xs: Array, us: Array, *, step: float = 1e-5
) -> tuple[Array, Array, Array]:
    """Second derivatives of the dynamics by central differences of ``linearize``.

    Perturbs every knot at once along each tangent direction (the derivatives at a knot depend
    on that knot only), so the cost is ``2 (ndx + nu)`` linearizations of the horizon.

    Args:
        dynamics: The dynamics.
        xs: States (T, nx) (or more rows; the first T are used).
        us: Controls (T, nu).
        step: Difference step; 1e-5 balances truncation (h^2) and rounding (eps / h).

    Returns:
        ``fxx`` (T, ndx, ndx, ndx), ``fux`` (T, ndx, nu, ndx), ``fuu`` (T, ndx, nu, nu), indexed
        [knot, output, first argument, second argument], symmetrized where symmetric.
    """
    space, h = dynamics.space, step
    T, nu = us.shape
    ndx = space.ndx
    xs = xs[:T]
    fxx = np.empty((T, ndx, ndx, ndx))
    fux = np.empty((T, ndx, nu, ndx))
    fuu = np.empty((T, ndx, nu, nu))
    e = np.zeros(ndx)
    for b in range(ndx):
        e[b] = h
        plus = np.array([space.integrate(x, e) for x in xs])
        minus = np.array([space.integrate(x, -e) for x in xs])
        e[b] = 0.0
        dp = dynamics.linearize(plus, us, check=False)
        dm = dynamics.linearize(minus, us, check=False)
        fxx[..., b] = (dp.fx - dm.fx) / (2 * h)
        fux[..., b] = (dp.fu - dm.fu) / (2 * h)
    for d in range(nu):
        du = np.zeros(nu)
        du[d] = h
        dp = dynamics.linearize(xs, us + du, check=False)
        dm = dynamics.linearize(xs, us - du, check=False)
        fuu[..., d] = (dp.fu - dm.fu) / (2 * h)
    # Symmetrize in the two arguments, which halves the differencing noise.
    fxx = 0.5 * (fxx + fxx.transpose(0, 1, 3, 2))
    fuu = 0.5 * (fuu + fuu.transpose(0, 1, 3, 2))
    return fxx, fux, fuu
