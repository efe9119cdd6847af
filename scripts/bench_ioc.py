"""IOC accuracy and speed on the two-link arm and UR5 obstacle-reaching benchmarks.

For each task, noise level and learner (DLM by each gradient route, max-margin), fits from
weights perturbed by up to +-45% over several seeds and prints medians of the relative weight
error |w - w*| / |w*|, the cosine to w*, the held-out RMSE (plans from new starts under the
learned vs the true weights), wall time and inner solves.

For scale (DESIGN.md section 6, the issue's figures measured on this machine): a published
bilevel IOC method (gradient descent through Pontryagin's conditions with an NLP solver inside)
needs about 2,400 s for a 10,000-iteration fit of the two-link arm, ending at 0.17% weight error.

    python scripts/bench_ioc.py [--seeds 5] [--tasks arm ur5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import robots
from ioc.app.tasks import (
    OBSTACLE_REACHING_WEIGHTS,
    TWO_LINK_ARM_WEIGHTS,
    obstacle_reaching_benchmark,
    two_link_arm_problem,
)
from ioc.learn import registry
from ioc.solvers import ILQR
from ioc.types import Trajectory

SOLVER = ILQR(max_iter=300, tol=1e-12)


def arm_task():
    robot = robots.load("planar_arm", n_links=2)
    starts = np.array([[0.2, -0.5, 0, 0], [-0.4, 0.8, 0, 0], [1.0, 1.2, 0, 0], [-1.0, -0.3, 0, 0]])
    held_out = np.array([[0.6, -1.0, 0, 0], [-0.8, 0.4, 0, 0], [0.0, 1.5, 0, 0], [1.3, -0.6, 0, 0]])
    return (
        two_link_arm_problem(robot, starts[0]),
        starts,
        held_out,
        np.array(TWO_LINK_ARM_WEIGHTS),
        4,
    )


def ur5_task():
    robot = robots.load("ur5")
    template = obstacle_reaching_benchmark(robot)
    rng = np.random.default_rng(0)
    starts = np.array([
        np.concatenate((robot.q0 + 0.1 * rng.standard_normal(robot.nq), np.zeros(robot.nv)))
        for _ in range(8)
    ])  # fmt: skip
    return template, starts[:4], starts[4:], np.array(OBSTACLE_REACHING_WEIGHTS), 3


LEARNERS = {
    "dlm-exact": ("dlm", {}),
    "dlm-exact-starts": ("dlm", {"refine_starts": True}),
    "dlm-perturbation": ("dlm", {"gradient": "perturbation", "epsilon": 1e-4}),
    "dlm-blackbox": ("dlm", {"gradient": "blackbox", "max_iter": 40}),
    "max-margin": ("max_margin", {}),
}
"""Rows of the benchmark: a learner of ``ioc.learn.registry`` and its options."""


def make_learner(label: str, fixed: int):
    name, options = LEARNERS[label]
    if "fixed" in registry.options(name):
        options = {**options, "fixed": fixed}
    return registry.create(name, SOLVER, options)


def run(task_name, learners, noises, seeds):
    template, starts, held_out, w_true, fixed = {"arm": arm_task, "ur5": ur5_task}[task_name]()
    clean = [SOLVER.solve(template.with_x0(x0)) for x0 in starts]
    true_plans = [SOLVER.solve(template.with_x0(x0)) for x0 in held_out]
    rows = []
    for noise in noises:
        for name in learners:
            stats = {"error": [], "cosine": [], "rmse": [], "time": [], "solves": []}
            for seed in range(seeds):
                rng = np.random.default_rng(seed)
                demos = [
                    Trajectory(
                        c.xs + noise * rng.standard_normal(c.xs.shape),
                        c.us + noise * rng.standard_normal(c.us.shape),
                    )
                    for c in clean
                ]
                w0 = w_true * (1 + rng.uniform(-0.45, 0.45, w_true.size))
                w0[fixed] = w_true[fixed]
                start = time.perf_counter()
                fit = make_learner(name, fixed).fit(demos, template, weights_init=w0)
                stats["time"].append(time.perf_counter() - start)
                stats["solves"].append(fit.inner_solves)
                w = fit.weights
                scaled = w * (w_true[fixed] / w[fixed]) if w[fixed] > 0 else w
                stats["error"].append(np.linalg.norm(scaled - w_true) / np.linalg.norm(w_true))
                stats["cosine"].append(w @ w_true / (np.linalg.norm(w) * np.linalg.norm(w_true)))
                rmse = []
                for x0, plan in zip(held_out, true_plans, strict=True):
                    learned = SOLVER.solve(template.with_x0(x0).with_cost(fit.cost))
                    rmse.append(np.sqrt(np.mean((learned.xs - plan.xs) ** 2)))
                stats["rmse"].append(float(np.mean(rmse)))
            row = {"task": task_name, "noise": noise, "learner": name}
            row.update({k: float(np.median(v)) for k, v in stats.items()})
            rows.append(row)
            print(
                f"{task_name:<4} noise {noise:<6} {name:<17} error {100 * row['error']:8.4f}%  "
                f"cos {row['cosine']:.6f}  held-out RMSE {row['rmse']:.2e}  "
                f"time {row['time']:7.2f} s  solves {row['solves']:6.0f}",
                flush=True,
            )
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tasks", nargs="+", default=["arm", "ur5"], choices=["arm", "ur5"])
    parser.add_argument("--learners", nargs="+", default=list(LEARNERS), choices=list(LEARNERS))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    rows = []
    for task in args.tasks:
        noises = [0.0, 0.001, 0.01, 0.03] if task == "arm" else [0.0, 0.01]
        rows += run(task, args.learners, noises, args.seeds)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
