"""Standard problems built from the registry robots, for benchmarks, demos and tests.

``reaching_problem`` is the classic manipulator reaching task of Crocoddyl's examples (and of
``tests/data/crocoddyl_reaching_*``): semi-implicit Euler dynamics, a frame-position term towards
a fixed goal, state regularisation to the start and control regularisation as running costs,
and larger terminal weights. Weights are given in Crocoddyl's convention (running terms are
multiplied by ``dt``, each term is ``w * 0.5 ||r||^2``) and converted to ours here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ioc.costs import ControlEffort, FramePosition, LinearCost, StateRegularization
from ioc.dynamics import MultibodyDynamics
from ioc.solvers import Problem
from ioc.types import as_vector


@dataclass(frozen=True)
class ReachingWeights:
    """Weights of the reaching task in Crocoddyl's convention (running ones multiplied by dt)."""

    goal: float = 1.0
    """Running frame-position weight."""
    state: float = 1e-2
    """Running state-regularisation weight."""
    control: float = 1e-4
    """Running control-regularisation weight."""
    terminal_goal: float = 1e3
    """Terminal frame-position weight."""
    terminal_state: float = 1e-2
    """Terminal state-regularisation weight."""


def reaching_problem(
    robot,
    goal: npt.ArrayLike,
    *,
    dt: float = 0.01,
    horizon: int = 100,
    weights: ReachingWeights | None = None,
    x0: npt.ArrayLike | None = None,
    u_bounds: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
) -> Problem:
    """The reaching problem for a ``robots.RobotModel``.

    Args:
        robot: The robot; its default frame reaches for ``goal``.
        goal: Goal position of the frame (3,), world coordinates (m).
        dt: Time step (s).
        horizon: Number of control steps T.
        weights: Cost weights in Crocoddyl's convention; :class:`ReachingWeights` by default.
        x0: Start state (nx,); the robot's ``q0`` at rest by default. The state regularisation
            pulls towards it.
        u_bounds: Optional control bounds ``(lower, upper)``.

    Returns:
        The problem; its cost's feature names are ``goal``, ``state``, ``control``,
        ``terminal_goal`` and ``terminal_state``.
    """
    weights = weights or ReachingWeights()
    dynamics = MultibodyDynamics.from_robot(robot, dt)
    space = dynamics.space
    x0 = np.concatenate((robot.q0, np.zeros(robot.nv))) if x0 is None else x0
    x0 = as_vector(x0, space.nx, "x0")
    goal = as_vector(goal, 3, "goal")
    features = [
        FramePosition(robot.model, robot.frame, goal, name="goal"),
        StateRegularization(space, x0, name="state"),
        ControlEffort(robot.nu, ndx=space.ndx, name="control"),
        FramePosition(robot.model, robot.frame, goal, terminal=True, name="terminal_goal"),
        StateRegularization(space, x0, terminal=True, name="terminal_state"),
    ]
    w = [
        dt * weights.goal,
        dt * weights.state,
        dt * weights.control,
        weights.terminal_goal,
        weights.terminal_state,
    ]
    return Problem(dynamics, LinearCost(features, w), x0, horizon, u_bounds=u_bounds)
