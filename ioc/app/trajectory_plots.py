"""Demonstrations against the plans that reproduce them, in joint and task space, as a PNG file."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from ioc.app.figures import check_path, color, figure, save
from ioc.costs.kinematics import frame_positions
from ioc.data.base import Demonstration
from ioc.data.demoset import DemoSet
from ioc.errors import ShapeError
from ioc.solvers.results import SolveResult
from ioc.types import Array, Trajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["demos_vs_plans"]


def demos_vs_plans(
    demos: DemoSet | Sequence[Demonstration | Trajectory],
    plans: Sequence[Trajectory | SolveResult],
    path: str | os.PathLike,
    *,
    robot: Any = None,
    frame: str | None = None,
    dt: float | None = None,
) -> Figure:
    """Plots demonstrations and the plans that reproduce them, in joint and task space.

    Plan ``k`` reproduces demonstration ``k`` (e.g. ``LearnResult.plans``); both are drawn in
    colour ``k``, the demonstration solid and light, the plan dashed on top; the legend names the
    demonstrations. Joint space: one axes per configuration coordinate ``q[i]`` against time,
    in rad (revolute joints) or m (prismatic joints, free-flyer positions). Task space, when
    ``robot`` is given: the positions of ``frame`` (Pinocchio forward kinematics of every ``q``)
    projected on the world xy and xz planes, leaving out a plane along which nothing moves (a
    planar arm gets one panel). A demonstration without ``q`` appears in task space only, from
    its ``p``.

    Time: a ``Demonstration`` uses its ``t`` (from ``t[0]``); a ``Trajectory`` or
    ``SolveResult`` has knots ``k * dt``. Without ``dt``, it is the ``DemoSet``'s ``dt`` or the
    mean step of the first ``Demonstration``; with only trajectories and no ``dt`` the axis is
    the knot index.

    Args:
        demos: A ``DemoSet``, or a sequence of ``Demonstration`` and ``Trajectory``.
        plans: One ``Trajectory`` or ``SolveResult`` per demonstration.
        path: PNG file to write (suffix ``.png``; its folder must exist).
        robot: A ``robots.RobotModel`` (``robots.load("ur5")``), or None for joint space only.
            It gives ``nq`` (states are ``(q, v)`` with ``nq + nv`` columns) and the joint names.
            Without it, ``nq`` is the demonstrations' ``q`` columns, or half the state size.
        frame: Frame whose positions are drawn; ``robot.frame`` by default. Needs ``robot``.
        dt: Time step of the trajectories in seconds, or None (see above).

    Returns:
        The figure: ``nq`` joint axes, then, with ``robot``, the xy and xz axes (one of them
        when the positions stay in a plane). Each axes holds one line per demonstration (those
        without ``q`` are missing from the joint axes) and one per plan.

    Raises:
        TypeError: If an item of ``demos`` or ``plans`` has another type.
        ValueError: If ``demos`` is empty, ``plans`` has another length, ``frame`` is given
            without ``robot`` or is not a frame of it, a task-space-only demonstration observes
            another frame, ``dt`` is not positive, or ``path`` is not a ``.png`` file in an
            existing folder.
        ShapeError: If a state or configuration has another size than the robot's (or the
            demonstrations') ``nq``, ``nq + nv``.
    """
    target = check_path(path)
    set_dt = demos.dt if isinstance(demos, DemoSet) else None
    demos, plans = list(demos), list(plans)
    _check_items(demos, plans, dt)
    model, frame = _model_and_frame(robot, frame)
    nq, nx, origin = _joint_sizes(demos, plans, model)
    if dt is None:
        dt = set_dt
    if dt is None:
        first = next((d for d in demos if isinstance(d, Demonstration)), None)
        dt = None if first is None else float(np.mean(np.diff(first.t)))
    curves = []  # (times, q or None, name) for the demos, then the plans
    for i, demo in enumerate(demos):
        curves.append(_demo_curve(demo, f"demos[{i}]", nq, nx, origin, dt))
    for i, plan in enumerate(plans):
        trajectory = plan.trajectory if isinstance(plan, SolveResult) else plan
        curves.append(_demo_curve(trajectory, f"plans[{i}]", nq, nx, origin, dt))

    columns = min(nq, 3)
    rows = -(-nq // columns) + (1 if model is not None else 0)
    fig = figure(figsize=(4 * columns if model is None else max(4 * columns, 9), 2.8 * rows))
    grid = fig.add_gridspec(rows, 6)
    _joint_axes(fig, grid, curves, len(demos), model, nq, "time (s)" if dt is not None else "knot")
    if model is not None:
        _task_axes(fig, grid, rows - 1, curves, demos, model, frame)
    save(fig, target)
    return fig


def _check_items(demos: list, plans: list, dt: float | None) -> None:
    if not demos:
        raise ValueError("demos is empty; expected at least one demonstration")
    for i, demo in enumerate(demos):
        if not isinstance(demo, Demonstration | Trajectory):
            raise TypeError(
                f"demos[{i}] is a {type(demo).__name__}; expected a Demonstration or Trajectory"
            )
    for i, plan in enumerate(plans):
        if not isinstance(plan, Trajectory | SolveResult):
            raise TypeError(
                f"plans[{i}] is a {type(plan).__name__}; expected a Trajectory or SolveResult"
            )
    if len(plans) != len(demos):
        raise ValueError(
            f"plans has {len(plans)} entries; expected one per demonstration ({len(demos)})"
        )
    if dt is not None and not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds; got {dt!r}")


def _model_and_frame(robot: Any, frame: str | None) -> tuple[pin.Model | None, str | None]:
    """The robot's Pinocchio model and the frame to draw (checked), or None without a robot."""
    if robot is None:
        if frame is not None:
            raise ValueError(f"frame {frame!r} given without robot; pass robot=robots.load(...)")
        return None, None
    model = getattr(robot, "model", None)
    if not isinstance(model, pin.Model):
        raise TypeError(
            f"robot is a {type(robot).__name__}; expected a robots.RobotModel (with .model)"
        )
    frame = robot.frame if frame is None else frame
    if not model.existFrame(frame):
        raise ValueError(f"frame {frame!r} is not a frame of robot {robot.name!r}")
    return model, frame


def _joint_axes(fig, grid, curves: list, m: int, model, nq: int, xlabel: str) -> None:
    """One axes per configuration coordinate: the ``m`` demos, then their plans dashed."""
    labels = _joint_labels(model) if model is not None else [f"q[{i}]" for i in range(nq)]
    units = _joint_units(model) if model is not None else [""] * nq
    columns = min(nq, 3)
    span = 6 // columns
    axes = [
        fig.add_subplot(grid[i // columns, (i % columns) * span : (i % columns + 1) * span])
        for i in range(nq)
    ]
    for k, (times, q, _) in enumerate(curves):
        if q is not None:
            for i, ax in enumerate(axes):
                ax.plot(times, q[:, i], **_line_style(k, m))
    for i, ax in enumerate(axes):
        ax.set(title=labels[i], ylabel=units[i], xlabel=xlabel if i >= nq - columns else "")
    _style_legend(axes[0], [name for _, _, name in curves[:m]])


def _task_axes(fig, grid, row: int, curves: list, demos: list, model, frame: str) -> None:
    """The frame's positions projected on the planes it moves in, in the last row."""
    m = len(demos)
    positions = []
    for k, (_, q, _) in enumerate(curves):
        if q is not None:
            positions.append(frame_positions(model, frame, q))
            continue
        demo = demos[k]
        if demo.frame is not None and demo.frame != frame:
            raise ValueError(
                f"demos[{k}] ({demo.name!r}) observes frame {demo.frame!r}, not {frame!r}"
            )
        positions.append(demo.p)
    axis = "xyz"
    for j, (a, b) in enumerate(_planes(positions)):
        ax = fig.add_subplot(grid[row, 3 * j : 3 * (j + 1)])
        for k, p in enumerate(positions):
            ax.plot(p[:, a], p[:, b], **_line_style(k, m))
        ax.set(
            xlabel=f"{axis[a]} (m)",
            ylabel=f"{axis[b]} (m)",
            title=f"{frame}: {axis[a]}{axis[b]} projection",
            aspect="equal",
            adjustable="datalim",
        )


def _joint_sizes(demos: list, plans: list, model: pin.Model | None) -> tuple[int, int, str]:
    """``nq``, the state size ``nx`` and where they come from (for error messages)."""
    if model is not None:
        return model.nq, model.nq + model.nv, "for the robot"
    with_q = next((d for d in demos if isinstance(d, Demonstration) and d.q is not None), None)
    trajectories = [d for d in demos if isinstance(d, Trajectory)] + plans
    if with_q is not None:
        nq, nv = with_q.nq, with_q.nv or with_q.nq
        return nq, nq + nv, f"(nq = {nq}, nv = {nv}, from demo {with_q.name!r})"
    first = trajectories[0] if trajectories else None
    nx = (first.trajectory if isinstance(first, SolveResult) else first).xs.shape[1]
    if nx % 2:
        raise ShapeError(f"the states have nx = {nx} (odd) columns; pass robot= to give nq and nv")
    return nx // 2, nx, "(nq = nv = nx / 2 without a robot)"


def _demo_curve(item, where: str, nq: int, nx: int, origin: str, dt: float | None):
    """``(times, q or None, name)`` of a demonstration or trajectory, sizes checked."""
    if isinstance(item, Demonstration):
        if item.q is not None and item.q.shape[1] != nq:
            raise ShapeError(
                f"{where} ({item.name!r}) has q of shape {item.q.shape}; expected (K, nq) = "
                f"({item.K}, {nq}) {origin}"
            )
        return item.t - item.t[0], item.q, item.name
    xs = item.xs
    if xs.shape[1] != nx:
        raise ShapeError(
            f"{where} has xs of shape {xs.shape}; expected (T + 1, nq + nv) = "
            f"({xs.shape[0]}, {nx}) {origin}"
        )
    steps = np.arange(xs.shape[0], dtype=float)
    return (steps if dt is None else steps * dt), xs[:, :nq], where


def _joint_labels(model: pin.Model) -> list[str]:
    """One label per configuration coordinate: the joint name, indexed for multi-dof joints."""
    labels = []
    for j in range(1, model.njoints):
        name, size = model.names[j], model.joints[j].nq
        labels += [name] if size == 1 else [f"{name}[{c}]" for c in range(size)]
    return labels


def _line_style(k: int, m: int) -> dict:
    """Curve ``k`` of ``m`` demonstrations and then their plans: plans dashed, above the demos."""
    if k < m:
        return {"color": color(k), "ls": "-", "lw": 2.5, "alpha": 0.45, "zorder": 2}
    return {"color": color(k - m), "ls": "--", "lw": 1.2, "zorder": 3}


def _style_legend(ax: Axes, names: list[str]) -> None:
    """A legend of the demonstrations by colour (up to ten) and of the plans' dashes."""
    from matplotlib.lines import Line2D

    shown = names[:10]
    handles = [Line2D([], [], **{**_line_style(k, len(names)), "alpha": 0.8})
               for k in range(len(shown))]  # fmt: skip
    handles.append(Line2D([], [], color="0.2", ls="--", lw=1.2))
    labels = [*shown, "plan (dashed)"] if len(names) <= 10 else [*shown[:9], "...", "plan"]
    ax.legend(handles, labels[: len(handles)], fontsize="small")


def _planes(positions: list[Array]) -> list[tuple[int, int]]:
    """The projections worth drawing: xy and xz, without one along which nothing moves."""
    stacked = np.vstack(positions)
    spread = np.ptp(stacked, axis=0)
    moving = spread > 1e-9 * max(1.0, float(np.abs(stacked).max()))
    planes = [(a, b) for a, b in ((0, 1), (0, 2)) if moving[a] and moving[b]]
    if not planes:
        axes = [i for i in range(3) if moving[i]]
        planes = [(axes[0], axes[1])] if len(axes) >= 2 else [(0, 1)]
    return planes


def _joint_units(model: pin.Model) -> list[str]:
    """The unit of each configuration coordinate: rad, m, or "" (cosines, quaternions)."""
    units = []
    for j in range(1, model.njoints):
        kind, size = model.joints[j].shortname(), model.joints[j].nq
        if kind.startswith("JointModelFreeFlyer"):
            units += ["m"] * 3 + [""] * 4
        elif kind.startswith("JointModelPlanar"):
            units += ["m", "m", "", ""]
        elif kind.startswith("JointModelP") or kind.startswith("JointModelTranslation"):
            units += ["m"] * size
        elif kind.startswith("JointModelR") and size == 1:
            units += ["rad"]
        else:  # continuous joints (cos, sin), spherical joints (quaternion), composites
            units += [""] * size
    return units
