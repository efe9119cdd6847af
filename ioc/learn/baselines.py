"""Baselines that learn a policy instead of a cost: behavioural cloning and DAgger.

Both fit a time-varying affine feedback policy ``u_t = u_bar_t + K_t (x_t (-) x_bar_t)`` by ridge
regression on demonstrated (or expert-labelled) state-control pairs at each knot. Behavioural
cloning regresses on the demonstrations only; DAgger (Ross, Gordon & Bagnell, AISTATS 2011)
rolls the current policy out from the training starts, asks the expert for the control at every
visited state and refits on the aggregated data. The expert here is the planner under the true
cost: the first control of the optimal plan from the visited state over the remaining horizon.
Comparing their plans from held-out starts with those of a learned cost shows what IOC buys.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ioc.learn.base import demo_problems
from ioc.solvers import Problem
from ioc.types import Array, Trajectory

RIDGE = 1e-1
"""Ridge on the gains, relative to the spread of the states: a handful of demonstrations never
determines a full gain matrix, and unregularised gains make the policy diverge."""


@dataclass(frozen=True)
class AffinePolicy:
    """``u_t = u_bar[t] + K[t] (x_t (-) x_bar[t])`` over a horizon."""

    x_bar: Array
    """Reference states (T, nx)."""
    u_bar: Array
    """Reference controls (T, nu)."""
    K: Array
    """Gains (T, nu, ndx)."""

    def rollout(self, dynamics, x0: Array) -> Trajectory:
        """Runs the policy through the dynamics from ``x0``."""
        T = self.u_bar.shape[0]
        xs, us = [np.asarray(x0, dtype=float)], []
        for t in range(T):
            dx = dynamics.space.difference(self.x_bar[t], xs[-1])
            us.append(self.u_bar[t] + self.K[t] @ dx)
            xs.append(dynamics.step(xs[-1], us[-1], check=False))
        return Trajectory(np.array(xs), np.array(us))


def fit_affine_policy(space, samples: list[list[tuple[Array, Array]]], ridge: float = RIDGE):
    """Ridge regression of ``u`` on ``x (-) x_bar`` at each knot; ``samples[t]`` = [(x, u), ...]."""
    T = len(samples)
    nx, nu = samples[0][0][0].size, samples[0][0][1].size
    x_bar, u_bar = np.empty((T, nx)), np.empty((T, nu))
    K = np.zeros((T, nu, space.ndx))
    for t, pairs in enumerate(samples):
        xs = np.array([x for x, _ in pairs])
        us = np.array([u for _, u in pairs])
        x_bar[t] = xs[np.argmin(np.linalg.norm(xs - xs.mean(axis=0), axis=1))]
        dx = np.array([space.difference(x_bar[t], x) for x in xs])
        dx_mean, u_mean = dx.mean(axis=0), us.mean(axis=0)
        A, B = dx - dx_mean, us - u_mean
        scale = max(float(np.sum(A * A)) / max(len(xs), 1), 1e-12)
        K[t] = np.linalg.solve(A.T @ A + ridge * scale * np.eye(space.ndx), A.T @ B).T
        u_bar[t] = u_mean - K[t] @ dx_mean
        x_bar[t] = space.integrate(x_bar[t], np.zeros(space.ndx))
    return AffinePolicy(x_bar, u_bar, K)


class BehaviouralCloning:
    """Time-varying affine policy regressed on the demonstrations (same horizon each).

    Args:
        ridge: Relative ridge on the gains.
    """

    def __init__(self, *, ridge: float = RIDGE) -> None:
        self.ridge = float(ridge)

    def fit(self, demos, template: Problem) -> AffinePolicy:
        """Fits the policy; the demos must share one horizon."""
        pairs = demo_problems(template, demos)
        T = _common_horizon(pairs)
        samples = [[(d.xs[t], d.us[t]) for _, d in pairs] for t in range(T)]
        return fit_affine_policy(template.dynamics.space, samples, self.ridge)


class DAgger:
    """DAgger with the planner under the true weights as the interactive expert.

    Args:
        solver: Planner for the expert's labels.
        expert_weights: The true weights (n_features,) of the template's cost.
        iterations: Aggregation rounds after the initial behavioural cloning.
        ridge: Relative ridge on the gains.
    """

    def __init__(
        self, solver, expert_weights, *, iterations: int = 4, ridge: float = RIDGE
    ) -> None:
        self.solver, self.iterations, self.ridge = solver, int(iterations), float(ridge)
        self.expert_weights = np.asarray(expert_weights, dtype=float)

    def fit(self, demos, template: Problem) -> AffinePolicy:
        """Behavioural cloning, then ``iterations`` rounds of expert relabelling."""
        pairs = demo_problems(template, demos)
        T = _common_horizon(pairs)
        space = template.dynamics.space
        samples = [[(d.xs[t], d.us[t]) for _, d in pairs] for t in range(T)]
        policy = fit_affine_policy(space, samples, self.ridge)
        expert = template.cost.with_weights(self.expert_weights)
        for _ in range(self.iterations):
            for problem, _ in pairs:
                visited = policy.rollout(template.dynamics, problem.x0)
                for t in range(T):
                    x = visited.xs[t]
                    if not np.all(np.isfinite(x)):
                        break  # the policy diverged: label the states before it only
                    plan = self.solver.solve(
                        Problem(template.dynamics, expert, x, T - t, template.u_bounds)
                    )
                    samples[t].append((x, plan.us[0]))
            policy = fit_affine_policy(space, samples, self.ridge)
        return policy


def _common_horizon(pairs) -> int:
    horizons = {len(d) for _, d in pairs}
    if len(horizons) != 1:
        raise ValueError(f"demos have horizons {sorted(horizons)}; the policy needs one horizon")
    return horizons.pop()
