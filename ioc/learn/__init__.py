"""Learning cost weights from demonstrations.

Every learner follows one contract, ``fit(demos, template, *, weights_init=None, callback=None,
runner=None) -> LearnResult`` (:mod:`ioc.learn.base`), and is listed by name, with its options,
in :mod:`ioc.learn.registry`.
"""

from ioc.costs.imitation import BoundedLoss, TaskSpaceLoss, TrajectoryLoss
from ioc.learn.base import Learner, LearnIterationInfo, LearnResult, demo_problems, demo_trajectory
from ioc.learn.baselines import AffinePolicy, BehaviouralCloning, DAgger, PolicyResult
from ioc.learn.dlm import (
    BlackBox,
    DemoControls,
    DirectLossMinimization,
    ExactGradient,
    PerturbationGradient,
    PreviousPlan,
    Restart,
)
from ioc.learn.feature_matching import (
    MWAL,
    AbbeelNgMaxMargin,
    AbbeelNgProjection,
    FrankWolfeApprenticeship,
    MixtureResult,
)
from ioc.learn.fit import PrintLearnIterations, trajectory_loss
from ioc.learn.identifiability import IdentifiabilityReport, identifiability, optimality_matrix
from ioc.learn.inverse_kkt import InverseKKT
from ioc.learn.max_margin import (
    ConstraintGeneration,
    MaxMarginPlanning,
    Subgradient,
    bounded_trajectory_loss,
)
from ioc.learn.maxent import FittedTemperature, FixedTemperature, MaxEntIOC
from ioc.learn.maxent_noise import NoisyRestart
from ioc.learn.multistart import MultiStart
from ioc.learn.primitives import DMP, DMPModel, ProMP, ProMPModel, anchor, shift, similarity
from ioc.learn.runner import Runner

__all__ = [
    "DMP",
    "DMPModel",
    "AbbeelNgMaxMargin",
    "AbbeelNgProjection",
    "AffinePolicy",
    "BehaviouralCloning",
    "BlackBox",
    "BoundedLoss",
    "ConstraintGeneration",
    "DAgger",
    "DemoControls",
    "DirectLossMinimization",
    "ExactGradient",
    "FittedTemperature",
    "FixedTemperature",
    "FrankWolfeApprenticeship",
    "IdentifiabilityReport",
    "InverseKKT",
    "LearnIterationInfo",
    "LearnResult",
    "Learner",
    "MWAL",
    "MaxEntIOC",
    "MaxMarginPlanning",
    "MixtureResult",
    "MultiStart",
    "NoisyRestart",
    "PerturbationGradient",
    "PolicyResult",
    "PreviousPlan",
    "PrintLearnIterations",
    "Restart",
    "Runner",
    "Subgradient",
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
