"""Learned costs that generalize: recorded arm motions, planned from new starts to new ends.

The ds-opt demonstrations (GPL-3.0, read at run time from the shared data folder, never shipped
with ``ioc``): five 3-D tasks of a KUKA LWR guided by hand (end-effector paths, 11-21 demos
each) and four 2-D shapes drawn with a mouse (3-6 demos each). Every task is planned on a point
mass by default; with ``arm = true`` the 3-D tasks are planned on the Panda with gravity
compensated (its end effector placed on the demos by inverse kinematics), where the arm's
posture and torque features join the cost. Every motion is time-normalised to the horizon of
its fold (the median duration of the training demos at the planner's ``dt``).

Every method gets the held-out demo's start and end point. The learned cost plans from them:
its features take their parameters from the task, not from a recorded path (goal, arrival at
rest, joint acceleration -- fixed weight, it sets the scale --, joint velocity, posture and
torque on the arm; the time-scaled progress along the start-goal line in three phase windows;
the deviation from the straight line; the lift over it, as two features of heights 0 and
``lift`` whose weights set the learned height; the approach line through the goal; in the
leave-one-demo-out, the timing and shape relative to the start and goal, as pairs of chord
profiles (progress along the chord, excursion across it, in units of its length) with opposite
bumps at ``bumps`` phases, whose weights set the learned timing and shape; and, where
the training demos agree on a point in mid-motion, a via region there). The cost-free
baselines move the training demos to the same ends: the nearest demo (by start) shifted,
anchored (both offsets blended in time) or similarity-transformed, the mean demo (the faded
mean) anchored or similarity-transformed, the time-warped mean (DTW barycenter) anchored,
DMP (Ijspeert et al. 2013) and ProMP conditioning (Paraschos et al. 2013), and the
minimum-jerk line. Direct loss minimisation learns the weights on the training demos only.
With ``oracle = true`` each fold also fits the weights on its held-out demos themselves and plans
them (the ``oracle`` column): what the features can do with weights that have seen the demos
they are scored on, an optimistic ceiling; below the baselines it means the features are too
weak, above them that the learned weights do not carry over to the held-out demos. With
``joint = true`` the ``joint`` column fits the training and held-out demos together (one weight
vector for all: an in-sample ceiling). With ``via_even = N`` the via regions are N points evenly
along the training demos' DTW barycenter (a shape copied from the training path: not a
task-general feature). With ``demo_timing = true`` the progress features follow the training
demos' mean progress along their chords instead of the minimum-jerk timing (4 held-out demos per
set: learned RMSE 2.7% lower on the median ds-opt set, none won; no change on the letters); in
the leave-one-task-out the other tasks' demos set that timing (4 held-out demos per set, seeds
0-2: learned RMSE 0.5-1.7% lower on the median ds-opt set, 0, 2 and 1 of 9 won against 0, 2
and 0 without it; 3.0% lower on the median letter, 3 of 13 won instead of 1).

Development: PbDlib's handwritten letters (``tasks = ["letter_A", ...]``, 2-D, 10-16 demos
each) run like the 2-D sets; try a change of the cost or the learner on them, then let the nine
ds-opt sets report it.

Protocols: leave-one-demo-out over every demo of a task (the via regions and the approach
direction are estimated from all the training demos of the fold, the baselines' copies; with
``warm_start`` each fold's fit starts from the previous fold's learned weights, a fit that may
have seen this fold's held-out demo: only its starting point, the fit then runs on this fold's
demos to its own tolerance; on two cube-pick folds the learned RMSE moved by 0.5% with the
looser learner tolerance, at a third of the time), and leave-one-task-out: weights learned on
``task_demos`` demos of each other task of the same dimension plan every demo of the held-out
task from its start to its goal, with the task-general features only (approach from above in
3-D); the baselines then copy the other tasks' demos. A task that records the same motion as the
held-out one (:func:`same_motion`: the sink and both via-point sets start and end at the same
points and follow one path) is not another task: it is left out with it. The weights fitted on
the other tasks overfit them (on 2-4 of 9 sets, seeds 0-2, they plan the held-out task worse
than the initial weights), so the leave-one-task-out regularises them, with a strength picked on
the training tasks alone (:func:`choose_transfer`: an inner leave-one-task-out among them, each
inner fold learning on the others and planning its held-out task's training demos): the learned
weights are the fit's after ``k`` of its steps (``task_stop``, early stopping), optionally with
their log-weights shrunk toward the initial ones, ``log w = (1 - a) log w0 + a log w_k``
(``task_shrink``); the ``fitted`` column plans the fit as it is. Measured on the nine sets,
seeds 0-2 (held-out RMSE, against the fit as it is): early stopping (k among 1, 2, 3, 4, 6, 8
and all) raises the median gain over the initial weights from 5%, 5%, 5% to 11%, 9%, 11%, and
the sets won from 0, 1, 0 to 1, 1, 1 of 9 (the messy snake; the regularised weights plan better
than the fitted ones on 7, 6 and 6 of 9: 5-19% better on the sink and both via points, 1-2%
worse on the L-shape, 8% worse on the cube pick with seed 2); shrinkage alone (a among 0, 0.25,
0.5, 0.75 and 1, seed 0) gives 0 of 9 and 0% (the held-out RMSE is not monotone along the
shrinkage path: often worse midway than at either end); both together 1 of 9 and 6%. The inner
folds take the leave-one-task-out from 26 s to 68 s. On letters A-F (development, seed 0) the
inner folds pick 6, 8 or all steps, at least as many as the fits make: their learned plans are
the fitted ones.
Errors are in the units of
the recordings (mm for the 3-D tasks).

Before anything else each 3-D recording has its one gap closed: every 3-D demo jumps by 3-17
cm between two samples (a pause in the recording, 9-144 times the median step); the gap is
bridged by a cubic Hermite segment through the recorded positions and velocities at its ends,
at their mean speed (``gap_factor = 0`` keeps the jumps).

    python demos/kinesthetic_arm_ioc.py [--quick] [--config FILE] [--seed S] [--out DIR]
        [--plot] [--display]

``--quick``: one 2-D task (3 demos, leave-one-demo-out) in a few seconds. The full table (the
default configuration, 100 fits) takes about 35 minutes of CPU on one core (22-28 s per 3-D
fold, measured on its first six sets). ``--out`` writes ``metrics.json`` (and ``partial.json``
after each set), ``--plot`` ``kinesthetic_arm.png`` (each task's first held-out demo against
every method), ``--display`` the HTML replay of one 3-D plan.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import sys
import time
import tomllib
import zlib
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin

import robots
from ioc import (
    DMP,
    FDDP,
    ApproachLine,
    ChordProfile,
    ControlEffort,
    DirectLossMinimization,
    FramePosition,
    GoalProgress,
    JointAcceleration,
    JointVelocity,
    Lift,
    LinearCost,
    LineDeviation,
    MultibodyDynamics,
    Posture,
    Problem,
    ProMP,
    TaskSpaceLoss,
    Trajectory,
    TrajectoryLoss,
    ViaRegion,
    dtw,
    dtw_barycenter,
)
from ioc.costs import frame_positions
from ioc.data.importers import load_ds_opt, load_pbdlib_letter, shared_data_dir
from ioc.data.kinematic import inverse_kinematics
from ioc.errors import ValidationError
from ioc.files import write_json
from ioc.learn import anchor, shift, similarity
from ioc.learn.primitives import minimum_jerk

TASKS_3D = ["3D-cube-pick", "3D_Cshape_top", "3D_sink", "3D_viapoint_1", "3D_viapoint_2"]
TASKS_2D = ["2D_Ashape", "2D_Lshape", "2D_messy-snake", "2D_multi-behavior"]
LETTERS = [f"letter_{c}" for c in "ABCDEFGHIJKLM"]
"""The development tasks: PbDlib's handwritten letters (2-D, 10-16 demos each), for trying a
change of the cost or the learner before the ds-opt sets report it (``tasks = LETTERS``)."""
DEFAULTS = {
    # smallest first: an interrupted full run has the most sets (the sets are independent)
    "tasks": [
        *TASKS_2D,
        "3D_sink",
        "3D_Cshape_top",
        "3D-cube-pick",
        "3D_viapoint_2",
        "3D_viapoint_1",
    ],
    "protocols": ["demo", "task"],
    "dt": 0.1,
    "folds": 0,
    "max_train": 8,
    "task_demos": 4,
    "same_motion": 2.0,
    "warm_start": True,
    "oracle": False,
    "joint": False,
    "arm": False,
    "gap_factor": 8.0,
    "task_shrink": [1.0],
    "task_stop": [1, 2, 3, 4, 6, 8, 0],
    "placement_3d": {"scale": 0.6, "yaw_deg": 180.0, "center": [0.45, 0.0, 0.4]},
    "placement_2d": {"scale": 0.1},
    "features": {
        "goal": 100.0,
        "rest": 1.0,
        "acceleration": 0.01,
        "velocity": 0.01,
        "posture": 0.01,
        "effort": 0.001,
        "progress": 1.0,
        "straight": 1.0,
        "lift": 1.0,
        "timing": 1.0,
        "normal": 1.0,
        "side": 1.0,
        "approach": 10.0,
        "via": 10.0,
    },
    "geometry": {
        "lift": 0.2,
        "bumps": 3,
        "bump_height": 0.5,
        "approach_from": 0.7,
        "via_max": 2,
        "via_spread": 0.5,
        "via_width": 0.1,
        "via_even": 0,
        "demo_timing": False,
    },
    "solver": {"max_iter": 100, "tol": 1e-8},
    "learner": {"max_iter": 60, "tol": 1e-4},
    "quick": {
        "tasks": ["2D_Lshape"],
        "protocols": ["demo"],
        "learner": {"max_iter": 15, "tol": 1e-6},
    },
}
"""The configuration; equal to ``demos/configs/kinesthetic_arm.toml``."""
FIXED = "acceleration"
"""The feature whose weight stays at its initial value (the scale of a cost is not learnable)."""
PROGRESS_WINDOWS = ((0.0, 1 / 3), (1 / 3, 2 / 3), (2 / 3, 1.0))
"""Phase windows of the three progress features: the learned weights shape the timing."""
BASELINES = (
    "line",
    "nearest_shift",
    "nearest_anchor",
    "nearest_similar",
    "mean_anchor",
    "mean_similar",
    "warped_anchor",
    "dmp",
    "promp",
)
METHODS = ("learned", "initial", *BASELINES)
ORACLE = "oracle"
"""With ``oracle = true``: the plans of the weights fitted on the held-out demos themselves, the
best the cost's features can do with any weights the learner finds (a ceiling, not a method)."""
JOINT = "joint"
"""With ``joint = true``: the plans of the weights fitted on the learner's demos and the held-out
ones together, what one weight vector does on all of them (an in-sample ceiling, between the
learned plans and the oracle's: near the learned plans, the features cannot fit the held-out
demo and the training demos at once; near the oracle, the training demos alone do not pin the
weights down)."""
CEILINGS = (ORACLE, JOINT)
FITTED = "fitted"
"""In the leave-one-task-out: the plans of the weights as fitted, before the regulariser
(``task_shrink``, ``task_stop``) made them the learned weights."""
IK_TOL = 1e-3
"""Largest inverse-kinematics error (m) accepted for a start or a demo path."""
UP = np.array([0.0, 0.0, 1.0])


def main(argv: list[str] | None = None) -> dict:
    """Runs the story; returns its summary numbers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one 2-D task, a few seconds")
    parser.add_argument("--config", type=Path, default=None, help="TOML file (see DEFAULTS)")
    parser.add_argument("--seed", type=int, default=0, help="subsampling of demos (if any)")
    parser.add_argument("--out", type=Path, default=None, help="folder of the written files")
    parser.add_argument("--plot", action="store_true", help="held-out demos vs methods (PNG)")
    parser.add_argument("--display", action="store_true", help="HTML replay (needs meshcat)")
    args = parser.parse_args(argv)
    config = load_config(args.config, quick=args.quick)
    shared = shared_data_dir()
    files = {n: _task_file(shared, n) for n in config["tasks"]} if shared is not None else {}
    if shared is None or not all(f.is_file() for f in files.values()):
        print("kinesthetic_arm_ioc: no ds_opt_demos or pbdlib_2Dletters folder in the shared "
              "data (set IOC_SHARED_DATA); skipped")  # fmt: skip
        return {"skipped": True}

    start = time.perf_counter()
    tasks = {name: prepare(path, config) for name, path in files.items()}
    results = {"demo": {}, "task": {}}
    for name, task in tasks.items():
        if "demo" in config["protocols"]:
            results["demo"][name] = leave_one_demo_out(task, config, args.seed)
            _progress("leave-one-demo-out", name, results, start, args.out)
        if "task" in config["protocols"]:
            others = [t for n, t in tasks.items() if n != name and t.dim == task.dim]
            others = [t for t in others if not same_motion(task, t, config["same_motion"])]
            if others:
                results["task"][name] = leave_one_task_out(task, others, config, args.seed)
                _progress("leave-one-task-out", name, results, start, args.out)
    summary = {
        "skipped": False,
        "config": config,
        "seed": args.seed,
        "units": "the recordings' (m for the 3-D tasks, GUI units for the 2-D ones)",
        "protocols": {p: {n: r["metrics"] for n, r in res.items()} for p, res in results.items()},
        "bars": bars(results),
        "seconds": time.perf_counter() - start,
    }
    print_table(summary)
    out = args.out if args.out is not None else Path(".")
    if args.out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "metrics.json", summary)
        print(f"wrote {out / 'metrics.json'}")
    if args.plot:
        out.mkdir(parents=True, exist_ok=True)
        _plot(results, out / "kinesthetic_arm.png")
    if args.display:
        _replay(results, config, out / "replay.html")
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
    overrides = config.pop("quick")
    if quick:
        _update(config, overrides, "[quick]")
    shrink = config["task_shrink"]
    if not shrink or not all(
        isinstance(a, (int, float)) and not isinstance(a, bool) and 0 <= a <= 1 for a in shrink
    ):
        raise ValidationError(f"task_shrink must be numbers in [0, 1], at least one; got {shrink}")
    config["task_shrink"] = [float(a) for a in shrink]
    stop = config["task_stop"]
    if not stop or not all(isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in stop):
        raise ValidationError(f"task_stop must be integers >= 0, at least one; got {stop}")
    unknown = set(config["protocols"]) - {"demo", "task"}
    if unknown:
        raise ValidationError(f"protocols must be 'demo' and/or 'task'; got {sorted(unknown)}")
    for name in config["tasks"]:
        if name not in TASKS_3D + TASKS_2D + LETTERS:
            raise ValidationError(
                f"unknown task {name!r}; known: {', '.join(DEFAULTS['tasks'])}, and the "
                f"development letters {LETTERS[0]} .. {LETTERS[-1]}"
            )
    return config


# -- the recordings ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Task:
    """One ds-opt task placed in the workspace of its robot."""

    name: str
    dim: int
    """2 or 3: the dimension of the recordings."""
    paths: tuple
    """Placed positions (K_i, 3) per demo, at the recording's step (gaps closed), m."""
    durations: np.ndarray
    """Durations (s) of the demos (gaps closed)."""
    scale: float
    """Robot metres per recording unit."""
    names: tuple


def _task_file(shared: Path, name: str) -> Path:
    """The file of a task in the shared data folder."""
    if name in LETTERS:
        return shared / "pbdlib_2Dletters" / f"{name.removeprefix('letter_')}.mat"
    return shared / "ds_opt_demos" / f"{name}.mat"


def prepare(path: Path, config: dict) -> Task:
    """Loads a ds-opt (or letter) file, closes each 3-D demo's recording gap, places it."""
    if path.parent.name == "pbdlib_2Dletters":
        demos = load_pbdlib_letter(path)
        name = f"letter_{path.stem}"
    else:
        demos = load_ds_opt(path, point_mass=True)  # positions q and velocities v, any dimension
        name = path.stem
    dim = demos[0].q.shape[1]
    closed = [
        close_gap(d.q, d.v, demos.dt, config["gap_factor"] if dim == 3 else 0.0) for d in demos
    ]
    points = np.concatenate(closed)
    box = 0.5 * (points.min(axis=0) + points.max(axis=0))
    if dim == 3:
        placement = config["placement_3d"]
        yaw = np.deg2rad(placement["yaw_deg"])
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        offset = np.asarray(placement["center"], dtype=float)
    else:
        placement = config["placement_2d"]
        R, offset = np.eye(3), np.zeros(3)
        closed = [np.column_stack((p, np.zeros(len(p)))) for p in closed]
        box = np.append(box, 0.0)
    scale = float(placement["scale"])
    paths = tuple(offset + scale * (p - box) @ R.T for p in closed)
    durations = np.array([demos.dt * (len(p) - 1) for p in paths])
    return Task(name, dim, paths, durations, scale, tuple(d.name for d in demos))


def close_gap(p: np.ndarray, v: np.ndarray, dt: float, factor: float) -> np.ndarray:
    """Bridges the largest step of a recording when it is ``factor`` times the median step.

    The bridge is the cubic Hermite segment between the two samples with their recorded
    velocities, its duration the jump over their mean speed, sampled at ``dt``.

    Args:
        p: Positions (K, d).
        v: Recorded velocities (K, d).
        dt: Sampling step (s).
        factor: Threshold on the step, relative to the median step (0: never bridge).

    Returns:
        The positions with the bridge inserted (K', d).
    """
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    k = int(steps.argmax())
    if factor <= 0 or steps[k] < factor * np.median(steps):
        return p
    speed = max(0.5 * (np.linalg.norm(v[k]) + np.linalg.norm(v[k + 1])), 1e-9)
    n = max(2, round(steps[k] / speed / dt))
    duration = n * dt
    s = np.linspace(0.0, 1.0, n + 1)[1:-1, None]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s  # the Hermite basis
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    bridge = h00 * p[k] + h10 * duration * v[k] + h01 * p[k + 1] + h11 * duration * v[k + 1]
    return np.vstack((p[: k + 1], bridge, p[k + 1 :]))


def on_grid(p: np.ndarray, T: int) -> np.ndarray:
    """Positions (K, 3) resampled linearly in normalised time to T + 1 knots."""
    s, knots = np.linspace(0.0, 1.0, p.shape[0]), np.linspace(0.0, 1.0, T + 1)
    return np.column_stack([np.interp(knots, s, column) for column in p.T])


# -- the robots --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Body:
    """The robot that plans a task: the gravity-compensated Panda or the 2-D point mass."""

    robot: object
    dynamics: MultibodyDynamics
    arm: bool
    """An arm (inverse kinematics, posture and torque features) or the point mass."""

    def start_state(self, position: np.ndarray) -> np.ndarray:
        """The state at rest with the frame at ``position``."""
        robot = self.robot
        if not self.arm:
            return np.concatenate((position[: robot.nq], np.zeros(robot.nv)))
        ik = inverse_kinematics(robot.model, robot.frame, position, robot.q0)
        if ik.max_error > IK_TOL:
            raise ValidationError(
                f"start {position} is out of reach of {robot.name!r} (error {ik.max_error:.3g} "
                "m); change [placement_3d]"
            )
        return np.concatenate((ik.q[0], np.zeros(robot.nv)))

    def trajectory(self, path: np.ndarray) -> Trajectory:
        """A state trajectory through ``path`` (T + 1, 3) from rest (the learner's demo)."""
        robot, dt = self.robot, self.dynamics.dt
        x0 = self.start_state(path[0])
        if self.arm:
            ik = inverse_kinematics(robot.model, robot.frame, path, x0[: robot.nq], q_ref=robot.q0)
            if ik.max_error > IK_TOL:
                raise ValidationError(f"a demo leaves the reach of {robot.name!r}")
            q = ik.q
        else:
            q = path[:, : robot.nq]
        v = np.gradient(q, dt, axis=0)
        xs = np.concatenate((q, v), axis=1)
        xs[0] = x0
        return Trajectory(xs, np.zeros((path.shape[0] - 1, robot.nu)))

    def loss(self, problem: Problem, demo: Trajectory):
        """The learner's loss: squared distances of the frame positions to the demo's."""
        robot = self.robot
        if self.arm:
            return TaskSpaceLoss(robot.model, robot.frame, self.positions(demo.xs))
        weights = np.concatenate((np.ones(robot.nv), np.zeros(robot.nv)))  # q is the position
        return TrajectoryLoss(problem.dynamics.space, demo.xs, state_weights=weights)

    def positions(self, xs: np.ndarray) -> np.ndarray:
        """Frame positions (T + 1, 3) of a state trajectory."""
        return frame_positions(self.robot.model, self.robot.frame, xs)


@cache
def body(dim: int, dt: float, arm: bool = True) -> Body:
    """The Panda (3-D tasks, unless ``arm`` is False) or the point mass, dynamics at ``dt``."""
    if dim == 2 or not arm:
        robot = robots.load("point_mass", dim=dim)
    else:
        robot = robots.load("panda")
        model = robot.model.copy()
        model.gravity = pin.Motion.Zero()  # kinesthetic teaching runs gravity compensation
        robot = dataclasses.replace(robot, model=model)
    return Body(robot, MultibodyDynamics.from_robot(robot, dt), dim == 3 and arm)


# -- the cost ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Geometry:
    """Cost parameters beyond the start and goal: approach, via regions, lift, chord profiles."""

    approach: np.ndarray | None
    """Unit approach direction at the goal, or None (no approach feature)."""
    vias: tuple = ()
    """``(center (3,), (begin, end))`` of each via region."""
    lift: float = 0.0
    """Height (m) of the high lift feature; 0: no lift features (2-D)."""
    axes: tuple = ("along", "side")
    """Axes of the chord profiles: ``side`` is the in-plane normal of the 2-D tasks."""
    bumps: int = 0
    """Phases of the bumps of the chord profiles (0: none)."""
    bump_height: float = 0.5
    """Height (fraction of the chord) of each profile's bump, either way."""
    approach_from: float = 0.7
    """Phase from which the approach feature is active."""
    timing: np.ndarray | None = None
    """Reference progress of the progress features at even phases (the training demos' mean
    progress along their own chords), or None: the minimum-jerk timing."""


def estimate_geometry(paths: list, dim: int, config: dict) -> Geometry:
    """Approach direction and via regions of a task from its training paths (T + 1, 3).

    The approach direction is the mean direction from each path's position at phase
    ``approach_from`` to its end. A via region is where the training paths agree in mid-motion:
    aligned by dynamic time warping to their DTW barycenter, their spread (RMS distance to the
    barycenter) at each barycenter sample between 15% and 85% of it has local minima where they
    come together (strictly below the spread just before); those below ``via_spread`` times the
    largest spread, at most ``via_max`` (the narrowest, 20% of the barycenter apart), are via
    regions, centred on the barycenter and active within ``via_width`` of the mean phase at
    which the paths pass there.
    """
    geo = config["geometry"]
    T = paths[0].shape[0] - 1
    k = round(geo["approach_from"] * T)
    direction = np.mean([_unit(p[-1] - p[k]) for p in paths], axis=0)
    center = dtw_barycenter(paths)
    L = center.shape[0]
    squares, counts, phases = np.zeros(L), np.zeros(L), np.zeros(L)
    for p in paths:
        alignment = dtw(p, center)
        squares += np.bincount(
            alignment.index_b,
            np.sum((p[alignment.index_a] - center[alignment.index_b]) ** 2, axis=1),
            minlength=L,
        )
        counts += np.bincount(alignment.index_b, minlength=L)
        phases += np.bincount(alignment.index_b, alignment.index_a / T, minlength=L)
    spread, phase = np.sqrt(squares / counts), phases / counts
    inner = [
        j
        for j in range(max(1, round(0.15 * L)), min(L - 1, round(0.85 * L)))
        if spread[j] < spread[j - 1]
        and spread[j] <= spread[j + 1]
        and spread[j] < geo["via_spread"] * spread.max()
    ]
    chosen: list[int] = []
    for j in sorted(inner, key=lambda j: spread[j]):
        if len(chosen) < geo["via_max"] and all(abs(j - c) >= 0.2 * L for c in chosen):
            chosen.append(j)
    n = geo["via_even"]
    if n:
        chosen = [round(k * (L - 1) / (n + 1)) for k in range(1, n + 1)]
    w = geo["via_width"]
    vias = tuple(
        (center[j], (max(0.0, phase[j] - w), min(1.0, phase[j] + w))) for j in sorted(chosen)
    )
    lift = geo["lift"] if dim == 3 else 0.0
    return Geometry(
        _unit(direction), vias, lift, approach_from=geo["approach_from"],
        timing=_mean_timing(paths, geo), **_profiles(dim, geo),
    )  # fmt: skip


def _mean_timing(paths, geo: dict) -> np.ndarray | None:
    """The progress features' timing: ``paths``' mean progress along their chords, or None.

    None (the minimum-jerk timing) unless ``demo_timing``; ``paths`` are on one grid.
    """
    if not (geo["demo_timing"] and len(paths)):
        return None
    return np.mean([_progress_along(p) for p in paths], axis=0)


def _progress_along(path: np.ndarray) -> np.ndarray:
    """The fraction of the start-goal distance covered at each sample, along the chord."""
    chord = path[-1] - path[0]
    return (path - path[0]) @ chord / (chord @ chord)


def general_geometry(dim: int, config: dict, paths: list = ()) -> Geometry:
    """The task-general parameters of the leave-one-task-out: approach from above in 3-D.

    No chord profiles: they carry a task's own timing and shape, and the ds-opt tasks differ in
    both (the chord-frame mean of the other tasks' demos is further from a held-out task's
    demos than the minimum-jerk line on 7 of 9 sets; learned on the other tasks, the profiles
    made the held-out plans 15% worse than the initial weights on the median set). With
    ``demo_timing`` the progress features follow the mean progress along their chords of
    ``paths`` (the other tasks' demos, on one grid), else the minimum-jerk timing.
    """
    geo = config["geometry"]
    timing = _mean_timing(paths, geo)
    if dim == 3:
        return Geometry(UP, lift=geo["lift"], approach_from=geo["approach_from"], timing=timing)
    return Geometry(None, timing=timing)


def _profiles(dim: int, geo: dict) -> dict:
    """The chord profiles' axes, bump count and height (:class:`Geometry` fields)."""
    axes = ("along", "normal", "side") if dim == 3 else ("along", "side")
    return {"axes": axes, "bumps": geo["bumps"], "bump_height": geo["bump_height"]}


def cost_for(bod: Body, start, goal, geometry: Geometry, weights: dict) -> LinearCost:
    """The features of a motion from ``start`` to ``goal`` (module docstring) and their weights."""
    robot, dynamics, space = bod.robot, bod.dynamics, bod.dynamics.space
    model, frame = robot.model, robot.frame
    # On the point mass (1 kg, no gravity) the force is the acceleration: the same feature at a
    # fraction of the cost of the generic one.
    acceleration = (
        JointAcceleration(dynamics, name="acceleration")
        if bod.arm
        else ControlEffort(robot.nu, ndx=space.ndx, name="acceleration")
    )
    features = [
        FramePosition(model, frame, goal, terminal=True, name="goal"),
        JointVelocity(space, terminal=True, name="rest"),
        acceleration,
        JointVelocity(space, name="velocity"),
    ]
    if bod.arm:
        features += [
            Posture(space, robot.q0, name="posture"),
            ControlEffort(robot.nu, ndx=space.ndx, name="effort"),
        ]
    for i, window in enumerate(PROGRESS_WINDOWS):
        features.append(GoalProgress(
            model, frame, start, goal, window=window, timing=geometry.timing, name=f"progress{i}"
        ))  # fmt: skip
    features.append(LineDeviation(model, frame, start, goal, name="straight"))
    if geometry.lift > 0:
        for height, label in ((0.0, "low"), (geometry.lift, "high")):
            features.append(Lift(model, frame, start, goal, height=height, name=f"lift_{label}"))
    width = 1.0 / (geometry.bumps + 1)  # neighbours overlap by half: the bumps sum to 1
    for axis in geometry.axes:
        for j in range(geometry.bumps):
            for sign, label in ((1.0, "plus"), (-1.0, "minus")):
                height = sign * geometry.bump_height
                name = f"{'timing' if axis == 'along' else axis}{j}_{label}"
                kw = {"axis": axis, "height": height, "center": (j + 1) * width, "width": width}
                features.append(ChordProfile(model, frame, start, goal, **kw, name=name))
    if geometry.approach is not None:
        window = (geometry.approach_from, 1.0)
        features.append(
            ApproachLine(model, frame, goal, geometry.approach, window=window, name="approach")
        )
    for i, (center, window) in enumerate(geometry.vias):
        features.append(ViaRegion(model, frame, center, window=window, name=f"via{i}"))
    return LinearCost(features, [weights[_family(f.name)] for f in features])


def _family(name: str) -> str:
    """The initial-weight key of a feature name: ``timing2_plus`` -> ``timing``."""
    return name.split("_")[0].rstrip("0123456789")


@dataclasses.dataclass(frozen=True)
class TaskTemplate(Problem):
    """A template whose features take each demonstration's own start and end point.

    The learner builds every demonstration's problem with :meth:`for_demonstration`; this one
    also rebuilds its cost from the demonstration's end points (same names and weights).
    """

    body: Body | None = None
    geometry: Geometry | None = None
    weights: dict | None = None
    """Initial weights by feature family (``[features]``)."""
    costs: dict = dataclasses.field(default_factory=dict, compare=False, repr=False)
    """The costs built so far, by end points: the learner rebuilds every demonstration's
    problem at each of its evaluations, and the features (with their cached phase grids) depend
    on the end points only."""

    def task_cost(self, start: np.ndarray, goal: np.ndarray) -> LinearCost:
        """The features of the motion from ``start`` to ``goal``, with the initial weights."""
        key = (start.tobytes(), goal.tobytes())
        if key not in self.costs:
            self.costs[key] = cost_for(self.body, start, goal, self.geometry, self.weights)
        return self.costs[key]

    def for_demonstration(self, demo) -> Problem:
        """The problem of the demo: its start, horizon, and the features of its end points."""
        problem = super().for_demonstration(demo)
        start, goal = self.body.positions(demo.xs[[0, -1]])
        cost = self.task_cost(start, goal).with_weights(self.cost.weights)
        return Problem(problem.dynamics, cost, problem.x0, problem.horizon, problem.u_bounds)


def template(bod: Body, geometry: Geometry, weights: dict, demo: Trajectory) -> TaskTemplate:
    """The learner's template, with the features of the first demonstration's end points."""
    start, goal = bod.positions(demo.xs[[0, -1]])
    cost = cost_for(bod, start, goal, geometry, weights)
    return TaskTemplate(
        bod.dynamics, cost, demo.xs[0], len(demo), body=bod, geometry=geometry, weights=weights
    )


# -- the protocols -----------------------------------------------------------------------------


def leave_one_demo_out(task: Task, config: dict, seed: int) -> dict:
    """Every demo (or ``folds`` of them) held out in turn; the others learn and are copied.

    The learner sees ``max_train`` of the other demos (seeded; all when 0), the baselines copy
    all of them; the horizon is the median duration of the learner's demos.
    """
    rng = np.random.default_rng([seed, zlib.crc32(task.name.encode())])
    held = np.arange(len(task.paths))
    if config["folds"]:
        held = np.sort(rng.permutation(held)[: config["folds"]])
    folds, warm = [], None
    for i in held:
        others = [j for j in range(len(task.paths)) if j != i]
        learn = others
        if config["max_train"]:
            learn = sorted(rng.permutation(others)[: config["max_train"]].tolist())
        T = horizon(task.durations[learn], config["dt"])
        learn_paths = [on_grid(task.paths[j], T) for j in learn]
        copies = [on_grid(task.paths[j], T) for j in others]
        geometry = estimate_geometry(copies, task.dim, config)  # from every training demo
        test = on_grid(task.paths[i], T)
        fold = run_fold(task, [test], learn_paths, copies, geometry, config, warm)
        folds.append(fold)
        if config["warm_start"]:
            warm = dict(zip(fold["features"], fold["fit"].weights, strict=True))
    return summarize(task, folds, [task.names[i] for i in held])


def leave_one_task_out(task: Task, others: list, config: dict, seed: int) -> dict:
    """Weights learned on ``task_demos`` demos of each other task plan this task's demos.

    Each training demo keeps its own task's horizon; the held-out task is planned over the
    median duration of all the other tasks' demos (nothing of it but its ends is given). The
    baselines copy the same training demos, resampled to that horizon. The learned weights are
    the fit regularised as :func:`choose_transfer` picks on the training tasks alone.
    """
    rng = np.random.default_rng([seed, zlib.crc32(task.name.encode()), 1])
    chosen = {o.name: rng.permutation(len(o.paths))[: config["task_demos"]] for o in others}
    held = np.arange(len(task.paths))
    if config["folds"]:
        held = np.sort(rng.permutation(held)[: config["folds"]])
    T, learn_paths, copies = _task_paths(others, chosen, config)
    tests = [on_grid(task.paths[i], T) for i in held]
    transfer, scores = choose_transfer(others, chosen, config)
    geometry = general_geometry(task.dim, config, copies)
    fold = run_fold(task, tests, learn_paths, copies, geometry, config, transfer=transfer)
    result = summarize(task, [fold], [task.names[i] for i in held])
    result["metrics"]["trained_on"] = [o.name for o in others]
    result["metrics"]["transfer"] = {
        "shrink": transfer[0], "stop": transfer[1], "candidates": transfers(config),
        "inner": scores,
    }  # fmt: skip
    return result


def _task_paths(tasks: list, chosen: dict, config: dict) -> tuple:
    """The horizon of ``tasks``' demos, the learner's paths and the baselines' copies.

    Of the demos ``chosen[task name]``: the learner's on their task's own horizon, the copies on
    the common one.
    """
    T = horizon(np.concatenate([t.durations for t in tasks]), config["dt"])
    learn_paths, copies = [], []
    for t in tasks:
        own = horizon(t.durations, config["dt"])
        learn_paths += [on_grid(t.paths[j], own) for j in chosen[t.name]]
        copies += [on_grid(t.paths[j], T) for j in chosen[t.name]]
    return T, learn_paths, copies


def inner_folds(tasks: list, factor: float) -> list:
    """The leave-one-task-out among ``tasks``: (held-out task, the tasks that learn) pairs.

    As in the outer protocol, a task recording the same motion as the held-out one
    (:func:`same_motion`) is left out with it; a task with no other left has no fold.
    """
    folds = []
    for held in tasks:
        train = [t for t in tasks if t is not held and not same_motion(held, t, factor)]
        if train:
            folds.append((held, train))
    return folds


def transfers(config: dict) -> list:
    """The candidate regularisers of the leave-one-task-out: (shrinkage, stop) pairs.

    Every ``task_shrink`` strength with every ``task_stop`` iteration count (:func:`regularised`).
    """
    return [(a, k) for a in config["task_shrink"] for k in config["task_stop"]]


def regularised(fit, initial, transfer: tuple) -> np.ndarray:
    """The weights of ``fit`` after ``k`` of its steps (0: all), shrunk at strength ``a``.

    ``transfer = (a, k)``: the weights ``fit.history[k]`` (``history[0]`` is the fit's start,
    the initial weights; its last entry if it made fewer steps) are shrunk toward ``initial``
    by :func:`shrunk` (``a = 1``: not at all).
    """
    a, k = transfer
    weights = fit.weights if k == 0 else fit.history[min(k, len(fit.history) - 1)].weights
    return shrunk(initial, weights, a)


def choose_transfer(tasks: list, chosen: dict, config: dict) -> tuple[tuple, dict]:
    """The regulariser among :func:`transfers`, by a leave-one-task-out of ``tasks`` alone.

    ``tasks`` are the training tasks only, with the demos ``chosen`` of each (the outer fold's
    training demos): each inner fold (:func:`inner_folds`) learns on its training tasks and
    plans its held-out task's demos with the weights of every candidate. The candidate of the
    lowest mean log-RMSE over the inner folds is chosen (the first of equals); with one
    candidate, or no inner fold, the last. Returns it and the inner folds'
    RMSE per candidate (recording units, by held-out task).
    """
    candidates = transfers(config)
    scores: dict = {}
    if len(candidates) > 1:
        for held, train in inner_folds(tasks, config["same_motion"]):
            T, learn_paths, copies = _task_paths(train, chosen, config)
            geometry = general_geometry(held.dim, config, copies)
            _, tmpl, _, fit = _fit(held.dim, learn_paths, geometry, config)
            tests = [on_grid(held.paths[j], T) for j in chosen[held.name]]
            scores[held.name] = [
                float(np.mean([
                    _rmse(tmpl.body.positions(_plan(tmpl, p[0], p[-1], T, w, config).xs), p)
                    for p in tests
                ])) / held.scale
                for w in (regularised(fit, tmpl.cost.weights, t) for t in candidates)
            ]  # fmt: skip
    if not scores:
        return candidates[-1], scores
    logs = np.mean(np.log(list(scores.values())), axis=0)
    return candidates[int(np.argmin(logs))], scores


def same_motion(a: Task, b: Task, factor: float) -> bool:
    """Whether two tasks record one motion: their demos are as close as each task's own.

    Closeness is the mean RMSE between demos on a common normalised time grid; ``a`` and ``b``
    are one motion when the mean between them is below ``factor`` times the smaller of the two
    means within them (0: never). The ds-opt sink and both via-point sets are one motion (same
    start, goal and path within 1.5 times their own spread; other pairs are 3 times apart or
    more): holding out one of them while training on the others holds out no task.
    """
    if factor <= 0:
        return False
    grids = [[on_grid(p, 50) for p in t.paths] for t in (a, b)]

    def spread(x: list, y: list) -> float:
        return float(np.mean([_rmse(p, q) for p in x for q in y if p is not q]))

    within = min(spread(grids[0], grids[0]), spread(grids[1], grids[1]))
    return spread(grids[0], grids[1]) < factor * within


def horizon(durations: np.ndarray, dt: float) -> int:
    """The number of steps of the median duration."""
    return max(2, round(float(np.median(durations)) / dt))


def run_fold(task, tests, learn_paths, copies, geometry, config, warm=None, transfer=None) -> dict:
    """Learns on ``learn_paths``, predicts every test path from its ends by every method.

    Args:
        task: The task of the test paths.
        tests: Held-out paths (T + 1, 3) on the fold's grid.
        learn_paths: The learner's demos, paths (T_i + 1, 3) on their own grids.
        copies: The baselines' demos, paths (T + 1, 3) on the fold's grid.
        geometry: Task parameters of the cost.
        config: The configuration.
        warm: Weights by feature name the fit starts from (the features it lacks start from
            ``[features]``), or None: all from ``[features]``. The ``initial`` plans keep those.
        transfer: The regulariser (shrinkage, stop) of the learned weights (:func:`regularised`),
            or None: the fitted weights. With one, the fitted weights also plan, as ``fitted``.
    """
    T = tests[0].shape[0] - 1
    learner, tmpl, fit_from, fit = _fit(task.dim, learn_paths, geometry, config, warm)
    bod, initial = tmpl.body, tmpl.cost.weights
    planned = [("learned", fit.weights), ("initial", initial)]
    if transfer is not None:
        planned[0] = ("learned", regularised(fit, initial, transfer))
        planned.append((FITTED, fit.weights))
    held = [bod.trajectory(p) for p in tests]
    for ceiling, fitted in ((ORACLE, held), (JOINT, [*map(bod.trajectory, learn_paths), *held])):
        if config[ceiling]:
            planned.append((ceiling, learner.fit(fitted, fit_from).weights))
    dmp = DMP().fit(copies, config["dt"])
    promp = ProMP().fit(copies)
    warped = on_grid(dtw_barycenter(copies), T)
    predictions = {m: [] for m in (*METHODS, *[m for m, _ in planned[2:]])}
    converged = []
    for path in tests:
        s, g = path[0], path[-1]
        for method, w in planned:
            plan = _plan(tmpl, s, g, T, w, config)
            predictions[method].append(bod.positions(plan.xs))
            if method == "learned":
                converged.append(plan.success)
        for method, p in baselines(copies, s, g, dmp, promp, warped).items():
            predictions[method].append(p)
    return {
        "tests": tests,
        "predictions": predictions,
        "fit": fit,
        "convergence": convergence(fit, learn_paths, bod, task.scale),
        "converged": converged,
        "features": tmpl.cost.names,
        "initial": initial,
        "train": copies,
        "geometry": geometry,
    }


def _fit(dim: int, learn_paths: list, geometry: Geometry, config: dict, warm=None) -> tuple:
    """The learner, its template, the template the fit starts from, and the fit.

    The template has the initial weights ``[features]``, the one the fit starts from ``warm``'s
    (see :func:`run_fold`); the fit is on ``learn_paths``.
    """
    bod = body(dim, config["dt"], config["arm"])
    demos = [bod.trajectory(p) for p in learn_paths]
    tmpl = template(bod, geometry, config["features"], demos[0])
    # The demos are recorded paths without torques: their controls are placeholders (zeros)
    # and their velocities finite differences, so they are off the dynamics by construction,
    # not by noise. Hence no start refinement: every start is known exactly (at rest on the
    # recorded start, as the held-out plans start), and refining it (what the learner does by
    # default for demos off their dynamics) fits the training demos by moving their starts
    # instead of by the weights. And no inverse-KKT initialisation: it reads optimality from
    # the demonstrated controls, which are not there. The fit starts from [features]. No
    # restart either: the plans of a cost of a few task features miss recorded paths far above
    # the demos' noise at any weights (the model's limit, not a wrong basin), so a restart
    # would run on every fold, from inverse-KKT estimates of those missing controls.
    learner = DirectLossMinimization(
        FDDP(**config["solver"]), loss=bod.loss, fixed=FIXED, refine_starts=False, init=None,
        restart=None, **config["learner"],
    )  # fmt: skip
    fit_from = tmpl
    if warm is not None:
        w0 = [warm.get(n, w) for n, w in zip(tmpl.cost.names, tmpl.cost.weights, strict=True)]
        fit_from = dataclasses.replace(tmpl, cost=tmpl.cost.with_weights(w0))
    return learner, tmpl, fit_from, learner.fit(demos, fit_from)


def _plan(tmpl: TaskTemplate, s: np.ndarray, g: np.ndarray, T: int, weights, config: dict):
    """The plan (a solver result) of the cost ``weights`` from ``s`` to ``g`` in ``T`` steps."""
    bod = tmpl.body
    cost = tmpl.task_cost(s, g).with_weights(weights)
    return FDDP(**config["solver"]).solve(Problem(bod.dynamics, cost, bod.start_state(s), T))


def shrunk(initial, fitted, strength: float) -> np.ndarray:
    """The weights ``initial^(1 - a) * fitted^a``: the log-weights shrunk toward the initial ones.

    ``a = strength``: 1 gives the fitted weights, 0 the initial ones, both exactly.
    """
    initial, fitted = np.asarray(initial, float), np.asarray(fitted, float)
    return initial ** (1.0 - strength) * fitted**strength


def convergence(fit, paths: list, bod: Body, scale: float) -> dict:
    """Why a fit stopped, in numbers (``why``): the last relative change of its loss, and more.

    The more: its plans' miss of the training demos (RMSE, recording units) against their
    spread (their RMSE to their mean path, on the normalised time grid of the first): a miss
    above the spread is a fit the features cannot close, however long it runs.
    """
    losses = [h.loss for h in fit.history]
    change = abs(losses[-1] - losses[-2]) / max(abs(losses[-2]), 1e-300) if len(losses) > 1 else 0.0
    miss = spread = float("nan")
    if len(fit.plans) == len(paths):
        pairs = zip(fit.plans, paths, strict=True)
        miss = float(np.mean([_rmse(bod.positions(t.xs), p) for t, p in pairs]))
        grid = [on_grid(p, paths[0].shape[0] - 1) for p in paths]
        mean = np.mean(grid, axis=0)
        spread = float(np.mean([_rmse(p, mean) for p in grid]))
    stop = "converged" if fit.status.name == "CONVERGED" else fit.status.name.lower()
    why = (
        f"{stop} after {fit.iterations} iterations, last change in loss {change:.1e}; "
        f"training miss {miss / scale:.3g} against the demos' spread {spread / scale:.3g}"
    )
    return {"last_change": change, "train_miss": miss / scale, "train_spread": spread / scale,
            "why": why}  # fmt: skip


def baselines(copies, s, g, dmp, promp, warped) -> dict:
    """The cost-free predictions of the motion from ``s`` to ``g`` (module docstring)."""
    T = copies[0].shape[0] - 1
    nearest = min(copies, key=lambda p: np.linalg.norm(p[0] - s))
    mean = np.mean(copies, axis=0)
    return {
        "line": s + minimum_jerk(T)[:, None] * (g - s),
        "nearest_shift": shift(nearest, s),
        "nearest_anchor": anchor(nearest, s, g),
        "nearest_similar": _similar(nearest, s, g),
        "mean_anchor": anchor(mean, s, g),
        "mean_similar": _similar(mean, s, g),
        "warped_anchor": anchor(warped, s, g),
        "dmp": dmp.rollout(s, g),
        "promp": promp.condition([0, T], [s, g]).path(),
    }


def _similar(path, s, g):
    """The similarity of the paths' own plane: in-plane for the 2-D tasks (z = 0)."""
    if np.allclose(path[:, 2], 0.0) and s[2] == 0.0 and g[2] == 0.0:
        return np.column_stack((similarity(path[:, :2], s[:2], g[:2]), np.zeros(len(path))))
    return similarity(path, s, g)


def summarize(task: Task, folds: list, held_names: list) -> dict:
    """Per-method RMSE and final-point error (recording units) and the fits' outcomes.

    ``rmse_along`` is the RMS of the error's component along the held-out demo's chord: the
    part of the RMSE that timing explains (the rest is shape, across the chord).
    """
    methods = list(folds[0]["predictions"])
    errors = {m: [] for m in methods}
    finals = {m: [] for m in methods}
    alongs = {m: [] for m in methods}
    for fold in folds:
        for m in methods:
            for p, d in zip(fold["predictions"][m], fold["tests"], strict=True):
                errors[m].append(_rmse(p, d) / task.scale)
                finals[m].append(float(np.linalg.norm(p[-1] - d[-1])) / task.scale)
                along = (p - d) @ _unit(d[-1] - d[0])
                alongs[m].append(float(np.sqrt(np.mean(along**2))) / task.scale)
    fits = [f["fit"] for f in folds]
    metrics = {
        "held_out": held_names,
        "horizon": [int(f["tests"][0].shape[0] - 1) for f in folds],
        "rmse": {m: float(np.mean(v)) for m, v in errors.items()},
        "final": {m: float(np.mean(v)) for m, v in finals.items()},
        "rmse_along": {m: float(np.mean(v)) for m, v in alongs.items()},
        "rmse_per_demo": errors,
        "best_baseline": min(BASELINES, key=lambda m: np.mean(errors[m])),
        "fits": [
            {
                "status": f.status.name,
                "message": f.message,
                "iterations": f.iterations,
                **folds[k]["convergence"],
                "weights": dict(zip(folds[k]["features"], f.weights.tolist(), strict=True)),
            }
            for k, f in enumerate(fits)
        ],
        "plans_converged": int(sum(sum(f["converged"]) for f in folds)),
        "plans": int(sum(len(f["converged"]) for f in folds)),
        "vias": [len(f["geometry"].vias) for f in folds],
    }
    return {"metrics": metrics, "first": folds[0], "scale": task.scale, "dim": task.dim}


def bars(results: dict) -> dict:
    """The issue's bars: sets where the learned plans beat every baseline; learning's gain."""
    out = {}
    for protocol, res in results.items():
        rmse = {name: r["metrics"]["rmse"] for name, r in res.items()}
        best = {name: r["metrics"]["best_baseline"] for name, r in res.items()}
        wins = [name for name, e in rmse.items() if e["learned"] < e[best[name]]]
        gains = [1 - e["learned"] / e["initial"] for e in rmse.values()]
        out[protocol] = {
            "sets": len(res),
            "learned_beats_every_baseline": wins,
            "median_gain_over_initial": float(np.median(gains)) if gains else None,
        }
    return out


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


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
            config[key] = _typed(value, config[key], f"{where}: key {key!r}")


def _typed(value, default, where: str):
    """``value`` if it has the type of ``default`` (bool, int, float, str, list).

    An int where a float is expected becomes a float; any other mismatch is an error naming
    both.
    """
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, type(default))
    if not ok:
        raise ValidationError(
            f"{where} must be {type(default).__name__} (like {default!r}); got {value!r}"
        )
    return value


def _progress(protocol: str, name: str, results: dict, start: float, out: Path | None) -> None:
    """Prints the set's line; with ``out``, writes the sets so far to ``partial.json``."""
    m = results["demo" if protocol == "leave-one-demo-out" else "task"][name]["metrics"]
    print(
        f"{protocol} {name}: learned {m['rmse']['learned']:.4g}, best baseline "
        f"{m['best_baseline']} {m['rmse'][m['best_baseline']]:.4g} "
        f"({time.perf_counter() - start:.0f} s)",
        flush=True,
    )
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        done = {p: {n: r["metrics"] for n, r in res.items()} for p, res in results.items()}
        write_json(out / "partial.json", {"protocols": done, "bars": bars(results)})


def print_table(summary: dict) -> None:
    """The table of the closing note: held-out RMSE per set and protocol."""
    for protocol, tasks in summary["protocols"].items():
        if not tasks:
            continue
        title = {"demo": "leave-one-demo-out", "task": "leave-one-task-out"}[protocol]
        ceilings = [c for c in (FITTED, *CEILINGS) if all(c in m["rmse"] for m in tasks.values())]
        print(f"\n{title}: held-out RMSE (recording units x 1000: mm for 3-D)")
        print(
            f"{'task':<19}{'n':>3}{'learned':>9}{'initial':>9}{'best baseline':>26}"
            f"{'line':>8}{'dmp':>8}{'promp':>8}{''.join(f'{c:>8}' for c in ceilings)}  fits"
        )
        for name, m in tasks.items():
            r = {k: 1e3 * v for k, v in m["rmse"].items()}
            best = m["best_baseline"]
            statuses = {}
            for f in m["fits"]:
                statuses[f["status"]] = statuses.get(f["status"], 0) + 1
            fits = ", ".join(f"{v} {k}" for k, v in statuses.items())
            if "transfer" in m:
                fits += f", shrink {m['transfer']['shrink']:g}, stop {m['transfer']['stop']}"
            print(
                f"{name:<19}{len(m['held_out']):>3}{r['learned']:>9.1f}{r['initial']:>9.1f}"
                f"{best:>17} {r[best]:>8.1f}{r['line']:>8.1f}{r['dmp']:>8.1f}"
                f"{r['promp']:>8.1f}{''.join(f'{r[c]:>8.1f}' for c in ceilings)}  {fits}"
            )
        bar = summary["bars"][protocol]
        print(
            f"learned beats every baseline on {len(bar['learned_beats_every_baseline'])} of "
            f"{bar['sets']}; median gain over the initial weights "
            f"{100 * bar['median_gain_over_initial']:.0f}%"
        )


def _plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [(p, n, r) for p, res in results.items() for n, r in res.items()]
    fig, axes = plt.subplots(len(runs), 1, figsize=(7, 3.2 * len(runs)), squeeze=False)
    for ax, (protocol, name, r) in zip(axes[:, 0], runs, strict=True):
        first = r["first"]
        demo = first["tests"][0]
        # The plane of the largest spread of the held-out demo.
        _, _, vt = np.linalg.svd(demo - demo.mean(axis=0), full_matrices=False)
        basis = vt[:2].T
        for p in first["train"]:
            ax.plot(*(p @ basis).T, color="0.85", lw=0.7)
        for k, method in enumerate(METHODS):
            ls = "-" if method in ("learned", "initial") else "--"
            ax.plot(
                *(first["predictions"][method][0] @ basis).T,
                ls,
                lw=1.0,
                color=f"C{k}",
                label=method,
            )
        ax.plot(*(demo @ basis).T, "k", lw=2.0, label="held-out demo")
        ax.set_title(f"{name} ({protocol} held out)", fontsize=9)
        ax.set_aspect("equal")
    axes[0, 0].legend(fontsize=6, ncol=3, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    print(f"wrote {path}")


def _replay(results: dict, config: dict, path: Path) -> None:
    from ioc.viz.meshcat import replay  # never imports meshcat itself: replay() does

    arm = [(n, r) for n, r in results["demo"].items() if r["dim"] == 3]
    if not arm:
        print("no 3-D task: no replay")
        return
    name, r = arm[0]
    bod = body(3, config["dt"])
    demo = bod.trajectory(r["first"]["tests"][0])
    plan = bod.trajectory(r["first"]["predictions"]["learned"][0])
    try:
        replay(bod.robot, [demo, plan], dt=config["dt"], html=path)
    except ImportError as error:
        print(f"no HTML replay: {error}")
        return
    print(f"wrote {path} ({name}: held-out demo and learned plan, by inverse kinematics)")


if __name__ == "__main__":
    try:
        main()
    except (ValidationError, OSError, tomllib.TOMLDecodeError) as error:
        print(f"kinesthetic_arm_ioc: error: {error}", file=sys.stderr)
        sys.exit(2)
