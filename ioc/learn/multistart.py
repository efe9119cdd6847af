"""Multi-start: one learner fitted from several starting weights, the lowest objective kept.

The first fit is the learner as it is (with its initialisation, if any); each other one starts
from ``weights_init`` with every free weight multiplied by ``10 ** (spread z)``, ``z`` standard
normal (seeded), and without the initialisation, so that the starts differ. The fits share the
runner, hence its executor and checkpoint (in order). The result is the best fit's, by the
learner's own objective (the last ``history`` loss), with the inner solves and times of all
of them and a message listing every start's objective.

With ``on_miss`` the other starts run only while every fit so far ends with its plans missing
the demonstrations far above their noise (the doubt :data:`ioc.learn.fit.MISS_DOUBT`: a wrong
basin), and the first fit that does not is the result: a fit that explains the demonstrations
costs nothing more. On a salted development zoo at noise 0.01 (``scripts/bench_zoo.py --split
dev --salt 1``) two of the three fits whose plans missed (by 58-582x the noise, where fits from
the true weights reach it: the inner problems have several local optima, and the
demonstrations are not all the lowest) recover from the first random start; on the test split
one of three.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

from ioc.checkpoint import fingerprint
from ioc.learn.base import LearnResult, Status
from ioc.learn.fit import MISS_DOUBT, Fit, describe
from ioc.learn.runner import Runner

__all__ = ["MultiStart"]


class MultiStart:
    """Fits ``learner`` from ``starts`` starting weights and returns the best fit.

    Args:
        learner: A learner with ``fixed`` (and, optionally, ``init``).
        starts: Number of fits (>= 1).
        spread: Standard deviation of the random starts around ``weights_init``, in decades.
        seed: Seed of the random starts.
        on_miss: Run the other starts only while the fits miss the demonstrations far above
            their noise (the module docstring).

    Raises:
        ValueError: If ``starts < 1`` or ``spread <= 0``.
    """

    def __init__(self, learner, *, starts: int = 4, spread: float = 1.0, seed: int = 0,
                 on_miss: bool = False) -> None:  # fmt: skip
        if starts < 1:
            raise ValueError(f"starts must be >= 1; got {starts}")
        if not spread > 0:
            raise ValueError(f"spread must be positive; got {spread}")
        self.learner, self.starts, self.spread, self.seed = learner, int(starts), float(spread), seed
        self.on_miss = bool(on_miss)

    @property
    def name(self) -> str:
        """The inner learner's name."""
        return getattr(self.learner, "name", type(self.learner).__name__)

    def fit(self, demos, template, *, weights_init=None, callback=None,
            runner: Runner | None = None) -> LearnResult:  # fmt: skip
        """Fits from every start; arguments as the learner's ``fit``.

        Returns:
            The best fit's :class:`~ioc.learn.base.LearnResult`, its ``inner_solves`` and
            ``timing`` summed over the starts.
        """
        runner = Runner() if runner is None else runner
        check = Fit(self.learner, demos, template, weights_init, None, runner)
        identity = fingerprint("multi_start", describe(self), check.identity())
        results = []
        with runner.session(identity):
            for w in self._starting_weights(check):
                learner = self.learner if not results else _without_init(self.learner)
                results.append(learner.fit(check.demos, template, weights_init=w,
                                           callback=callback, runner=runner))  # fmt: skip
                if results[-1].status is Status.STOPPED_BY_CALLBACK:
                    break  # the caller asked to stop: no other start
                if self.on_miss and not _misses(results[-1]):
                    break
        if len(results) == 1:
            return results[0]
        objectives = [r.history[-1].loss if r.history else np.inf for r in results]
        best = int(np.argmin(objectives))
        how = "the lowest objective"
        if self.on_miss and not _misses(results[-1]):
            best, how = len(results) - 1, "the first whose plans do not miss far above the noise"
        listed = ", ".join(f"{v:.4e}" for v in objectives)
        timing = {k: float(sum(r.timing.get(k, 0.0) for r in results))
                  for k in results[best].timing}  # fmt: skip
        return dataclasses.replace(
            results[best], inner_solves=sum(r.inner_solves for r in results), timing=timing,
            message=f"{results[best].message}; start {best} of {len(results)} starts, {how} "
                    f"(objectives {listed})",
        )  # fmt: skip

    def _starting_weights(self, check: Fit) -> list[np.ndarray]:
        rng = np.random.default_rng(self.seed)
        out = [check.w0]
        for _ in range(self.starts - 1):
            w = check.w0.copy()
            w[check.free] *= 10.0 ** (self.spread * rng.standard_normal(check.free.size))
            out.append(w)
        return out

    def __repr__(self) -> str:
        on_miss = ", on_miss=True" if self.on_miss else ""
        return (f"MultiStart({self.learner!r}, starts={self.starts}, spread={self.spread:g}"
                f"{on_miss})")  # fmt: skip


def _misses(result: LearnResult) -> bool:
    """Whether a fit ends with its plans far above the noise of the demonstrations."""
    return any(doubt.startswith(MISS_DOUBT) for doubt in result.doubts)


def _without_init(learner):
    if getattr(learner, "init", None) is None:
        return learner
    bare = copy.copy(learner)
    bare.init = None
    return bare
