"""Demonstration alignment: DTW baselines and the EM alignment of Coates, Abbeel & Ng (2008)."""

from ioc.align import dynamic, synthetic  # noqa: F401  (submodules, for ioc.align.<name>)
from ioc.align.dtw import Alignment, dtw, dtw_barycenter
from ioc.align.em import (
    AlignPriors,
    AlignResult,
    AlignStatus,
    EMIterationInfo,
    NoiseLevels,
    align_demonstrations,
)

__all__ = [
    "AlignPriors",
    "AlignResult",
    "AlignStatus",
    "Alignment",
    "EMIterationInfo",
    "NoiseLevels",
    "align_demonstrations",
    "dtw",
    "dtw_barycenter",
]
