"""Our shooting solvers against Crocoddyl 3.2.1 on the reaching problems, interleaved.

For each robot, solver pair and horizon T, alternates rounds of our solves (this process) and
Crocoddyl's (scripts/reference/bench.py in Crocoddyl's own virtual environment, see
scripts/reference/README.md), then prints median time per iteration, iterations, median time to
convergence and the ratios ours / Crocoddyl (also the median of the per-round ratios, which
pairs measurements close in time on a loaded machine). Line-search trials per iteration come from
the iteration logs (ours: history; Crocoddyl: tests/data reference logs, T = 100).

    python scripts/bench_solvers.py [--crocoddyl-python .venv/bin/python]
        [--robots ur5 talos_arm panda] [--horizons 50 100] [--scaling 200 400] [--rounds 5]
        [--json out.json]
    python scripts/bench_solvers.py --ddp     # DDP against ILQR: iterations, tail (no timing)

Crocoddyl 3.2.1 runs on pin 4.0.0, so on pin 4.0.0 one environment holds both (the default is this
interpreter). The first line says whether our side runs the compiled kernels (ioc.native) or the
Python path (``IOC_NATIVE=0`` forces the latter). Each row also gives the range of the per-round
ratios (the spread on a loaded machine).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import robots
from ioc import native
from ioc.app.tasks import reaching_problem
from ioc.solvers import DDP, FDDP, ILQR

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"
PAIRS = {
    "ddp": ("ILQR", ILQR, {}),
    "fddp": ("FDDP", FDDP, {}),
    "boxfddp": ("FDDP+box", FDDP, {"tol": 5e-5}),
}


def build(name: str, T: int, bounded: bool):
    meta = json.loads((DATA / f"crocoddyl_reaching_{name}.json").read_text())
    robot = robots.load(name)
    x0 = np.concatenate((robot.q0, np.zeros(robot.nv)))
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q0)
    goal = data.oMf[robot.model.getFrameId(robot.frame)].translation + np.array(meta["goal_offset"])
    bounds = (np.array(meta["box"]["u_lb"]), np.array(meta["box"]["u_ub"])) if bounded else None
    problem = reaching_problem(robot, goal, dt=meta["dt"], horizon=T, u_bounds=bounds)
    us_init = np.tile(
        pin.rnea(robot.model, data, robot.q0, np.zeros(robot.nv), np.zeros(robot.nv)), (T, 1)
    )
    return problem, us_init, x0


def ours(solver, problem, us_init, repeats, clock=time.perf_counter):
    """Times ``repeats`` solves after one untimed one, as Crocoddyl's side does (``--warmup 1``):
    each round follows a Crocoddyl process that has evicted our caches."""
    solver.solve(problem, us_init=us_init)
    per_iter, total, iters, trials = [], [], [], []
    for _ in range(repeats):
        start = clock()
        result = solver.solve(problem, us_init=us_init)
        elapsed = clock() - start
        total.append(elapsed)
        per_iter.append(elapsed / max(result.iterations, 1))
        iters.append(result.iterations)
        trials.append(np.mean([h.trials for h in result.history]))
    return {
        "per_iter": per_iter,
        "total": total,
        "iterations": iters[-1],
        "cost": result.cost,
        "trials": float(np.mean(trials)),
        "success": result.success,
    }


def _trials(step):
    return 10 if step == 0 else int(round(-np.log2(step))) + 1


def crocoddyl(python, name, solver, T, repeats, clock="wall"):
    out = subprocess.run(
        [
            python,
            str(ROOT / "scripts" / "reference" / "bench.py"),
            "--robot",
            name,
            "--solver",
            solver,
            "--T",
            str(T),
            "--repeats",
            str(repeats),
            "--warmup",
            "1",
            "--maxiter",
            "200",
            "--clock",
            clock,
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    r = json.loads(out.stdout)
    iters = max(r["iterations"], 1)
    return {
        "per_iter": [t / iters for t in r["times"]],
        "total": r["times"],
        "iterations": r["iterations"],
        "cost": r["cost"],
    }


def crocoddyl_trials(name, solver):
    arrays = np.load(DATA / f"crocoddyl_reaching_{name}.npz", allow_pickle=False)
    return float(np.mean([_trials(s) for s in arrays[f"{solver}/steps"]]))


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--crocoddyl-python", default=sys.executable)
    parser.add_argument("--robots", nargs="+", default=["ur5", "talos_arm", "panda"])
    parser.add_argument("--solvers", nargs="+", default=list(PAIRS), choices=list(PAIRS))
    parser.add_argument(
        "--horizons", nargs="+", type=int, default=[50, 100], help="every robot and solver"
    )
    parser.add_argument(
        "--scaling", nargs="*", type=int, default=[], help="more horizons, UR5 FDDP only"
    )
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3, help="solves per round and side")
    parser.add_argument(
        "--clock",
        choices=["wall", "cpu"],
        default="wall",
        help="wall time, or each process's CPU time (less disturbed by other load)",
    )
    parser.add_argument("--json")
    parser.add_argument(
        "--ddp", action="store_true", help="DDP's iterations and last expected decreases only"
    )
    args = parser.parse_args(argv)
    if args.ddp:
        return ddp_tails(args.robots, args.horizons)
    have_croco = (
        Path(args.crocoddyl_python).exists()
        and subprocess.run([args.crocoddyl_python, "-c", "import crocoddyl"]).returncode == 0
    )
    if not have_croco:
        print(
            f"no Crocoddyl python at {args.crocoddyl_python}: timing ours only "
            "(create it with scripts/reference/setup_venv.sh)"
        )
    print(f"ours: {native.path()}")
    cases = [(n, s, T) for T in args.horizons for n in args.robots for s in args.solvers]
    cases += [("ur5", "fddp", T) for T in args.scaling if T not in args.horizons]
    rows = []
    for name, croco_solver, T in cases:
        label, Solver, options = PAIRS[croco_solver]
        problem, us_init, _ = build(name, T, croco_solver == "boxfddp")
        solver = Solver(max_iter=200, **options)
        solver.solve(problem, us_init=us_init)  # warm-up (compiled kernels, caches)
        mine = {"per_iter": [], "total": []}
        theirs = {"per_iter": [], "total": []}
        round_ratios, round_totals = [], []  # neighbours in time share the machine's load
        for _ in range(args.rounds):
            clock = time.perf_counter if args.clock == "wall" else time.process_time
            m = ours(solver, problem, us_init, args.repeats, clock)
            mine = {
                **m,
                "per_iter": mine["per_iter"] + m["per_iter"],
                "total": mine["total"] + m["total"],
            }
            if have_croco:
                c = crocoddyl(
                    args.crocoddyl_python, name, croco_solver, T, args.repeats, args.clock
                )
                theirs = {
                    **c,
                    "per_iter": theirs["per_iter"] + c["per_iter"],
                    "total": theirs["total"] + c["total"],
                }
                round_ratios.append(np.median(m["per_iter"]) / np.median(c["per_iter"]))
                round_totals.append(np.median(m["total"]) / np.median(c["total"]))
        row = {
            "robot": name,
            "solver": label,
            "crocoddyl": croco_solver,
            "T": T,
            "ours_ms_per_iter": 1e3 * float(np.median(mine["per_iter"])),
            "ours_ms_total": 1e3 * float(np.median(mine["total"])),
            "ours_iterations": mine["iterations"],
            "ours_cost": mine["cost"],
            "ours_trials_per_iter": mine["trials"],
        }
        if have_croco:
            row.update(
                {
                    "croco_ms_per_iter": 1e3 * float(np.median(theirs["per_iter"])),
                    "croco_ms_total": 1e3 * float(np.median(theirs["total"])),
                    "croco_iterations": theirs["iterations"],
                    "croco_cost": theirs["cost"],
                }
            )
            row["ratio_per_iter"] = row["ours_ms_per_iter"] / row["croco_ms_per_iter"]
            row["ratio_total"] = row["ours_ms_total"] / row["croco_ms_total"]
            row["ratio_per_iter_rounds"] = float(np.median(round_ratios))
            row["ratio_per_iter_range"] = [float(min(round_ratios)), float(max(round_ratios))]
            row["ratio_total_range"] = [float(min(round_totals)), float(max(round_totals))]
            if T == 100:
                row["croco_trials_per_iter"] = crocoddyl_trials(name, croco_solver)
        rows.append(row)
        print(_format(row), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


def ddp_tails(names, horizons):
    """DDP against ILQR from the quasi-static start: iterations, costs, last expected decreases."""
    for T in horizons:
        for name in names:
            problem, us_init, _ = build(name, T, False)
            ilqr = ILQR(max_iter=200).solve(problem, us_init=us_init)
            ddp = DDP(max_iter=200).solve(problem, us_init=us_init)
            tail = ", ".join(f"{h.grad_norm:.1e}" for h in ddp.history[-5:])
            print(
                f"{name:<10} T={T:<4} ILQR {ilqr.iterations:3d} it | DDP {ddp.iterations:3d} it "
                f"{ddp.status.value}, cost - ILQR's {ddp.cost - ilqr.cost:+.1e} | "
                f"last |d0 + d1/2|: {tail}",
                flush=True,
            )


def _format(r):
    s = (
        f"{r['robot']:<10} {r['solver']:<9} T={r['T']:<4} ours {r['ours_ms_per_iter']:6.2f} ms/it "
        f"{r['ours_iterations']:3d} it {r['ours_ms_total']:7.1f} ms"
    )
    if "croco_ms_per_iter" in r:
        s += (
            f" | croco {r['croco_ms_per_iter']:6.2f} ms/it {r['croco_iterations']:3d} it "
            f"{r['croco_ms_total']:7.1f} ms | ratio/it {r['ratio_per_iter']:.2f} "
            f"(rounds {r['ratio_per_iter_rounds']:.2f}, {r['ratio_per_iter_range'][0]:.2f}-"
            f"{r['ratio_per_iter_range'][1]:.2f}) total {r['ratio_total']:.2f} "
            f"({r['ratio_total_range'][0]:.2f}-{r['ratio_total_range'][1]:.2f})"
        )
    if "croco_trials_per_iter" in r:
        s += f" | trials/it {r['ours_trials_per_iter']:.2f} vs {r['croco_trials_per_iter']:.2f}"
    return s


if __name__ == "__main__":
    main()
