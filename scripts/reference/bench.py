#!/usr/bin/env python
"""Time one Crocoddyl solver on the reaching problem; print ONE JSON line.

Run with the Crocoddyl venv's python, e.g.

    .venv-crocoddyl/bin/python scripts/reference/bench.py \\
        --robot panda --solver fddp --T 200 --repeats 10

Output (stdout, a single line; nothing else is written to stdout):

    {"robot", "solver", "T", "iterations", "cost", "converged",
     "time_per_iteration_median", "time_to_convergence_median", "times",
     "th_stop", "maxiter", "is_feasible", "nthreads", "u_lb", "u_ub",
     "crocoddyl", "pinocchio"}

Times are seconds (time.perf_counter around solver.solve(), fresh solver per
run, no callbacks, ``--warmup`` untimed solves first).  The problem is the one
of crocoddyl_problems.py with horizon T (dt = 0.01).  For boxfddp the control
bounds are those of the T = 100 reference (reaching.py), whatever T is.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time

import crocoddyl_problems as cp


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--robot", required=True, choices=list(cp.ROBOTS))
    ap.add_argument("--solver", required=True, choices=list(cp.SOLVERS))
    ap.add_argument(
        "--T", type=int, default=cp.T_DEFAULT, help="number of running knots (default %(default)s)"
    )
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--maxiter", type=int, default=cp.MAXITER)
    ap.add_argument(
        "--th-stop",
        type=float,
        default=None,
        help="override the solver's default th_stop (DDP/FDDP 1e-9, BoxFDDP 5e-5)",
    )
    ap.add_argument(
        "--nthreads",
        type=int,
        default=cp.NTHREADS,
        help="ShootingProblem.nthreads (default %(default)s)",
    )
    ap.add_argument(
        "--clock",
        choices=["wall", "cpu"],
        default="wall",
        help="time.perf_counter (wall) or time.process_time (CPU time of this process)",
    )
    args = ap.parse_args(argv)
    if args.T < 1 or args.repeats < 1:
        ap.error("--T and --repeats must be >= 1")

    # keep stdout clean: anything printed while solving goes to stderr
    with contextlib.redirect_stdout(sys.stderr):
        R = cp.Reaching(args.robot, T=args.T, nthreads=args.nthreads)
        u_lb = u_ub = None
        if args.solver == "boxfddp":
            u_lb, u_ub = cp.reference_box(args.robot, nthreads=args.nthreads)
            R.set_box(u_lb, u_ub)
        res = cp.time_solves(
            R,
            args.solver,
            args.repeats,
            maxiter=args.maxiter,
            is_feasible=cp.IS_FEASIBLE,
            th_stop=args.th_stop,
            warmup=args.warmup,
            clock=time.perf_counter if args.clock == "wall" else time.process_time,
        )
        th_stop = R.make_solver(args.solver, args.th_stop).th_stop
    out = {
        "robot": args.robot,
        "solver": args.solver,
        "T": args.T,
        "iterations": res["iterations"],
        "cost": res["cost"],
        "converged": res["converged"],
        "time_per_iteration_median": res["time_per_iteration_median"],
        "time_to_convergence_median": res["time_to_convergence_median"],
        "times": res["times"],
        "iterations_all_equal": res["iterations_all_equal"],
        "th_stop": th_stop,
        "maxiter": args.maxiter,
        "is_feasible": cp.IS_FEASIBLE,
        "nthreads": args.nthreads,
        "u_lb": None if u_lb is None else [float(v) for v in u_lb],
        "u_ub": None if u_ub is None else [float(v) for v in u_ub],
        **{k: v for k, v in cp.versions().items() if k in ("crocoddyl", "pinocchio")},
    }
    sys.stdout.write(json.dumps(out) + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
