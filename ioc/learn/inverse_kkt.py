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

import time

import numpy as np
import scipy.optimize

from ioc.learn.base import LearnIterationInfo, LearnResult, Status, demo_problems, split_weights
from ioc.learn.identifiability import optimality_matrix
from ioc.learn.losses import TrajectoryLoss
from ioc.solvers import Problem
from ioc.types import Trajectory, as_vector


class InverseKKT:
    """Learns weights that make the demonstrations (closest to) optimal.

    Args:
        solver: Solver used only to report the plans and losses under the learned weights
            (``None`` skips them).
        fixed: Index or name of the weight held at its initial value; the last by default.
        nonnegative: Keep the weights >= 0.
    """

    def __init__(self, solver=None, *, fixed: int | str = -1, nonnegative: bool = True) -> None:
        self.solver, self.fixed, self.nonnegative = solver, fixed, bool(nonnegative)

    def fit(self, demos, template: Problem, *, weights_init=None, callback=None) -> LearnResult:
        """Solves the inverse-KKT QP; arguments as ``DirectLossMinimization.fit``."""
        start = time.perf_counter()
        cost = template.cost
        K = len(cost.weights)
        w0 = as_vector(cost.weights if weights_init is None else weights_init, K, "weights_init")
        if not np.any(w0):
            raise ValueError("weights_init is all zeros; the scale would be undefined")
        fixed, free = split_weights(cost, self.fixed)
        G = optimality_matrix(demos, template)
        lower = 0.0 if self.nonnegative else -np.inf
        out = scipy.optimize.lsq_linear(
            G[:, free], -G[:, fixed] * w0[fixed], bounds=(lower, np.inf), method="bvls"
        )
        w = w0.copy()
        w[free] = out.x
        learned = cost.with_weights(w)
        gradient = G[:, free].T @ (G @ w)
        info = LearnIterationInfo(1, w, float(out.cost), float(np.linalg.norm(gradient)))
        if callback is not None:
            try:
                callback(info)
            except StopIteration:
                pass
        plans, losses, inner = [], [], 0.0
        if self.solver is not None:
            for problem, demo in demo_problems(template, demos):
                t0 = time.perf_counter()
                r = self.solver.solve(problem.with_cost(learned), us_init=demo.us)
                inner += time.perf_counter() - t0
                plans.append(Trajectory(r.xs, r.us))
                losses.append(TrajectoryLoss(problem.dynamics.space, demo.xs).value(r.xs, r.us))
        status = Status.CONVERGED if out.success else Status.MAX_ITER
        return LearnResult(
            weights=w,
            cost=learned,
            demo_losses=np.array(losses),
            status=status,
            message=f"inverse KKT: {out.message}",
            iterations=1,
            history=(info,),
            inner_solves=len(plans),
            timing={"total": time.perf_counter() - start, "inner": inner},
            plans=tuple(plans),
        )
