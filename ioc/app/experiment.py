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
learner fits from perturbed weights, and the cell records the relative weight error (after
matching the scale of the fixed weight), the cosine to the truth, the held-out RMSE of the plans,
the learning time and, apart, the time of the final plans. With ``demos = "recorded.npz"`` (a
path relative to the configuration) the cells use a recorded demonstration set instead: each
seed splits it at random into ``starts`` training and ``held_out`` held-out demonstrations (no
noise levels: the recordings have their own), the fits start from the configuration's weights,
and the held-out RMSE compares the plans from the held-out starts with the held-out recordings
(there are no true weights to compare with). Every learner is built by the learner registry
from the ``[learner]`` options that apply to it (the others are ignored with a warning).

``run_experiment`` writes ``results.json``, ``results.csv``, the resolved configuration and, with
matplotlib, ``errors.png`` (error against noise per learner) into the output folder; every file
is written atomically. Finished cells go to ``cells.json`` as they finish: ``resume=True``
(``ioc experiment --resume``) continues a killed run, with any executor (``--workers N``,
``--scheduler ADDRESS``) or none: the cells do not depend on where they ran.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import sys
import threading
import warnings
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ioc.app.config import Config, ConfigError, build_learner, parse
from ioc.app.generate import generate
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


def _settings(cfg: Config) -> dict:
    spec = dict(cfg.raw.get("experiment", {}))
    unknown = sorted(set(spec) - EXPERIMENT_KEYS)
    if unknown:
        raise ConfigError(
            f"unknown key {unknown[0]!r} in [experiment]; allowed: {sorted(EXPERIMENT_KEYS)}"
        )
    settings = {
        "learners": list(spec.get("learners", ["dlm"])),
        "noise": [float(v) for v in spec.get("noise", [0.0, 0.01])],
        "seeds": int(spec.get("seeds", 3)),
        "starts": int(spec.get("starts", 4)),
        "held_out": int(spec.get("held_out", 2)),
        "spread": float(spec.get("spread", 0.3)),
        "perturbation": float(spec.get("perturbation", 0.45)),
        "demos": None,
    }
    for name in settings["learners"]:
        if name not in registry.names():
            raise ConfigError(
                f"[experiment] learners: unknown {name!r}; allowed: {list(registry.names())}"
            )
    if "demos" in spec:
        settings.update(_recorded(cfg, spec))
    return settings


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
    held_out = int(spec.get("held_out", 2))
    starts = int(spec.get("starts", count - held_out))
    if starts < 1 or held_out < 0 or starts + held_out > count:
        raise ConfigError(
            f"[experiment] starts = {starts} and held_out = {held_out} need {starts + held_out} "
            f"of the {count} demonstrations in {path}"
        )
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return {"demos": str(path.resolve()), "demos_sha256": digest, "noise": [None],
            "starts": starts, "held_out": held_out}  # fmt: skip


def _fixed_index(cfg: Config) -> int:
    try:
        return split_weights(cfg.problem.cost, cfg.learner.get("fixed", -1))[0]
    except ValueError as error:
        raise ConfigError(f"[learner] {error}") from None


def random_starts(problem, n: int, spread: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` starts around the problem's: configurations perturbed by ``spread`` (std), the
    velocities kept."""
    space = problem.dynamics.space
    out = []
    for _ in range(n):
        d = np.zeros(space.ndx)
        d[: space.nv] = spread * rng.standard_normal(space.nv)
        out.append(space.integrate(problem.x0, d))
    return np.array(out)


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
    held = [recorded[i].to_trajectory() for i in order[settings["starts"] :][: settings["held_out"]]]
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
        "relative_error": None, "cosine": None,
        "held_out_rmse": float(np.mean(rmse)) if rmse else float("nan"),
        "time": float(fit.timing.get("learn", fit.timing.get("total", np.nan))),
        "plan_time": float(fit.timing.get("plans", 0.0)),
        "inner_solves": int(getattr(fit, "inner_solves", 0)),
    }  # fmt: skip
    if fit.weights is not None:
        w, w_true = fit.weights, data.true_weights
        if w_true is not None:
            scaled = w * (w_true[fixed] / w[fixed]) if w[fixed] > 0 else w
            row["relative_error"] = float(np.linalg.norm(scaled - w_true) / np.linalg.norm(w_true))
            row["cosine"] = float(w @ w_true / (np.linalg.norm(w) * np.linalg.norm(w_true)))
        row.update({f"w_{n}": float(v) for n, v in zip(cfg.problem.cost.names, w, strict=True)})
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
        progress: Show a progress bar; by default only when standard error is a terminal.
        executor: A ``concurrent.futures.Executor`` to run the cells on; serial when None.
        resume: Keep the finished cells of the folder's ``cells.json``.

    Returns:
        The :class:`ExperimentResult`.

    Raises:
        CheckpointError: If the folder holds cells of a run and ``resume`` is false, or cells of
            another configuration, or a corrupt ``cells.json``.
    """
    from tqdm import tqdm

    settings = _settings(cfg)
    _fixed_index(cfg)  # validates [learner] fixed before any cell runs
    for name in settings["learners"]:
        build_learner(cfg, name)  # validates the options; warns once about those ignored
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cells = [(n, s, name) for n in settings["noise"] for s in range(settings["seeds"])
             for name in settings["learners"]]  # fmt: skip
    identity = fingerprint(cfg.raw, settings)
    done = _finished_cells(folder / CELLS, identity, resume)
    show = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=len(cells), initial=len(done), desc="experiment", disable=not show)
    pending = [i for i in range(len(cells)) if str(i) not in done]

    def finish(i: int, row: dict) -> None:
        done[str(i)] = row
        write_json(folder / CELLS, {"format": CELLS_FORMAT, "identity": identity, "rows": done})
        bar.update(1)

    if executor is None:
        for i in pending:
            finish(i, run_cell(cfg.raw, settings, *cells[i]))
    else:
        futures = {executor.submit(run_cell, cfg.raw, settings, *cells[i]): i for i in pending}
        for future in as_completed(futures):
            finish(futures[future], future.result())
    bar.close()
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


def _finished_cells(path: Path, identity: str, resume: bool) -> dict:
    if not path.exists():
        return {}
    if not resume:
        raise CheckpointError(
            f"{path.parent} holds the cells of an earlier run ({CELLS}); resume it (--resume) or "
            "choose another folder"
        )
    content = read_manifest(path, CELLS_FORMAT, identity)
    rows = content.get("rows")
    if not isinstance(rows, dict):
        raise CheckpointError(f"{path} has no table of rows")
    return rows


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
