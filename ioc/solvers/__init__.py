"""Trajectory optimization: problems, shooting solvers and their results."""

from ioc.solvers.callbacks import PrintIterations
from ioc.solvers.ddp import DDP, FDDP, ILQR, ShootingSolver
from ioc.solvers.problem import Problem
from ioc.solvers.results import IterationInfo, SolveResult, Status
from ioc.solvers.sensitivity import SolutionSensitivity
from ioc.solvers.warm_start import quasi_static, zero_controls

__all__ = [
    "DDP",
    "FDDP",
    "ILQR",
    "IterationInfo",
    "PrintIterations",
    "Problem",
    "ShootingSolver",
    "SolutionSensitivity",
    "SolveResult",
    "Status",
    "quasi_static",
    "zero_controls",
]
