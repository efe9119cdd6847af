"""Every learner of ``ioc.learn`` on the same tasks, noise levels and numbers of demonstrations.

Tasks: ``arm`` (the two-link arm of the IOC literature, ``two_link_arm_problem``),
``ur5_reach`` (``reaching_problem`` on the UR5) and ``ur5_obstacle``
(``obstacle_reaching_benchmark`` on the UR5). For every task and seed the training and held-out
starts are drawn around the template's start (configurations perturbed by ``spread``, at rest);
for every noise level ``ioc.app.generate`` solves the training starts under the true weights
and adds the noise, and the first ``n`` of those demonstrations make the ``n``-demo set (so the
sets are nested). Every weight learner fits from the true weights perturbed by up to +-45 %
(the scale weight, ``control``, kept at its true value).

Per (task, learner, noise, demos), medians over the seeds:

- ``cosine``: of the learned and true weights (``-`` for the policy baselines ``bc``, ``dagger``);
- ``rel_error``: ``|w s - w*| / |w*|`` with ``s = w*_control / w_control`` (the learners fix the
  control weight; max-margin's scale is set by its margin, so it is rescaled here);
- ``held_out_rmse``: RMSE between the plans from held-out starts under the learned and the true
  weights (the baselines roll their policy out instead);
- ``time``: wall time of the fit (s); ``solves``: inner solver calls during the fit, counted by
  wrapping the solver (``reported`` in the CSV / JSON: the ``LearnResult.inner_solves``);
- CSV / JSON only: ``train_loss`` (the sum of ``LearnResult.demo_losses``), the learned weights.

A learner that raises (``error``) or does not converge is recorded with its status and message,
a policy that diverges from a held-out start as ``diverged`` (its RMSE ``inf``). Writes
``results.md``, ``results.csv``, ``results.json`` and ``held_out_rmse.png`` into ``--out``.

    python scripts/compare_learners.py --quick
    python scripts/compare_learners.py --tasks arm ur5_obstacle --learners dlm bc --seeds 3
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import robots
from ioc.app.generate import generate, random_starts
from ioc.app.tasks import obstacle_reaching_benchmark, reaching_problem, two_link_arm_problem
from ioc.errors import NotConvergedError
from ioc.files import write_atomic, write_json, write_text
from ioc.learn import registry
from ioc.learn.base import split_weights
from ioc.solvers import ILQR, Problem

SOLVER = ILQR(max_iter=300, tol=1e-12)
HELD_OUT = 3
PERTURBATION = 0.45


@dataclass(frozen=True)
class Task:
    """A template problem (true weights in its cost) and how to draw its starts."""

    name: str
    robot: str
    template: Problem
    fixed: int
    """Index of the weight that fixes the scale (``control``)."""
    spread: float
    """Std of the start configurations around the template's (rad)."""


def arm_task() -> Task:
    robot = robots.load("planar_arm", n_links=2)
    template = two_link_arm_problem(robot, np.zeros(4))
    return Task("arm", "planar_arm", template, split_weights(template.cost, "control")[0], 0.7)


def ur5_reach_task() -> Task:
    template = reaching_problem(robots.load("ur5"), [0.6, 0.3, -0.15])
    return Task("ur5_reach", "ur5", template, split_weights(template.cost, "control")[0], 0.1)


def ur5_obstacle_task() -> Task:
    template = obstacle_reaching_benchmark(robots.load("ur5"))
    return Task("ur5_obstacle", "ur5", template, split_weights(template.cost, "control")[0], 0.1)


TASKS = {"arm": arm_task, "ur5_reach": ur5_reach_task, "ur5_obstacle": ur5_obstacle_task}


QUICK = {"dlm": 30, "max_margin": 30, "maxent": 100, "projection": 15,
         "feature_max_margin": 15, "mwal": 15, "frank_wolfe": 15}  # fmt: skip
"""Outer iterations of the cheap settings (``--quick``); ``dagger`` runs 2 rounds instead of 4."""


def make_learner(name: str, solver, task: Task, quick: bool):
    """Learner ``name`` of ``ioc.learn.registry`` with the task's fixed weight (where it takes
    one) and, with ``quick``, fewer iterations."""
    accepted = registry.options(name)
    options = {"fixed": task.fixed} if "fixed" in accepted else {}
    if quick and name in QUICK:
        options["max_iter"] = QUICK[name]
    if quick and name == "dagger":
        options["iterations"] = 2
    return registry.create(name, solver, options)


class CountingSolver:
    """Forwards to a solver and counts its ``solve`` calls."""

    def __init__(self, solver) -> None:
        self.solver, self.calls = solver, 0

    def solve(self, problem, *args, **kwargs):
        self.calls += 1
        return self.solver.solve(problem, *args, **kwargs)

    def __getattr__(self, name):
        return getattr(self.solver, name)

    def __repr__(self) -> str:
        return repr(self.solver)


def task_starts(task: Task, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` starts at rest, configurations ``spread``-perturbed around the template's."""
    starts = random_starts(task.template, n, task.spread, rng)
    starts[:, task.template.dynamics.space.nq :] = 0.0
    return starts


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    if not np.all(np.isfinite(a)):
        return float("inf")
    return float(np.sqrt(np.mean((a - b) ** 2)))


def run_one(task, name, demos, w0, held_out, truth, quick) -> dict:
    """Fits one learner on one demo set and measures it; failures become the row's status."""
    template, w_true = task.template, task.template.cost.weights
    solver = CountingSolver(SOLVER)
    row = {**_blank("error", ""), "status": "converged"}
    start = time.perf_counter()
    try:
        learner = make_learner(name, solver, task, quick)
        if registry.entry(name).policy:
            policy = learner.fit(demos, template).policy
            row["time"] = time.perf_counter() - start
            plans = [policy.rollout(template.dynamics, x0) for x0 in held_out]
            diverged = sum(not np.all(np.isfinite(p.xs)) for p in plans)
            if diverged:
                row["status"] = "diverged"
                row["message"] = (
                    f"the policy diverges from {diverged} of {len(plans)} held-out starts"
                )
        else:
            fit = learner.fit(demos, template, weights_init=w0)
            row["time"] = time.perf_counter() - start
            w = fit.weights
            row["status"], row["message"] = fit.status.name.lower(), fit.message
            row["reported"] = int(fit.inner_solves)
            row["train_loss"] = float(np.sum(fit.demo_losses)) if fit.demo_losses.size else None
            row["weights"] = dict(zip(template.cost.names, map(float, w), strict=True))
            scale = w_true[task.fixed] / w[task.fixed] if w[task.fixed] > 0 else 1.0
            row["rel_error"] = float(np.linalg.norm(scale * w - w_true) / np.linalg.norm(w_true))
            norm = np.linalg.norm(w) * np.linalg.norm(w_true)
            row["cosine"] = float(w @ w_true / norm) if norm > 0 else float("nan")
            plans = [SOLVER.solve(template.with_x0(x0).with_cost(fit.cost)) for x0 in held_out]
            unsolved = sum(not p.success for p in plans)
            if unsolved:
                row["message"] += f"; {unsolved} of {len(plans)} held-out plans did not converge"
        row["held_out_rmse"] = float(
            np.mean([_rmse(p.xs, t.xs) for p, t in zip(plans, truth, strict=True)])
        )
    except Exception as error:  # a failing learner is a result of the comparison
        if np.isnan(row["time"]):
            row["time"] = time.perf_counter() - start
        row["status"], row["message"] = "error", f"{type(error).__name__}: {error}"
    row["solves"] = solver.calls
    return row


def run(tasks, learners, noises, n_demos, seeds, quick, log=print) -> tuple[list, list]:
    """The grid over ``Task`` objects; returns the per-seed runs and the cells (medians)."""
    runs = []
    for task in tasks:
        w_true = task.template.cost.weights
        for seed in range(seeds):
            starts = task_starts(task, max(n_demos), np.random.default_rng([seed, 0]))
            held_out = task_starts(task, HELD_OUT, np.random.default_rng([seed, 1]))
            truth = [SOLVER.solve(task.template.with_x0(x0)) for x0 in held_out]
            rng = np.random.default_rng([seed, 2])
            w0 = w_true * (1 + rng.uniform(-PERTURBATION, PERTURBATION, w_true.size))
            w0[task.fixed] = w_true[task.fixed]
            for k, noise in enumerate(noises):
                try:
                    demo_set = generate(task.template, starts, w_true, solver=SOLVER,
                                        robot=task.robot, noise=noise,
                                        rng=np.random.default_rng([seed, 3, k]))  # fmt: skip
                    trajectories, failure = [d.to_trajectory() for d in demo_set], None
                except NotConvergedError as error:
                    trajectories, failure = [], f"no demonstrations: {error}"
                for n in n_demos:
                    for name in learners:
                        if failure is None:
                            row = run_one(task, name, trajectories[:n], w0, held_out, truth, quick)
                        else:
                            row = _blank("error", failure)
                        row = {"task": task.name, "learner": name, "noise": noise,
                               "demos": n, "seed": seed, **row}  # fmt: skip
                        runs.append(row)
                        log(_progress(row))
    return runs, aggregate(runs)


def _blank(status: str, message: str) -> dict:
    """A row without measurements."""
    return {"status": status, "message": message, "cosine": None, "rel_error": None,
            "held_out_rmse": float("nan"), "time": float("nan"), "solves": 0, "reported": None,
            "train_loss": None, "weights": None}  # fmt: skip


def aggregate(runs: list[dict]) -> list[dict]:
    """One row per (task, learner, noise, demos): medians over the seeds, worst status."""
    cells: dict = {}
    for r in runs:
        cells.setdefault((r["task"], r["learner"], r["noise"], r["demos"]), []).append(r)
    rows = []
    for (task, name, noise, n), group in cells.items():
        failed = [r for r in group if r["status"] != "converged"]
        status, message = "converged", group[0]["message"]
        if failed:
            status = failed[0]["status"]
            message = failed[0]["message"]
            if len(group) > 1:
                message = f"{len(failed)}/{len(group)} seeds: {message}"
        row = {"task": task, "learner": name, "noise": noise, "demos": n, "status": status,
               "message": message, "seeds": len(group)}  # fmt: skip
        for key in (
            "cosine",
            "rel_error",
            "held_out_rmse",
            "time",
            "solves",
            "reported",
            "train_loss",
        ):
            values = [r[key] for r in group if r[key] is not None]
            row[key] = float(np.median(values)) if values else None
        row["weights"] = group[0]["weights"] if len(group) == 1 else None
        rows.append(row)
    return rows


def _progress(row: dict) -> str:
    return (
        f"{row['task']:<12} {row['learner']:<18} noise {row['noise']:<5g} demos {row['demos']:<3d}"
        f" seed {row['seed']}  {row['status']:<9} rmse {row['held_out_rmse']:.2e}"
        f"  {row['time']:7.2f} s  solves {row['solves']}"
    )


def _number(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def markdown(rows: list[dict]) -> str:
    """The cells as a markdown table; notes give the message of every unconverged cell."""
    lines = [
        "| task | learner | noise | demos | status | cosine | rel. error | held-out RMSE | "
        "time (s) | solves |",
        "|---|---|---:|---:|---|---:|---:|---:|---:|---:|",
    ]
    notes = []
    for r in rows:
        status = r["status"]
        if r["message"] and status != "converged":
            notes.append(f"{len(notes) + 1}. {r['task']} {r['learner']} noise {r['noise']:g} "
                         f"demos {r['demos']}: {r['message']}")  # fmt: skip
            status = f"{status} [{len(notes)}]"
        lines.append(
            f"| {r['task']} | {r['learner']} | {r['noise']:g} | {r['demos']} | {status} | "
            f"{_number(r['cosine'], '.6f')} | {_number(r['rel_error'], '.2e')} | "
            f"{_number(r['held_out_rmse'], '.2e')} | {r['time']:.3g} | {r['solves']:.0f} |"
        )
    return "\n".join(lines + ([""] + notes if notes else [])) + "\n"


def write_csv(path: Path, rows: list[dict]) -> None:
    buffer = io.StringIO()
    fields = [k for k in rows[0] if k != "weights"] + ["weights"]
    writer = csv.DictWriter(buffer, fieldnames=fields)
    writer.writeheader()
    for r in rows:
        weights = r["weights"] or {}
        writer.writerow({**r, "weights": " ".join(f"{k}={v:.6g}" for k, v in weights.items())})
    write_atomic(path, lambda f: f.write(buffer.getvalue().encode()))


def _finite(data):
    """``data`` with non-finite floats as ``None`` (JSON has no NaN or infinity)."""
    if isinstance(data, dict):
        return {k: _finite(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_finite(v) for v in data]
    if isinstance(data, float) and not np.isfinite(data):
        return None
    return data


def _positive(value) -> bool:
    return value is not None and bool(np.isfinite(value)) and value > 0


def plot(rows: list[dict], path: Path) -> bool:
    """Held-out RMSE against the number of demos: one panel per (noise, task), log-log."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    noises = list(dict.fromkeys(r["noise"] for r in rows))
    learners = list(dict.fromkeys(r["learner"] for r in rows))
    demos = sorted({r["demos"] for r in rows})
    colors = dict(zip(learners, plt.cm.tab10(np.linspace(0, 1, 10)), strict=False))
    fig, axes = plt.subplots(len(noises), len(tasks), figsize=(4.5 * len(tasks),
                             3.2 * len(noises)), squeeze=False, sharex=True)  # fmt: skip
    for i, noise in enumerate(noises):
        for j, task in enumerate(tasks):
            ax = axes[i, j]
            for name in learners:
                key = (task, noise, name)
                cell = [r for r in rows if (r["task"], r["noise"], r["learner"]) == key
                        and _positive(r["held_out_rmse"])]  # fmt: skip
                if cell:
                    ax.plot([r["demos"] for r in cell], [r["held_out_rmse"] for r in cell],
                            "o-", label=name, color=colors.get(name))  # fmt: skip
            ax.set(xscale="log", yscale="log", title=f"{task}, noise {noise:g}")
            ax.set_xticks(demos, [str(n) for n in demos], minor=False)
            ax.set_xticks([], minor=True)
            if i == len(noises) - 1:
                ax.set_xlabel("demonstrations")
            if j == 0:
                ax.set_ylabel("held-out RMSE")
    handles = {}
    for ax in axes.flat:
        handles.update(zip(*reversed(ax.get_legend_handles_labels()), strict=True))
    fig.legend(handles.values(), handles.keys(), loc="center right", fontsize="small")
    fig.tight_layout(rect=(0, 0, 1 - 1.6 / fig.get_figwidth(), 1))
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=100)
    plt.close(fig)
    write_atomic(path, lambda f: f.write(png.getvalue()))
    return True


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    quick = "arm only, noise 0 and 0.01, 1 and 3 demos, cheap learner settings"
    parser.add_argument("--quick", action="store_true", help=quick)
    parser.add_argument("--tasks", nargs="+", choices=list(TASKS))
    parser.add_argument("--learners", nargs="+", choices=registry.names())
    parser.add_argument("--noise", nargs="+", type=float)
    parser.add_argument("--demos", nargs="+", type=int)
    parser.add_argument("--seeds", type=int, default=1, help="seeds 0 .. N-1 (default 1)")
    parser.add_argument("--out", type=Path, default=Path("results/compare_learners"))
    args = parser.parse_args(argv)
    tasks = args.tasks or (["arm"] if args.quick else list(TASKS))
    learners = args.learners or list(registry.names())
    noises = args.noise or ([0.0, 0.01] if args.quick else [0.0, 0.01, 0.03])
    n_demos = sorted(set(args.demos or ([1, 3] if args.quick else [1, 3, 10])))
    if min(n_demos) < 1 or args.seeds < 1 or min(noises) < 0:
        parser.error("--demos and --seeds must be >= 1 and --noise >= 0")

    def log(line):
        print(line, file=sys.stderr, flush=True)

    start = time.perf_counter()
    built = [TASKS[name]() for name in tasks]
    runs, rows = run(built, learners, noises, n_demos, args.seeds, args.quick, log)
    args.out.mkdir(parents=True, exist_ok=True)
    table = markdown(rows)
    settings = {"tasks": tasks, "learners": learners, "noise": noises, "demos": n_demos,
                "seeds": args.seeds, "quick": args.quick, "held_out": HELD_OUT,
                "perturbation": PERTURBATION, "solver": repr(SOLVER)}  # fmt: skip
    true_weights = {
        t.name: dict(zip(t.template.cost.names, map(float, t.template.cost.weights), strict=True))
        for t in built
    }
    write_text(args.out / "results.md", table)
    write_csv(args.out / "results.csv", rows)
    write_json(args.out / "results.json", _finite({"settings": settings, "rows": rows,
               "true_weights": true_weights, "runs": runs}))  # fmt: skip
    plotted = plot(rows, args.out / "held_out_rmse.png")
    print(table)
    files = "results.{md,csv,json}" + (" and held_out_rmse.png" if plotted else "")
    print(f"{len(rows)} cells, {len(runs)} fits in {time.perf_counter() - start:.1f} s; "
          f"wrote {files} to {args.out}")  # fmt: skip
    return rows


if __name__ == "__main__":
    main()
