"""Shooting solvers: iLQR (Gauss-Newton DDP) and feasibility-driven multiple shooting (FDDP).

Both iterate a Riccati backward pass (:mod:`ioc.solvers.lq`) and a line search over a
nonlinear forward pass (:mod:`ioc.solvers.rollout`), with Levenberg-Marquardt regularisation,
and follow Crocoddyl's ``SolverDDP`` and ``SolverFDDP`` (Mastalli et al., ICRA 2020) step for
step so that both reach the same optimum in the same number of iterations:

- expected improvement of a step ``alpha``: ``alpha (d0 + alpha d1 / 2)`` with
  ``d0 = sum Qu'k``, ``d1 = -sum k'Quu k`` (plus the gap terms of Mastalli et al., eq. (15), for
  FDDP on an infeasible trajectory);
- a step is accepted when the actual decrease is at least ``accept_ratio`` times the expected one;
- the regularisation is divided by ``reg_factor`` after a step longer than ``0.5`` and multiplied
  by it after a step of at most ``0.01`` (or when ``Quu`` is not positive definite);
- convergence when the trajectory is feasible and ``|d0 + d1 / 2| < tol``.

``DDP`` switches from ILQR's Gauss-Newton step to Newton's near the optimum (see :class:`DDP`).
``ILQR`` rolls the dynamics out in full at every trial step (single shooting), so any warm start
becomes feasible after the first accepted step. ``FDDP`` keeps the gaps ``f(x_t, u_t) (-) x_{t+1}``
and closes them by the fraction ``alpha`` per step, so it accepts an infeasible warm start such as
a recorded demonstration. With control bounds in the problem, the backward pass solves a box QP
per knot (projected Newton, Tassa et al., ICRA 2014) and trial controls are clamped: Crocoddyl's
``SolverBoxDDP`` / ``SolverBoxFDDP``. The iteration itself is
:class:`ioc.solvers.shooting.ShootingRun`; the classes here hold configuration only.
"""

from __future__ import annotations

from collections.abc import Callable

from ioc.solvers.problem import Problem
from ioc.solvers.results import IterationInfo, SolveResult
from ioc.solvers.shooting import ShootingRun
from ioc.solvers.warm_start import quasi_static
from ioc.types import Array

Callback = Callable[[IterationInfo], None]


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
    accept_ratio_infeasible = 0.0  # used by multiple shooting only (FDDP)
    exact_cost_hessians = False  # options of DDP
    newton_from_start = False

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
        run = ShootingRun(self, problem, us_init, xs_init, callback)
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
    """Differential dynamic programming: Gauss-Newton's step far from an optimum, Newton's near it.

    Newton's step adds to the Q-function Hessians the dynamics' second-order terms
    ``sum_i Vx'_i d^2 f_i`` (Mayne 1966; Tassa et al. 2012) and uses the cost's full Hessians
    (the residual features' ``r d^2 r`` terms included). Far from an optimum that Hessian can be
    indefinite and its model poor, while Gauss-Newton's is positive semi-definite; near a strict
    local minimum it is positive definite and Newton's convergence is quadratic, where
    Gauss-Newton's is only linear, at the rate the neglected curvature sets. So DDP iterates as
    :class:`ILQR` until a step is accepted at the regularisation floor (the local model is
    trusted, Levenberg-Marquardt does not damp it) with an expected decrease below
    ``NEWTON_SWITCH * tol`` (:mod:`ioc.solvers.shooting`), then takes Newton's steps; it returns
    to Gauss-Newton's when Newton's ``Quu`` is not positive definite (the model has no minimum
    there), or when a step is rejected or taken with a larger regularisation. From the
    quasi-static start it takes no more iterations than ILQR on the reaching problems.

    On a linear-quadratic problem DDP equals :class:`ILQR`. The second derivatives are central
    differences of the analytic first derivatives (``2 (ndx + nu)`` extra linearizations and as
    many cost gradients per Newton iteration). On manifolds the dynamics tensor is taken in the
    tangent coordinates at each knot without transport terms: exact on vector spaces, an
    approximation elsewhere.

    Args:
        fd_step: Step of the central differences of ``fx``, ``fu`` and the cost gradients.
        exact_cost_hessians: Newton's step with the cost's full Hessians (the default); False
            keeps the cost's Gauss-Newton Hessians with the dynamics' second-order terms (the
            classic DDP of Tassa et al., whose tail is linear).
        newton_from_start: Take the second-order step from the first iteration, raising the
            regularisation where ``Quu`` is not positive definite, instead of switching from
            Gauss-Newton's. The other options are those of :class:`ShootingSolver`.
    """

    second_order = True

    def __init__(
        self,
        *,
        fd_step: float = 1e-5,
        exact_cost_hessians: bool = True,
        newton_from_start: bool = False,
        **options,
    ) -> None:
        super().__init__(**options)
        self.fd_step = float(fd_step)
        self.exact_cost_hessians = bool(exact_cost_hessians)
        self.newton_from_start = bool(newton_from_start)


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

    @classmethod
    def like(cls, solver: ShootingSolver) -> FDDP:
        """An FDDP with the shared options of another shooting solver, silent.

        The options: tolerance, iteration limit, regularisation, acceptance, warm start.
        """
        return cls(
            max_iter=solver.max_iter, tol=solver.tol, reg_init=solver.reg_init,
            reg_min=solver.reg_min, reg_max=solver.reg_max, reg_factor=solver.reg_factor,
            accept_ratio=solver.accept_ratio, initial_controls=solver.initial_controls,
        )  # fmt: skip
