"""Seeded helicopter airshow demonstrations: an intended maneuver flown by a noisy "pilot".

The intended maneuver (``ioc.align.synthetic.airshow_maneuver`` on ``robots.helicopter``:
climb, loop, axial roll, recovery, rolled out through the helicopter's dynamics at ``--dt``) is
observed by ``--demos`` demonstrations sampled every ``2 dt``, each at its own locally varying
pace (0.7-1.4x, velocities scaled by it), with a drifting tangent bias (``--drift``, zero mean
over the demos), white noise (``--noise``) and different lengths. Writes a demo file (the
format of ``ioc.data``) and, with ``--truth``, the intended states and controls (npz).

    python scripts/helicopter_maneuver.py --out airshow.npz [--truth truth.npz] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np

import robots
from ioc import MultibodyDynamics
from ioc.align.synthetic import airshow_maneuver, warped_demonstrations
from ioc.data import Demonstration, DemoSet
from robots import helicopter


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="demo file to write (.npz)")
    parser.add_argument("--truth", default=None, help="also write the intended xs, us here")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--demos", type=int, default=5)
    parser.add_argument("--dt", type=float, default=0.01, help="step of the intended maneuver")
    parser.add_argument("--noise", type=float, default=0.02, help="tangent noise std (m, rad)")
    parser.add_argument("--drift", type=float, default=0.05, help="bias random-walk std")
    args = parser.parse_args(argv)
    robot = robots.load("helicopter")
    dynamics = MultibodyDynamics.from_robot(robot, dt=args.dt)
    xs, us = airshow_maneuver(dynamics, helicopter.hover_control(robot))
    rng = np.random.default_rng(args.seed)
    demos = warped_demonstrations(
        dynamics.space, xs, args.dt, rng, n_demos=args.demos, noise=args.noise, drift=args.drift
    )
    demo_set = DemoSet(
        tuple(Demonstration(name=d.name, t=d.t, q=d.q, v=d.v) for d in demos), robot="helicopter"
    )
    demo_set.save(args.out)
    if args.truth:
        np.savez(args.truth, xs=xs, us=us, dt=args.dt)
    lengths = [d.K for d in demos]
    print(f"wrote {len(demos)} demos of {lengths} samples to {args.out}")


if __name__ == "__main__":
    main()
