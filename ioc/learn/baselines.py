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

import time
from dataclasses import dataclass, field

import numpy as np

from ioc.costs.imitation import TrajectoryLoss
from ioc.learn.base import LearnIterationInfo, demo_problems, json_values, template_problem
from ioc.solvers import Problem
from ioc.status import Outcome, Status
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


@dataclass(frozen=True)
class PolicyResult(Outcome):
    """A policy learned from demonstrations, with its rollouts from their starts."""

    policy: AffinePolicy
    demo_losses: Array
    """Imitation loss of the policy's rollout from each demonstration's start (M,); infinite
    where the rollout diverged."""
    status: Status
    message: str
    iterations: int
    """Aggregation rounds (DAgger), 0 for behavioural cloning."""
    plans: tuple[Trajectory, ...]
    """The rollouts from each demonstration's start."""
    timing: dict = field(default_factory=dict)
    """Wall time in seconds: ``total``."""
    method: str = ""
    history: tuple[LearnIterationInfo, ...] = ()
    weights = None
    """A policy has no cost weights."""

    @property
    def loss(self) -> float:
        """Total imitation loss of the rollouts."""
        return float(np.sum(self.demo_losses))

    def to_dict(self) -> dict:
        """The fit as JSON values (``fit.json``): no weights, the rollouts' losses."""
        return json_values({
            "method": self.method, "weights": None, "status": self.status.name.lower(),
            "message": self.message, "doubts": [], "iterations": self.iterations,
            "loss": self.loss, "demo_losses": [float(v) for v in self.demo_losses],
            "history": [], "timing": {k: float(v) for k, v in self.timing.items()},
            "inner_solves": 0,
        })  # fmt: skip

    def __repr__(self) -> str:
        return f"PolicyResult({self.status.name}, {self.method}, loss={self.loss:.4g})"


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

    name = "bc"

    def __init__(self, *, ridge: float = RIDGE) -> None:
        self.ridge = float(ridge)

    def fit(self, demos, template, *, weights_init=None, callback=None, runner=None):
        """Fits the policy; the demos must share one horizon.

        Arguments as the weight learners' ``fit``; ``weights_init``, ``callback`` and
        ``runner`` do not apply (no weights, no iterations, no inner solves).

        Returns:
            The :class:`PolicyResult`.
        """
        start = time.perf_counter()
        template = template_problem(template)
        pairs = demo_problems(template, demos)
        T = _common_horizon(pairs)
        samples = [[(d.xs[t], d.us[t]) for _, d in pairs] for t in range(T)]
        policy = fit_affine_policy(template.dynamics.space, samples, self.ridge)
        return _policy_result(self.name, policy, template, pairs, 0, start)


class DAgger:
    """DAgger with the planner under the true weights as the interactive expert.

    Args:
        solver: Planner for the expert's labels.
        expert_weights: The true weights (n_features,) of the template's cost; the template's
            own weights when None.
        iterations: Aggregation rounds after the initial behavioural cloning.
        ridge: Relative ridge on the gains.
    """

    name = "dagger"

    def __init__(
        self, solver, expert_weights=None, *, iterations: int = 4, ridge: float = RIDGE
    ) -> None:
        self.solver, self.iterations, self.ridge = solver, int(iterations), float(ridge)
        self.expert_weights = (
            None if expert_weights is None else np.asarray(expert_weights, dtype=float)
        )

    def fit(self, demos, template, *, weights_init=None, callback=None, runner=None):
        """Behavioural cloning, then ``iterations`` rounds of expert relabelling.

        Arguments as :meth:`BehaviouralCloning.fit`.
        """
        start = time.perf_counter()
        template = template_problem(template)
        pairs = demo_problems(template, demos)
        T = _common_horizon(pairs)
        space = template.dynamics.space
        samples = [[(d.xs[t], d.us[t]) for _, d in pairs] for t in range(T)]
        policy = fit_affine_policy(space, samples, self.ridge)
        weights = template.cost.weights if self.expert_weights is None else self.expert_weights
        expert = template.cost.with_weights(weights)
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
        return _policy_result(self.name, policy, template, pairs, self.iterations, start)


def _common_horizon(pairs) -> int:
    horizons = {len(d) for _, d in pairs}
    if len(horizons) != 1:
        raise ValueError(f"demos have horizons {sorted(horizons)}; the policy needs one horizon")
    return horizons.pop()


def _policy_result(name, policy, template, pairs, iterations, start) -> PolicyResult:
    plans, losses = [], []
    for _, demo in pairs:
        rollout = policy.rollout(template.dynamics, demo.xs[0])
        plans.append(rollout)
        finite = np.all(np.isfinite(rollout.xs))
        space = template.dynamics.space
        losses.append(TrajectoryLoss(space, demo.xs).value(rollout.xs, rollout.us) if finite
                      else np.inf)  # fmt: skip
    diverged = int(np.sum(np.isinf(losses)))
    message = f"{name}: affine policy over {len(policy.u_bar)} steps"
    status = Status.CONVERGED
    if diverged:
        status = Status.NUMERICAL_ERROR
        message += f"; the rollout diverges from {diverged} of {len(pairs)} demonstration starts"
    return PolicyResult(policy, np.array(losses, dtype=float), status, message, iterations,
                        tuple(plans), {"total": time.perf_counter() - start}, name)  # fmt: skip
