"""The starts a learner's restart tries besides its own screen's: one home for both restarts
(DLM's :class:`ioc.learn.dlm_rescue.Restart`, MaxEnt's
:class:`ioc.learn.maxent_noise.NoisyRestart`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ioc.learn.max_margin import MaxMarginPlanning
from ioc.types import Array

__all__ = ["dlm_start", "margin_start", "perturbations"]


def margin_start(run, max_iter: int) -> Array | None:
    """The max-margin estimate (Ratliff et al. 2006, ``max_iter`` subgradient iterations from
    ``weights_init``) as a start of ``run`` (:meth:`ioc.learn.fit.Fit.scaled_estimate`: positive,
    rescaled, at its best scale); None if it fails or there is no solver to plan with.
    """
    if not max_iter or run.solver is None:
        return None
    return _start(run, MaxMarginPlanning(run.solver, max_iter=max_iter))


def dlm_start(run) -> Array | None:
    """DLM's estimate (:class:`ioc.learn.dlm.DirectLossMinimization` with the run's solver and
    fixed weight, its defaults otherwise) as a start of ``run``, like :func:`margin_start`; None
    if it fails or there is no solver to plan with.
    """
    if run.solver is None:
        return None
    from ioc.learn.dlm import DirectLossMinimization  # dlm's rescue imports maxent_noise

    return _start(run, DirectLossMinimization(run.solver, fixed=run.fixed))


def _start(run, learner) -> Array | None:
    """``learner``'s estimate as a start of ``run`` (:meth:`ioc.learn.fit.Fit.scaled_estimate`),
    or None.
    """
    found = run.scaled_estimate(learner, run.demos)
    return None if found is None else found[0]


def perturbations(theta: Array, count: int, spread: float,
                  seed: int) -> Iterator[tuple[str, Array]]:  # fmt: skip
    """``count`` copies of the log-weights ``theta`` perturbed by ``spread`` decades (standard
    deviation, seeded): (name, parameters).
    """
    rng = np.random.default_rng(seed)
    for k in range(count):
        step = spread * np.log(10.0) * rng.standard_normal(theta.shape)
        yield f"perturbation {k + 1}", theta + step
