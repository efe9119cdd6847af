"""Cost features evaluated over whole horizons, and the linear cost ``weights @ phi``.

See :mod:`ioc.costs.base` for the conventions (running and terminal features, no ``dt`` inside
features, tangent-space derivatives, shared evaluation), :mod:`ioc.costs.basic` and
:mod:`ioc.costs.multibody` and :mod:`ioc.costs.motion` for the features and
:mod:`ioc.costs.registry` for features by name.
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
    Residual,
    ResidualFeature,
)
from ioc.costs.basic import AccelerationRequirement, ControlEffort, JointAcceleration, JointVelocity
from ioc.costs.motion import ApproachLine, GoalProgress, Lift, LineDeviation, ViaRegion
from ioc.costs.multibody import (
    FrameOrientation,
    FramePlacement,
    FramePosition,
    FrameVelocity,
    JointLimits,
    Kinematics,
    KinematicsEvaluator,
    KinematicsRequirement,
    Posture,
    SphereObstacle,
    StateRegularization,
)

__all__ = [
    "AccelerationRequirement",
    "ApproachLine",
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
    "SphereObstacle",
    "StateRegularization",
    "ViaRegion",
    "registry",
]
