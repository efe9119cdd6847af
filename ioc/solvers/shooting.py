"""One solve of a shooting solver: its workspace, trajectory and iteration loop.

An iteration follows Crocoddyl's ``SolverDDP::solve`` / ``SolverFDDP::solve`` (Mastalli et al.,
ICRA 2020) in three named steps:

- :meth:`ShootingRun.compute_direction`: linearize at the current trajectory (after an accepted
  step) and solve the LQ subproblem (:func:`ioc.solvers.lq.riccati`), raising the
  regularisation until ``Quu`` is positive definite;
- :meth:`ShootingRun.try_step`: the backtracking line search over closed-loop rollouts
  (:mod:`ioc.solvers.rollout`), accepting a step whose actual decrease is at least
  ``accept_ratio`` times the expected ``alpha (d0 + alpha d1 / 2)``;
- :meth:`ShootingRun.stopping_criteria`: convergence when the trajectory is feasible and
  ``|d0 + d1 / 2| < tol``, failure when no step is accepted at the largest regularisation.

The options and their defaults are those of :class:`ioc.solvers.ddp.ShootingSolver`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ioc.dynamics.finite_difference import second_derivatives
from ioc.numdiff import gradient_jacobians
from ioc.solvers.callbacks import PrintIterations
from ioc.solvers.lq import LQProblem, RiccatiSolution, riccati
from ioc.solvers.results import IterationInfo, SolveResult, Status
from ioc.solvers.rollout import differences, feedback_rollout, gaps
from ioc.types import Array, Trajectory, as_matrix

STEP_LENGTHS = tuple(0.5**i for i in range(10))
"""Line-search step lengths, halving from 1 (Crocoddyl's default ``alphas``)."""
STEP_DECREASE_REG = 0.5
"""After a step longer than this, the regularisation decreases (Crocoddyl's th_stepdec)."""
STEP_INCREASE_REG = 0.01
"""After a step of at most this, the regularisation increases (Crocoddyl's th_stepinc)."""
NEWTON_SWITCH = 1e5
"""DDP takes Newton's step once the expected decrease is below this multiple of ``tol``."""
TH_GRAD = 1e-12
"""Below this expected decrease any step is accepted: the gradient vanishes (th_grad)."""


@dataclass(frozen=True)
class LineSearch:
    """The outcome of :meth:`ShootingRun.try_step`."""

    accepted: bool
    """Whether a step was taken."""
    alpha: float
    """The last step length tried (the accepted one, if any)."""
    d0: float
    """Expected-decrease coefficients at that step: ``dV_exp = alpha (d0 + alpha d1 / 2)``."""
    d1: float
    trials: int
    """Rollouts made (steps rejected beforehand are not rolled out)."""


class ShootingRun:
    """The state of one solve (see the module docstring); built by ``ShootingSolver.solve``."""

    def __init__(self, solver, problem, us_init, xs_init, callback) -> None:
        self.solver = solver
        self.problem = problem
        self.dynamics = dynamics = problem.dynamics
        self.space = space = dynamics.space
        self.data = data = problem.thread_data()
        cost_data = {} if data.cost is None else {"data": data.cost}
        self._cost_value = lambda xs, us: problem.cost.value(xs, us, check=False, **cost_data)
        self._cost_derivatives = lambda xs, us: problem.cost.derivatives(
            xs, us, check=False, **cost_data
        )
        T, nu, nx, ndx = problem.horizon, dynamics.nu, space.nx, space.ndx
        self.T, self.nu, self.ndx = T, nu, ndx
        if us_init is None:
            us_init = solver.initial_controls(problem)
        us = as_matrix(us_init, (T, nu), "us_init", "(horizon, nu)")
        self.u_bounds = problem.u_bounds
        if self.u_bounds is not None:
            us = np.clip(us, *self.u_bounds)
        if xs_init is None:
            xs = dynamics.rollout(problem.x0, us, data=data.dynamics)
            self.feasible = True
        else:
            xs = as_matrix(xs_init, (T + 1, nx), "xs_init", "(horizon + 1, nx)")
            self.feasible = False
        self.xs, self.us = xs, us
        self.callbacks = [c for c in (callback,) if c is not None]
        if solver.verbose >= 2:
            self.callbacks.insert(0, PrintIterations())
        self.sweep = RiccatiSolution.zeros(T, nu=nu, ndx=ndx)  # reused across iterations
        self.fs = np.zeros((T + 1, ndx))
        self.history: list[IterationInfo] = []
        self.trials = self.skipped = 0
        self.cost = math.nan
        self.reg = solver.reg_init
        self.recalc = True
        self.was_feasible = False
        self.lq: LQProblem | None = None
        # Whether the next direction is Newton's (DDP) rather than Gauss-Newton's.
        self.newton = solver.second_order and solver.newton_from_start

    # -- the three steps ------------------------------------------------------------------------

    def compute_direction(self, iteration: int) -> SolveResult | None:
        """Linearizes (after an accepted step) and solves the LQ subproblem.

        Raises the regularisation until ``Quu`` is positive definite.

        Returns:
            None on success, else the final result (non-finite derivatives, or ``Quu``
            indefinite at the largest regularisation).
        """
        solver = self.solver
        while True:
            if self.recalc:
                self.lq = self._linearize()
                if self.lq is None:
                    return self._result(
                        Status.NUMERICAL_ERROR,
                        f"non-finite derivatives at iteration {iteration}", iteration - 1,
                    )  # fmt: skip
                self.recalc = False
            if riccati(self._with_bounds(self.lq), self.reg, self.sweep) < 0:
                return None
            if self.newton and not solver.newton_from_start:
                # Not a minimum of Newton's model here: take Gauss-Newton's step instead.
                self.newton, self.recalc = False, True
                continue
            if self.reg >= solver.reg_max:
                return self._result(
                    Status.LINE_SEARCH_FAILED,
                    f"Quu not positive definite at the largest regularisation {self.reg:.1e}",
                    iteration - 1,
                )  # fmt: skip
            self.reg = min(self.reg * solver.reg_factor, solver.reg_max)

    def try_step(self) -> LineSearch:
        """Backtracking line search from the full step; takes the first acceptable one."""
        dg, dq = self._expected_terms()
        d0, d1 = dg, dq
        alpha = STEP_LENGTHS[-1]
        # Without gaps the expected change does not depend on the trial: a step whose expected
        # change is negative can only be rejected, so its rollout is skipped (Crocoddyl rolls
        # it out and rejects it; the iterations are the same).
        predictable = self.feasible or not self.solver.multiple_shooting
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
            if self._acceptable(alpha, d0, d1, self.cost - cost_try):
                self._accept(alpha, xs_try, us_try, cost_try)
                return LineSearch(True, alpha, d0, d1, self.trials - trials_before)
        return LineSearch(False, alpha, d0, d1, self.trials - trials_before)

    def stopping_criteria(self, search: LineSearch, stop: float, iteration: int):
        """The final result if the solve ends after this iteration, else None."""
        solver = self.solver
        if self.was_feasible and stop < solver.tol:
            return self._result(
                Status.CONVERGED, f"converged: expected decrease {stop:.2e} < tol", iteration
            )
        if not search.accepted and self.reg >= solver.reg_max:
            return self._result(
                Status.LINE_SEARCH_FAILED,
                f"no step decreased the cost at iteration {iteration} "
                f"(regularisation at its maximum {self.reg:.1e})", iteration,
            )  # fmt: skip
        return None

    # -- loop -----------------------------------------------------------------------------------

    def iterate(self) -> SolveResult:
        """Runs the iterations; returns the result (never raises on non-convergence)."""
        solver = self.solver
        failure = self._start()
        if failure is not None:
            return failure
        stop = math.inf
        for iteration in range(1, solver.max_iter + 1):
            failure = self.compute_direction(iteration)
            if failure is not None:
                return failure
            used_reg = self.reg
            search = self.try_step()
            self._update_regularisation(search.alpha)
            stop = abs(search.d0 + 0.5 * search.d1)
            self._update_newton(search, stop, used_reg)
            info = self._record(iteration, search, stop, used_reg)
            try:
                for callback in self.callbacks:
                    callback(info)
            except StopIteration:
                return self._result(Status.STOPPED_BY_CALLBACK, "stopped by callback", iteration)
            outcome = self.stopping_criteria(search, stop, iteration)
            if outcome is not None:
                return outcome
        return self._result(
            Status.MAX_ITER,
            f"maximum number of iterations ({solver.max_iter}) reached; "
            f"expected decrease {stop:.2e}",
            solver.max_iter,
        )

    # -- pieces ---------------------------------------------------------------------------------

    def _start(self) -> SolveResult | None:
        if not np.all(np.isfinite(self.xs)):
            return self._result(Status.NUMERICAL_ERROR, "the initial rollout is not finite")
        self.cost = float(self._cost_value(self.xs, self.us))
        if not math.isfinite(self.cost):
            return self._result(Status.NUMERICAL_ERROR, "the initial cost is not finite")
        return None

    def _linearize(self) -> LQProblem | None:
        """The LQ subproblem at the current trajectory, or None if a derivative is not finite."""
        xs, us, ddata = self.xs, self.us, self.data.dynamics
        d = self.dynamics.linearize(xs, us, check=False, data=ddata)
        second = None
        if self.newton:
            second = second_derivatives(
                self.dynamics, xs[: self.T], us, step=self.solver.fd_step, data=ddata
            )
        cd = self._cost_derivatives(xs, us)
        hessians = (cd.lxx, cd.lux, cd.luu)
        if self.newton and self.solver.exact_cost_hessians:  # Newton's step
            hessians = gradient_jacobians(
                self._cost_derivatives, self.space, xs, us, step=self.solver.fd_step
            )
        arrays = (d.fx, d.fu, cd.lx, cd.lu, *hessians)
        # A sum is non-finite iff an entry is (or it overflows past 1e308): one pass, no temporary.
        if not math.isfinite(sum(float(np.add.reduce(a, axis=None)) for a in arrays)):
            return None
        if not self.feasible:
            gaps(self.dynamics, ddata, self.problem.x0, xs, us, self.fs)
        fs = None if self.feasible else self.fs
        return LQProblem(*arrays, gaps=fs, second_order=second)

    def _with_bounds(self, lq: LQProblem) -> LQProblem:
        if self.u_bounds is None:
            return lq
        lower, upper = self.u_bounds
        return LQProblem(
            lq.fx, lq.fu, lq.lx, lq.lu, lq.lxx, lq.lux, lq.luu, gaps=lq.gaps,
            du_bounds=(lower - self.us, upper - self.us), second_order=lq.second_order,
        )  # fmt: skip

    def _expected_terms(self) -> tuple[float, float]:
        """Dg and dq of Crocoddyl's updateExpectedImprovement."""
        dg, dq = self.sweep.expected_terms()
        if not self.feasible:
            fs, Vx, Vxx = self.fs, self.sweep.Vx, self.sweep.Vxx
            dg -= float(np.einsum("ti,ti->", Vx, fs))
            dq += float(np.einsum("ti,tij,tj->", fs, Vxx, fs))
        return dg, dq

    def _expected(self, dg: float, dq: float, xs_try: Array) -> tuple[float, float]:
        if self.feasible or not self.solver.multiple_shooting:
            return dg, dq
        dx = differences(self.space, xs_try, self.xs)
        dv = -float(np.einsum("ti,tij,tj->", self.fs, self.sweep.Vxx, dx))
        return dg + dv, dq - 2.0 * dv

    def _acceptable(self, alpha: float, d0: float, d1: float, dV: float) -> bool:
        solver = self.solver
        multiple_shooting = solver.multiple_shooting
        dV_exp = alpha * (d0 + 0.5 * alpha * d1)
        if dV_exp >= 0:
            return (
                abs(d0) < TH_GRAD
                or dV > solver.accept_ratio * dV_exp
                or (not multiple_shooting and not self.feasible)
            )
        return (
            multiple_shooting and not self.feasible and dV > solver.accept_ratio_infeasible * dV_exp
        )

    def _accept(self, alpha: float, xs: Array, us: Array, cost: float) -> None:
        self.was_feasible = self.feasible
        self.xs, self.us, self.cost = xs, us, cost
        self.feasible = self.was_feasible or alpha == 1.0 or not self.solver.multiple_shooting
        if self.feasible:
            self.fs[:] = 0.0
        self.recalc = True

    def _forward(self, alpha: float) -> tuple[Array, Array, float]:
        """Trial trajectory for step length alpha and its cost (NaN if it diverged)."""
        closing_gaps = self.solver.multiple_shooting and not self.feasible and alpha != 1.0
        xs_try, us_try = feedback_rollout(
            self.dynamics, self.data.dynamics, self.problem.x0, (self.xs, self.us),
            (self.sweep.K, self.sweep.k), alpha, u_bounds=self.u_bounds,
            fs=self.fs if closing_gaps else None,
        )  # fmt: skip
        with np.errstate(all="ignore"):
            if not math.isfinite(float(np.add.reduce(xs_try, axis=None))):  # as in _linearize
                return xs_try, us_try, math.nan
            cost = float(self._cost_value(xs_try, us_try))
        return xs_try, us_try, cost

    def _update_newton(self, search: LineSearch, stop: float, used_reg: float) -> None:
        """DDP's switch between Gauss-Newton's and Newton's step (see ``ioc.solvers.ddp.DDP``)."""
        solver = self.solver
        if not solver.second_order or solver.newton_from_start:
            return
        trusted = search.accepted and used_reg <= solver.reg_min and self.feasible
        newton = trusted and stop < NEWTON_SWITCH * solver.tol
        if newton != self.newton:
            self.newton, self.recalc = newton, True

    def _update_regularisation(self, alpha: float) -> None:
        solver = self.solver
        if alpha > STEP_DECREASE_REG:
            self.reg = max(self.reg / solver.reg_factor, solver.reg_min)
        if alpha <= STEP_INCREASE_REG:
            self.reg = min(self.reg * solver.reg_factor, solver.reg_max)

    def _record(
        self, iteration: int, search: LineSearch, stop: float, used_reg: float
    ) -> IterationInfo:
        gap = 0.0
        if not self.feasible:
            if search.accepted:
                gaps(self.dynamics, self.data.dynamics, self.problem.x0, self.xs, self.us, self.fs)
            gap = float(np.abs(self.fs).max())
        step = search.alpha if search.accepted else 0.0
        info = IterationInfo(iteration, self.cost, stop, step, used_reg, gap, search.trials)
        self.history.append(info)
        return info

    def _result(self, status: Status, message: str, iterations: int = 0) -> SolveResult:
        if not self.feasible:
            gaps(self.dynamics, self.data.dynamics, self.problem.x0, self.xs, self.us, self.fs)
        return SolveResult(
            trajectory=Trajectory(self.xs.copy(), self.us.copy()),
            K=self.sweep.K.copy(),
            k=self.sweep.k.copy(),
            cost=self.cost,
            status=status,
            message=f"{status.value}: {message}" if status is not Status.CONVERGED else message,
            iterations=iterations,
            history=tuple(self.history),
            gaps=self.fs.copy(),
        )
