"""Learning cost weights from demonstrations."""

from ioc.learn.base import LearnIterationInfo, LearnResult, demo_problems, demo_trajectory
from ioc.learn.baselines import AffinePolicy, BehaviouralCloning, DAgger
from ioc.learn.dlm import DirectLossMinimization, trajectory_loss
from ioc.learn.feature_matching import (
    MWAL,
    AbbeelNgMaxMargin,
    AbbeelNgProjection,
    FrankWolfeApprenticeship,
    MixtureResult,
)
from ioc.learn.identifiability import IdentifiabilityReport, identifiability, optimality_matrix
from ioc.learn.inverse_kkt import InverseKKT
from ioc.learn.losses import BoundedLoss, TaskSpaceLoss, TrajectoryLoss
from ioc.learn.max_margin import MaxMarginPlanning, bounded_trajectory_loss
from ioc.learn.maxent import MaxEntIOC
from ioc.learn.primitives import DMP, DMPModel, ProMP, ProMPModel, anchor, shift, similarity

__all__ = [
    "AffinePolicy",
    "BehaviouralCloning",
    "DAgger",
    "DMP",
    "DMPModel",
    "MWAL",
    "AbbeelNgMaxMargin",
    "AbbeelNgProjection",
    "FrankWolfeApprenticeship",
    "MaxEntIOC",
    "MixtureResult",
    "BoundedLoss",
    "DirectLossMinimization",
    "IdentifiabilityReport",
    "InverseKKT",
    "LearnIterationInfo",
    "LearnResult",
    "MaxMarginPlanning",
    "ProMP",
    "ProMPModel",
    "TaskSpaceLoss",
    "TrajectoryLoss",
    "anchor",
    "bounded_trajectory_loss",
    "demo_problems",
    "demo_trajectory",
    "identifiability",
    "optimality_matrix",
    "shift",
    "similarity",
    "trajectory_loss",
]
