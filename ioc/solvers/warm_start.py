"""Initial controls of the solves that the library starts on its own.

A gravity-loaded arm started from zero controls falls during the first rollout, and the solver
then often ends in a poor local minimum (on a UR5 reaching problem, up to 3.4 times the cost
reached from a start that holds still). The default is therefore :func:`quasi_static`, the
control that holds the start state still (Crocoddyl's ``quasiStatic``), repeated on every knot.
A solver's ``initial_controls`` option takes either function, or any ``f(problem) -> us``.
"""

from __future__ import annotations

import numpy as np

from ioc.types import Array

__all__ = ["quasi_static", "zero_controls"]


def quasi_static(problem) -> Array:
    """The control that holds ``problem.x0`` still, on every knot, within the control bounds.

    Dynamics without a ``static_control(x)`` method (symbolic or finite-difference models)
    start from zero controls.

    Returns:
        Controls (T, nu).
    """
    static = getattr(problem.dynamics, "static_control", None)
    if static is None:
        return zero_controls(problem)
    u = np.asarray(static(problem.x0), dtype=float)
    if not np.all(np.isfinite(u)):
        return zero_controls(problem)
    if problem.u_bounds is not None:
        u = np.clip(u, *problem.u_bounds)
    return np.tile(u, (problem.horizon, 1))


def zero_controls(problem) -> Array:
    """Zero controls (T, nu)."""
    return np.zeros((problem.horizon, problem.nu))
