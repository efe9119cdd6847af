"""Crocoddyl problems as ioc problems, and learned weights back into Crocoddyl.

    problem = from_crocoddyl(shooting_problem)          # ioc Problem: same dynamics, same costs
    fit = DirectLossMinimization(FDDP()).fit(demos, problem)
    to_crocoddyl(fit, shooting_problem)                 # the learned weights, in place

Crocoddyl 3 (``crocoddyl.ShootingProblem``, the ``croc`` extra). The ioc problem has one feature
per active cost of the running models' ``CostModelSum``, named as there (``"goal"``), and one
per active cost of the terminal model, named ``"terminal/<name>"``; its weight is the cost
item's ``weight``, so the numbers of a fit are Crocoddyl's. The running models are integrated
with time step ``dt``, and Crocoddyl multiplies their cost by ``dt`` (the terminal cost is not
multiplied): the running features carry ``dt`` in their diagonal weights, ``W = dt * w_act``,
so that ``sum_t weight * phi_t`` is Crocoddyl's total cost exactly.

What is covered:

- dynamics: ``IntegratedActionModelEuler`` (symplectic Euler, ioc's ``SemiImplicitEuler``) over
  ``DifferentialActionModelFreeFwdDynamics`` with ``ActuationModelFull`` or
  ``ActuationModelFloatingBase``, the model's armature plus the differential model's
  ``armature``; one ``dt`` for every running model;
- costs: ``CostModelResidual`` with ``ActivationModelQuad`` or ``ActivationModelWeightedQuad``
  of the residuals ``ResidualModelState`` (:class:`~ioc.costs.StateRegularization`),
  ``ResidualModelControl`` (:class:`~ioc.costs.ControlEffort`, running only),
  ``ResidualModelFrameTranslation`` (:class:`~ioc.costs.FramePosition`),
  ``ResidualModelFramePlacement`` (:class:`~ioc.costs.FramePlacement`),
  ``ResidualModelFrameRotation`` (:class:`~ioc.costs.FrameOrientation`) and
  ``ResidualModelFrameVelocity`` (:class:`~ioc.costs.FrameVelocity`);
- control bounds: the running models' ``u_lb`` / ``u_ub`` with ``control_bounds=True`` (what
  ``SolverBoxFDDP`` solves; DDP and FDDP ignore them, hence the default False).

What is not, with a :class:`CrocoddylConversionError` naming the model and the cost: other
integrators (RK, whose cost averages the stages, and the implicit ones), contact and
constrained dynamics, other actuation models, other residuals and activations (barriers,
smooth absolute values), constraint managers, running models that differ from knot to knot
(another target, weight or ``dt`` per knot: ioc features hold one parameter set for the
horizon). Inactive costs are not features, and ``to_crocoddyl`` leaves them alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from ioc.costs import (
    ControlEffort,
    FrameOrientation,
    FramePlacement,
    FramePosition,
    FrameVelocity,
    LinearCost,
    StateRegularization,
)
from ioc.dynamics import LinearActuation, MultibodyDynamics, SemiImplicitEuler
from ioc.errors import IOCError
from ioc.solvers import Problem

try:
    import crocoddyl
except ImportError as error:  # pragma: no cover - the croc extra is installed in CI
    raise ImportError(
        "ioc.interop.crocoddyl needs Crocoddyl: pip install 'ioc[croc]' (crocoddyl==3.2.1)"
    ) from error

__all__ = ["CrocoddylConversionError", "TERMINAL_PREFIX", "from_crocoddyl", "to_crocoddyl"]

TERMINAL_PREFIX = "terminal/"
"""Prefix of the names of the terminal model's features."""

COVERED = (
    "ResidualModelState", "ResidualModelControl", "ResidualModelFrameTranslation",
    "ResidualModelFramePlacement", "ResidualModelFrameRotation", "ResidualModelFrameVelocity",
)  # fmt: skip
"""The residuals that :func:`from_crocoddyl` converts."""


class CrocoddylConversionError(IOCError, ValueError):
    """A Crocoddyl problem uses a model that ioc does not cover, or names do not match."""


def from_crocoddyl(shooting_problem: Any, *, control_bounds: bool = False) -> Problem:
    """The ioc problem of a Crocoddyl shooting problem (module docstring).

    Args:
        shooting_problem: A ``crocoddyl.ShootingProblem``.
        control_bounds: Take the running models' ``u_lb`` / ``u_ub`` as ``u_bounds``.

    Returns:
        The problem: same ``x0``, horizon ``T``, dynamics and total cost as Crocoddyl's.

    Raises:
        CrocoddylConversionError: If a model, residual or activation is not covered, or the
            running models differ between knots (the message names the knot and the cost).
    """
    running = list(shooting_problem.runningModels)
    terminal = shooting_problem.terminalModel
    first = _euler(running[0], "running model 0")
    dt = float(first.dt)
    reference = _signature(first, "running model 0", dt, control_bounds)
    for t, model in enumerate(running[1:], start=1):
        where = f"running model {t}"
        if _signature(_euler(model, where), where, dt, control_bounds) != reference:
            raise CrocoddylConversionError(
                f"{where} differs from running model 0 (its dt, dynamics, costs, weights or "
                "targets); from_crocoddyl needs one running model repeated over the horizon"
            )
    if _dynamics_key(_euler(terminal, "the terminal model").differential) != reference[0]:
        raise CrocoddylConversionError(
            "the terminal model's dynamics differ from the running models'"
        )
    dam = first.differential
    dynamics = MultibodyDynamics(
        _model(dam), dt, integrator=SemiImplicitEuler(), actuation=_actuation(dam)
    )
    features, weights = [], []
    for name, item in _costs(first.differential):
        features.append(_feature(item, name, dynamics, scale=dt, terminal=False))
        weights.append(float(item.weight))
    for name, item in _costs(terminal.differential):
        where = f"{TERMINAL_PREFIX}{name}"
        features.append(_feature(item, where, dynamics, scale=1.0, terminal=True))
        weights.append(float(item.weight))
    if not features:
        raise CrocoddylConversionError("the problem has no active cost")
    bounds = None
    if control_bounds:
        bounds = (np.array(first.u_lb, dtype=float), np.array(first.u_ub, dtype=float))
    x0 = np.array(shooting_problem.x0, dtype=float)
    return Problem(dynamics, LinearCost(features, weights), x0, len(running), u_bounds=bounds)


def to_crocoddyl(problem_or_fit: Any, shooting_problem: Any) -> Any:
    """Writes the weights of an ioc problem or fit into a Crocoddyl problem, in place.

    Args:
        problem_or_fit: A ``Problem`` (its ``cost``), a ``LearnResult`` (its learned ``cost``)
            or a ``LinearCost``, with the feature names of :func:`from_crocoddyl`.
        shooting_problem: The ``crocoddyl.ShootingProblem`` to update: every running model's
            cost of each running name, the terminal model's cost of each ``terminal/`` name.

    Returns:
        ``shooting_problem``, for chaining.

    Raises:
        CrocoddylConversionError: If the names are not exactly the active costs of the
            problem (the message lists the missing and the unknown ones).
    """
    cost = getattr(problem_or_fit, "cost", problem_or_fit)
    if not (hasattr(cost, "names") and hasattr(cost, "weights")):
        raise TypeError(
            "to_crocoddyl takes a Problem, a LearnResult or a LinearCost; got "
            f"{type(problem_or_fit).__name__}"
        )
    running = list(shooting_problem.runningModels)
    terminal = shooting_problem.terminalModel
    expected = [name for name, _ in _costs(running[0].differential)]
    expected += [TERMINAL_PREFIX + name for name, _ in _costs(terminal.differential)]
    names = list(cost.names)
    if sorted(names) != sorted(expected):
        missing = sorted(set(expected) - set(names))
        unknown = sorted(set(names) - set(expected))
        raise CrocoddylConversionError(
            f"the weights do not match the problem's active costs: missing {missing}, "
            f"unknown {unknown}"
        )
    for name, weight in zip(names, np.asarray(cost.weights, dtype=float), strict=True):
        if name.startswith(TERMINAL_PREFIX):
            terminal.differential.costs.costs[name[len(TERMINAL_PREFIX) :]].weight = float(weight)
        else:
            for model in running:
                model.differential.costs.costs[name].weight = float(weight)
    return shooting_problem


def _euler(model: Any, where: str) -> Any:
    if not isinstance(model, crocoddyl.IntegratedActionModelEuler):
        raise CrocoddylConversionError(
            f"{where} is a {type(model).__name__}; from_crocoddyl covers "
            "IntegratedActionModelEuler (symplectic Euler)"
        )
    dam = model.differential
    if not isinstance(dam, crocoddyl.DifferentialActionModelFreeFwdDynamics):
        raise CrocoddylConversionError(
            f"{where}: its differential model is a {type(dam).__name__}; from_crocoddyl covers "
            "DifferentialActionModelFreeFwdDynamics (no contacts)"
        )
    if dam.constraints is not None and dam.constraints.ng + dam.constraints.nh > 0:
        raise CrocoddylConversionError(f"{where} has constraints, which ioc does not cover")
    return model


def _model(dam: Any) -> pin.Model:
    """The Pinocchio model, with the differential model's armature added when it has one."""
    model = dam.state.pinocchio
    armature = np.array(dam.armature, dtype=float)
    if np.any(armature != 0.0):
        model = model.copy()
        model.armature = np.array(model.armature) + armature
    return model


def _actuation(dam: Any) -> LinearActuation:
    actuation, nv = dam.actuation, dam.state.nv
    if isinstance(actuation, crocoddyl.ActuationModelFull):
        return LinearActuation(np.eye(nv))
    if isinstance(actuation, crocoddyl.ActuationModelFloatingBase):
        return LinearActuation(np.eye(nv)[:, 6:])
    raise CrocoddylConversionError(
        f"the actuation is a {type(actuation).__name__}; from_crocoddyl covers "
        "ActuationModelFull and ActuationModelFloatingBase"
    )


def _costs(dam: Any) -> list[tuple[str, Any]]:
    """The active cost items of a differential model, in the CostModelSum's order."""
    active = set(dam.costs.active_set)
    return [(name, item) for name, item in dam.costs.costs.todict().items() if name in active]


def _dynamics_key(dam: Any) -> tuple:
    """What identifies the dynamics of a differential model."""
    return (
        dam.state.nq,
        dam.state.nv,
        type(dam.actuation).__name__,
        tuple(np.array(dam.armature, dtype=float)),
    )


def _signature(model: Any, where: str, dt: float, control_bounds: bool) -> tuple:
    """Everything of a running model that the ioc problem holds once for the horizon."""
    if float(model.dt) != dt:
        raise CrocoddylConversionError(
            f"{where} has dt = {model.dt}; running model 0 has dt = {dt} (one dt is needed)"
        )
    costs = tuple(
        (name, float(item.weight), _parameters(item, f"{where}: cost {name!r}"))
        for name, item in _costs(model.differential)
    )
    bounds = (tuple(np.array(model.u_lb)), tuple(np.array(model.u_ub))) if control_bounds else ()
    return _dynamics_key(model.differential), costs, bounds


def _parameters(item: Any, where: str) -> tuple:
    """The type and parameters of a cost item (to compare knots), checked to be covered."""
    cost = item.cost
    if not isinstance(cost, crocoddyl.CostModelResidual):
        raise CrocoddylConversionError(
            f"{where} is a {type(cost).__name__}; from_crocoddyl covers CostModelResidual"
        )
    residual, kind = cost.residual, type(cost.residual).__name__
    if kind not in COVERED:
        raise CrocoddylConversionError(
            f"{where} has a {kind}; from_crocoddyl covers {', '.join(COVERED)}"
        )
    values = [kind, tuple(_activation_weights(cost, where))]
    if hasattr(residual, "id"):
        values.append(int(residual.id))
    reference = residual.reference
    if isinstance(reference, pin.SE3):
        reference = reference.homogeneous
    elif isinstance(reference, pin.Motion):
        reference = reference.vector
        values.append(str(residual.type))
    values.append(tuple(np.asarray(reference, dtype=float).ravel()))
    return tuple(values)


def _activation_weights(cost: Any, where: str) -> np.ndarray:
    activation, nr = cost.activation, cost.residual.nr
    if isinstance(activation, crocoddyl.ActivationModelWeightedQuad):
        return np.array(activation.weights, dtype=float)
    if isinstance(activation, crocoddyl.ActivationModelQuad):
        return np.ones(nr)
    raise CrocoddylConversionError(
        f"{where} has a {type(activation).__name__}; from_crocoddyl covers "
        "ActivationModelQuad and ActivationModelWeightedQuad"
    )


def _feature(item: Any, name: str, dynamics: MultibodyDynamics, *, scale: float, terminal: bool):
    """The ioc feature of a cost item, ``W = scale * activation weights``."""
    cost = item.cost
    residual = cost.residual
    W = scale * _activation_weights(cost, f"cost {name!r}")
    model, space = dynamics.model, dynamics.space
    if isinstance(residual, crocoddyl.ResidualModelState):
        reference = np.array(residual.reference, dtype=float)
        return StateRegularization(space, reference, W, terminal=terminal, name=name)
    if isinstance(residual, crocoddyl.ResidualModelControl):
        if terminal:
            raise CrocoddylConversionError(
                f"cost {name!r}: a control residual in the terminal model (there is no control "
                "at the final knot)"
            )
        reference = np.array(residual.reference, dtype=float)
        return ControlEffort(dynamics.nu, reference, W, ndx=space.ndx, name=name)
    frame = int(residual.id)
    if isinstance(residual, crocoddyl.ResidualModelFrameTranslation):
        target = np.array(residual.reference, dtype=float)
        return FramePosition(model, frame, target, W, terminal=terminal, name=name)
    if isinstance(residual, crocoddyl.ResidualModelFramePlacement):
        target = pin.SE3(residual.reference)
        return FramePlacement(model, frame, target, W, terminal=terminal, name=name)
    if isinstance(residual, crocoddyl.ResidualModelFrameRotation):
        target = np.array(residual.reference, dtype=float)
        return FrameOrientation(model, frame, target, W, terminal=terminal, name=name)
    velocity = np.array(residual.reference.vector, dtype=float)  # ResidualModelFrameVelocity
    return FrameVelocity(model, frame, velocity, residual.type, W, terminal=terminal, name=name)
