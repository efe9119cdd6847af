"""Plots of fits, weights, demonstrations against plans, alignments and experiments, as PNG files.

Every function takes library objects, draws one figure, writes it to ``path`` as a PNG
atomically (rendered in memory, then :func:`ioc.files.write_atomic`: a temporary file in the same
folder renamed into place) and returns the ``matplotlib.figure.Figure``.

matplotlib (the ``plot`` extra) is imported only when a function runs, so ``import ioc`` and
``import ioc.app.plots`` work without it. Figures are built as ``matplotlib.figure.Figure`` objects
and rendered by Agg, without ``pyplot``: no GUI backend is selected, so the functions work
headless, the caller's backend is left as it was, and nothing accumulates in pyplot's figure
registry (a figure is freed with its last reference). A returned figure displays inline in
Jupyter; to draw it elsewhere, ``fig.savefig(...)`` to any format.

    from ioc.app import plots
    plots.learning_curve(fit, "fit.png", true_weights=w_true, names=template.cost.names)
    plots.weights_comparison(fit, w_true, "weights.png")
    plots.demos_vs_plans(demos, fit.plans, "plans.png", robot=robot)
    plots.alignment(aligned, demos, "alignment.png")
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ioc.align.results import AlignResult
from ioc.costs.kinematics import frame_positions
from ioc.data.base import Demonstration, DemoSet
from ioc.errors import ShapeError
from ioc.files import write_atomic
from ioc.learn.base import LearnIterationInfo, LearnResult
from ioc.solvers.results import SolveResult
from ioc.types import Array, Trajectory, as_vector

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "alignment",
    "demos_vs_plans",
    "experiment_errors",
    "learning_curve",
    "weights_comparison",
]

_INSTALL_HINT = 'ioc.app.plots needs matplotlib, from the `plot` extra: pip install "ioc[plot]"'
_DPI = 100
"""Resolution of the written PNG files (dots per inch of the figure sizes below)."""
_LOG_RATIO = 1e3
"""Automatic log scale when all values are positive and span more than this ratio."""


def learning_curve(
    history: Sequence[LearnIterationInfo] | LearnResult,
    path: str | os.PathLike,
    *,
    true_weights: npt.ArrayLike | None = None,
    names: Sequence[str] | None = None,
) -> Figure:
    """Plots a learner's objective and weights per outer iteration.

    Two axes: the loss against the iteration (log scale when every loss is positive), and one
    line per weight against the iteration, with each true weight as a dashed horizontal line of
    the same colour (log scale when every weight is positive and they span more than three
    decades).

    Args:
        history: ``LearnResult.history`` (a sequence of ``LearnIterationInfo``, at least one),
            or the ``LearnResult`` itself.
        path: PNG file to write (suffix ``.png``; its folder must exist).
        true_weights: Weights the demonstrations were made with, (n_features,), or None.
        names: Feature names, n_features of them (e.g. ``template.cost.names``); default
            ``w0, w1, ...``, or the learned cost's names when ``history`` is a ``LearnResult``.

    Returns:
        The figure: axes ``[loss, weights]``; the weights axes hold n_features lines, plus
        n_features dashed lines with ``true_weights``.

    Raises:
        TypeError: If ``history`` holds something other than ``LearnIterationInfo``.
        ValueError: If ``history`` is empty or ``path`` is not a ``.png`` file in an existing
            folder.
        ShapeError: If the iterations disagree on the number of weights, or ``true_weights`` or
            ``names`` do not have n_features entries.
        NonFiniteError: If ``true_weights`` has NaN or infinite entries.
    """
    target = _check_path(path)
    if isinstance(history, LearnResult):
        if names is None:
            names = _cost_names(history.cost)
        history = history.history
    history = list(history)
    if not history:
        raise ValueError("history is empty; expected at least one LearnIterationInfo")
    for i, info in enumerate(history):
        if not isinstance(info, LearnIterationInfo):
            raise TypeError(
                f"history[{i}] is a {type(info).__name__}; expected a LearnIterationInfo "
                "(the items of LearnResult.history)"
            )
    n = np.asarray(history[0].weights).size
    for i, info in enumerate(history):
        size = np.asarray(info.weights).shape
        if size != (n,):
            raise ShapeError(
                f"history[{i}].weights has shape {size}; expected (n_features,) = ({n},) as "
                "history[0]"
            )
    iterations = np.array([info.iteration for info in history])
    losses = np.array([info.loss for info in history], dtype=float)
    weights = np.array([info.weights for info in history], dtype=float)
    truth = None if true_weights is None else as_vector(true_weights, n, "true_weights")
    labels = _names(names, n)

    fig = _figure(figsize=(10, 4))
    ax_loss, ax_w = fig.subplots(1, 2)
    ax_loss.plot(iterations, losses, "o-", color="k")
    ax_loss.set(xlabel="outer iteration", ylabel="loss", title="learning objective")
    if np.all(losses > 0):
        ax_loss.set_yscale("log")
    for i in range(n):
        ax_w.plot(iterations, weights[:, i], "o-", ms=3, color=_color(i), label=labels[i])
        if truth is not None:
            ax_w.axhline(truth[i], color=_color(i), ls="--", lw=1)
    shown = weights if truth is None else np.vstack((weights, truth))
    if _wants_log(shown):
        ax_w.set_yscale("log")
    ax_w.set(
        xlabel="outer iteration",
        ylabel="weight",
        title="weights" + ("" if truth is None else " (dashed: true)"),
    )
    ax_w.legend(fontsize="small")
    _save(fig, target)
    return fig


def weights_comparison(
    learned: npt.ArrayLike | LearnResult,
    true: npt.ArrayLike,
    path: str | os.PathLike,
    *,
    names: Sequence[str] | None = None,
    fixed: int | str | None = -1,
    log: bool | None = None,
) -> Figure:
    """Plots learned against true weights as grouped bars, on a common scale.

    Weights are identifiable only up to scale, and learners hold one weight (``fixed``, the
    last by default) at its initial value. So both vectors are divided by their ``fixed``
    entry, which makes that bar 1 in both and every other bar the weight relative to it;
    ``fixed=None`` divides each vector by its Euclidean norm instead (the ``w / |w|`` of the
    IOC recovery tests). The title gives the cosine and the relative error
    ``|l - t| / |t|`` of the normalised vectors.

    Args:
        learned: Learned weights (n_features,), or a ``LearnResult`` (its ``weights``).
        true: True weights (n_features,).
        path: PNG file to write (suffix ``.png``; its folder must exist).
        names: Feature names, n_features of them; default ``w0, w1, ...``, or the learned
            cost's names when ``learned`` is a ``LearnResult``.
        fixed: Index (negative counts from the end) or feature name of the weight that sets the
            scale, as the learners' ``fixed`` option; None normalises by the norm.
        log: Log scale for the bars; None chooses it when every normalised weight is positive
            and they span more than three decades.

    Returns:
        The figure, one axes with two bar containers (``ax.containers``: learned, true) of
        n_features bars each.

    Raises:
        ShapeError: If ``learned``, ``true`` or ``names`` do not have n_features entries.
        NonFiniteError: If a weight is NaN or infinite.
        ValueError: If ``fixed`` names no feature or is out of range, the weight it selects (or
            the norm) is zero, or ``path`` is not a ``.png`` file in an existing folder.
    """
    target = _check_path(path)
    if isinstance(learned, LearnResult):
        if names is None:
            names = _cost_names(learned.cost)
        learned = learned.weights
    learned_array = np.asarray(learned, dtype=float)
    if learned_array.ndim != 1 or learned_array.size == 0:
        raise ShapeError(f"learned has shape {learned_array.shape}; expected (n_features,)")
    n = learned_array.size
    w_learned = as_vector(learned_array, n, "learned")
    w_true = as_vector(true, n, "true")
    labels = _names(names, n)
    if fixed is None:
        scale_learned, scale_true = np.linalg.norm(w_learned), np.linalg.norm(w_true)
        how = "divided by their norm"
    else:
        index = _fixed_index(fixed, labels, names is not None)
        scale_learned, scale_true = w_learned[index], w_true[index]
        how = f"relative to {labels[index]!r}"
    for which, scale in (("learned", scale_learned), ("true", scale_true)):
        if scale == 0:
            what = "norm" if fixed is None else f"weight {labels[index]!r} (fixed)"
            raise ValueError(f"{which} has a zero {what}; cannot normalise by it")
    a, b = w_learned / scale_learned, w_true / scale_true
    cosine = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    error = float(np.linalg.norm(a - b) / np.linalg.norm(b))

    fig = _figure(figsize=(max(5.0, 0.9 * n + 2), 4))
    ax = fig.subplots()
    x = np.arange(n)
    width = 0.4
    ax.bar(x - width / 2, a, width, label="learned", color="C0")
    ax.bar(x + width / 2, b, width, label="true", color="C7")
    ax.set_xticks(x, labels, rotation=30 if n > 6 else 0, ha="right" if n > 6 else "center")
    if log is None:
        log = _wants_log(np.vstack((a, b)))
    if log:
        ax.set_yscale("log")
    ax.set(ylabel=f"weight ({how})", title=f"cosine {cosine:.4f}, relative error {error:.2e}")
    ax.legend()
    _save(fig, target)
    return fig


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
    colour ``k``, the demonstration solid, the plan dashed. Joint space: one axes per
    configuration coordinate ``q[i]`` against time. Task space, when ``robot`` is given: the
    positions of ``frame`` (Pinocchio forward kinematics of every ``q``) projected on the world
    xy and xz planes. A demonstration without ``q`` appears in task space only, from its ``p``.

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
        The figure: ``nq`` joint axes, then, with ``robot``, the xy and xz axes. Each axes holds
        one line per demonstration (those without ``q`` are missing from the joint axes) and
        one per plan.

    Raises:
        TypeError: If an item of ``demos`` or ``plans`` has another type.
        ValueError: If ``demos`` is empty, ``plans`` has another length, ``frame`` is given
            without ``robot`` or is not a frame of it, a task-space-only demonstration observes
            another frame, ``dt`` is not positive, or ``path`` is not a ``.png`` file in an
            existing folder.
        ShapeError: If a state or configuration has another size than the robot's (or the
            demonstrations') ``nq``, ``nq + nv``.
    """
    target = _check_path(path)
    set_dt = demos.dt if isinstance(demos, DemoSet) else None
    demos = list(demos)
    plans = list(plans)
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
    if frame is not None and robot is None:
        raise ValueError(f"frame {frame!r} given without robot; pass robot=robots.load(...)")
    model = None if robot is None else getattr(robot, "model", None)
    if robot is not None and not isinstance(model, pin.Model):
        raise TypeError(
            f"robot is a {type(robot).__name__}; expected a robots.RobotModel (with .model)"
        )
    if robot is not None:
        frame = robot.frame if frame is None else frame
        if not model.existFrame(frame):
            raise ValueError(f"frame {frame!r} is not a frame of robot {robot.name!r}")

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

    labels = _joint_labels(model) if model is not None else [f"q[{i}]" for i in range(nq)]
    columns = min(nq, 3)
    rows = -(-nq // columns) + (1 if robot is not None else 0)
    fig = _figure(figsize=(4 * columns if robot is None else max(4 * columns, 9), 2.8 * rows))
    grid = fig.add_gridspec(rows, 6)
    span = 6 // columns
    joint_axes = [
        fig.add_subplot(grid[i // columns, (i % columns) * span : (i % columns + 1) * span])
        for i in range(nq)
    ]
    m = len(demos)
    for k, (times, q, _) in enumerate(curves):
        if q is None:
            continue
        style = {"color": _color(k % m), "ls": "-" if k < m else "--", "lw": 1.5 if k < m else 1}
        for i, ax in enumerate(joint_axes):
            ax.plot(times, q[:, i], **style)
    xlabel = "time (s)" if dt is not None else "knot"
    for i, ax in enumerate(joint_axes):
        ax.set(title=labels[i], xlabel=xlabel if i >= nq - columns else "")
    _style_legend(joint_axes[0])

    if robot is not None:
        positions = []
        for k, (_, q, _) in enumerate(curves):
            if q is not None:
                positions.append(frame_positions(model, frame, q))
            else:
                demo = demos[k]
                if demo.frame is not None and demo.frame != frame:
                    raise ValueError(
                        f"demos[{k}] ({demo.name!r}) observes frame {demo.frame!r}, not {frame!r}"
                    )
                positions.append(demo.p)
        for j, (a, b) in enumerate(((0, 1), (0, 2))):
            ax = fig.add_subplot(grid[rows - 1, 3 * j : 3 * (j + 1)])
            for k, p in enumerate(positions):
                ax.plot(p[:, a], p[:, b], color=_color(k % m), ls="-" if k < m else "--")
            axis = "xyz"
            ax.set(
                xlabel=f"{axis[a]} (m)",
                ylabel=f"{axis[b]} (m)",
                title=f"{frame}: {axis[a]}{axis[b]} projection",
                aspect="equal",
                adjustable="datalim",
            )
    _save(fig, target)
    return fig


def alignment(
    result: AlignResult,
    demos: Sequence[Any],
    path: str | os.PathLike,
    *,
    debias: bool = False,
) -> Figure:
    """Plots the demonstrations warped onto the intended trajectory, and their time-index maps.

    One axes per dimension ``i``: the intended ``result.intended[:, i]`` (thick black) against
    the hidden times ``result.times``, and each demo's samples ``q^k_j`` (thin, colour ``k``)
    placed at the times of their hidden steps ``result.times[tau^k_j]``. The last axes draws the
    time-index maps: demo sample index ``j`` against hidden step ``tau^k_j``, one line per demo
    (the diagonal would be a constant speed). The axes after it draw the learned pace: per demo,
    the expected step ``sum_s s d^k_s(step s)`` of each phase segment (hidden steps per sample;
    0 is a pause), against the hidden time.

    Args:
        result: The alignment (:func:`ioc.align.align_demonstrations`).
        demos: The demonstrations that were aligned, in the same order: arrays (N_k, n) or
            objects with ``.q`` (N_k, n) (a ``DemoSet`` or ``Demonstration`` list).
        path: PNG file to write (suffix ``.png``; its folder must exist).
        debias: Subtract each demo's estimated drift (``result.drift``) before drawing it.

    Returns:
        The figure: n dimension axes (1 + K lines each), then the time-index axes (K lines)
        and the pace axes (K lines).

    Raises:
        TypeError: If ``result`` is not an ``AlignResult``.
        ValueError: If ``demos`` has another number of demonstrations than ``result``, or
            ``path`` is not a ``.png`` file in an existing folder.
        ShapeError: If a demonstration's positions are not (N_k, n), with N_k its number of
            time indices in ``result``.
    """
    target = _check_path(path)
    if not isinstance(result, AlignResult):
        raise TypeError(
            f"result is a {type(result).__name__}; expected an AlignResult "
            "(from ioc.align.align_demonstrations)"
        )
    if isinstance(demos, np.ndarray) and demos.ndim == 2:
        demos = [demos]
    demos = list(demos)
    K = len(result.alignments)
    if len(demos) != K:
        raise ValueError(
            f"demos has {len(demos)} demonstrations; expected the {K} that result aligns"
        )
    H, n = result.intended.shape
    names, qs = [], []
    for k, demo in enumerate(demos):
        name = getattr(demo, "name", None)
        names.append(name if isinstance(name, str) else f"demo {k}")
        q = np.asarray(demo.q if hasattr(demo, "q") else demo, dtype=float)
        expected = (result.alignments[k].size, n)
        if q.shape != expected:
            raise ShapeError(
                f"demos[{k}] has positions of shape {q.shape}; expected (N_k, n) = {expected} "
                "as in result"
            )
        qs.append(q - result.drift[k] if debias else q)

    columns = min(n + 2, 3)
    rows = -(-(n + 2) // columns)
    fig = _figure(figsize=(4.5 * columns, 3.2 * rows))
    axes = [fig.add_subplot(rows, columns, i + 1) for i in range(n + 2)]
    times = result.times
    for i in range(n):
        ax = axes[i]
        (intended,) = ax.plot(times, result.intended[:, i], color="k", lw=3, zorder=3)
        for k, (q, tau) in enumerate(zip(qs, result.alignments, strict=True)):
            ax.plot(times[tau], q[:, i], color=_color(k), lw=0.8, alpha=0.8, label=names[k])
        ax.set(xlabel="hidden time", title=f"dimension {i}" + (" (de-biased)" if debias else ""))
        ax.legend([intended], ["intended"], fontsize="small")
    ax_map = axes[n]
    for k, tau in enumerate(result.alignments):
        ax_map.plot(tau, np.arange(tau.size), color=_color(k), lw=1, label=names[k])
    ax_map.set(xlabel="hidden step", ylabel="demo sample", title="time-index maps", xlim=(0, H - 1))
    if K <= 10:
        ax_map.legend(fontsize="small")
    _pace(axes[n + 1], result, names)
    fig.suptitle(f"alignment: {result.status.name.lower()}, {result.iterations} iterations")
    _save(fig, target)
    return fig


def _pace(ax, result: AlignResult, names: list[str]) -> None:
    """The learned expected step per phase segment of every demo, against the hidden time."""
    probabilities = np.asarray(result.noise.step_probabilities)  # (K, S, steps)
    K, S, steps = probabilities.shape
    pace = probabilities @ np.arange(steps)
    edges = np.linspace(result.times[0], result.times[-1], S + 1)
    for k in range(K):
        ax.stairs(pace[k], edges, color=_color(k), lw=1, label=names[k])
    ax.set(xlabel="hidden time", ylabel="hidden steps per sample", title="learned pace")
    ax.set_ylim(bottom=0)


def experiment_errors(
    rows: Sequence[dict],
    path: str | os.PathLike,
    *,
    learners: Sequence[str] | None = None,
    noise: Sequence[float] | None = None,
) -> Figure:
    """Plots the median relative weight error against the demonstration noise, per learner.

    Args:
        rows: Rows of :func:`ioc.app.experiment.run_experiment` (``ExperimentResult.rows``), each
            with ``learner``, ``noise`` and ``relative_error``.
        path: PNG file to write (suffix ``.png``; its folder must exist).
        learners: Learners to draw, in order; default those in ``rows``, in order of appearance.
        noise: Noise levels of the x axis; default the sorted levels in ``rows``.

    Returns:
        The figure, one axes with one line per learner (log scale when every median is
        positive).

    Raises:
        ValueError: If ``rows`` is empty, a row lacks a key, or ``path`` is not a ``.png`` file
            in an existing folder.
    """
    target = _check_path(path)
    rows = list(rows)
    if not rows:
        raise ValueError("rows is empty; expected the rows of an experiment")
    for i, row in enumerate(rows):
        missing = sorted({"learner", "noise", "relative_error"} - set(row))
        if missing:
            raise ValueError(f"rows[{i}] lacks the keys {missing}")
    learners = list(dict.fromkeys(r["learner"] for r in rows)) if learners is None else learners
    noise = sorted({r["noise"] for r in rows}) if noise is None else list(noise)
    fig = _figure(figsize=(6, 4))
    ax = fig.subplots()
    medians = []
    for name in learners:
        values = [
            [r["relative_error"] for r in rows if r["learner"] == name and r["noise"] == level]
            for level in noise
        ]
        median = [float(np.median(v)) if v else np.nan for v in values]
        medians.extend(median)
        ax.plot(noise, median, "o-", label=name)
    if np.all(np.asarray(medians)[np.isfinite(medians)] > 0):
        ax.set_yscale("log")
    ax.set(xlabel="demonstration noise (std)", ylabel="relative weight error (median)")
    ax.legend()
    _save(fig, target)
    return fig


def _figure(**options) -> Figure:
    """A new pyplot-free figure; ImportError naming the extra without matplotlib."""
    try:
        from matplotlib.figure import Figure
    except ImportError as error:
        raise ImportError(_INSTALL_HINT) from error
    return Figure(**options)


def _check_path(path: str | os.PathLike) -> Path:
    """Checked once, before drawing: a ``.png`` file in an existing folder."""
    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"path is a {type(path).__name__}; expected a str or os.PathLike")
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise ValueError(f"path {str(path)!r} has suffix {target.suffix!r}; expected '.png'")
    if not target.parent.is_dir():
        raise ValueError(f"path {str(path)!r}: folder {str(target.parent)!r} does not exist")
    return target


def _save(fig: Figure, target: Path) -> None:
    """Renders to memory first, so a drawing error leaves no file, then writes atomically."""
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=_DPI)
    write_atomic(target, lambda handle: handle.write(png.getvalue()))


def _color(k: int) -> str:
    return f"C{k % 10}"


def _wants_log(values: Array) -> bool:
    return bool(np.all(values > 0) and values.max() / values.min() > _LOG_RATIO)


def _names(names: Sequence[str] | None, n: int) -> list[str]:
    if names is None:
        return [f"w{i}" for i in range(n)]
    labels = [str(name) for name in names]
    if len(labels) != n:
        raise ShapeError(f"names has {len(labels)} entries; expected n_features = {n}")
    return labels


def _cost_names(cost: Any) -> Sequence[str] | None:
    return getattr(cost, "names", None)


def _fixed_index(fixed: int | str, labels: list[str], named: bool) -> int:
    n = len(labels)
    if isinstance(fixed, str):
        if not named or fixed not in labels:
            raise ValueError(f"fixed names no feature: {fixed!r}; features are {labels}")
        return labels.index(fixed)
    if not -n <= fixed < n:
        raise ValueError(f"fixed = {fixed} is out of range for {n} features")
    return fixed % n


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


def _style_legend(ax: Axes) -> None:
    """A legend of the two line styles, from proxies that are not added to the axes."""
    from matplotlib.lines import Line2D

    ax.legend(
        [Line2D([], [], color="0.3"), Line2D([], [], color="0.3", ls="--")],
        ["demonstration", "plan"],
        fontsize="small",
    )
