"""Demonstration alignment: DTW baselines and the EM alignment of Coates, Abbeel & Ng (2008)."""

from ioc.align import dynamic, synthetic  # noqa: F401  (submodules, for ioc.align.<name>)
from ioc.align.dtw import Alignment, dtw, dtw_barycenter
from ioc.align.em import AlignModel, align_demonstrations, em_loop
from ioc.align.results import AlignPriors, AlignResult, EMIterationInfo, NoiseLevels

__all__ = [
    "AlignModel",
    "AlignPriors",
    "AlignResult",
    "Alignment",
    "EMIterationInfo",
    "NoiseLevels",
    "align_demonstrations",
    "dtw",
    "dtw_barycenter",
    "em_loop",
]
