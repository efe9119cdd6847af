"""The optimal control problem solved by the shooting solvers.

    minimise_{xs, us}  cost(xs, us)
    subject to         x_{t+1} = f(x_t, u_t),  x_0 = x0,  u_lower <= u_t <= u_upper,

over ``T = horizon`` control steps, where ``cost`` is a ``LinearCost`` (running and terminal
features, see :mod:`ioc.costs`) or anything with its ``value`` and ``derivatives`` methods.

A problem is immutable and picklable (it can be sent to a process pool as it is); the buffers a
solve writes live in the :class:`ProblemData` that :meth:`Problem.create_data` returns
(Crocoddyl's ``ShootingProblem`` / ``createData``). Solves take this thread's default one
(:meth:`~ioc.workspace.ThreadDefaultData.thread_data`), allocated once per problem and thread as
Crocoddyl's problem allocates its datas once.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ioc.dynamics.base import Dynamics
from ioc.errors import ShapeError
from ioc.types import Array, as_vector
from ioc.workspace import ThreadDefaultData


@dataclass(frozen=True)
class ProblemData:
    """The workspaces of one solve: the dynamics' and the cost's (None where none is needed)."""

    dynamics: Any
    """From ``dynamics.create_data()``."""
    cost: Any
    """From ``cost.create_data()``, or None for costs without one."""


@dataclass(frozen=True)
class Problem(ThreadDefaultData):
    """A finite-horizon optimal control problem.

    Args:
        dynamics: Discrete dynamics.
        cost: Total cost over the horizon (running and terminal terms).
        x0: Initial state (nx,).
        horizon: Number of control steps T.
        u_bounds: Optional ``(lower, upper)`` control bounds, each (nu,) (may hold +-inf).
    """

    dynamics: Dynamics
    cost: Any
    x0: Array
    horizon: int
    u_bounds: tuple[Array, Array] | None = None

    def __post_init__(self) -> None:
        nx, nu = self.dynamics.space.nx, self.dynamics.nu
        object.__setattr__(self, "x0", as_vector(self.x0, nx, "x0"))
        self.x0.setflags(write=False)
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ValueError(f"horizon must be a positive integer; got {self.horizon!r}")
        object.__setattr__(self, "horizon", int(self.horizon))
        if self.u_bounds is not None:
            lower, upper = (np.array(b, dtype=float) for b in self.u_bounds)
            for name, b in (("u_bounds[0] (lower)", lower), ("u_bounds[1] (upper)", upper)):
                if b.shape != (nu,):
                    raise ShapeError(f"{name} has shape {b.shape}; expected (nu,) = ({nu},)")
                if np.any(np.isnan(b)):
                    raise ValueError(f"{name} holds NaN")
            if np.any(lower > upper):
                bad = np.flatnonzero(lower > upper)
                raise ValueError(f"u_bounds: lower > upper at controls {bad}")
            lower.setflags(write=False)
            upper.setflags(write=False)
            object.__setattr__(self, "u_bounds", (lower, upper))

    @property
    def nu(self) -> int:
        """Number of controls."""
        return self.dynamics.nu

    def create_data(self) -> ProblemData:
        """Returns fresh workspaces for one solve of this problem."""
        create_cost_data = getattr(self.cost, "create_data", None)
        return ProblemData(
            self.dynamics.create_data(), None if create_cost_data is None else create_cost_data()
        )

    def with_x0(self, x0: Array) -> Problem:
        """Returns the same problem from another initial state."""
        return replace(self, x0=x0)

    def for_demonstration(self, demo: Any) -> Problem:
        """The same problem from a demonstration's first state over its number of steps.

        Args:
            demo: A ``Trajectory`` or an object with ``to_trajectory()`` (a demonstration on
                this problem's time grid).

        Raises:
            ShapeError: If the demonstration's state or control size differs from the problem's.
        """
        trajectory = demo.to_trajectory() if hasattr(demo, "to_trajectory") else demo
        nx, nu = self.dynamics.space.nx, self.nu
        if trajectory.xs.shape[1] != nx or trajectory.us.shape[1] != nu:
            raise ShapeError(
                f"demonstration has states of size {trajectory.xs.shape[1]} and controls of size "
                f"{trajectory.us.shape[1]}; expected the problem's (nx, nu) = ({nx}, {nu})"
            )
        return replace(self, x0=trajectory.xs[0], horizon=trajectory.us.shape[0])

    def with_cost(self, cost: Any) -> Problem:
        """Returns the same problem with another cost (e.g. ``cost.with_weights(w)``)."""
        return replace(self, cost=cost)

    def __repr__(self) -> str:
        bounds = "" if self.u_bounds is None else ", bounded"
        return f"Problem(T={self.horizon}, nx={self.dynamics.space.nx}, nu={self.nu}{bounds})"
