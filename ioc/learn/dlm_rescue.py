"""What a DLM fit does when its plans end far above the noise: tighter solves, other starts.

At the optimum of the maximum-likelihood loss the plans miss the demonstrations by their noise;
a fit that ends missing them by more than :data:`ioc.learn.fit.DOUBT_RATIO` times it (the "plans
miss" doubt) is in a wrong basin of the imitation loss, or its features cannot explain the
demonstrations. In the zoo at noise 0.01 (``scripts/bench_zoo.py``, issue 13) such fits ended
at 34-253 % weight error while the same problems recovered at noise 0: no screened start
(:data:`ioc.learn.dlm.SCREEN`) was in the right basin. :class:`Restart` then tries, in order
and while its budget lasts:

1. the screen's other candidates (the end of their short run, or a short run from the start the
   screen did not reach), among them, when none of the screen's own ends near the noise, the
   one the screen adds (:meth:`Restart.screen_candidates`):
2. the inverse-KKT estimate of the demonstrations smoothed through the dynamics (the
   trajectory of the linearized dynamics nearest each recording, as MaxEnt's noise model
   smooths them, :meth:`ioc.learn.maxent_noise.NoisyDemo.smooth`): the estimate of the noisy
   recordings is poor because their states and controls do not satisfy the dynamics (on the
   speed split's UR5 problem at noise 0.01: weight error 0.99 raw, 0.18 smoothed, and a loss
   at its best scale of 6.8e4 against 7.3e2);
3. the max-margin estimate (Ratliff et al. 2006, subgradient iterations from ``weights_init``);
4. the first fit's log-weights perturbed by ``spread`` decades (seeded).

The estimates are made positive and rescaled to the fixed weight
(:func:`ioc.learn.fit.positive_estimate`), at their best scale. They are computed only when
the candidates before them did not reach the noise.

Each candidate without a run gets a short one (the screen's evaluations), the candidates stop at
the first run that ends near the noise, and the fit goes on (at most ``evaluations`` batches of
plans) from the lowest end. Its result is kept when its loss is below the first fit's; the
message lists what was tried. A fit that ends near the noise pays nothing.

On exact demonstrations (less noise than :data:`ioc.learn.fit.DOUBT_FLOOR`, the inner solves'
accuracy) the miss may be the solves' own: :func:`tighten` goes on with tighter inner solves.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from ioc.learn.base import FitStopped, Status
from ioc.learn.inverse_kkt import InverseKKT
from ioc.learn.maxent_noise import NoisyDemo
from ioc.learn.restart import margin_start, perturbations
from ioc.types import Array

__all__ = ["Restart", "tighten"]

TIGHTER = 1e-3
"""Factor of the inner solver's tolerance when a fit goes on (:data:`TIGHTENINGS`)."""
TIGHT_EVALUATIONS = 20
"""Evaluations of each round with the tighter inner tolerance (:data:`TIGHTENINGS`)."""
TIGHTENINGS = 2
"""A least-squares fit on demonstrations that show less noise than
:data:`ioc.learn.fit.DOUBT_FLOOR` (the inner solves' accuracy) that stops with its plans
missing them by more than :data:`ioc.learn.fit.DOUBT_RATIO` times that floor goes on from where
it stopped with the inner tolerance times :data:`TIGHTER` for at most
:data:`TIGHT_EVALUATIONS` evaluations, at most this many times, while each round at least
halves the loss; a round that does not lower it is undone. The model: at the optimum the
residuals are the noise; a trust region that collapses far above it sees residuals the inner
solves resolve no better than their tolerance (an iLQR tolerance bounds the expected decrease
of the cost, so a plan is off its optimum by about ``sqrt(tol / curvature)``, large for weakly
weighted terms)."""


@dataclass(frozen=True)
class Restart:
    """The restart of a DLM fit whose plans end far above the noise (the module docstring).

    Args:
        candidates: Short runs at most (the screen's ends cost none).
        evaluations: Batches of plans of the fit from the lowest end.
        perturbed: Perturbed copies of the best point among the candidates.
        spread: Standard deviation of the perturbations of the log-weights, in decades.
        smoothed: Try the inverse-KKT estimate of the smoothed demonstrations.
        margin_iter: Subgradient iterations of the max-margin estimate (0: none; its first
            iterations only search its scale).
        seed: Seed of the perturbations.
        floor: The restart runs only when the plans miss by more than
            :data:`ioc.learn.fit.DOUBT_RATIO` times the larger of the noise and this (rad,
            rad/s): exact demonstrations that a fit recovers are missed by the inner solves'
            accuracy (2.8e-5 RMS on a 4-link arm of a salted development zoo, error 4e-5),
            wrong basins by a large fraction of a radian.
    """

    candidates: int = 4
    evaluations: int = 40
    perturbed: int = 2
    spread: float = 0.5
    smoothed: bool = True
    floor: float = 1e-3
    margin_iter: int = 30
    seed: int = 0

    def __post_init__(self) -> None:
        if min(self.candidates, self.evaluations, self.perturbed, self.margin_iter) < 0:
            raise ValueError(f"Restart needs counts >= 0; got {self!r}")
        if not (self.spread > 0 and self.floor >= 0):
            raise ValueError(f"Restart needs spread > 0 (decades) and floor >= 0; got {self!r}")

    def rescue(self, run, theta: Array, status: Status, message: str):
        """The fit ``run`` ended at ``theta`` far above the noise: the better of it and the fit
        from the lowest candidate, and a note saying what was tried.

        Returns:
            The parameters, status and message to keep, and the note.
        """
        loss0 = run.objective(run.weights(theta))
        kept = run.snapshot()
        ends, tried = [], []
        for name, start in self._starts(run, theta):
            if len(tried) >= self.candidates:
                break
            end = self._end(run, start)
            tried.append(f"{name}: {_number(end[2] if end else np.inf)}")
            if end is None:
                continue
            ends.append((end[2], name, end))
            run.deltas = end[1]
            if not run.misses(end[0]):
                break  # this one explains the demonstrations to their noise
        if not ends:
            run.restore(kept)
            return theta, status, message, f"restart: no candidate ran ({', '.join(tried)})"
        _, name, (start, deltas, _) = min(ends, key=lambda e: e[0])
        run.deltas = deltas
        try:
            found, found_status, found_message = run.least_squares(start, self.evaluations)
            found_loss = run.objective(run.weights(found))
        except FitStopped as stop:
            if stop.status is Status.STOPPED_BY_CALLBACK:
                raise
            found_loss = np.inf
        listed = ", ".join(tried)
        if not found_loss < loss0 * (1.0 - run.ftol):  # lower beyond the stopping tolerance
            run.restore(kept)
            run.objective(run.weights(theta))  # the kept point's plans, cached again
            return theta, status, message, (f"restarted (the plans missed far above the "
                                            f"noise; tried {listed}; from {name}: "
                                            f"{_number(found_loss)}): no lower loss than "
                                            f"{loss0:.3e}, the first fit kept")  # fmt: skip
        note = (f"restarted from {name} (the first fit's plans missed far above the noise, "
                f"loss {loss0:.3e}; tried {listed}): loss {found_loss:.3e}")  # fmt: skip
        return found, found_status, found_message, note

    def _starts(self, run, theta: Array):
        """The candidate starts, in order: (name, (theta, deltas, loss or None))."""
        zero = np.zeros_like(run.deltas)
        yield from ((name, end) for name, end in run.screened.items() if end is not None)
        for name, (w, _, _) in self.screen_candidates(run, skip=run.screened):
            yield name, (run.parameters(w), zero, None)
        found = margin_start(run, self.margin_iter)
        if found is not None:
            yield "the max-margin estimate", (run.parameters(found), zero, None)
        # around the first fit's end, the lowest point known
        for name, start in perturbations(theta, self.perturbed, self.spread, self.seed):
            yield name, (start, zero, None)

    def screen_candidates(self, run, skip=()):
        """What the screen tries once none of its candidates ends near the noise: the
        inverse-KKT estimate of the smoothed demonstrations, (name, (weights, objective,
        factor)); computed only then, and not if its name is in ``skip``.
        """
        name = "the inverse_kkt estimate of the smoothed demonstrations"
        if not (self.smoothed and run.noisy) or name in skip:  # exact ones: the same estimate
            return
        smoothed = []
        for demo in run.demos:
            problem = run.template.for_demonstration(demo)
            try:
                smoothed.append(NoisyDemo(problem, demo).smooth(problem, demo, 1.0).about)
            except FitStopped:  # a demonstration far off the dynamics: no such estimate
                return
        found = run.scaled_estimate(InverseKKT(fixed=run.fixed), smoothed)
        if found is not None:
            yield name, found

    def _end(self, run, start):
        """Where ``start`` leads: a screened end as it is (its loss under the current loss), or
        the end of a short run (the screen's evaluations); None if its plans fail.
        """
        theta, deltas, loss = start
        run.deltas = deltas
        try:
            if loss is None:
                theta, _, _ = run.least_squares(theta, run.learner.screen or 6)
            return theta, run.deltas.copy(), run.objective(run.weights(theta))
        except FitStopped as stop:
            if stop.status is Status.STOPPED_BY_CALLBACK:
                raise
            return None


def tighten(run, theta: Array, notes: list[str]) -> Array:
    """Goes on from ``theta`` with tighter inner solves while the plans miss far above the
    noise (:data:`TIGHTENINGS`), keeping a round only if it lowers the loss; notes what it did.
    """
    loss = run.objective(run.weights(theta))
    for _ in range(TIGHTENINGS):
        if not run.misses(theta):
            break
        solver, kept = run.solver, run.snapshot()
        run.solver = copy.copy(solver)
        run.solver.tol = solver.tol * TIGHTER
        run.clear_plans()
        try:
            found, _, _ = run.least_squares(theta, TIGHT_EVALUATIONS)
            found_loss = run.objective(run.weights(found))
        except FitStopped as stop:  # the tighter solves fail: keep what the looser ones gave
            if stop.status is Status.STOPPED_BY_CALLBACK:
                raise
            found_loss = np.inf
        if not found_loss < loss * (1.0 - run.ftol):  # within the stopping tolerance
            run.solver = solver
            run.restore(kept)
            run.clear_plans()
            notes.append(f"inner tolerance {solver.tol * TIGHTER:.0e} tried: no lower loss")
            break
        notes.append(f"went on with the inner tolerance {run.solver.tol:.0e}: loss "
                     f"{loss:.3e} -> {found_loss:.3e} (the plans missed the "
                     "demonstrations far above their noise)")  # fmt: skip
        theta, (loss, previous) = found, (found_loss, loss)
        if not loss < 0.5 * previous:
            break
    return theta


def _number(value: float) -> str:
    return f"{value:.3e}" if np.isfinite(value) else "failed"
