"""Scripted experiments: learners x noise levels x seeds on one configured task.

The ``[experiment]`` table of a configuration (``ioc.app.config``) sets the grid:

    [experiment]
    learners = ["dlm", "dlm_starts", "max_margin", "inverse_kkt"]   # ioc.learn.registry names
    noise = [0.0, 0.01]
    seeds = 3
    starts = 4            # demonstrations per fit
    held_out = 2          # new starts to compare plans on
    spread = 0.3          # std of the start configurations (rad)
    perturbation = 0.45   # initial weights: truth times 1 + U(-p, p)

For every cell the demonstrations are generated from the configuration's (true) weights, each
learner fits from perturbed weights, and the cell records, with the units in the column names:
``weight_error_percent``, the relative weight error ``|w - w_true| / |w_true|`` in percent
after matching the scale of the fixed weight; ``cosine`` to the truth; ``held_out_rmse``, the
RMSE between the states of the learned and the true plans from held-out starts (in the state's
units: rad and rad/s for revolute joints); ``time_s``, the learning time in seconds, and apart
``plan_time_s``, the time of the final plans; ``inner_solves`` and the learned weights
``w_<feature>``. Values JSON cannot hold (NaN, infinities of a failed fit) are null.

With ``demos = "recorded.npz"`` (a path relative to the configuration) the cells use a recorded
demonstration set instead: each seed splits it at random into ``starts`` training and
``held_out`` held-out demonstrations (no noise levels: the recordings have their own), the fits
start from the configuration's weights, and the held-out RMSE compares the plans from the
held-out starts with the held-out recordings (there are no true weights to compare with, so the
weight error and cosine are null). Every learner is built by the learner registry from the
``[learner]`` options that apply to it (the others are ignored with a warning).

``run_experiment`` writes ``results.json``, ``results.csv``, the resolved configuration and, with
matplotlib, ``errors.png`` (the error of every cell per learner and noise level) into the output
folder; every file is written atomically. Finished cells go to ``cells.json`` as they finish,
each with the SHA-256 of its row (checked on resuming): ``resume=True`` (``ioc experiment
--resume``) continues a killed run, with any executor (``--workers N``, ``--scheduler ADDRESS``)
or none: the cells do not depend on where they ran.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import sys
import threading
import warnings
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ioc.app.config import Config, ConfigError, build_learner, parse
from ioc.app.generate import generate, random_starts
from ioc.app.progress import Progress
from ioc.checkpoint import CheckpointError, fingerprint, read_manifest
from ioc.files import write_atomic, write_json
from ioc.learn import registry
from ioc.learn.base import split_weights

CELLS = "cells.json"
CELLS_FORMAT = "ioc-experiment-cells"
EXPERIMENT_KEYS = {
    "learners", "noise", "seeds", "starts", "held_out", "spread", "perturbation", "demos",
}  # fmt: skip


@dataclass(frozen=True)
class ExperimentResult:
    """Rows of the grid and where they were written."""

    rows: tuple[dict, ...]
    folder: Path

    def __repr__(self) -> str:
        return f"ExperimentResult(cells={len(self.rows)}, folder={str(self.folder)!r})"


@dataclass(frozen=True)
class CellData:
    """What a cell's learners fit and are scored on."""

    demos: list
    """Training demonstrations (``Demonstration`` objects)."""
    held_out: np.ndarray
    """Held-out starts (H, nx)."""
    truth: list
    """The trajectories to compare the held-out plans with (true plans or recordings)."""
    weights_init: np.ndarray
    """Initial weights of the fits."""
    true_weights: np.ndarray | None
    """The weights the demonstrations were generated with (None for recordings)."""


MAX_CELLS = 100_000
"""Largest grid (noise levels x seeds x learners) an experiment may ask for."""


def _settings(cfg: Config) -> dict:
    """The ``[experiment]`` table, checked (each value's type and range) and with defaults."""
    spec = dict(cfg.raw.get("experiment", {}))
    unknown = sorted(set(spec) - EXPERIMENT_KEYS)
    if unknown:
        raise ConfigError(
            f"unknown key {unknown[0]!r} in [experiment]; allowed: {sorted(EXPERIMENT_KEYS)}"
        )
    learners = spec.get("learners", ["dlm"])
    if not isinstance(learners, list) or not learners:
        raise ConfigError(
            f"[experiment] learners: expected a non-empty list of learner names; got {learners!r}"
        )
    for name in learners:
        if name not in registry.names():
            raise ConfigError(
                f"[experiment] learners: unknown {name!r}; allowed: {list(registry.names())}"
            )
    if "demos" in spec:
        return {**_common_settings(spec, learners), **_recorded(cfg, spec)}
    noise = spec.get("noise", [0.0, 0.01])
    if not isinstance(noise, list) or not noise:
        raise ConfigError(f"[experiment] noise: expected a non-empty list of stds; got {noise!r}")
    settings = {
        **_common_settings(spec, learners),
        "noise": [_real(v, "noise", 0.0, math.inf) for v in noise],
        "starts": _count(spec, "starts", 4, 1),
        "held_out": _count(spec, "held_out", 2, 0),
        "demos": None,
    }
    cells = len(settings["noise"]) * settings["seeds"] * len(learners)
    if cells > MAX_CELLS:
        raise ConfigError(
            f"[experiment]: {len(settings['noise'])} noise levels x {settings['seeds']} seeds x "
            f"{len(learners)} learners make {cells} cells; at most {MAX_CELLS}"
        )
    return settings


def _common_settings(spec: dict, learners: list) -> dict:
    return {
        "learners": list(learners),
        "seeds": _count(spec, "seeds", 3, 1),
        "spread": _real(spec.get("spread", 0.3), "spread", 0.0, math.inf),
        "perturbation": _real(spec.get("perturbation", 0.45), "perturbation", 0.0, 1.0),
    }


def _recorded(cfg: Config, spec: dict) -> dict:
    """The settings of a recorded demonstration set: its path, digest and split sizes."""
    if not isinstance(spec["demos"], str):
        raise ConfigError(f"[experiment] demos: expected a path to an .npz demo set; got "
                          f"{spec['demos']!r}")  # fmt: skip
    if "noise" in spec:
        raise ConfigError("[experiment] noise does not apply to recorded demos (demos = ...)")
    path = Path(spec["demos"])
    if not path.is_absolute() and cfg.path is not None:
        path = Path(cfg.path).parent / path
    if not path.is_file():
        raise ConfigError(f"[experiment] demos: {str(path)!r} is not a file")
    count = len(_load_demos(cfg, str(path)))
    held_out = _count(spec, "held_out", 2, 0)
    starts = _count(spec, "starts", max(count - held_out, 1), 1)
    if starts + held_out > count:
        raise ConfigError(
            f"[experiment] starts = {starts} and held_out = {held_out} need {starts + held_out} "
            f"of the {count} demonstrations in {path}"
        )
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return {"demos": str(path.resolve()), "demos_sha256": digest, "noise": [None],
            "starts": starts, "held_out": held_out}  # fmt: skip


def _count(spec: dict, key: str, default: int, minimum: int) -> int:
    value = spec.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= MAX_CELLS:
        raise ConfigError(
            f"[experiment] {key}: expected an integer from {minimum} to {MAX_CELLS}; got {value!r}"
        )
    return value


def _real(value, key: str, low: float, high: float) -> float:
    """A finite number in ``[low, high)`` (``high`` included when infinite)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"[experiment] {key}: expected a number; got {value!r}")
    number = float(value)
    if not (math.isfinite(number) and low <= number and (number < high or high == math.inf)):
        bound = f">= {low}" if high == math.inf else f"in [{low}, {high})"
        raise ConfigError(f"[experiment] {key}: expected a finite number {bound}; got {value!r}")
    return number


def _fixed_index(cfg: Config) -> int:
    try:
        return split_weights(cfg.problem.cost, cfg.learner.get("fixed", -1))[0]
    except ValueError as error:
        raise ConfigError(f"[learner] {error}") from None


_LOCAL = threading.local()


def _config(raw: dict) -> Config:
    """The configuration of ``raw``, parsed once per process and thread."""
    cache = _LOCAL.__dict__.setdefault("configs", {})
    key = json.dumps(raw, sort_keys=True)
    if key not in cache:
        cache[key] = parse(raw)
    return cache[key]


def _load_demos(cfg: Config, path: str):
    from ioc.data import DemoSet

    demos = DemoSet.load(path).check_robot(cfg.robot)
    dt = cfg.problem.dynamics.dt
    if demos.dt is not None and not np.isclose(demos.dt, dt):
        demos = DemoSet([d.resample(dt, cfg.robot.model) for d in demos], robot=demos.robot)
    return list(demos)


def cell_data(cfg: Config, settings: dict, noise: float | None, seed: int) -> CellData:
    """The demonstrations, held-out starts and trajectories, and initial weights of a cell."""
    cache = _LOCAL.__dict__.setdefault("demos", {})
    key = (id(cfg), noise, seed)
    if key not in cache:
        rng = np.random.default_rng(seed)
        if settings["demos"] is not None:
            cache[key] = _recorded_cell(cfg, settings, rng)
        else:
            cache[key] = _synthetic_cell(cfg, settings, noise, rng)
    return cache[key]


def _synthetic_cell(cfg: Config, settings: dict, noise: float, rng) -> CellData:
    w_true, fixed = cfg.weights, _fixed_index(cfg)
    starts = random_starts(cfg.problem, settings["starts"] + settings["held_out"],
                           settings["spread"], rng)  # fmt: skip
    demos = generate(cfg.problem, starts[: settings["starts"]], w_true, solver=cfg.solver,
                     robot=cfg.robot.name, noise=noise, rng=rng)  # fmt: skip
    held_out = starts[settings["starts"] :]
    truth = [cfg.solver.solve(cfg.problem.with_x0(x0)).trajectory for x0 in held_out]
    p = settings["perturbation"]
    w0 = w_true * (1 + rng.uniform(-p, p, w_true.size))
    w0[fixed] = w_true[fixed]
    return CellData(list(demos), held_out, truth, w0, w_true)


def _recorded_cell(cfg: Config, settings: dict, rng) -> CellData:
    recorded = _load_demos(cfg, settings["demos"])
    order = rng.permutation(len(recorded))
    train = [recorded[i] for i in order[: settings["starts"]]]
    held = [
        recorded[i].to_trajectory() for i in order[settings["starts"] :][: settings["held_out"]]
    ]
    held_out = np.array([t.xs[0] for t in held]).reshape(len(held), -1)
    return CellData(train, held_out, held, cfg.weights.copy(), None)


def fit_cell(cfg: Config, data: CellData, name: str, fixed: int) -> tuple[object, dict]:
    """Fits learner ``name`` on a cell's demonstrations and scores it.

    Returns:
        The learner's result and the row's measurements (see the module docstring).
    """
    with warnings.catch_warnings():  # options written for other learners: said once, in run
        warnings.simplefilter("ignore", UserWarning)
        _, learner = build_learner(cfg, name)
    fit = learner.fit(data.demos, cfg.problem, weights_init=data.weights_init)
    rmse = []
    for x0, truth in zip(data.held_out, data.truth, strict=True):
        problem = cfg.problem.with_x0(x0)
        if len(truth) != problem.horizon:
            problem = problem.for_demonstration(truth)
        if fit.weights is None:  # a policy
            plan = fit.policy.rollout(problem.dynamics, x0)
        else:
            plan = cfg.solver.solve(problem.with_cost(fit.cost)).trajectory
        rmse.append(float(np.sqrt(np.mean((plan.xs - truth.xs) ** 2))))
    row = {
        "status": fit.status.name.lower(),
        "weight_error_percent": None, "cosine": None,
        "held_out_rmse": _json_number(np.mean(rmse)) if rmse else None,
        "time_s": _json_number(fit.timing.get("learn", fit.timing.get("total", np.nan))),
        "plan_time_s": _json_number(fit.timing.get("plans", 0.0)),
        "inner_solves": int(getattr(fit, "inner_solves", 0)),
    }  # fmt: skip
    if fit.weights is not None:
        w, w_true = fit.weights, data.true_weights
        if w_true is not None:
            scaled = w * (w_true[fixed] / w[fixed]) if w[fixed] > 0 else w
            error = np.linalg.norm(scaled - w_true) / np.linalg.norm(w_true)
            row["weight_error_percent"] = _json_number(100 * error)
            row["cosine"] = _json_number(w @ w_true / (np.linalg.norm(w) * np.linalg.norm(w_true)))
        row.update(
            {f"w_{n}": _json_number(v) for n, v in zip(cfg.problem.cost.names, w, strict=True)}
        )
    return fit, row


def run_cell(raw: dict, settings: dict, noise: float | None, seed: int, name: str) -> dict:
    """One cell of the grid: generate (or split) the demonstrations, fit, score. Runs anywhere.

    Args:
        raw: The configuration as read (the worker parses and caches it).
        settings: The resolved ``[experiment]`` settings.
        noise: Demonstration noise (std); None for a recorded set.
        seed: Seed of the demonstrations (or the split) and initial weights.
        name: Learner name (``ioc.learn.registry``).

    Returns:
        The cell's row (see the module docstring).
    """
    cfg = _config(raw)
    data = cell_data(cfg, settings, noise, seed)
    _, row = fit_cell(cfg, data, name, _fixed_index(cfg))
    return {"learner": name, "noise": noise, "seed": seed, **row}


def _json_number(value) -> float | None:
    """A float, or None for NaN and infinities (which JSON cannot hold)."""
    value = float(value)
    return value if math.isfinite(value) else None


def run_experiment(
    cfg: Config,
    folder: str | Path,
    *,
    progress: bool | None = None,
    executor=None,
    resume: bool = False,
) -> ExperimentResult:
    """Runs the configured grid and writes its results.

    Every finished cell is added to ``cells.json`` in the folder (atomically), so that a killed
    run continues with ``resume=True`` where it stopped; each cell derives its random numbers
    from its seed, so the rows do not depend on the order the cells ran in, nor where.

    Args:
        cfg: A configuration with an ``[experiment]`` table (defaults otherwise).
        folder: Output folder (created).
        progress: Show progress (:class:`ioc.app.progress.Progress`: a bar on a terminal, a line
            every few seconds otherwise); by default only when standard error is a terminal.
        executor: A ``concurrent.futures.Executor`` to run the cells on; serial when None.
        resume: Keep the finished cells of the folder's ``cells.json``.

    Returns:
        The :class:`ExperimentResult`.

    Raises:
        CheckpointError: If the folder holds cells of a run and ``resume`` is false, or cells of
            another configuration, or a corrupt ``cells.json``.
    """
    settings = _settings(cfg)
    _fixed_index(cfg)  # validates [learner] fixed before any cell runs
    for name in settings["learners"]:
        build_learner(cfg, name)  # validates the options; warns once about those ignored
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cells = [(n, s, name) for n in settings["noise"] for s in range(settings["seeds"])
             for name in settings["learners"]]  # fmt: skip
    identity = fingerprint(cfg.raw, settings)
    done = _finished_cells(folder / CELLS, identity, resume, len(cells))
    show = sys.stderr.isatty() if progress is None else progress
    pending = [i for i in range(len(cells)) if str(i) not in done]
    with Progress("experiment", "cells", total=len(cells), initial=len(done)) if show else (
        contextlib.nullcontext()
    ) as bar:  # fmt: skip

        def finish(i: int, row: dict) -> None:
            done[str(i)] = row
            digests = {key: _digest(value) for key, value in done.items()}
            write_json(folder / CELLS, {"format": CELLS_FORMAT, "identity": identity,
                                        "rows": done, "sha256": digests})  # fmt: skip
            if bar is not None:
                bar.update(1)

        if executor is None:
            for i in pending:
                finish(i, run_cell(cfg.raw, settings, *cells[i]))
        else:
            futures = {executor.submit(run_cell, cfg.raw, settings, *cells[i]): i for i in pending}
            for future in as_completed(futures):
                finish(futures[future], future.result())
    _LOCAL.__dict__.pop("demos", None)
    rows = [done[str(i)] for i in range(len(cells))]
    _write_results(cfg, settings, rows, folder)
    return ExperimentResult(tuple(rows), folder)


def _write_results(cfg: Config, settings: dict, rows: list[dict], folder: Path) -> None:
    names = cfg.problem.cost.names
    truth = None if settings["demos"] else dict(zip(names, map(float, cfg.weights), strict=True))
    write_json(folder / "results.json", {"settings": settings, "true_weights": truth,
                                         "rows": rows})  # fmt: skip
    fields = list(dict.fromkeys(k for row in rows for k in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(folder / "results.csv", lambda f: f.write(buffer.getvalue().encode()))
    write_json(folder / "config.json", cfg.raw)
    _plot(rows, settings, folder)


def _finished_cells(path: Path, identity: str, resume: bool, count: int) -> dict:
    """The finished cells of ``cells.json``, each checked against its SHA-256."""
    if not path.exists():
        return {}
    if not resume:
        raise CheckpointError(
            f"{path.parent} holds the cells of an earlier run ({CELLS}); resume it (--resume) or "
            "choose another folder"
        )
    content = read_manifest(path, CELLS_FORMAT, identity)
    rows, digests = content.get("rows"), content.get("sha256")
    if not isinstance(rows, dict) or not isinstance(digests, dict):
        raise CheckpointError(f"{path} has no table of rows and digests")
    for key, row in rows.items():
        if not (key.isdigit() and int(key) < count and isinstance(row, dict)):
            raise CheckpointError(f"{path}: cell {key[:20]!r} is not a cell of this grid")
        if digests.get(key) != _digest(row):
            raise CheckpointError(
                f"{path}: cell {key} was altered (its SHA-256 differs from the recorded one)"
            )
    return rows


def summary(rows: list[dict]) -> list[str]:
    """The console summary: per learner and noise level, the median over the seeds and range.

    Noise levels are never pooled (an error at noise 0 and one at 0.01 differ by decades).
    """
    seeds = len({r["seed"] for r in rows})
    lines = [
        f"  median over {seeds} seed(s) per noise level [min, max]: weight error |w - w_true| / "
        "|w_true| in %, cosine to the truth, held-out RMSE of the plans' states"
    ]
    for name in dict.fromkeys(r["learner"] for r in rows):
        for noise in sorted({r["noise"] for r in rows}):
            cell = [r for r in rows if r["learner"] == name and r["noise"] == noise]
            error = _spread(cell, "weight_error_percent", ".3g")
            level = "recorded" if noise is None else format(noise, "g")
            lines.append(
                f"  {name:<18} noise {level:<8} weight error {error} %  cosine "
                f"{_spread(cell, 'cosine', '.5f')}  held-out RMSE "
                f"{_spread(cell, 'held_out_rmse', '.2e')}"
            )
    return lines


def _spread(rows: list[dict], key: str, fmt: str) -> str:
    """``median [min, max]`` of ``key`` over ``rows`` (n/a without a value)."""
    values = [r[key] for r in rows if r[key] is not None]
    if not values:
        return "n/a"
    median = format(float(np.median(values)), fmt)
    if len(values) == 1:
        return median
    return f"{median} [{format(min(values), fmt)}, {format(max(values), fmt)}]"


def _digest(row: dict) -> str:
    """SHA-256 of a row's canonical JSON (the rows hold only JSON values)."""
    return hashlib.sha256(json.dumps(row, sort_keys=True).encode()).hexdigest()


def _plot(rows, settings, folder: Path) -> None:
    from ioc.app import plots

    if settings["demos"] is not None:  # one "noise level": the recordings'
        return
    try:
        plots.experiment_errors(
            rows, folder / "errors.png", learners=settings["learners"], noise=settings["noise"]
        )
    except ImportError:  # no matplotlib: no plot
        return
