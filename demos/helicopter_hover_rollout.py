"""Simulate the registry's helicopter from hover through a roll-cyclic pulse.

Shows the dynamics layer on a free-flyer: the robot registry, ``MultibodyDynamics`` with the
robot's rotor actuation and damping, a rollout, and an analytic linearization checked against
finite differences.

    python demos/helicopter_hover_rollout.py [--quick] [--seed S]
"""

from __future__ import annotations

import argparse

import numpy as np

import robots
from ioc import FiniteDifferenceDynamics, MultibodyDynamics
from robots import helicopter


def main(argv: list[str] | None = None) -> dict:
    """Runs the demo; returns its summary numbers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short horizon")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    robot = robots.load("helicopter")
    dynamics = MultibodyDynamics.from_robot(robot, dt=0.01)
    T = 50 if args.quick else 300
    hover = helicopter.hover_control(robot)
    us = np.tile(hover, (T, 1))
    us[: T // 5, 0] += 0.2  # a roll-cyclic pulse during the first fifth
    x0 = np.concatenate((robot.q0, np.zeros(robot.nv)))
    xs = dynamics.rollout(x0, us)

    rng = np.random.default_rng(args.seed)
    x = dynamics.space.random(rng)
    analytic = dynamics.derivatives(x, hover)
    numeric = FiniteDifferenceDynamics(dynamics).derivatives(x, hover)
    error = max(np.abs(analytic.fx - numeric.fx).max(), np.abs(analytic.fu - numeric.fu).max())

    drift = np.linalg.norm(xs[-1, :3] - x0[:3])
    roll_rate = np.abs(xs[:, robot.nq + 3]).max()
    print(f"helicopter: {robot.description}")
    print(
        f"  {T} steps of {dynamics.dt} s: moved {drift:.3f} m, peak roll rate {roll_rate:.3f} rad/s"
    )
    print(f"  linearization vs finite differences: max error {error:.2e}")
    return {"drift": drift, "roll_rate": roll_rate, "derivative_error": error}


if __name__ == "__main__":
    main()
