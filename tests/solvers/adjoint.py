"""The gradient of the total cost of a rollout with respect to the controls, by adjoints."""

from __future__ import annotations

import numpy as np


def control_gradient(problem, xs, us):
    """d cost(rollout(x0, us)) / d us, shape (T, nu), at a feasible trajectory xs."""
    d = problem.dynamics.linearize(xs, us)
    c = problem.cost.derivatives(xs, us)
    lam = c.lx[-1]
    grad = np.empty_like(us)
    for t in reversed(range(us.shape[0])):
        grad[t] = c.lu[t] + d.fu[t].T @ lam
        lam = c.lx[t] + d.fx[t].T @ lam
    return grad
