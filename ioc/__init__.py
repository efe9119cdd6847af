"""Inverse optimal control by trajectory optimization, on Pinocchio.

The public names are re-exported here; see DESIGN.md for how the parts fit. They are imported
on first use (PEP 562), so that ``import ioc`` and the command line start without loading
Pinocchio, numba, SciPy or CasADi: ``from ioc import Problem`` imports ``ioc.solvers`` then.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS: dict[str, tuple[str, ...]] = {
    "ioc.align": ("AlignResult", "align_demonstrations", "dtw", "dtw_barycenter"),
    "ioc.app.specs": ("ProblemSpec",),
    "ioc.checkpoint": ("CheckpointError",),
    "ioc.costs": (
        "ControlEffort", "CostDerivatives", "FeatureSet", "FrameOrientation", "FramePlacement",
        "FramePosition", "FrameVelocity", "JointAcceleration", "JointLimits", "JointVelocity",
        "LinearCost", "Posture", "SphereObstacle", "StateRegularization",
        "ApproachLine", "ChordProfile", "GoalProgress", "Lift", "LineDeviation", "ViaRegion",
    ),
    "ioc.data": ("Demonstration", "DemoSet"),
    "ioc.dynamics": (
        "RK4", "Dynamics", "DynamicsDerivatives", "ExplicitEuler", "FiniteDifferenceDynamics",
        "LinearActuation", "MultibodyDynamics", "MultibodySpace", "SemiImplicitEuler",
        "SymbolicDynamics",
    ),
    "ioc.errors": (
        "IOCError", "NonFiniteError", "NotConvergedError", "ShapeError", "ValidationError",
    ),
    "ioc.learn": (
        "DirectLossMinimization", "InverseKKT", "LearnResult", "MaxEntIOC", "MaxMarginPlanning",
        "TaskSpaceLoss", "TrajectoryLoss", "identifiability", "DMP", "ProMP",
    ),
    "ioc.solvers": (
        "DDP", "FDDP", "ILQR", "IterationInfo", "PrintIterations", "Problem",
        "SolutionSensitivity", "SolveResult", "Status",
    ),
    "ioc.spaces": ("EuclideanSpace", "StateSpace"),
    "ioc.types": ("Array", "Trajectory"),
}  # fmt: skip
"""The public names, by the module they come from."""
_SUBMODULES = ("numdiff",)
"""Public submodules, imported on first use as attributes (``ioc.numdiff``)."""

_ORIGIN = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_ORIGIN) + list(_SUBMODULES)


def __getattr__(name: str) -> Any:
    if name in _ORIGIN:
        value = getattr(importlib.import_module(_ORIGIN[name]), name)
    elif name in _SUBMODULES:
        value = importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module 'ioc' has no attribute {name!r}")
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
