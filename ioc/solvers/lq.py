"""The linear-quadratic subproblem of the shooting solvers and its Riccati solution.

Every Newton-type step of :mod:`ioc.solvers.ddp`, the sensitivity LQR of
:mod:`ioc.solvers.sensitivity` and the Laplace terms of the MaxEnt learner solve the same
time-varying LQ problem (Mastalli et al., "Crocoddyl", ICRA 2020, eqs. (5)-(9)):

    minimise   sum_t [ lx_t' dx_t + lu_t' du_t + 0.5 dx_t' lxx_t dx_t + du_t' lux_t dx_t
                       + 0.5 du_t' luu_t du_t ] + lx_T' dx_T + 0.5 dx_T' lxx_T dx_T
    subject to dx_{t+1} = fx_t dx_t + fu_t du_t + fs_{t+1},   dx_0 = fs_0,
               du_lb_t <= du_t <= du_ub_t                      (optional box),

with, for DDP, the dynamics' second-order terms contracted with the next value gradient. An
:class:`LQProblem` names these arrays (trajax's ``tvlqr(Q, q, R, r, M, A, B, c)``, aligator's
``LQRKnot``); :func:`riccati` solves it into a :class:`RiccatiSolution` with the compiled kernel
of :mod:`ioc.solvers.riccati`. The minimiser is ``du_t = -k_t - K_t dx_t``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ioc.solvers.riccati import backward_pass
from ioc.types import Array

__all__ = ["LQProblem", "RiccatiSolution", "riccati"]

# The kernel's signature takes every array; these stand where a problem has no such term (never
# read: the kernel's flags skip them). One shape per rank keeps one compiled specialisation.
_NO_TENSOR = np.zeros((1, 1, 1, 1))
_NO_MATRIX = np.zeros((1, 1))


@dataclass(frozen=True, eq=False)
class LQProblem:
    """A time-varying LQ problem over ``T`` steps in the tangent space (see the module docstring).

    The arrays are used as given (not copied): build one per backward pass.
    """

    fx: Array
    """Dynamics Jacobians w.r.t. the state, (T, ndx, ndx)."""
    fu: Array
    """Dynamics Jacobians w.r.t. the controls, (T, ndx, nu)."""
    lx: Array
    """Cost gradients w.r.t. the states, (T + 1, ndx)."""
    lu: Array
    """Cost gradients w.r.t. the controls, (T, nu)."""
    lxx: Array
    """Cost Hessians w.r.t. the states, (T + 1, ndx, ndx)."""
    lux: Array
    """Cost cross Hessians, (T, nu, ndx)."""
    luu: Array
    """Cost Hessians w.r.t. the controls, (T, nu, nu)."""
    gaps: Array | None = None
    """Defects ``fs`` (T + 1, ndx) of a multiple-shooting trajectory; None when it is feasible."""
    du_bounds: tuple[Array, Array] | None = None
    """``(du_lb, du_ub)``, each (T, nu): bounds on the control step ``-k`` (box QP per knot),
    applied once the trajectory is feasible (Crocoddyl's BoxFDDP); None when unbounded."""
    second_order: tuple[Array, Array, Array] | None = None
    """``(fxx, fux, fuu)``, (T, ndx, ndx, ndx), (T, ndx, nu, ndx), (T, ndx, nu, nu), indexed
    [knot, output, first, second argument]: DDP's terms ``sum_i Vx'_i f_i''``; None for
    Gauss-Newton."""

    @property
    def horizon(self) -> int:
        """Number of steps T."""
        return self.fu.shape[0]


@dataclass(frozen=True, eq=False)
class RiccatiSolution:
    """Buffers the Riccati sweep writes in place; allocate once with :meth:`zeros` and reuse."""

    K: Array
    """Feedback gains (T, nu, ndx)."""
    k: Array
    """Feedforward terms (T, nu); on input, the box QPs' warm start."""
    Vx: Array
    """Value gradients (T + 1, ndx)."""
    Vxx: Array
    """Value Hessians (T + 1, ndx, ndx)."""
    Qu: Array
    """Q-function gradients w.r.t. the controls (T, nu), zero on controls clamped by the box."""
    Quuk: Array
    """``Quu k`` (T, nu)."""

    @classmethod
    def zeros(cls, horizon: int, ndx: int, nu: int) -> RiccatiSolution:
        """Zero buffers for a horizon of ``horizon`` steps."""
        T = horizon
        return cls(
            K=np.zeros((T, nu, ndx)),
            k=np.zeros((T, nu)),
            Vx=np.zeros((T + 1, ndx)),
            Vxx=np.zeros((T + 1, ndx, ndx)),
            Qu=np.zeros((T, nu)),
            Quuk=np.zeros((T, nu)),
        )

    def expected_terms(self) -> tuple[float, float]:
        """Crocoddyl's ``dg = sum Qu'k`` and ``dq = -sum k'Quu k``.

        On a feasible trajectory a step ``alpha`` is expected to decrease the cost by
        ``alpha (dg + alpha dq / 2)``.
        """
        k = self.k.ravel()
        dg = float(self.Qu.ravel() @ k)
        dq = -float(k @ self.Quuk.ravel())
        return dg, dq


def riccati(lq: LQProblem, reg: float, out: RiccatiSolution) -> int:
    """Solves the LQ problem by the Riccati recursion, in place into ``out``.

    Args:
        lq: The problem.
        reg: Levenberg-Marquardt regularisation added to ``Quu`` and ``Vxx``.
        out: The solution buffers (their shapes match ``lq``).

    Returns:
        -1 on success, else the knot where ``Quu`` is not positive definite (``out`` is then
        partially overwritten).
    """
    feasible = lq.gaps is None
    bounded = lq.du_bounds is not None
    du_lb, du_ub = lq.du_bounds if bounded else (_NO_MATRIX, _NO_MATRIX)
    second = lq.second_order is not None
    fxx, fux, fuu = lq.second_order if second else (_NO_TENSOR, _NO_TENSOR, _NO_TENSOR)
    gaps = _NO_MATRIX if feasible else lq.gaps
    return backward_pass(
        lq.fx, lq.fu, lq.lx, lq.lu, lq.lxx, lq.lux, lq.luu, gaps, reg, feasible, bounded,
        du_lb, du_ub, second, fxx, fux, fuu, out.K, out.k, out.Vx, out.Vxx, out.Qu, out.Quuk,
    )  # fmt: skip
