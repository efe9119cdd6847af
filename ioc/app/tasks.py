"""Standard problems built from the registry robots, for benchmarks, demos and tests.

``two_link_arm_problem`` is the two-link arm of the IOC literature (planar, l = m = 1, no gravity,
explicit Euler, dt = 0.1, T = 35) with the cost
``sum_t [w1 (q1 - pi/2)^2 + w2 q2^2 + w3 dq1^2 + w4 dq2^2] + 0.01 |u|^2`` and the same state terms
at the final knot, true weights (1, 1, 0.5, 0.5). Our features are ``0.5 r^2``, so the weights
here are twice the paper's: ``TWO_LINK_ARM_WEIGHTS = (2, 2, 1, 1, 0.02)``.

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

from ioc.costs import (
    ControlEffort,
    FeatureSum,
    FramePosition,
    JointVelocity,
    LinearCost,
    Posture,
    SphereObstacle,
    StateRegularization,
    frame_positions,
)
from ioc.dynamics import ExplicitEuler, MultibodyDynamics
from ioc.solvers import ILQR, Problem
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


TWO_LINK_ARM_WEIGHTS = (2.0, 2.0, 1.0, 1.0, 0.02)
"""True weights of :func:`two_link_arm_problem` (features q1, q2, dq1, dq2, control)."""


def two_link_arm_problem(
    robot, x0: npt.ArrayLike, *, dt: float = 0.1, horizon: int = 35
) -> Problem:
    """The two-link arm IOC benchmark from a start ``x0`` (q1, q2, dq1, dq2).

    Args:
        robot: ``robots.load("planar_arm", n_links=2)`` (l = m = 1, g = 0 by default).
        x0: Start state (4,).
        dt: Time step (s); explicit Euler.
        horizon: Number of control steps.

    Returns:
        The problem with features ``q1``, ``q2``, ``dq1``, ``dq2`` (each at every knot,
        running and final) and ``control``, weighted by ``TWO_LINK_ARM_WEIGHTS``.
    """
    dynamics = MultibodyDynamics.from_robot(robot, dt, integrator=ExplicitEuler())
    space = dynamics.space
    target = np.array([np.pi / 2, 0.0, 0.0, 0.0])
    features = []
    for i, name in enumerate(("q1", "q2", "dq1", "dq2")):
        w = np.zeros(4)
        w[i] = 1.0
        parts = [
            StateRegularization(space, target, w, name=f"{name}_running"),
            StateRegularization(space, target, w, terminal=True, name=f"{name}_final"),
        ]
        features.append(FeatureSum(name, parts))
    features.append(ControlEffort(robot.nu, ndx=space.ndx, name="control"))
    cost = LinearCost(features, TWO_LINK_ARM_WEIGHTS)
    return Problem(dynamics, cost, as_vector(x0, space.nx, "x0"), horizon)


OBSTACLE_REACHING_WEIGHTS = (1e2, 1e-1, 1e-2, 1e-4, 10.0)
"""True weights of :func:`obstacle_reaching_problem`: terminal goal, posture, joint velocity,
control effort, obstacle clearance."""


def obstacle_reaching_problem(
    robot,
    x0: npt.ArrayLike,
    goal: npt.ArrayLike,
    obstacle_center: npt.ArrayLike,
    obstacle_radius: float,
    *,
    dt: float = 0.02,
    horizon: int = 50,
) -> Problem:
    """An arm reaching a goal around a spherical obstacle: the IOC benchmark with 5 features.

    Features (running unless stated): ``goal`` (terminal frame position), ``posture`` (towards
    the robot's ``q0``), ``velocity`` (joint velocity), ``control`` (effort) and ``obstacle``
    (smooth clearance of the default frame from the sphere), weighted by
    ``OBSTACLE_REACHING_WEIGHTS``.

    Args:
        robot: A registry arm.
        x0: Start state (nx,).
        goal: Goal position of the frame (3,).
        obstacle_center: Sphere centre (3,).
        obstacle_radius: Sphere radius (m).
        dt: Time step (s).
        horizon: Number of control steps.
    """
    dynamics = MultibodyDynamics.from_robot(robot, dt)
    space = dynamics.space
    features = [
        FramePosition(robot.model, robot.frame, goal, terminal=True, name="goal"),
        Posture(space, robot.q0, name="posture"),
        JointVelocity(space, name="velocity"),
        ControlEffort(robot.nu, ndx=space.ndx, name="control"),
        SphereObstacle(
            robot.model, [robot.frame], obstacle_center, obstacle_radius, name="obstacle"
        ),
    ]
    cost = LinearCost(features, OBSTACLE_REACHING_WEIGHTS)
    return Problem(dynamics, cost, as_vector(x0, space.nx, "x0"), horizon)


def obstacle_reaching_benchmark(
    robot, *, offset: npt.ArrayLike = (-0.3, 0.25, -0.1), radius: float = 0.08
) -> Problem:
    """The obstacle-reaching template with the sphere placed where it matters.

    The goal is the frame's position at ``q0`` plus ``offset``. The sphere (``radius``) is
    centred 3 cm above the midpoint (t = T / 2) of the obstacle-free optimal motion from rest at
    ``q0``, so that the optimal motions under ``OBSTACLE_REACHING_WEIGHTS`` touch its smooth
    clearance zone and the obstacle weight is identifiable.

    Args:
        robot: A registry arm.
        offset: Goal offset from the frame's start position (m).
        radius: Sphere radius (m).

    Returns:
        The template problem from rest at ``q0``.
    """
    model = robot.model
    goal = frame_positions(model, robot.frame, robot.q0[None])[0] + np.asarray(offset, dtype=float)
    x0 = np.concatenate((robot.q0, np.zeros(robot.nv)))
    free = obstacle_reaching_problem(robot, x0, goal, goal, 1e-3)
    weights = np.array(OBSTACLE_REACHING_WEIGHTS)
    weights[-1] = 0.0
    plan = ILQR(max_iter=300).solve(free.with_cost(free.cost.with_weights(weights)))
    middle = plan.xs[free.horizon // 2 : free.horizon // 2 + 1]
    center = frame_positions(model, robot.frame, middle)[0] + np.array([0.0, 0.0, 0.03])
    return obstacle_reaching_problem(robot, x0, goal, center, radius)
