"""Inverse KKT: weights from the optimality conditions of the demonstrations, in one QP.

Englert, Vien & Toussaint, "Inverse KKT: learning cost functions of manipulation tasks from
demonstrations", IJRR 2017. At an optimal demonstration the control gradient of the cost
vanishes; with the dynamics eliminated by adjoints (the multipliers are the costates along the
demonstrated states) this is ``G w = 0``, ``G`` from :func:`optimality_matrix`. The learner
solves the non-negative least-squares problem (a convex QP)

    min_w ||G w||^2   s.t.  w >= 0,  w_fixed = its initial value     (the scale),

with ``scipy.optimize.lsq_linear``. No inner solve is needed: it is the fast baseline and the
natural warm start of the bilevel learners. Noise in the demonstrations biases it (the
gradient is evaluated on noisy states), which the bilevel learners do not suffer from.
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from ioc.learn.base import FitStopped, Status
from ioc.learn.fit import BaseLearner, Fit
from ioc.learn.identifiability import optimality_matrix
from ioc.types import Array


class _Run(Fit):
    def learn(self) -> tuple[Array, Status, str]:
        G = optimality_matrix(self.demos, self.template)
        if not np.all(np.isfinite(G)):
            raise FitStopped(
                Status.NUMERICAL_ERROR, "inverse KKT: the optimality conditions are not finite "
                "on the demonstrations (values too large to square)",
            )  # fmt: skip
        fixed, free, w0 = self.fixed, self.free, self.w0
        lower = 0.0 if self.learner.nonnegative else -np.inf
        out = scipy.optimize.lsq_linear(
            G[:, free], -G[:, fixed] * w0[fixed], bounds=(lower, np.inf), method="bvls"
        )
        w = w0.copy()
        w[free] = out.x
        gradient = G[:, free].T @ (G @ w)
        self.record(w, float(out.cost), float(np.linalg.norm(gradient)))
        status = Status.CONVERGED if out.success else Status.MAX_ITER
        return w, status, f"inverse KKT: {out.message}"


class InverseKKT(BaseLearner):
    """Learns weights that make the demonstrations (closest to) optimal.

    Args:
        solver: Solver used only to report the plans and losses under the learned weights
            (``None`` skips them).
        fixed: Index or name of the weight held at its initial value; the last by default.
        nonnegative: Keep the weights >= 0.
        verbose: 0 silent, 1 a summary line, 2 a line per iteration.
    """

    name = "inverse_kkt"
    Run = _Run

    def __init__(
        self, solver=None, *, fixed: int | str = -1, nonnegative: bool = True, verbose: int = 0
    ) -> None:
        self.solver, self.fixed, self.nonnegative = solver, fixed, bool(nonnegative)
        self.verbose = int(verbose)

    def __repr__(self) -> str:
        return f"InverseKKT(fixed={self.fixed!r}, nonnegative={self.nonnegative})"
