#!/usr/bin/env python
"""Generate Crocoddyl reference solutions of the manipulator reaching problem.

Run with the Crocoddyl venv's python (see README.md in this directory), from
the repository root:

    .venv-crocoddyl/bin/python scripts/reference/reaching.py

For each robot (ur5, talos_arm, panda) it solves the reaching problem of
``crocoddyl_problems.py`` with SolverDDP, SolverFDDP, SolverBoxFDDP (crocoddyl
default th_stop = 5e-5) and SolverBoxFDDP with th_stop = 1e-9
("boxfddp_tight", the tightly converged box optimum), and writes

    tests/data/crocoddyl_reaching_<robot>.npz   (arrays, allow_pickle=False)
    tests/data/crocoddyl_reaching_<robot>.json  (definition + summary)
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import shlex
import sys
from pathlib import Path

import crocoddyl_problems as cp
import numpy as np

REPO = Path(__file__).resolve().parents[2]

# solver key -> (crocoddyl kind, th_stop override)
VARIANTS = {
    "ddp": ("ddp", None),
    "fddp": ("fddp", None),
    "boxfddp": ("boxfddp", None),
    "boxfddp_tight": ("boxfddp", 1e-9),
}

# crocoddyl 3.2.1, src/core/solvers/box-fddp.cpp: qp_(nu, 100, 0.1, 1e-5, 0.)
BOXQP_SETTINGS = {"maxiter": 100, "th_acceptstep": 0.1, "th_grad": 1e-5, "reg": 0.0}

LOG_FIELDS = (
    "cost",
    "stop",
    "step",
    "preg",
    "d1",
    "d2",
    "dV",
    "dVexp",
    "ffeas",
    "is_feasible",
    "iter",
)


def solver_settings(solver) -> dict:
    out = {
        "class": type(solver).__name__,
        "th_stop": solver.th_stop,
        "th_acceptStep": solver.th_acceptStep,
        "th_grad": solver.th_grad,
        "th_gapTol": solver.th_gapTol,
        "th_stepDec": solver.th_stepDec,
        "th_stepInc": solver.th_stepInc,
        "reg_incFactor": solver.reg_incFactor,
        "reg_decFactor": solver.reg_decFactor,
        "reg_min": solver.reg_min,
        "reg_max": solver.reg_max,
        "alphas": [float(a) for a in solver.alphas],
    }
    if hasattr(solver, "th_acceptNegStep"):
        out["th_acceptNegStep"] = solver.th_acceptNegStep
    if type(solver).__name__ == "SolverBoxFDDP":
        out["box_qp"] = dict(BOXQP_SETTINGS)
    return out


def run_robot(robot: str, args, cmdline: str) -> dict:
    R = cp.Reaching(robot, T=args.T, nthreads=args.nthreads)
    xs_init, us_init = R.initial_guess()
    init_cost = R.problem.calc(xs_init, us_init)
    rollout = R.problem.rollout(us_init)
    init_gap = max(float(np.abs(a - b).max()) for a, b in zip(rollout, xs_init, strict=True))

    arrays: dict[str, np.ndarray] = {
        "x0": R.x0,
        "q0": R.q0,
        "goal": R.goal,
        "goal_offset": R.goal_offset,
        "frame_position_x0": R.p0,
        "gravity_torque_x0": R.gravity_torque,
        "xs_init": np.array(xs_init),
        "us_init": np.array(us_init),
        "armature": np.array(R.model.armature),
        "default_u_lb": R.default_u_lb,
        "default_u_ub": R.default_u_ub,
        "joint_names": np.array([R.model.names[j] for j in range(1, R.model.njoints)]),
        "frame_name": np.array(R.frame),
        "robot": np.array(robot),
        "solver_names": np.array(list(VARIANTS)),
        "dt": np.array(R.dt),
        "T": np.array(R.T),
    }
    for part in ("running", "terminal"):
        for k, v in R.weights[part].items():
            arrays[f"weights/{part}/{k}"] = np.array(v)

    results: dict[str, dict] = {}
    settings: dict[str, dict] = {}
    for key, (kind, th_stop) in VARIANTS.items():
        if kind == "boxfddp" and R.u_lb is None:
            # bounds from the unconstrained FDDP optimum (computed above)
            lb, ub = R.box_from_solution(np.array(arrays["fddp/us"]))
            R.set_box(lb, ub)
            arrays["u_lb"], arrays["u_ub"] = R.u_lb, R.u_ub
        solver, ok, log = cp.solve_once(
            R, kind, maxiter=args.maxiter, is_feasible=cp.IS_FEASIBLE, th_stop=th_stop
        )
        xs = np.array(solver.xs)
        us = np.array(solver.us)
        n_it = cp.n_iterations(solver, ok, args.maxiter)
        assert len(log.rows) == n_it, (len(log.rows), n_it)
        frame_pos = np.array([R.frame_position(x) for x in xs])
        grad = cp.reduced_gradient(R, xs, us)
        kkt = (
            cp.kkt_violation(grad, us, R.u_lb, R.u_ub)
            if kind == "boxfddp"
            else cp.kkt_violation(grad, us)
        )
        err = float(np.linalg.norm(frame_pos[-1] - R.goal))
        arrays[f"{key}/xs"] = xs
        arrays[f"{key}/us"] = us
        arrays[f"{key}/frame_positions"] = frame_pos
        arrays[f"{key}/dJdu"] = grad
        for f in LOG_FIELDS:
            name = {
                "cost": "costs",
                "stop": "stops",
                "step": "steps",
                "preg": "pregs",
                "iter": "iters",
            }.get(f, f)
            arrays[f"{key}/{name}"] = np.array([r[f] for r in log.rows])
        summary = {
            "converged": bool(ok),
            "iterations": n_it,
            "crocoddyl_iter": int(solver.iter),
            "cost": float(solver.cost),
            "init_cost": float(init_cost),
            "stop": float(solver.stop),
            "final_step": float(solver.stepLength),
            "final_preg": float(solver.preg),
            "ffeas": float(solver.ffeas),
            "final_frame_error": err,
            "dJdu_inf_norm": float(np.abs(grad).max()),
            "kkt_violation": kkt,
            "frame_travel": float(np.linalg.norm(frame_pos[-1] - R.p0)),
            "cost_monotone": bool(
                np.all(np.diff(np.r_[init_cost, arrays[f"{key}/costs"]]) <= 1e-12)
            ),
        }
        if kind == "boxfddp":
            tol = 1e-9
            at_lb = np.isclose(us, R.u_lb[None, :], rtol=0, atol=tol)
            at_ub = np.isclose(us, R.u_ub[None, :], rtol=0, atol=tol)
            active = at_lb | at_ub
            arrays[f"{key}/active"] = active
            summary["active_knots"] = int(active.any(axis=1).sum())
            summary["active_per_joint"] = active.sum(axis=0).tolist()
            summary["max_bound_violation"] = float(
                max((us - R.u_ub).max(), (R.u_lb - us).max(), 0.0)
            )
        if args.repeats > 0:
            t = cp.time_solves(
                R,
                kind,
                args.repeats,
                maxiter=args.maxiter,
                is_feasible=cp.IS_FEASIBLE,
                th_stop=th_stop,
                warmup=1,
            )
            if not t["iterations_all_equal"] or t["iterations"] != n_it:
                print(f"warning: {robot}/{key}: timed runs iterations differ", file=sys.stderr)
            arrays[f"{key}/times"] = np.array(t["times"])
            summary["time_to_convergence_median_s"] = t["time_to_convergence_median"]
            summary["time_per_iteration_median_s"] = t["time_per_iteration_median"]
            summary["timing_repeats"] = args.repeats
        results[key] = summary
        settings[key] = solver_settings(solver)
        print(
            f"{robot:10s} {key:14s} conv={ok!s:5s} it={n_it:3d} "
            f"cost={solver.cost:.12g} stop={solver.stop:.2e} "
            f"err={err:.2e} m kkt={kkt:.1e}"
            + (
                f" t/it={1e3 * summary['time_per_iteration_median_s']:.3f} ms"
                if args.repeats > 0
                else ""
            )
            + (f" active_knots={summary['active_knots']}" if kind == "boxfddp" else "")
        )

    definition = {
        "description": (
            "Classic manipulator reaching problem solved with Crocoddyl "
            "(reference for ioc solvers). Generated by "
            "scripts/reference/reaching.py; conventions in "
            "scripts/reference/CROCODDYL_CONVENTIONS.md."
        ),
        "command": cmdline,
        "generated_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "versions": cp.versions(),
        "robot": robot,
        "loader": cp.ROBOTS[robot]["loader"] + " (example_robot_data.load)",
        "locked_joints": cp.ROBOTS[robot]["lock_joints"],
        "locked_at": "loader q0 (pinocchio.buildReducedModel)"
        if cp.ROBOTS[robot]["lock_joints"]
        else None,
        "joint_names": arrays["joint_names"].tolist(),
        "frame": R.frame,
        "frame_id": int(R.frame_id),
        "nq": R.nq,
        "nv": R.nv,
        "nu": R.nu,
        "armature": arrays["armature"].tolist(),
        "gravity": np.array(R.model.gravity.linear).tolist(),
        "dt": R.dt,
        "T": R.T,
        "x0": R.x0.tolist(),
        "frame_position_x0": R.p0.tolist(),
        "goal_offset": R.goal_offset.tolist(),
        "goal": R.goal.tolist(),
        "dynamics": (
            "DifferentialActionModelFreeFwdDynamics + ActuationModelFull "
            "(a = pinocchio.aba(q, v, u); pin >= 3 ABA includes "
            "model.armature; damping/friction unused); "
            "IntegratedActionModelEuler: v' = v + a dt, q' = q (+) (v + a dt) dt"
        ),
        "weights": R.weights,
        "costs": {
            "running (x dt)": "w_goal*0.5*|p_frame(q)-goal|^2 + "
            "w_x*0.5*|x (-) x0|^2 + w_u*0.5*|u|^2",
            "terminal (no dt)": "w_goal_T*0.5*|p_frame(q)-goal|^2 + w_x_T*0.5*|x (-) x0|^2",
            "x (-) x0": "[pinocchio.difference(q0, q), v - 0]",
            "p_frame": "oMf[frame].translation (world frame)",
            "terminal_model": "IntegratedActionModelEuler(dam_T, 0.0); "
            "calc(x) -> cost = dam_T cost (dt unused)",
        },
        "init": {
            "us_init": "problem.quasiStatic([x0]*T) = pinocchio.rnea(q0, 0, 0) for every knot",
            "xs_init": "[x0] * (T + 1)",
            "init_cost": float(init_cost),
            "max |rollout(us_init) - xs_init|": init_gap,
        },
        "solve_call": {
            "maxiter": args.maxiter,
            "is_feasible": cp.IS_FEASIBLE,
            "init_reg": "NaN (default) -> preg = reg_min = 1e-9",
            "nthreads": R.nthreads,
        },
        "box": {
            "applies_to": ["boxfddp", "boxfddp_tight"],
            "u_lb": R.u_lb.tolist(),
            "u_ub": R.u_ub.tolist(),
            "rule": (
                f"b_j = roundup_3sig(max({cp.BOX_FRACTION} * max_t "
                f"|u_fddp_j|, {cp.BOX_GRAVITY_MARGIN} * |g_j(q0)|, "
                f"{cp.BOX_FLOOR})), u in [-b, b], set on every running "
                "model (u_lb/u_ub)"
            ),
            "ddp_fddp_control_limits": (
                "crocoddyl's default limits = -/+ URDF effortLimit are set on "
                "the models but ignored by SolverDDP/SolverFDDP"
            ),
            "default_u_ub_effort": R.default_u_ub.tolist(),
        },
        "solver_settings": settings,
        "timing": {
            "clock": "time.perf_counter around solver.solve() only (fresh "
            "solver each run, no callbacks, 1 untimed warm-up)",
            "repeats": args.repeats,
            "time_per_iteration": "median over runs of time / iterations",
        },
        "kkt_violation_definition": (
            "dJdu = exact gradient of the total cost w.r.t. us along the "
            "rollout (adjoint recursion); kkt_violation = max|dJdu| "
            "(ddp/fddp) or the box projected-gradient violation: max |dJdu| "
            "on free controls, max(dJdu,0) at u_ub, max(-dJdu,0) at u_lb "
            "(active = within 1e-9 of a bound)"
        ),
        "iterations_definition": (
            "number of completed iterations = callback calls = "
            "crocoddyl solver.iter + 1 when converged (crocoddyl returns "
            "before ++iter)"
        ),
        "npz_keys": sorted(arrays),
        "results": results,
    }
    return definition, arrays


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--robots", nargs="+", default=list(cp.ROBOTS), choices=list(cp.ROBOTS))
    ap.add_argument(
        "--T", type=int, default=cp.T_DEFAULT, help="number of running knots (default %(default)s)"
    )
    ap.add_argument("--maxiter", type=int, default=cp.MAXITER)
    ap.add_argument(
        "--repeats", type=int, default=20, help="timed solves per solver (0 disables timing)"
    )
    ap.add_argument(
        "--nthreads",
        type=int,
        default=cp.NTHREADS,
        help="ShootingProblem.nthreads (default %(default)s)",
    )
    ap.add_argument("--out-dir", type=Path, default=REPO / "tests" / "data")
    args = ap.parse_args(argv)
    cmdline = " ".join(
        shlex.quote(a)
        for a in [
            "python",
            "scripts/reference/reaching.py",
            *(sys.argv[1:] if argv is None else argv),
        ]
    )
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for robot in args.robots:
        definition, arrays = run_robot(robot, args, cmdline)
        stem = args.out_dir / f"crocoddyl_reaching_{robot}"
        np.savez_compressed(stem.with_suffix(".npz"), **arrays)
        with open(stem.with_suffix(".json"), "w") as fh:
            json.dump(definition, fh, indent=1)
            fh.write("\n")
        # the npz must load without pickle
        with np.load(stem.with_suffix(".npz"), allow_pickle=False) as z:
            assert set(z.files) == set(arrays)
        print(f"wrote {stem}.npz/.json")


if __name__ == "__main__":
    main()
