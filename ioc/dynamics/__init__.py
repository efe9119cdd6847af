"""Discrete-time dynamics with tangent-space derivatives."""

from ioc.dynamics.actuation import LinearActuation
from ioc.dynamics.base import Dynamics, DynamicsBase, DynamicsDerivatives
from ioc.dynamics.finite_difference import FiniteDifferenceDynamics
from ioc.dynamics.integrators import (
    RK4,
    ExplicitEuler,
    Integrator,
    SecondOrderDynamics,
    SemiImplicitEuler,
)
from ioc.dynamics.multibody import MultibodyData, MultibodyDynamics
from ioc.dynamics.symbolic import SymbolicDynamics, cartpole, point_mass
from ioc.spaces.multibody import MultibodySpace  # re-exported: its home moved to ioc.spaces

__all__ = [
    "RK4",
    "Dynamics",
    "DynamicsBase",
    "DynamicsDerivatives",
    "ExplicitEuler",
    "FiniteDifferenceDynamics",
    "Integrator",
    "LinearActuation",
    "MultibodyData",
    "MultibodyDynamics",
    "MultibodySpace",
    "SecondOrderDynamics",
    "SemiImplicitEuler",
    "SymbolicDynamics",
    "cartpole",
    "point_mass",
]
