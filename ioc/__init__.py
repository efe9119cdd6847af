"""Inverse optimal control by trajectory optimization, on Pinocchio.

The public names are re-exported here; see DESIGN.md for how the parts fit.
"""

from ioc import numdiff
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
from ioc.errors import IOCError, NonFiniteError, NotConvergedError, ShapeError
from ioc.spaces import EuclideanSpace, StateSpace
from ioc.types import Array, Trajectory

__version__ = "0.1.0"

__all__ = [
    "RK4",
    "Array",
    "Dynamics",
    "DynamicsDerivatives",
    "EuclideanSpace",
    "ExplicitEuler",
    "FiniteDifferenceDynamics",
    "IOCError",
    "LinearActuation",
    "MultibodyDynamics",
    "MultibodySpace",
    "NonFiniteError",
    "NotConvergedError",
    "SemiImplicitEuler",
    "ShapeError",
    "StateSpace",
    "SymbolicDynamics",
    "Trajectory",
    "numdiff",
]
