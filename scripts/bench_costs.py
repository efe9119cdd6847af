"""Micro-benchmark of the cost layer on a UR5 reaching cost (T = 100).

Times ``LinearCost.derivatives`` and ``LinearCost.value`` of the Crocoddyl-style reaching cost
(frame position, state regularization and control effort running; frame position and state
regularization terminal) against a plain per-knot Pinocchio loop of ``computeJointJacobians +
updateFramePlacements + getFrameJacobian``, and prints medians per knot and their ratio.

    python scripts/bench_costs.py [--horizon 100] [--repeats 200] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pinocchio as pin

import robots
from ioc import native
from ioc.costs import ControlEffort, FramePosition, LinearCost, StateRegularization
from ioc.dynamics import MultibodyDynamics


def _median(fn, repeats):
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--json", help="also write the numbers to this file")
    args = parser.parse_args(argv)
    print(f"path: {native.path()}")  # the times depend on it

    robot = robots.load("ur5")
    dynamics = MultibodyDynamics.from_robot(robot, 0.01)
    space, T = dynamics.space, args.horizon
    x0 = np.concatenate((robot.q0, np.zeros(robot.nv)))
    goal = np.array([0.4, 0.1, 0.3])
    cost = LinearCost(
        [
            FramePosition(robot.model, robot.frame, goal),
            StateRegularization(space, x0),
            ControlEffort(robot.nu, ndx=space.ndx),
            FramePosition(robot.model, robot.frame, goal, terminal=True),
            StateRegularization(space, x0, terminal=True),
        ],
        [1e-2, 1e-4, 1e-6, 1e3, 1e-2],
    )
    rng = np.random.default_rng(0)
    xs = np.array([space.random(rng) for _ in range(T + 1)])
    us = rng.standard_normal((T, robot.nu))

    model, data = robot.model, robot.model.createData()
    frame = model.getFrameId(robot.frame)

    def baseline():
        for t in range(T + 1):
            pin.computeJointJacobians(model, data, xs[t, : model.nq])
            pin.updateFramePlacements(model, data)
            pin.getFrameJacobian(model, data, frame, pin.LOCAL)

    times = {
        "derivatives": _median(lambda: cost.derivatives(xs, us, check=False), args.repeats),
        "derivatives_checked": _median(lambda: cost.derivatives(xs, us), args.repeats),
        "value": _median(lambda: cost.value(xs, us, check=False), args.repeats),
        "pinocchio_loop": _median(baseline, args.repeats),
    }
    per_knot = {key: 1e6 * value / (T + 1) for key, value in times.items()}
    print(f"UR5 reaching cost, T = {T}, medians of {args.repeats} runs (us per knot)")
    for key, value in per_knot.items():
        ratio = value / per_knot["pinocchio_loop"]
        print(f"  {key:<22s} {value:8.2f}   {ratio:5.2f} x pinocchio loop")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"horizon": T, "us_per_knot": per_knot}, f, indent=2)


if __name__ == "__main__":
    main()
