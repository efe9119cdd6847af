"""Learning cost weights from demonstrations."""

from ioc.learn.base import LearnIterationInfo, LearnResult, demo_problems, demo_trajectory
from ioc.learn.dlm import DirectLossMinimization, trajectory_loss
from ioc.learn.identifiability import IdentifiabilityReport, identifiability
from ioc.learn.losses import BoundedLoss, TaskSpaceLoss, TrajectoryLoss

__all__ = [
    "BoundedLoss",
    "DirectLossMinimization",
    "IdentifiabilityReport",
    "LearnIterationInfo",
    "LearnResult",
    "TaskSpaceLoss",
    "TrajectoryLoss",
    "demo_problems",
    "demo_trajectory",
    "identifiability",
    "trajectory_loss",
]
