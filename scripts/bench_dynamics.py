"""Per-knot cost of the dynamics derivatives against Pinocchio's ABA derivatives alone.

For each arm, 100 random knots; interleaved repeats of
  baseline: a Python loop calling pinocchio.computeABADerivatives at each knot,
  linearize: MultibodyDynamics.linearize over the 100 knots (what the solvers call),
  per-knot:  a Python loop calling MultibodyDynamics.derivatives(x, u, check=False),
and prints median per-knot times and their ratios to the baseline measured in the same run.

    python scripts/bench_dynamics.py [--robots ur5 panda] [--repeats 200] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pinocchio as pin

import robots
from ioc import RK4, ExplicitEuler, MultibodyDynamics, SemiImplicitEuler, native


def bench(name: str, integrator, knots: int, repeats: int, rng: np.random.Generator) -> dict:
    robot = robots.load(name)
    dynamics = MultibodyDynamics.from_robot(robot, 0.01, integrator=integrator)
    xs = np.array([dynamics.space.random(rng) for _ in range(knots)])
    us = rng.uniform(-0.5, 0.5, (knots, robot.nu)) * robot.u_upper
    model, data = robot.model, robot.model.createData()
    qs, vs = xs[:, : robot.nq], xs[:, robot.nq :]

    def baseline():
        for t in range(knots):
            pin.computeABADerivatives(model, data, qs[t], vs[t], us[t])

    def linearize():
        dynamics.linearize(xs, us, check=False)

    def per_knot():
        for t in range(knots):
            dynamics.derivatives(xs[t], us[t], check=False)

    runs = {"baseline": baseline, "linearize": linearize, "per_knot": per_knot}
    times = {key: [] for key in runs}
    for _ in range(repeats):  # interleaved, so machine noise hits all three alike
        for key, fn in runs.items():
            start = time.perf_counter()
            fn()
            times[key].append((time.perf_counter() - start) / knots)
    med = {key: float(np.median(v)) for key, v in times.items()}
    return {
        "robot": name,
        "integrator": repr(integrator),
        "nv": robot.nv,
        "median_us_per_knot": {k: 1e6 * v for k, v in med.items()},
        "ratio_linearize": med["linearize"] / med["baseline"],
        "ratio_per_knot": med["per_knot"] / med["baseline"],
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robots", nargs="+", default=["ur5", "panda", "talos_arm"])
    parser.add_argument("--knots", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument(
        "--all-integrators", action="store_true", help="also explicit Euler and RK4"
    )
    parser.add_argument("--json", help="write the results to this file")
    args = parser.parse_args(argv)
    print(f"path: {native.path()}")  # the times depend on it
    rng = np.random.default_rng(0)
    integrators = [SemiImplicitEuler()] + ([ExplicitEuler(), RK4()] if args.all_integrators else [])
    rows = [bench(n, i, args.knots, args.repeats, rng) for n in args.robots for i in integrators]
    print(
        f"{'robot':<10} {'integrator':<20} {'ABA-deriv us':>12} {'linearize us':>12} "
        f"{'ratio':>6} {'per-knot us':>11} {'ratio':>6}"
    )
    for r in rows:
        m = r["median_us_per_knot"]
        print(
            f"{r['robot']:<10} {r['integrator']:<20} {m['baseline']:12.2f} {m['linearize']:12.2f} "
            f"{r['ratio_linearize']:6.2f} {m['per_knot']:11.2f} {r['ratio_per_knot']:6.2f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
