"""Plots of fits, weights, demonstrations against plans, alignments and experiments, as PNG files.

Every function takes library objects, draws one figure, writes it to ``path`` as a PNG
atomically (:mod:`ioc.app.figures`: rendered in memory, then a temporary file in the same folder
renamed into place) and returns the ``matplotlib.figure.Figure``.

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

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ioc.align.results import AlignResult
from ioc.app.figures import check_path as _check_path
from ioc.app.figures import color as _color
from ioc.app.figures import figure as _figure
from ioc.app.figures import save as _save
from ioc.app.figures import wants_log as _wants_log
from ioc.app.trajectory_plots import demos_vs_plans
from ioc.errors import ShapeError
from ioc.learn.base import LearnIterationInfo, LearnResult
from ioc.status import Status
from ioc.types import as_vector

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "alignment",
    "demos_vs_plans",
    "experiment_errors",
    "learning_curve",
    "weights_comparison",
]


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


def alignment(
    result: AlignResult,
    demos: Sequence[Any],
    path: str | os.PathLike,
    *,
    debias: bool = False,
    units: str | None = None,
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
        units: Unit of the positions (e.g. ``"m"``, a ``DemoSet``'s ``units["q"]``), for the
            axis labels; None leaves them without one.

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
    timed = any(isinstance(getattr(demo, "t", None), np.ndarray) for demo in demos)
    xlabel = "hidden time (s)" if timed else "hidden time (samples)"
    for i in range(n):
        ax = axes[i]
        (intended,) = ax.plot(times, result.intended[:, i], color="k", lw=3, zorder=3)
        for k, (q, tau) in enumerate(zip(qs, result.alignments, strict=True)):
            ax.plot(times[tau], q[:, i], color=_color(k), lw=0.8, alpha=0.8, label=names[k])
        ax.set(
            xlabel=xlabel,
            ylabel=f"position ({units})" if units else "position",
            title=f"dimension {i}" + (" (de-biased)" if debias else ""),
        )
        ax.legend([intended], ["intended"], fontsize="small")
    ax_map = axes[n]
    for k, tau in enumerate(result.alignments):
        ax_map.plot(tau, np.arange(tau.size), color=_color(k), lw=1, label=names[k])
    ax_map.set(xlabel="hidden step", ylabel="demo sample", title="time-index maps", xlim=(0, H - 1))
    if K <= 10:
        ax_map.legend(fontsize="small")
    _pace(axes[n + 1], result, names, xlabel)
    fig.suptitle(_alignment_title(result))
    _save(fig, target)
    return fig


def _pace(ax, result: AlignResult, names: list[str], xlabel: str) -> None:
    """The learned expected step per phase segment of every demo, against the hidden time."""
    probabilities = np.asarray(result.noise.step_probabilities)  # (K, S, steps)
    K, S, steps = probabilities.shape
    pace = probabilities @ np.arange(steps)
    edges = np.linspace(result.times[0], result.times[-1], S + 1)
    for k in range(K):
        ax.stairs(pace[k], edges, color=_color(k), lw=1, label=names[k])
    ax.set(xlabel=xlabel, ylabel="hidden steps per sample", title="learned pace")
    ax.set_ylim(bottom=0)


def _alignment_title(result: AlignResult) -> str:
    """The suptitle: how EM ended, in words (a run to its iteration budget is no failure)."""
    n = result.iterations
    if result.status is Status.CONVERGED:
        return f"alignment: converged after {n} EM iterations"
    if result.status is Status.MAX_ITER:
        return f"alignment: stopped after the {n} EM iterations asked for"
    return f"alignment after {n} EM iterations: {result.message}"


def experiment_errors(
    rows: Sequence[dict],
    path: str | os.PathLike,
    *,
    learners: Sequence[str] | None = None,
    noise: Sequence[float] | None = None,
) -> Figure:
    """Plots the weight error of every cell: per learner, one column of points per noise level.

    Each seed's error is a point and the median over the seeds a short horizontal bar, so the
    spread over seeds shows; noise levels are side by side in their own colours (not joined by
    lines, which would suggest values in between). Cells without an error (a failed fit) are
    left out. The y axis is logarithmic when every error is positive.

    Args:
        rows: Rows of :func:`ioc.app.experiment.run_experiment` (``ExperimentResult.rows``), each
            with ``learner``, ``noise`` and ``weight_error_percent``.
        path: PNG file to write (suffix ``.png``; its folder must exist).
        learners: Learners to draw, in order; default those in ``rows``, in order of appearance.
        noise: Noise levels, in order; default the sorted levels in ``rows``.

    Returns:
        The figure, one axes with, per learner and noise level that has rows, a scatter of the
        seeds (``ax.collections``) and a median bar (``ax.lines``).

    Raises:
        ValueError: If ``rows`` is empty, a row lacks a key, or ``path`` is not a ``.png`` file
            in an existing folder.
    """
    target = _check_path(path)
    rows = list(rows)
    if not rows:
        raise ValueError("rows is empty; expected the rows of an experiment")
    for i, row in enumerate(rows):
        missing = sorted({"learner", "noise", "weight_error_percent"} - set(row))
        if missing:
            raise ValueError(f"rows[{i}] lacks the keys {missing}")
    learners = list(dict.fromkeys(r["learner"] for r in rows)) if learners is None else learners
    noise = sorted({r["noise"] for r in rows}) if noise is None else list(noise)
    fig = _figure(figsize=(max(6.0, 1.1 * len(learners) + 2), 4.5))
    ax = fig.subplots()
    width = 0.7 / max(len(noise), 1)
    shown = []
    for j, level in enumerate(noise):
        for i, name in enumerate(learners):
            errors = [r["weight_error_percent"] for r in rows
                      if r["learner"] == name and r["noise"] == level
                      and r["weight_error_percent"] is not None]  # fmt: skip
            if not errors:
                continue
            x = i + (j - (len(noise) - 1) / 2) * width
            ax.scatter([x] * len(errors), errors, s=14, color=_color(j), alpha=0.7,
                       label=f"noise {level:g}" if i == 0 else None, zorder=3)  # fmt: skip
            ax.plot([x - 0.4 * width, x + 0.4 * width], [np.median(errors)] * 2,
                    color=_color(j), lw=2.5, zorder=4)  # fmt: skip
            shown.extend(errors)
    if shown and min(shown) > 0:
        ax.set_yscale("log")
    ax.set_xticks(range(len(learners)), learners, rotation=30 if len(learners) > 4 else 0,
                  ha="right" if len(learners) > 4 else "center")  # fmt: skip
    ax.set(
        ylabel="weight error (%)",
        title="weight error per cell (points: seeds, bars: median over seeds)",
    )
    if shown:
        ax.legend(title="demonstration noise (std)", fontsize="small")
    _save(fig, target)
    return fig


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
