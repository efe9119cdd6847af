"""Inverse optimal control by trajectory optimization, on Pinocchio.

The public names are re-exported here; see DESIGN.md for how the parts fit.
"""

from ioc import numdiff
from ioc.align import AlignResult, align_demonstrations, dtw, dtw_barycenter
from ioc.checkpoint import CheckpointError
from ioc.costs import (
    ControlEffort,
    CostDerivatives,
    FeatureSet,
    FrameOrientation,
    FramePlacement,
    FramePosition,
    FrameVelocity,
    JointAcceleration,
    JointLimits,
    JointVelocity,
    LinearCost,
    Posture,
    SphereObstacle,
    StateRegularization,
)
from ioc.data import Demonstration, DemoSet
from ioc.dynamics import (
    RK4,
    Dynamics,
    DynamicsDerivatives,
    ExplicitEuler,
    FiniteDifferenceDynamics,
    LinearActuation,
    MultibodyDynamics,
    MultibodySpace,
    SemiImplicitEuler,
    SymbolicDynamics,
)
from ioc.errors import IOCError, NonFiniteError, NotConvergedError, ShapeError, ValidationError
from ioc.learn import (
    DirectLossMinimization,
    InverseKKT,
    LearnResult,
    MaxEntIOC,
    MaxMarginPlanning,
    TaskSpaceLoss,
    TrajectoryLoss,
    identifiability,
)
from ioc.solvers import (
    DDP,
    FDDP,
    ILQR,
    IterationInfo,
    PrintIterations,
    Problem,
    SolutionSensitivity,
    SolveResult,
    Status,
)
from ioc.spaces import EuclideanSpace, StateSpace
from ioc.app.specs import ProblemSpec
from ioc.types import Array, Trajectory

__version__ = "0.1.0"

__all__ = [
    "AlignResult",
    "DDP",
    "DemoSet",
    "Demonstration",
    "DirectLossMinimization",
    "InverseKKT",
    "LearnResult",
    "MaxEntIOC",
    "MaxMarginPlanning",
    "ProblemSpec",
    "TaskSpaceLoss",
    "TrajectoryLoss",
    "align_demonstrations",
    "dtw",
    "dtw_barycenter",
    "identifiability",
    "FDDP",
    "ILQR",
    "RK4",
    "ControlEffort",
    "CostDerivatives",
    "FeatureSet",
    "FrameOrientation",
    "FramePlacement",
    "FramePosition",
    "FrameVelocity",
    "IterationInfo",
    "JointAcceleration",
    "JointLimits",
    "JointVelocity",
    "LinearCost",
    "Posture",
    "PrintIterations",
    "Problem",
    "SolutionSensitivity",
    "SolveResult",
    "SphereObstacle",
    "StateRegularization",
    "Status",
    "Array",
    "Dynamics",
    "DynamicsDerivatives",
    "EuclideanSpace",
    "ExplicitEuler",
    "FiniteDifferenceDynamics",
    "CheckpointError",
    "IOCError",
    "LinearActuation",
    "MultibodyDynamics",
    "MultibodySpace",
    "NonFiniteError",
    "NotConvergedError",
    "SemiImplicitEuler",
    "ShapeError",
    "ValidationError",
    "StateSpace",
    "SymbolicDynamics",
    "Trajectory",
    "numdiff",
]
