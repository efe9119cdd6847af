"""Plan a UR5 reaching motion with FDDP, with and without torque bounds.

The classic manipulator reaching task (``ioc.app.tasks.reaching_problem``): the tool frame moves to a
goal 25 cm away in one second while state and control regularisation keep the motion smooth.
Shows the registry robot, the whole-horizon cost, the FDDP solver with its iteration table, the
box-constrained variant, and the sensitivity of the final tool error to the cost weights.

    python demos/ur5_reach_fddp.py [--quick] [--plot] [--seed S]
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

import robots
from ioc import FDDP, SolutionSensitivity
from ioc.app.tasks import reaching_problem


def main(argv: list[str] | None = None) -> dict:
    """Runs the demo; returns its summary numbers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter horizon")
    parser.add_argument("--plot", action="store_true", help="plot the joint trajectories")
    parser.add_argument("--seed", type=int, default=0, help="perturbs the goal")
    args = parser.parse_args(argv)

    robot = robots.load("ur5")
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q0)
    frame = robot.model.getFrameId(robot.frame)
    start = data.oMf[frame].translation.copy()
    rng = np.random.default_rng(args.seed)
    goal = start + np.array([-0.2, 0.1, -0.15]) + 0.02 * rng.standard_normal(3)
    horizon = 50 if args.quick else 100
    problem = reaching_problem(robot, goal, dt=0.01, horizon=horizon)
    gravity = pin.rnea(robot.model, data, robot.q0, np.zeros(robot.nv), np.zeros(robot.nv))
    us_init = np.tile(gravity, (horizon, 1))

    result = FDDP(max_iter=200, verbose=0 if args.quick else 2).solve(problem, us_init=us_init)
    q_final = result.xs[-1, : robot.nq]
    pin.framesForwardKinematics(robot.model, data, q_final)
    error = np.linalg.norm(data.oMf[frame].translation - goal)

    limit = 0.5 * np.abs(result.us).max(axis=0)
    bounded = reaching_problem(robot, goal, horizon=horizon, u_bounds=(-limit, limit))
    boxed = FDDP(max_iter=300, tol=5e-5).solve(bounded, us_init=np.clip(us_init, -limit, limit))

    # How the final tool position error changes with each weight: one adjoint solve.
    sensitivity = SolutionSensitivity(problem, result)
    J = pin.computeFrameJacobian(robot.model, data, q_final, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
    loss_x = np.zeros((horizon + 1, 2 * robot.nv))
    loss_x[-1, : robot.nv] = J.T @ (data.oMf[frame].translation - goal)
    gradient = sensitivity.gradient(loss_x, np.zeros_like(result.us))

    print(f"UR5 reaching, T = {horizon}: {result!r}")
    print(f"  final tool error {1e3 * error:.2f} mm; cost {result.cost:.6f}")
    print(f"  with torque bounds at half the peak torques: {boxed!r}")
    print("  d(0.5 |tool error|^2) / d(weight):")
    for name, g in zip(problem.cost.names, gradient, strict=True):
        print(f"    {name:<15} {g: .3e}")
    if args.plot:
        _plot(result, boxed, problem.dynamics.dt)
    return {
        "converged": result.success,
        "boxed_converged": boxed.success,
        "final_error": error,
        "bounds_respected": bool(np.all(np.abs(boxed.us) <= limit + 1e-12)),
        "gradient": gradient,
    }


def _plot(result, boxed, dt):
    import matplotlib.pyplot as plt

    t = dt * np.arange(len(result.us))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    axes[0].plot(t, result.us)
    axes[0].set(title="torques (unbounded)", xlabel="t [s]", ylabel="N m")
    axes[1].plot(t, boxed.us)
    axes[1].set(title="torques (bounded)", xlabel="t [s]")
    fig.tight_layout()
    plt.show()


if __name__ == "__main__":
    main()
