"""Align five noisy, time-warped helicopter airshow demos and fly the intended maneuver.

The story of Coates, Abbeel & Ng (2008): a pilot flies the same maneuver (climb, loop, axial
roll, recovery) five times, each at a varying pace (0.7-1.4x), with a drifting offset and
noise. ``align_demonstrations`` with the helicopter's dynamics (an extended Kalman smoother on
the free-flyer's tangent space) recovers the intended maneuver on SE(3) with its controls; FDDP
then tracks it (a tracking cost on the intended states and controls) and we report how far the
flown trajectory is from the intended one and the intended one from the truth.

    python demos/helicopter_airshow.py [--quick] [--seed S]
"""

from __future__ import annotations

import argparse

import numpy as np

import robots
from ioc import FDDP, CostDerivatives, LinearCost, MultibodyDynamics, Problem
from ioc.align import align_demonstrations, dtw
from ioc.align.synthetic import airshow_maneuver, warped_demonstrations
from robots import helicopter


class TrajectoryTracking:
    """``0.5 ||x_t (-) xs_ref[t]||^2_W + 0.5 w_u ||u_t - us_ref[t]||^2`` at every knot."""

    def __init__(self, space, xs_ref, us_ref, weights, control_weight, name="tracking"):
        self.space, self.xs_ref, self.us_ref = space, xs_ref, us_ref
        self.weights, self.control_weight, self.name = weights, control_weight, name
        self.nx, self.ndx, self.nu = space.nx, space.ndx, us_ref.shape[1]

    def _residuals(self, xs):
        return np.array([self.space.difference(r, x) for r, x in zip(self.xs_ref, xs, strict=True)])

    def values(self, xs, us, cache=None):
        """Per-knot values (T + 1,)."""
        r = self._residuals(xs)
        out = 0.5 * (r**2 @ self.weights)
        out[:-1] += 0.5 * self.control_weight * ((us - self.us_ref) ** 2).sum(axis=1)
        return out

    def derivatives(self, xs, us, cache=None):
        """Gauss-Newton derivatives at every knot, in the tangent space."""
        T, ndx, nu = us.shape[0], self.ndx, self.nu
        d = CostDerivatives.zeros(T, ndx, nu)
        for t, (ref, x) in enumerate(zip(self.xs_ref, xs, strict=True)):
            r = self.space.difference(ref, x)
            J = self.space.difference_jacobians(ref, x)[1]
            WJ = self.weights[:, None] * J
            d.lx[t] = WJ.T @ r
            d.lxx[t] = J.T @ WJ
        d.lu[:] = self.control_weight * (us - self.us_ref)
        d.luu[:] = self.control_weight * np.eye(nu)
        return d


def rms_errors(space, xs, xs_ref):
    """RMS position (m) and rotation (rad) errors of xs against xs_ref (same length)."""
    e = np.array([space.difference(r, x)[:6] for r, x in zip(xs_ref, xs, strict=True)])
    q = np.array([x[3:7] for x in xs])
    position = np.sqrt(np.mean(np.sum((np.array(xs)[:, :3] - xs_ref[:, :3]) ** 2, axis=1)))
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    return float(position), float(np.sqrt(np.mean(np.sum(e[:, 3:6] ** 2, axis=1))))


def main(argv: list[str] | None = None) -> dict:
    """Runs the demo; returns its summary numbers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer iterations")
    parser.add_argument("--plot", action="store_true", help="plot the paths (matplotlib)")
    parser.add_argument("--display", action="store_true", help="unused (no viewer)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)

    robot = robots.load("helicopter")
    dynamics = MultibodyDynamics.from_robot(robot, dt=0.01)
    truth_xs, truth_us = airshow_maneuver(dynamics, helicopter.hover_control(robot))
    demos = warped_demonstrations(dynamics.space, truth_xs, dynamics.dt, rng, noise=0.02)
    print(f"{len(demos)} demos of {[d.K for d in demos]} samples at {2 * dynamics.dt} s")

    result = align_demonstrations(demos, dynamics=dynamics, max_iter=6 if args.quick else 20)
    intended = result.trajectory
    print(f"alignment: {result!r}")
    # the hidden clock runs at the demos' mean pace: compare after the best monotone re-timing
    path = dtw(intended.xs[:, :7], truth_xs[:, :7])
    pos, rot = rms_errors(dynamics.space, intended.xs[path.index_a], truth_xs[path.index_b])
    print(f"  intended vs true maneuver (re-timed): {pos:.3f} m, {rot:.3f} rad RMS")

    weights = np.concatenate([np.full(3, 10.0), np.full(3, 10.0), np.full(6, 0.1)])
    feature = TrajectoryTracking(dynamics.space, intended.xs, intended.us, weights, 1e-2)
    problem = Problem(
        dynamics,
        LinearCost([feature], [1.0]),
        intended.xs[0],
        len(intended),
        u_bounds=(robot.u_lower, robot.u_upper),
    )
    solver = FDDP(max_iter=10 if args.quick else 50)
    solved = solver.solve(problem, us_init=intended.us, xs_init=intended.xs)
    flown = solved.trajectory.xs
    pos_t, rot_t = rms_errors(dynamics.space, flown, intended.xs)
    open_loop = dynamics.rollout(intended.xs[0], intended.us)
    pos_o, rot_o = rms_errors(dynamics.space, open_loop, intended.xs)
    print(f"tracking ({solved.status.name}, {solved.iterations} iterations):")
    print(f"  flown vs intended: {pos_t:.3f} m, {rot_t:.3f} rad RMS")
    print(f"  open-loop intended controls vs intended: {pos_o:.3f} m, {rot_o:.3f} rad RMS")
    if args.plot:
        _plot(truth_xs, intended.xs, flown, demos)
    return {
        "intended_position_error": pos,
        "intended_rotation_error": rot,
        "tracking_position_error": pos_t,
        "tracking_rotation_error": rot_t,
        "open_loop_position_error": pos_o,
    }


def _plot(truth, intended, flown, demos):
    import matplotlib.pyplot as plt

    ax = plt.figure().add_subplot(projection="3d")
    for d in demos:
        ax.plot(*d.q[:, :3].T, color="0.7", lw=0.8)
    ax.plot(*truth[:, :3].T, "k--", label="true intent")
    ax.plot(*intended[:, :3].T, "b", label="aligned intent")
    ax.plot(*flown[:, :3].T, "r:", label="flown (FDDP)")
    ax.legend()
    plt.show()


if __name__ == "__main__":
    main()
