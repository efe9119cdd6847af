"""The strategies of :mod:`ioc.learn.dlm`: where its inner solves start, and how its outer loop
gets its gradients and runs (see that module's docstring for the comparisons behind them).

A warm start has ``warm_starts(run) -> dict`` of the tasks' ``us_init`` (and ``xs_init``) lists;
a gradient route has ``gradient(run, w)`` and ``minimise(run, theta0) -> (theta, status,
message)``, calling back into the DLM run (``run.least_squares``, ``run.lbfgs``, ...).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ioc.learn.base import Status
from ioc.learn.inner import as_feature, plan
from ioc.types import Array

if TYPE_CHECKING:
    from ioc.learn.dlm import _Run

__all__ = ["BlackBox", "DemoControls", "ExactGradient", "PerturbationGradient", "PreviousPlan"]


@dataclass(frozen=True)
class DemoControls:
    """Every inner solve starts from the demonstration's controls around its states (``F``
    depends on ``w`` alone).
    """

    def warm_starts(self, run: _Run) -> dict[str, list[Array]]:
        """The warm starts of the next batch of plans (``us_init``, ``xs_init``)."""
        return run.around_demos()


@dataclass(frozen=True)
class PreviousPlan:
    """Every inner solve starts from the last plan of the same demonstration."""

    def warm_starts(self, run: _Run) -> dict[str, list[Array]]:
        """The warm starts of the next batch of plans (``us_init``)."""
        return {"us_init": list(run.warm)}


@dataclass(frozen=True)
class ExactGradient:
    """Implicit-function-theorem gradients; least squares for losses in residual form."""

    def gradient(self, run: _Run, w: Array) -> Array:
        """``dF/dw`` (n_features,)."""
        return run.exact_gradient(w)

    def minimise(self, run: _Run, theta0: Array) -> tuple[Array, Status, str]:
        """The outer optimisation from the free weights ``theta0``."""
        if run.residual_form:
            return run.least_squares(theta0)
        return run.lbfgs(theta0, self)


@dataclass(frozen=True)
class PerturbationGradient:
    """The direct-loss perturbation estimate (McAllester et al. 2010) in L-BFGS-B.

    Args:
        epsilon: Loss multiplier of the loss-augmented solve, relative to ``F(w)`` over the
            cost.
    """

    epsilon: float = 1e-4

    def __post_init__(self) -> None:
        if not self.epsilon > 0:
            raise ValueError(f"epsilon must be positive; got {self.epsilon}")

    def gradient(self, run: _Run, w: Array) -> Array:
        """The estimate of ``dF/dw`` (n_features,): one loss-augmented solve per demonstration
        from its plan, ``epsilon`` scaled by the plans' cost over the loss.
        """
        solved = run.plans(w)
        F = run.objective(w)
        total_cost = sum(record.cost for _, record in solved)
        eps = self.epsilon * max(total_cost, 1e-12) / max(F, 1e-12)
        K = len(w)
        tasks = run.tasks(w, us_init=[r.us for _, r in solved], augment=as_feature,
                          augment_weight=eps)  # fmt: skip
        perturbed = run.runner.map(plan, tasks)
        return np.sum(
            [(p.counts[:K] - r.counts) / eps
             for p, (_, r) in zip(perturbed, solved, strict=True)],
            axis=0,
        )  # fmt: skip

    def minimise(self, run: _Run, theta0: Array) -> tuple[Array, Status, str]:
        """L-BFGS-B on the estimated gradients."""
        return run.lbfgs(theta0, self)


@dataclass(frozen=True)
class BlackBox:
    """CMA-ES (``cmaes``) on the free parameters (the logarithms of the free weights).

    Args:
        sigma: Initial step on the log-weights.
        population: Population size (default ``4 + 3 ln n``).
        seed: Seed of CMA-ES.
    """

    sigma: float = 0.3
    population: int | None = None
    seed: int = 0

    def gradient(self, run: _Run, w: Array) -> Array:
        """The exact ``dF/dw`` (for :meth:`DirectLossMinimization.evaluate`)."""
        return run.exact_gradient(w)

    def minimise(self, run: _Run, theta0: Array) -> tuple[Array, Status, str]:
        """CMA-ES generations, each one an outer iteration (the best sample recorded)."""
        import cmaes

        optimizer = cmaes.CMA(
            mean=theta0, sigma=self.sigma, seed=self.seed, population_size=self.population,
            bounds=run.theta_bounds(len(theta0)),
        )  # fmt: skip
        best, best_value = theta0, run.objective(run.weights(theta0))
        for _ in range(run.learner.max_iter):
            samples = []
            for _ in range(optimizer.population_size):
                z = optimizer.ask()
                value = run.objective(run.weights(z))
                samples.append((z, value))
                if value < best_value:
                    best, best_value = z, value
            optimizer.tell(samples)
            run.record_theta(best, float("nan"))
            if optimizer.should_stop():
                return best, Status.CONVERGED, "CMA-ES: converged"
        return best, Status.MAX_ITER, "CMA-ES: maximum number of generations"
