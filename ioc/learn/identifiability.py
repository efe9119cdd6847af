"""Can the demonstrations tell the weights apart?

At an optimal demonstration the total gradient of the cost with respect to the controls
vanishes, ``G w = 0`` with column ``k`` of ``G`` the total gradient of feature ``k``'s count with
respect to all controls (through the dynamics, by adjoints along the demonstrated states),
stacked over demonstrations (the optimality conditions behind inverse KKT, Englert et al. 2017).
The weights are identifiable up to scale exactly when ``G`` has a one-dimensional null space.
With the columns scaled to unit norm, the singular values ``s_1 >= ... >= s_K`` tell how well:
``s_K`` near 0 is the consistent direction (the demonstrations are optimal for it) and the
*separation* ``s_{K-1} / s_1`` near 0 means a second direction explains the demonstrations
almost as well, so some weights cannot be told apart. Features whose gradient vanishes on every
demonstration (an obstacle never approached) are reported as inactive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ioc.learn.base import demo_problems
from ioc.solvers import Problem
from ioc.types import Array

INACTIVE_TOL = 1e-12
"""Columns of G below this norm (relative to the largest) are features without effect."""


@dataclass(frozen=True)
class IdentifiabilityReport:
    """How well demonstrations determine the weights of a cost."""

    names: tuple[str, ...]
    """Feature names."""
    singular_values: Array
    """Singular values of the column-normalised optimality matrix, descending (K,)."""
    separation: float
    """``s_{K-1} / s_1``: near 0 when two directions of weights explain the demos alike."""
    consistency: float
    """``s_K / s_1``: near 0 when one direction makes the demonstrations optimal."""
    direction: Array
    """Unit-norm, non-negative-leaning weights of the smallest singular value (K,): the
    inverse-KKT estimate of the weights up to scale."""
    inactive: tuple[str, ...]
    """Features with no effect on the optimality of any demonstration."""

    @property
    def identifiable(self) -> bool:
        """Whether every feature is active and the separation exceeds 1e-6."""
        return not self.inactive and self.separation > 1e-6

    def __repr__(self) -> str:
        return (
            f"IdentifiabilityReport(identifiable={self.identifiable}, separation="
            f"{self.separation:.2e}, consistency={self.consistency:.2e}, "
            f"inactive={list(self.inactive)})"
        )


def optimality_matrix(demos, template: Problem) -> Array:
    """``G`` (sum_i T_i nu, K): column k is feature k's total control gradient along the demos.

    The gradient runs through the dynamics by adjoints along each demonstration's states, so
    ``G @ w`` is the gradient of the cost ``w . Phi`` with respect to all demonstrated controls,
    which vanishes at the weights the demonstrations are optimal for.
    """
    features = template.cost.features
    blocks = []
    for problem, demo in demo_problems(template, demos):
        d = problem.dynamics.linearize(demo.xs, demo.us)
        columns = []
        for f in features.derivatives(demo.xs, demo.us):
            lam = f.lx[-1]
            grad = np.empty_like(demo.us)
            for t in range(len(demo) - 1, -1, -1):
                grad[t] = f.lu[t] + d.fu[t].T @ lam
                lam = f.lx[t] + d.fx[t].T @ lam
            columns.append(grad.ravel())
        blocks.append(np.array(columns).T)
    return np.concatenate(blocks)


def identifiability(demos, template: Problem) -> IdentifiabilityReport:
    """Analyses the optimality conditions of the demonstrations for the template's features.

    Args:
        demos: Demonstrations on the template's grid (as for the learners).
        template: Problem with a ``LinearCost``.

    Returns:
        The :class:`IdentifiabilityReport`.
    """
    features = template.cost.features
    G = optimality_matrix(demos, template)
    norms = np.linalg.norm(G, axis=0)
    active = norms > INACTIVE_TOL * max(norms.max(), 1e-300)
    inactive = tuple(n for n, a in zip(features.names, active, strict=True) if not a)
    Gn = G[:, active] / norms[active]
    _, s, vt = np.linalg.svd(Gn, full_matrices=False)
    direction = np.zeros(len(features.names))
    v = vt[-1] / norms[active]
    v = v if v.sum() >= 0 else -v
    direction[active] = v / np.linalg.norm(v)
    K = s.size
    separation = float(s[K - 2] / s[0]) if K >= 2 else 1.0
    return IdentifiabilityReport(
        names=features.names,
        singular_values=s,
        separation=separation,
        consistency=float(s[-1] / s[0]),
        direction=direction,
        inactive=inactive,
    )
