"""Cost features evaluated over whole horizons, and the linear cost ``weights @ phi``.

See :mod:`ioc.costs.base` for the conventions (running and terminal features, no ``dt`` inside
features, tangent-space derivatives, shared evaluation), :mod:`ioc.costs.residual` for the
residual form, :mod:`ioc.costs.basic`, :mod:`ioc.costs.state` and :mod:`ioc.costs.frames` for the
features, :mod:`ioc.costs.motion` for the task-general features of a point-to-point motion
(frame kinematics in :mod:`ioc.costs.kinematics`), :mod:`ioc.costs.imitation` for the imitation
losses (features too, for loss-augmented plans) and :mod:`ioc.costs.registry` for features by name.
"""

from ioc.costs import registry
from ioc.costs.base import (
    CostDerivatives,
    EvaluationCache,
    Evaluator,
    Feature,
    FeatureSet,
    FeatureSum,
    LinearCost,
    Requirement,
)
from ioc.costs.basic import AccelerationRequirement, ControlEffort, JointAcceleration, JointVelocity
from ioc.costs.frames import (
    FrameOrientation,
    FramePlacement,
    FramePosition,
    FrameVelocity,
    SphereObstacle,
)
from ioc.costs.imitation import BoundedLoss, ResidualJacobian, TaskSpaceLoss, TrajectoryLoss
from ioc.costs.kinematics import (
    Kinematics,
    KinematicsEvaluator,
    KinematicsRequirement,
    frame_positions,
)
from ioc.costs.motion import (
    ApproachLine,
    ChordProfile,
    GoalProgress,
    Lift,
    LineDeviation,
    ViaRegion,
)
from ioc.costs.residual import Residual, ResidualFeature
from ioc.costs.state import JointLimits, Posture, StateRegularization

__all__ = [
    "AccelerationRequirement",
    "ApproachLine",
    "ChordProfile",
    "BoundedLoss",
    "ControlEffort",
    "CostDerivatives",
    "EvaluationCache",
    "Evaluator",
    "Feature",
    "FeatureSet",
    "FeatureSum",
    "FrameOrientation",
    "FramePlacement",
    "FramePosition",
    "FrameVelocity",
    "GoalProgress",
    "JointAcceleration",
    "JointLimits",
    "JointVelocity",
    "Kinematics",
    "KinematicsEvaluator",
    "KinematicsRequirement",
    "Lift",
    "LineDeviation",
    "LinearCost",
    "Posture",
    "Requirement",
    "Residual",
    "ResidualFeature",
    "ResidualJacobian",
    "SphereObstacle",
    "StateRegularization",
    "TaskSpaceLoss",
    "TrajectoryLoss",
    "ViaRegion",
    "frame_positions",
    "registry",
]
