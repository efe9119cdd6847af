"""Scale search: the one multiple of the initial weights that best reproduces the demonstrations.

A baseline with a single unknown: the free weights are ``s w_init`` (the fixed weight keeps its
value) and ``s`` minimises the summed imitation loss of the plans, ``F(s) = sum_i L_i(xi_i*(s
w_init))``, by golden sections on ``log s`` within ``[1 / bracket, bracket]``. It shows how
much of a fit is the balance between the fixed weight and the others, and costs one solve per
demonstration per iteration.
"""

from __future__ import annotations

import numpy as np

from ioc.learn.base import Status
from ioc.learn.fit import BaseLearner, Fit, trajectory_loss
from ioc.types import Array

GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


class _Run(Fit):
    def scaled(self, log_s: float) -> Array:
        w = self.w0.copy()
        w[self.free] *= np.exp(log_s)
        return w

    def objective(self, w: Array) -> float:
        plans = self.solve_plans(w, loss=trajectory_loss, **self.around_demos())
        return float(sum(p.loss for p in plans))

    def learn(self) -> tuple[Array, Status, str]:
        lo, hi = -np.log(self.learner.bracket), np.log(self.learner.bracket)
        a, b = hi - GOLDEN * (hi - lo), lo + GOLDEN * (hi - lo)
        fa, fb = self.objective(self.scaled(a)), self.objective(self.scaled(b))
        for _ in range(self.learner.max_iter):
            if fa < fb:
                hi, b, fb = b, a, fa
                a = hi - GOLDEN * (hi - lo)
                fa = self.objective(self.scaled(a))
            else:
                lo, a, fa = a, b, fb
                b = lo + GOLDEN * (hi - lo)
                fb = self.objective(self.scaled(b))
            best = a if fa < fb else b
            self.record(self.scaled(best), min(fa, fb), float("nan"))
        best = a if fa < fb else b
        status = Status.CONVERGED if hi - lo < 1e-3 else Status.MAX_ITER
        return self.scaled(best), status, f"scale search: s = {np.exp(best):.6g} (log s to {hi - lo:.1e})"


class ScaleSearch(BaseLearner):
    """Learns the one scale of ``weights_init``'s free weights against the fixed one.

    Args:
        solver: Inner optimal-control solver.
        fixed: Index or name of the weight that keeps its value; the last by default.
        max_iter: Golden-section iterations (each one solve per demonstration).
        bracket: The scale is searched within ``[1 / bracket, bracket]``.
        verbose: 0 silent, 1 a summary line, 2 a line per iteration.
    """

    name = "scale_search"
    Run = _Run

    def __init__(self, solver, *, fixed: int | str = -1, max_iter: int = 30,
                 bracket: float = 1e3, verbose: int = 0) -> None:  # fmt: skip
        if not bracket > 1:
            raise ValueError(f"bracket must be > 1; got {bracket}")
        self.solver, self.fixed, self.max_iter = solver, fixed, int(max_iter)
        self.bracket, self.verbose = float(bracket), int(verbose)
