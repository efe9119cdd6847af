"""Learn how a person moved a robot arm: IOC on kinesthetic KUKA LWR demonstrations.

The ds-opt 3-D demonstrations (GPL-3.0, read at run time from the shared data folder, never
shipped with ``ioc``) are end-effector paths of a KUKA LWR 4+ guided by hand, 11-21 per task,
from different starts to a common target. For each task the demos are placed in the workspace
of a 7-joint arm (``p' = center + scale * Rz(yaw) (p - c)``, ``c`` the centre of the bounding
box of all the task's demos, identical for every demo of the task), time-normalised to the
task's median duration and sampled at the planner's ``dt``, then split (seeded) into training
and held-out demos.

The arm is the registry Panda with gravity compensated (its model has zero gravity): a KUKA
under kinesthetic teaching runs gravity compensation too, and the uncompensated wrist is an
unstable inverted pendulum at the planner's step. Learning uses the task-space demos directly
(``TaskSpaceLoss``, partial observations) rather than joint paths from inverse kinematics: the
person's joint angles were never recorded (and were the KUKA's), and a 7-joint arm reaching a
3-D point keeps a 4-D null space that inverse kinematics fills with its own posture choice, so
a joint-space loss would fit the IK's choice, not the person (``loss = "joint"`` learns from
the IK joint paths instead, for comparison). Inverse kinematics
(``ioc.data.kinematic``) gives each demo's start configuration (at rest) and the joint path
that carries a training demo into the learner (its loss compares only the frame positions) or
is replayed.

Features: terminal frame position to the target (the mean training end point, or with
``goal = "demo_end"`` the held-out demo's own end), frame position at via phases to the mean
training path there, joint acceleration (its weight fixed: the scale is not identifiable),
joint velocity, terminal joint velocity and torque. Direct loss minimisation (exact gradients,
L-BFGS-B) learns the weights on the training demos; the learned cost then plans from the starts
of the held-out demos. Per task the table gives the task-space RMSE over the knots and the
final-point error to the held-out demos (in mm of the demonstrations, i.e. robot-space errors
divided by ``scale``) of (a) the learned plan, (a0) the plan with the initial weights, (b) a
straight line from the start to the target with a minimum-jerk time profile, (c) the
nearest training demo (by start position) shifted to the new start and (d) the mean training
path with its start offset faded out along the minimum-jerk profile (a movement-primitive-like
average, the strongest of the non-planning baselines). ``--quick``: one task, 4
training and 2 held-out demos, 5 learner iterations.

    python demos/kinesthetic_arm_ioc.py [--quick] [--config demos/configs/kinesthetic_arm.toml]
        [--seed S] [--out DIR] [--plot] [--display]

``--out`` writes ``metrics.json``; ``--plot`` ``kinesthetic_arm.png`` and ``--display`` the
HTML replay ``replay.html`` of one held-out demo and its plan (into ``--out``, default ``.``).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import time
import tomllib
import zlib
from pathlib import Path

import numpy as np
import pinocchio as pin

import robots
from ioc import (
    FDDP,
    ControlEffort,
    CostDerivatives,
    DirectLossMinimization,
    FramePosition,
    JointAcceleration,
    JointVelocity,
    LinearCost,
    MultibodyDynamics,
    Problem,
    TaskSpaceLoss,
    Trajectory,
    TrajectoryLoss,
)
from ioc.data.importers import load_ds_opt, shared_data_dir
from ioc.data.kinematic import frame_positions, inverse_kinematics
from ioc.errors import ValidationError
from ioc.files import write_json

DEFAULTS = {
    "robot": "panda",
    "tasks": ["3D-cube-pick", "3D_Cshape_top", "3D_sink", "3D_viapoint_1", "3D_viapoint_2"],
    "dt": 0.1,
    "train_fraction": 0.5,
    "max_train": 0,
    "max_test": 0,
    "goal": "train_mean",
    "loss": "task_space",
    "placement": {"scale": 0.6, "yaw_deg": 180.0, "center": [0.45, 0.0, 0.4]},
    "features": {
        "goal": 100.0,
        "via": 10.0,
        "acceleration": 0.01,
        "velocity": 0.01,
        "rest": 1.0,
        "effort": 0.001,
        "via_phases": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9],
        "fixed": "acceleration",
    },
    "solver": {"max_iter": 200, "tol": 1e-9},
    "learner": {"max_iter": 20},
    "quick": {
        "tasks": ["3D_viapoint_1"],
        "max_train": 4,
        "max_test": 2,
        "learner": {"max_iter": 5},
    },
}
"""The configuration; equal to ``demos/configs/kinesthetic_arm.toml``."""
FEATURES = ("goal", "via", "acceleration", "velocity", "rest", "effort")
METHODS = ("learned", "initial", "line", "nearest", "mean")
IK_TOL = 1e-3
"""Largest start-configuration error (m) accepted from inverse kinematics."""


def main(argv: list[str] | None = None) -> dict:
    """Runs the story; returns its summary numbers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one task, 4 + 2 demos, 5 iterations")
    parser.add_argument("--config", type=Path, default=None, help="TOML file (see DEFAULTS)")
    parser.add_argument("--seed", type=int, default=0, help="train/held-out split")
    parser.add_argument("--out", type=Path, default=None, help="folder of the written files")
    parser.add_argument("--plot", action="store_true", help="plot demos vs plans (PNG)")
    parser.add_argument("--display", action="store_true", help="HTML replay (needs meshcat)")
    args = parser.parse_args(argv)
    config = load_config(args.config, quick=args.quick)
    folder = shared_data_dir()
    folder = None if folder is None else folder / "ds_opt_demos"
    if folder is None or not folder.is_dir():
        print("kinesthetic_arm_ioc: no ds_opt_demos folder (set IOC_SHARED_DATA); skipped")
        return {"skipped": True}

    robot = gravity_compensated(robots.load(config["robot"]))
    results = {}
    for task in config["tasks"]:
        results[task] = run_task(load_ds_opt(folder / f"{task}.mat"), robot, config, args.seed)
        print(f"{task}: done in {results[task]['metrics']['seconds']:.0f} s")
    _print_table(results)
    summary = {
        "skipped": False,
        "config": config,
        "seed": args.seed,
        "units": "m, in the demonstrations' frame (robot-space errors divided by scale)",
        "tasks": {task: r["metrics"] for task, r in results.items()},
    }
    out = args.out if args.out is not None else Path(".")
    if args.out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "metrics.json", summary)
        print(f"wrote {out / 'metrics.json'}")
    if args.plot:
        out.mkdir(parents=True, exist_ok=True)
        _plot(results, out / "kinesthetic_arm.png")
    if args.display:
        _replay(robot, results, config["dt"], out / "replay.html")
    return summary


def load_config(path: Path | None = None, *, quick: bool = False) -> dict:
    """The configuration: :data:`DEFAULTS` updated by the TOML file, then by ``quick``.

    Raises:
        ValidationError: If a key is unknown (the message names it and the allowed ones).
    """
    config = copy.deepcopy(DEFAULTS)
    if path is not None:
        with open(path, "rb") as handle:
            _update(config, tomllib.load(handle), str(path))
    if quick:
        overrides = config.pop("quick")
        _update(config, overrides, "[quick]")
    else:
        config.pop("quick")
    if config["goal"] not in ("train_mean", "demo_end"):
        raise ValidationError(f"goal must be 'train_mean' or 'demo_end'; got {config['goal']!r}")
    if config["loss"] not in ("task_space", "joint"):
        raise ValidationError(f"loss must be 'task_space' or 'joint'; got {config['loss']!r}")
    return config


def gravity_compensated(robot):
    """The robot with zero gravity in its model (torques are on top of gravity compensation)."""
    model = robot.model.copy()
    model.gravity = pin.Motion.Zero()
    return dataclasses.replace(robot, model=model)


def run_task(demos, robot, config: dict, seed: int) -> dict:
    """Places, splits, learns and evaluates one task; returns metrics and paths for plots."""
    start_time = time.perf_counter()
    name = demos.source.rsplit(": ", 1)[-1].removesuffix(".mat")
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
    placement = config["placement"]
    scale = placement["scale"]
    points = np.concatenate([d.p for d in demos])
    box_center = 0.5 * (points.min(axis=0) + points.max(axis=0))
    order = rng.permutation(len(demos))
    n_train = max(2, round(config["train_fraction"] * len(demos)))
    train, test = order[:n_train], order[n_train:]
    if config["max_train"]:
        train = train[: config["max_train"]]
    if config["max_test"]:
        test = test[: config["max_test"]]
    if len(test) == 0:
        raise ValidationError(
            f"{name}: train_fraction = {config['train_fraction']} of {len(demos)} demos leaves "
            "no held-out demo; lower it"
        )
    dt = config["dt"]
    T = max(2, round(float(np.median([demos[int(i)].duration for i in train])) / dt))
    paths = [on_grid(place(d.p, box_center, placement), T) for d in demos]

    dynamics = MultibodyDynamics.from_robot(robot, dt)
    train_paths = [paths[i] for i in train]
    target = np.mean([p[-1] for p in train_paths], axis=0)
    template = reaching_template(robot, dynamics, train_paths, target, T, config["features"])
    starts = {int(i): start_state(robot, paths[i][0]) for i in (*train, *test)}
    solver = FDDP(**config["solver"])

    def loss(problem, trajectory):
        if config["loss"] == "joint":  # the IK joint path; velocities in rad/s weigh 1 / 100
            weights = np.concatenate((np.ones(robot.nv), 0.01 * np.ones(robot.nv)))
            return TrajectoryLoss(problem.dynamics.space, trajectory.xs, state_weights=weights)
        positions = frame_positions(robot.model, robot.frame, trajectory.xs)
        return TaskSpaceLoss(robot.model, robot.frame, positions)

    # A demo enters the learner as a trajectory from its start whose positions are the demo's:
    # its joint path comes from inverse kinematics, warm-started at the start configuration.
    demo_trajectories = [joint_trajectory(robot, paths[i], starts[int(i)], dt) for i in train]
    learner = DirectLossMinimization(
        solver, loss=loss, fixed=config["features"]["fixed"], **config["learner"]
    )
    fit = learner.fit(demo_trajectories, template)

    predictions = {method: [] for method in METHODS}
    reached, converged = [], []  # each learned plan: distance of its end to its target, status
    for i in test:
        demo_path = paths[i]
        goal = target if config["goal"] == "train_mean" else demo_path[-1]
        problem = template.with_x0(starts[int(i)])
        if config["goal"] == "demo_end":
            problem = problem.with_cost(with_goal(template.cost, robot, goal))
        plans = {
            "learned": solver.solve(problem.with_cost(problem.cost.with_weights(fit.weights))),
            "initial": solver.solve(problem),
        }
        for method, plan in plans.items():
            predictions[method].append(frame_positions(robot.model, robot.frame, plan.xs))
        predictions["line"].append(minimum_jerk_line(demo_path[0], goal, T))
        nearest = min(train, key=lambda j: np.linalg.norm(paths[j][0] - demo_path[0]))
        predictions["nearest"].append(paths[nearest] - paths[nearest][0] + demo_path[0])
        predictions["mean"].append(faded_mean(train_paths, demo_path[0]))
        if "plan" not in predictions:  # the first held-out demo's plan, for the replay
            predictions["plan"] = plans["learned"].xs
        reached.append(np.linalg.norm(predictions["learned"][-1][-1] - goal) / scale)
        converged.append(plans["learned"].success)
    held_out = [paths[i] for i in test]
    metrics = {
        "demos": len(demos),
        "train": [demos[int(i)].name for i in train],
        "held_out": [demos[int(i)].name for i in test],
        "horizon": T,
        "dt": dt,
        "duration": T * dt,
        "box_center": box_center.tolist(),
        "weights_initial": dict(zip(FEATURES, template.cost.weights.tolist(), strict=True)),
        "weights": dict(zip(FEATURES, fit.weights.tolist(), strict=True)),
        "learn_status": fit.status.name,
        "learn_iterations": fit.iterations,
        "train_loss": float(np.sum(fit.demo_losses)),
        "learned_target_error": float(np.mean(reached)),
        "learned_plans_converged": int(np.sum(converged)),
        "seconds": 0.0,
    }
    for method in METHODS:
        rmse = [_rmse(p, d) / scale for p, d in zip(predictions[method], held_out, strict=True)]
        final = [
            np.linalg.norm(p[-1] - d[-1]) / scale
            for p, d in zip(predictions[method], held_out, strict=True)
        ]
        metrics[method] = {
            "rmse": float(np.mean(rmse)),
            "final": float(np.mean(final)),
            "rmse_per_demo": [float(x) for x in rmse],
            "final_per_demo": [float(x) for x in final],
        }
    metrics["seconds"] = time.perf_counter() - start_time
    return {"metrics": metrics, "held_out": held_out, "train": train_paths, **predictions}


def place(p: np.ndarray, box_center: np.ndarray, placement: dict) -> np.ndarray:
    """``center + scale * Rz(yaw) (p - box_center)`` for positions (K, 3)."""
    yaw = np.deg2rad(placement["yaw_deg"])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(placement["center"]) + placement["scale"] * (p - box_center) @ R.T


def on_grid(p: np.ndarray, T: int) -> np.ndarray:
    """Positions (K, 3) resampled linearly in normalised time to T + 1 knots."""
    s, knots = np.linspace(0.0, 1.0, p.shape[0]), np.linspace(0.0, 1.0, T + 1)
    return np.column_stack([np.interp(knots, s, column) for column in p.T])


def minimum_jerk_line(start: np.ndarray, goal: np.ndarray, T: int) -> np.ndarray:
    """The straight line start -> goal with the minimum-jerk profile (Flash & Hogan 1985)."""
    tau = np.linspace(0.0, 1.0, T + 1)[:, None]
    return start + (10 * tau**3 - 15 * tau**4 + 6 * tau**5) * (goal - start)


def faded_mean(train_paths: list, start: np.ndarray) -> np.ndarray:
    """The mean training path moved to start at ``start``, the offset fading out.

    The offset fades along the minimum-jerk profile, so the path still ends at the mean
    training end point.
    """
    mean = np.mean(train_paths, axis=0)
    fade = 1.0 - minimum_jerk_line(np.zeros(1), np.ones(1), mean.shape[0] - 1)
    return mean + fade * (start - mean[0])


def start_state(robot, position: np.ndarray) -> np.ndarray:
    """The state at rest whose frame is at ``position`` (inverse kinematics from ``q0``)."""
    ik = inverse_kinematics(robot.model, robot.frame, position, robot.q0)
    if ik.max_error > IK_TOL:
        raise ValidationError(
            f"start {position} is out of reach of {robot.name!r} (error {ik.max_error:.3g} m > "
            f"{IK_TOL} m); change [placement] scale or center"
        )
    return np.concatenate((ik.q[0], np.zeros(robot.nv)))


def joint_trajectory(robot, path: np.ndarray, x0: np.ndarray, dt: float) -> Trajectory:
    """A joint trajectory through ``path`` (T + 1, 3) from ``x0``: IK, finite-difference v."""
    ik = inverse_kinematics(robot.model, robot.frame, path, x0[: robot.nq], q_ref=robot.q0)
    if ik.max_error > IK_TOL:
        raise ValidationError(
            f"a demo path leaves the reach of {robot.name!r} (error {ik.max_error:.3g} m); "
            "change [placement] scale or center"
        )
    v = np.gradient(ik.q, dt, axis=0)
    v[0] = 0.0
    xs = np.concatenate((ik.q, v), axis=1)
    xs[0] = x0
    return Trajectory(xs, np.zeros((path.shape[0] - 1, robot.nu)))


def reaching_template(robot, dynamics, train_paths, target, T: int, weights: dict) -> Problem:
    """The template problem: features :data:`FEATURES` with the initial weights, from rest."""
    knots = sorted({min(T, max(1, round(phase * T))) for phase in weights["via_phases"]})
    model, frame = robot.model, robot.frame
    features = [
        FramePosition(model, frame, target, terminal=True, name="goal"),
        KnotPositions(model, frame, np.mean(train_paths, axis=0), knots, name="via"),
        JointAcceleration(dynamics, name="acceleration"),
        JointVelocity(dynamics.space, name="velocity"),
        JointVelocity(dynamics.space, terminal=True, name="rest"),
        ControlEffort(robot.nu, ndx=dynamics.space.ndx, name="effort"),
    ]
    cost = LinearCost(features, [weights[f] for f in FEATURES])
    return Problem(dynamics, cost, np.concatenate((robot.q0, np.zeros(robot.nv))), T)


def with_goal(cost: LinearCost, robot, goal: np.ndarray) -> LinearCost:
    """The cost with the terminal frame-position feature moved to ``goal``."""
    features = list(cost.features.features)
    features[0] = FramePosition(robot.model, robot.frame, goal, terminal=True, name="goal")
    return LinearCost(features, cost.weights)


class KnotPositions:
    """Via points: ``0.5 sum_k ||p(q_k) - pd_k||^2`` of a frame at keyframes ``k``.

    (``TaskSpaceLoss`` with ``knots`` is the same function, but inside a ``LinearCost`` its
    values ask the shared kinematics for Jacobians, which a values-only evaluation lacks.)

    Args:
        model: Pinocchio model.
        frame: Frame name.
        targets: ``pd`` (T + 1, 3), m; rows outside ``knots`` are ignored.
        knots: Keyframe indices (1..T).
        name: Feature name.
    """

    def __init__(self, model, frame, targets, knots, *, name: str) -> None:
        self.model, self.data = model, model.createData()
        self.frame_id = model.getFrameId(frame)
        self.targets, self.knots = np.asarray(targets, dtype=float), np.asarray(knots)
        self.name = name

    def _residuals(self, xs, jacobians: bool):
        model, data, nq = self.model, self.data, self.model.nq
        r, J = [], []
        for k in self.knots:
            q = xs[k, :nq]
            pin.framesForwardKinematics(model, data, q)
            r.append(data.oMf[self.frame_id].translation - self.targets[k])
            if jacobians:
                frame = pin.LOCAL_WORLD_ALIGNED
                J.append(pin.computeFrameJacobian(model, data, q, self.frame_id, frame)[:3])
        return r, J

    def values(self, xs, us, cache=None):
        """Per-knot values (T + 1,), zero outside the keyframes."""
        out = np.zeros(xs.shape[0])
        out[self.knots] = [0.5 * e @ e for e in self._residuals(xs, False)[0]]
        return out

    def derivatives(self, xs, us, cache=None):
        """Gradient and Gauss-Newton Hessian ``J'J`` at the keyframes."""
        nv = self.model.nv
        out = CostDerivatives.zeros(us.shape[0], 2 * nv, us.shape[1])
        for k, e, J in zip(self.knots, *self._residuals(xs, True), strict=True):
            out.lx[k, :nv] = J.T @ e
            out.lxx[k, :nv, :nv] = J.T @ J
        return out


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def _update(config: dict, overrides: dict, where: str) -> None:
    """Updates ``config`` in place, nested tables included; unknown keys are errors."""
    for key, value in overrides.items():
        if key not in config:
            raise ValidationError(
                f"{where}: unknown key {key!r}; allowed keys: {', '.join(sorted(config))}"
            )
        if isinstance(config[key], dict) and key != "quick":
            if not isinstance(value, dict):
                raise ValidationError(f"{where}: key {key!r} must be a table")
            _update(config[key], value, f"{where} [{key}]")
        else:
            config[key] = value


def _print_table(results: dict) -> None:
    print("held-out demos: task-space RMSE / final-point error (mm, demonstration units)")
    print(
        f"{'task':<15}{'train':>6}{'test':>5}{'T':>5}"
        + "".join(
            f"{m:>18}"
            for m in ("learned", "initial weights", "min-jerk line", "nearest", "faded mean")
        )
    )
    for task, r in results.items():
        m = r["metrics"]
        cells = "".join(
            f"{1e3 * m[k]['rmse']:>10.1f} /{1e3 * m[k]['final']:>5.1f}" for k in METHODS
        )
        print(f"{task:<15}{len(m['train']):>6}{len(m['held_out']):>5}{m['horizon']:>5}{cells}")
    for task, r in results.items():
        m = r["metrics"]
        w = ", ".join(f"{k} {v:.3g}" for k, v in m["weights"].items())
        print(f"  {task}: learned weights {w} ({m['learn_status']}, {m['seconds']:.0f} s)")


def _plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(4.5 * len(results), 4.5))
    styles = {
        "learned": ("C0", "-"),
        "line": ("C1", "--"),
        "nearest": ("C2", ":"),
        "mean": ("C3", "-."),
    }
    for k, (task, r) in enumerate(results.items()):
        ax = fig.add_subplot(1, len(results), k + 1, projection="3d")
        for p in r["train"]:
            ax.plot(*p.T, color="0.8", lw=0.8)
        for j, demo in enumerate(r["held_out"]):
            ax.plot(*demo.T, "k", lw=1.5, label="held-out demo" if j == 0 else None)
            for method, (color, ls) in styles.items():
                label = method if j == 0 else None
                ax.plot(*r[method][j].T, color=color, ls=ls, lw=1.2, label=label)
        ax.set(title=task, xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")  # robot frame
    fig.axes[0].legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def _replay(robot, results: dict, dt: float, path: Path) -> None:
    from ioc.viz.meshcat import replay  # never imports meshcat itself: replay() does

    task, r = next(iter(results.items()))
    plan = r["plan"]
    demo = joint_trajectory(robot, r["held_out"][0], plan[0], dt)
    try:
        replay(robot, [demo, plan], dt=dt, html=path)
    except ImportError as error:
        print(f"no HTML replay: {error}")
        return
    print(f"wrote {path} ({task}: held-out demo by inverse kinematics, and the learned plan)")


if __name__ == "__main__":
    main()
