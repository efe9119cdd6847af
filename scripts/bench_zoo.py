"""The zoo: seeded random IOC problems that nobody tuned a learner for, fitted as a user would.

Issue 13, item 8 (DESIGN.md section 6, "IOC on unseen problems"). Every problem is a
configuration (the dictionary a TOML file gives) written to ``truth/<name>.toml``; its
demonstrations come from ``ioc generate``; every fit is ``ioc fit fit.toml --method M``, where
``fit.toml`` is the same configuration with neutral weights (1, except the fixed weight at its
true value), with ``ioc``'s default solver and learner settings. So the zoo measures what a user
gets, and every problem can be rerun by hand from its folder.

**Problems.** Problem ``i`` of a split belongs to the family ``FAMILIES[i % 6]``: ``ur5``,
``panda``, ``kinova``, ``planar_arm`` without gravity and with g = 9.81 (2 to 4 links) and
``cartpole``. Drawn from ``numpy.random.default_rng([salt, seed, attempt])`` with
``seed = SPLITS[split] + i``:

- the start at rest near the robot's reference posture, the time step and horizon;
- a target in the reachable workspace: the frame position (and orientation) of a random
  configuration;
- 3 to 8 features of ``ioc.costs.registry`` (see ``FEATURES``): always the terminal frame
  position and ``control_effort``, the fixed weight (last, so that every learner's default
  ``fixed = -1`` is it); a ``sphere_obstacle`` in 60 % of the problems, placed on the optimal
  path of the first demonstration without the obstacle (generated once without it) at a random
  knot, its centre off the path by half its radius;
- true weights ``importance / magnitude``: the importance log-uniform over four decades
  (``IMPORTANCE``), the magnitude the feature's count on a nominal motion (a minimum-jerk motion
  from the start to the target configuration, or holding the start, whichever is larger), so that
  every feature can matter;
- 3 to 8 demonstrations from starts spread by 0.05 to 0.4 rad (``ioc generate --spread``),
  with the noise levels 0, 0.01 and 0.03 drawn from the same seed (same starts).

A draw whose solves do not converge, whose clean demonstrations move more than ``MAX_STEP``
in one time step, or do not identify the weights (``ioc.identifiability``: a feature without
effect, or a separation below ``SEPARATION_MIN``), is redrawn with the next ``attempt``; every
rejection and its reason is recorded. The problems depend only on (split, salt, index): not on
``--learners``, ``--noise``, ``--problems`` or any learner setting. ``zoo_fingerprint`` (the
true configurations) and ``demos_fingerprint`` (the demonstrations at the noise levels run) in
``results.json`` tell whether two runs saw the same zoo. ``--resume`` keeps a finished fit (and
a built problem) only if the code (``code_fingerprint``: the sources of ``ioc`` and ``robots``),
its configuration and its demonstrations are unchanged.

**Splits.** ``dev`` (seeds 0 ..) is for tuning learners; ``test`` (seeds 1,000,000 ..) is what
the lead reports; ``--salt S`` draws a fresh zoo of the same distribution nobody has seen.
``--draw K`` (K > 0) keeps the problems, their starts and their clean motions, and draws the
noise again (``ioc.app.generate.add_noise`` from ``default_rng([demo_seed, K])``): over several
draws a learner's recoveries measure the estimator, not one draw of the noise. ``--draws N``
runs draws 0 .. N-1 (``--out``/``drawK``) and writes ``draws.{md,json}``: the recoveries in each
draw, their mean rate (all problems, and the determined ones) and each problem's share of the
draws recovered, beside the chance of an efficient estimator.
``--quick`` draws a few small problems from a third range (two-link arms, short horizons);
``--split speed`` issue 13's timing problem (UR5, dt 0.02, T 60, six features, five
demonstrations at noise 0.01; DLM by default), whose median time is the speed measure.

**Scores.** A fit recovers the weights when the relative error ``|s w - w*| / |w*| <= 2 %``,
``s = w*_fixed / w_fixed`` (weights are defined up to scale). For each learner and noise level:
the recovery rate, the median error, the median and total wall time of ``ioc fit``, and the
statuses (``silent`` counts the fits that report ``converged`` with no doubt in ``doubts`` but
did not recover the weights: wrong and not saying so).
The relative error is dominated by the largest weights, in whatever units the features have; the
``cost error`` weighs each weight's error by its feature's count on the clean demonstrations
(the share of the demonstrations' cost the learned weights misattribute) and is reported beside.
A learner that reports standard errors (DLM, ``fit.json``'s ``standard_errors``) also gets the
standard error of its relative error (``std_error``), whether its error is within three of them
(``within_3se``: the calibration of the standard errors), and the count of the fits that
recovered the weights *or* are within three standard errors with no "plans miss the
demonstrations" doubt (``recovered_or_noise``: what the noise lets any estimator do; in a wrong
basin the misfit inflates the standard errors, so they say nothing), beside the strict count,
which it never replaces.
Before any fit, each noisy level of a problem gets the precision of an efficient estimator at
the true weights (``precision``: :meth:`ioc.learn.DirectLossMinimization.precision` on the clean
demonstrations, the Cramer-Rao bound of the noise ``ioc generate`` adds, the starts estimated
too) and from it the chance that such an estimator recovers the weights (``recovery_chance``).
A cell's sum of chances (``efficient``) is what the noise lets any unbiased estimator do, to
first order; the problems with a chance of at least ``DETERMINED`` are the *determined* ones,
and ``recovered_determined`` counts the learner's recoveries among them.
A fit that raises is a row with status ``exception`` and the one-line message; with
``--timeout`` a fit still running is stopped and counted as ``timeout``.

    python scripts/bench_zoo.py --split dev --workers 2 --out results/zoo-dev
    python scripts/bench_zoo.py --split test --learners dlm maxent --noise 0.01
    python scripts/bench_zoo.py --quick --out /tmp/zoo
    python scripts/bench_zoo.py --split test --learners dlm --noise 0.01 --start truth
    python scripts/bench_zoo.py --split test --learners dlm --noise 0.01 --start truth --draws 10
    ioc fit results/zoo-dev/problems/dev-0007/fit.toml \\
        --demos results/zoo-dev/problems/dev-0007/demos_0.01.npz --method dlm --out fit.json

Outputs in ``--out``: ``results.json`` (settings, fingerprints, problems with their
identifiability reports and rejections, every fit, the summary), ``results.csv`` (one row per
fit), ``results.md`` (the tables), ``problems/<name>/`` (what a learner sees: ``fit.toml`` and
the demonstrations), ``truth/<name>.toml`` (the true configurations),
``fits/<name>/`` (every ``fit.json``) and ``cells/`` (finished fits, for ``--resume``).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import hashlib
import io
import json
import math
import multiprocessing
import os
import signal
import subprocess
import sys
import time
import tomllib
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
import pinocchio as pin

import ioc
import ioc.native
import robots
from ioc.app import cli
from ioc.app import config as config_module
from ioc.app.generate import add_noise
from ioc.costs import registry
from ioc.data import DemoSet
from ioc.files import write_json, write_text
from ioc.learn import DirectLossMinimization, identifiability
from ioc.learn import registry as learner_registry
from ioc.learn.fit import MISS_DOUBT
from ioc.solvers import quasi_static
from ioc.types import Trajectory

SPLITS = {"dev": 0, "test": 1_000_000, "quick": 2_000_000, "speed": 3_000_000}
"""First seed of each split; a split holds at most ``SPLIT_SIZE`` problems."""
SPLIT_SIZE = 1_000_000
NOISES = (0.0, 0.01, 0.03)
LEARNERS = ("dlm", "maxent", "max_margin", "inverse_kkt")
RECOVERY_TOL = 0.02
"""Relative weight error at or below which a fit recovers the weights."""
DETERMINED = 0.5
"""A problem's weights are *determined* at a noise level when an efficient estimator would
recover them with at least this chance (``recovery_chance``, :func:`_precision`)."""
IMPORTANCE = (-2.0, 2.0)
"""log10 range of the true weights relative to each feature's magnitude: four decades."""
SEPARATION_MIN = 1e-6
"""Smallest identifiability separation of a kept problem (the library's own threshold, frozen
here so that the zoo does not move with it)."""
MAX_STEP = 0.25
"""Largest motion of any coordinate in one time step on a kept problem's clean demonstrations
(rad or m): beyond it the time step does not resolve the motion (a light wrist spun up by the
optimizer at dt = 0.05 moves several radians per step), and noisy rollouts blow up."""
ATTEMPTS = 30
"""Draws per problem before it is given up (and reported as unbuilt)."""
OBSTACLE_PROBABILITY = 0.6
FIXED = "control"
"""Label of the fixed weight, always the last feature."""

ARM = {"dt": (0.03, 0.04, 0.05), "horizon": (20, 40), "start": 0.3, "target": 0.6}
PLANAR = {"dt": (0.05,), "horizon": (20, 40), "start": 0.4, "target": 0.8}
FAMILIES = {
    "ur5": {"robot": "ur5", **ARM},
    "panda": {"robot": "panda", **ARM},
    "kinova": {"robot": "kinova", **ARM, "dt": (0.02,)},  # its wrist needs the finer step
    "planar_arm": {"robot": "planar_arm", "links": (2, 4), "gravity": 0.0, **PLANAR},
    "planar_arm_gravity": {"robot": "planar_arm", "links": (2, 4), "gravity": 9.81, **PLANAR},
    "cartpole": {"robot": "cartpole", "dt": (0.05,), "horizon": (30, 50)},
}
QUICK = {"links": (2, 2), "horizon": (10, 15), "features": (3, 5), "demos": 3}
SPEED = {"dt": (0.02,), "horizon": (60, 60), "labels": ("goal", "velocity", "posture"),
         "demos": 5, "spread": 0.35}  # fmt: skip
SPLIT_FAMILIES = {
    "dev": FAMILIES,
    "test": FAMILIES,
    "quick": {
        "planar_arm": {**FAMILIES["planar_arm"], **QUICK},
        "planar_arm_gravity": {**FAMILIES["planar_arm_gravity"], **QUICK},
    },
    "speed": {"ur5": {**FAMILIES["ur5"], **SPEED}},
}
"""The families of each split. Beside the robot: ``dt`` choices, ``horizon``, ``links`` and
``features`` ranges (inclusive), the std of the start and target configurations around the
reference posture (rad), and optionally a fixed number of ``demos``, ``spread`` and feature
``labels`` (with an obstacle). ``speed`` is issue 13's timing problem: UR5, dt 0.02, T 60, six
features (running and terminal frame position, joint velocity, posture, obstacle, control), five
demonstrations spread by 0.35 rad."""

FEATURES = {
    # label: (registry name, terminal)
    "goal_terminal": ("frame_position", True),
    "goal": ("frame_position", False),
    "orientation_terminal": ("frame_orientation", True),
    "velocity": ("joint_velocity", False),
    "velocity_terminal": ("joint_velocity", True),
    "posture": ("posture", False),
    "state": ("state_regularization", False),
    "acceleration": ("joint_acceleration", False),
}
"""The optional features drawn from (besides the obstacle): ``state`` regularises towards the
start, ``posture`` towards the robot's reference configuration."""


class Rejected(Exception):
    """A draw that does not make a fair problem; the message says why."""


RING_AGAIN = 0.5
"""Seconds between the rings of a timeout that the fit did not stop at (:func:`_alarm`)."""


class FitTimeout(BaseException):
    """Raised by the alarm in a fit that runs past ``--timeout`` (no learner catches it)."""


# ---------------------------------------------------------------------------------------------
# Problems


def problem_seed(split: str, index: int) -> int:
    if not 0 <= index < SPLIT_SIZE:
        raise ValueError(f"problem index {index} out of range [0, {SPLIT_SIZE})")
    return SPLITS[split] + index


def build_problem(split, index: int, salt: int, noises, root: Path, code=None, reuse=False,
                  draw=0):  # fmt: skip
    """Draws problem ``index`` of ``split`` (redrawing unfair draws), writes its files.

    What a learner may see (``fit.toml``, the demonstrations) goes to ``root/problems/<name>/``,
    the true configuration to ``root/truth/<name>.toml``, and with ``code`` (a fingerprint of
    the library and of this script) the record to ``root/truth/<name>.json``. With ``reuse``, a
    problem built before by the same code is read back from there if its files are unchanged.
    ``draw`` > 0 replaces the noise ``ioc generate`` adds by draw ``draw`` of the same noise
    (:func:`_redraw`): the same problem, starts and clean motions.

    Returns:
        The problem's record: its draw, files, identifiability report and rejected draws; with
        ``"built": False`` when every attempt was rejected.
    """
    seed = problem_seed(split, index)
    families = SPLIT_FAMILIES[split]
    family = list(families)[index % len(families)]
    name = f"{split}-{index:04d}" + (f"-s{salt}" if salt else "")
    folder, truth = root / "problems" / name, root / "truth" / f"{name}.toml"
    folder.mkdir(parents=True, exist_ok=True)
    truth.parent.mkdir(parents=True, exist_ok=True)
    cache = root / "truth" / f"{name}.json"
    if reuse and code is not None and cache.exists():
        saved = json.loads(cache.read_text())
        p = saved["problem"]
        keys = {_key(noise) for noise in noises} | {"0"}
        if saved["code"] == code and (
            not p["built"] or keys <= set(p["files"]["demos"]) and _sha256(p) == p["sha256"]
        ):
            return p
    rejected = []
    for attempt in range(ATTEMPTS):
        rng = np.random.default_rng([salt, seed, attempt])
        try:
            record = _draw(families[family], rng, folder, truth)
        except Rejected as why:
            rejected.append({"attempt": attempt, "reason": str(why)})
            continue
        except Exception as error:  # a bug in a draw must not stop the zoo: report it
            rejected.append({"attempt": attempt, "reason": f"{type(error).__name__}: {error}"})
            continue
        for noise in noises:
            if noise:
                path = _demos_file(folder, noise, draw)
                if draw:
                    _redraw(record, noise, draw, path)
                else:
                    _generate(record["files"]["truth"], path, record, noise)
                record["files"]["demos"][_key(noise)] = str(path)
        record["draw"] = draw
        record["precision"] = {_key(noise): _precision(record, noise) for noise in noises if noise}
        record["sha256"] = _sha256(record)
        problem = {"name": name, "split": split, "index": index, "seed": seed, "salt": salt,
                   "family": family, "attempt": attempt, "built": True, "rejected": rejected,
                   **record}  # fmt: skip
        break
    else:
        problem = {"name": name, "split": split, "index": index, "seed": seed, "salt": salt,
                   "family": family, "built": False, "rejected": rejected}  # fmt: skip
    if code is not None:
        write_json(cache, {"code": code, "problem": problem})
    return problem


def _draw(family: dict, rng: np.random.Generator, folder: Path, truth: Path) -> dict:
    """One draw of a problem of ``family``; raises :class:`Rejected` if it is not fair."""
    robot_options = {}
    if family["robot"] == "planar_arm":
        low, high = family["links"]
        robot_options = {"n_links": int(rng.integers(low, high + 1)),
                         "gravity": family["gravity"]}  # fmt: skip
    robot = robots.load(family["robot"], **robot_options)
    dt = float(rng.choice(family["dt"]))
    horizon = int(rng.integers(family["horizon"][0], family["horizon"][1] + 1))
    q_start, q_target = _configurations(robot, family, rng)
    target = _placement(robot, q_target)
    low, high = family.get("features", (3, 8))
    n_features = int(rng.integers(low, high + 1))
    if "labels" in family:
        obstacle, chosen = True, list(family["labels"])
    else:
        obstacle = bool(rng.uniform() < OBSTACLE_PROBABILITY)
        optional = [k for k in FEATURES if k != "goal_terminal"]
        chosen = [str(k) for k in rng.choice(optional, n_features - 2 - obstacle, replace=False)]
    labels = ["goal_terminal", *chosen]
    labels = [labels[i] for i in rng.permutation(len(labels))]
    raw = {
        "robot": robot.name,
        **({"robot_options": robot_options} if robot_options else {}),
        "dt": dt,
        "horizon": horizon,
        "x0": {"q": _list(q_start)},
        "features": [_feature(label, robot, target, q_start) for label in labels]
        + [{"name": "control_effort", "label": FIXED, "weight": 1.0}],
    }
    importance = 10.0 ** rng.uniform(*IMPORTANCE, size=len(raw["features"]) + 1)
    magnitudes = _magnitudes(raw, robot, q_start, q_target)
    for spec, scale, size in zip(raw["features"], importance[:-1], magnitudes, strict=True):
        spec["weight"] = _round(scale / size)
    record = {
        "robot": robot.name, "robot_options": robot_options, "dt": dt, "horizon": horizon,
        "demos": family.get("demos") or int(rng.integers(3, 9)),
        "spread": family.get("spread") or _round(float(rng.uniform(0.05, 0.4))),
        "demo_seed": int(rng.integers(2**31)),
        "obstacle": None,
    }  # fmt: skip
    if obstacle:  # on the path of the first demonstration without it
        write_text(truth, toml(raw))
        free = truth.with_name(f"{truth.stem}_obstacle_free.npz")
        free = DemoSet.load(_generate(truth, free, record, 0.0))
        spec, record["obstacle"] = _obstacle(free[0].q, robot, rng)
        spec["weight"] = _round(importance[-1] / record["obstacle"]["magnitude"])
        raw["features"].insert(int(rng.integers(0, len(raw["features"]))), spec)
    fit_raw = json.loads(json.dumps(raw))
    for spec in fit_raw["features"]:
        if spec["label"] != FIXED:
            spec["weight"] = 1.0
    files = {"truth": str(truth), "fit": str(folder / "fit.toml")}
    write_text(files["truth"], toml(raw))
    write_text(files["fit"], toml(fit_raw))
    record.update(
        features=[s["label"] for s in raw["features"]],
        weights_true={s["label"]: s["weight"] for s in raw["features"]},
        weights_init={s["label"]: s["weight"] for s in fit_raw["features"]},
        files=files,
    )  # fmt: skip
    record["files"]["demos"] = {"0": _generate(truth, _demos_file(folder, 0.0), record, 0.0)}
    cfg = config_module.load(files["truth"])
    clean = DemoSet.load(record["files"]["demos"]["0"])
    step = max(float(np.abs(d.v).max()) for d in clean) * dt
    if step > MAX_STEP:
        raise Rejected(f"the demonstrations move {step:.2f} per step > {MAX_STEP:g} (rad or m)")
    counts = sum(cfg.problem.cost.counts(d.to_trajectory()) for d in clean)
    record["counts"] = dict(zip(record["features"], map(float, counts), strict=True))
    report = identifiability(clean, cfg.problem)
    record["identifiability"] = {
        "identifiable": not report.inactive and report.separation > SEPARATION_MIN,
        "separation": report.separation,
        "consistency": report.consistency,
        "inactive": list(report.inactive),
        "singular_values": [float(s) for s in report.singular_values],
    }
    if report.inactive:
        raise Rejected(f"features without effect on the demonstrations: {list(report.inactive)}")
    if not report.separation > SEPARATION_MIN:
        raise Rejected(f"separation {report.separation:.2e} <= {SEPARATION_MIN:g}")
    return record


def _precision(record: dict, noise: float) -> dict:
    """What the demonstrations at ``noise`` let an efficient estimator do: the chance that it
    recovers the weights (``recovery_chance``, of :data:`RECOVERY_TOL`) and the weights'
    relative standard errors, at the true weights from the clean demonstrations
    (:meth:`ioc.learn.DirectLossMinimization.precision`: the Cramer-Rao bound of the noise
    that ``ioc generate`` adds, the starts estimated too). Learner-independent: no fit runs.
    """
    cfg = config_module.load(record["files"]["truth"])
    clean = DemoSet.load(record["files"]["demos"]["0"])
    weights = np.array([record["weights_true"][k] for k in record["features"]])
    try:
        bound = DirectLossMinimization(cfg.solver).precision(clean, cfg.problem, weights, noise)
    except ValueError as error:
        return {"recovery_chance": None, "standard_errors": None, "error": _one_line(error)}
    errors = dict(zip(record["features"], map(_json, bound.standard_errors), strict=True))
    return {"recovery_chance": bound.recovery_chance(weights, RECOVERY_TOL),
            "standard_errors": errors}  # fmt: skip


def _configurations(robot, family: dict, rng) -> tuple[np.ndarray, np.ndarray]:
    """A start and a target configuration (q of size nq) for the family."""
    model = robot.model
    if robot.name == "cartpole":  # the pole hanging, the cart near the middle of the rail
        start = np.array([rng.uniform(-0.3, 0.3), np.pi + rng.uniform(-0.4, 0.4)])
        target = np.array([rng.uniform(-1.0, 1.0), np.pi + rng.uniform(-0.8, 0.8)])
        return start, target
    start = pin.integrate(model, robot.q0, family["start"] * rng.standard_normal(model.nv))
    target = pin.integrate(model, robot.q0, family["target"] * rng.standard_normal(model.nv))
    return start, target


def _placement(robot, q: np.ndarray) -> pin.SE3:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.model.getFrameId(robot.frame)].copy()


def _feature(label: str, robot, target: pin.SE3, q_start: np.ndarray) -> dict:
    name, terminal = FEATURES[label]
    params: dict = {"terminal": True} if terminal else {}
    if name == "frame_position":
        params["target"] = _list(target.translation)
    elif name == "frame_orientation":
        params["target"] = [_list(row) for row in target.rotation]
    elif name == "state_regularization":
        params["reference"] = _list(np.concatenate((q_start, np.zeros(robot.nv))))
    return {"name": name, "label": label, "params": params, "weight": 1.0}


def _magnitudes(raw: dict, robot, q_start: np.ndarray, q_target: np.ndarray) -> np.ndarray:
    """Each feature's count on a nominal motion: the larger of holding the start and of a
    minimum-jerk motion to the target configuration (controls by inverse dynamics); terminal
    features that vanish on both take the per-knot mean of their running twin on the motion."""
    cfg = config_module.parse(raw)
    problem, model = cfg.problem, robot.model
    T, dt = problem.horizon, problem.dynamics.dt
    rest = Trajectory(np.tile(problem.x0, (T + 1, 1)), quasi_static(problem))
    tau = np.linspace(0.0, 1.0, T + 1)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / (T * dt)
    dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / (T * dt) ** 2
    dq = pin.difference(model, q_start, q_target)
    data = model.createData()
    xs, us = [], []
    for t in range(T + 1):
        q = pin.integrate(model, q_start, s[t] * dq)
        v, a = ds[t] * dq, dds[t] * dq
        xs.append(np.concatenate((q, v)))
        torque = pin.rnea(model, data, q, v, a) + robot.damping * v
        us.append(np.linalg.lstsq(robot.actuation, torque, rcond=None)[0])
    motion = Trajectory(np.array(xs), np.array(us[:-1]))
    features = problem.cost.features
    sizes = np.maximum(features.counts(rest), features.counts(motion))
    for k, spec in enumerate(raw["features"]):
        params = spec.get("params", {})
        if sizes[k] < 1e-9 and params.get("terminal"):
            twin = registry.build(spec["name"], robot=cfg.robot, dynamics=problem.dynamics,
                                  **{**params, "terminal": False})  # fmt: skip
            sizes[k] = twin.values(motion.xs, motion.us).sum() / T
    return np.maximum(sizes, 1e-9)


def _obstacle(qs: np.ndarray, robot, rng) -> tuple[dict, dict]:
    """A sphere on the frame's path along configurations ``qs``, off it by half its radius.

    Raises:
        Rejected: If the frame hardly moves.
    """
    model, data = robot.model, robot.model.createData()
    frame = model.getFrameId(robot.frame)
    path = []
    for q in qs:
        pin.framesForwardKinematics(model, data, q)
        path.append(data.oMf[frame].translation.copy())
    path = np.array(path)
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    if length < 1e-2:
        raise Rejected(f"the frame moves {length:.1e} m without the obstacle: nothing to block")
    T = len(path) - 1
    t = int(rng.integers(int(0.3 * T), int(0.7 * T) + 1))
    radius = float(np.clip(rng.uniform(0.15, 0.3) * length, 0.02, 0.25))
    tangent = path[min(t + 1, T)] - path[max(t - 1, 0)]
    plane = np.ptp(path, axis=0) > 1e-9  # planar robots keep the obstacle in their plane
    normal = rng.standard_normal(3) * plane
    if np.linalg.norm(tangent) > 1e-12:
        tangent /= np.linalg.norm(tangent)
        normal -= (normal @ tangent) * tangent
    normal /= max(np.linalg.norm(normal), 1e-12)
    center = path[t] + 0.5 * radius * normal
    radius = _round(radius)
    spec = {"name": "sphere_obstacle", "label": "obstacle",
            "params": {"center": _list(center), "radius": radius}}  # fmt: skip
    magnitude = 0.5 * (0.5 * radius) ** 2 * (T / 5)  # half the radius deep for a fifth of T
    record = {"center": _list(center), "radius": radius, "knot": t, "magnitude": magnitude}
    return spec, record


def _generate(config: Path, out: Path, record: dict, noise: float) -> str:
    """``ioc generate CONFIG --starts M --spread S --noise N --seed D``; returns the file.

    Raises:
        Rejected: If ``ioc generate`` fails (a solve did not converge).
    """
    argv = ["generate", str(config), "--starts", str(record["demos"]),
            "--spread", repr(record["spread"]), "--noise", repr(noise),
            "--seed", str(record["demo_seed"]), "--out", str(out), "--quiet"]  # fmt: skip
    status, message = _run_cli(argv)
    if status != 0:
        raise Rejected(f"ioc generate (noise {noise:g}): {message}")
    return str(out)


def _redraw(record: dict, noise: float, draw: int, out: Path) -> None:
    """Writes the clean demonstrations with noise draw ``draw`` (``ioc generate``'s noise model,
    :func:`ioc.app.generate.add_noise`, from ``default_rng([demo_seed, draw])``) to ``out``.
    """
    cfg = config_module.load(record["files"]["truth"])
    clean = DemoSet.load(record["files"]["demos"]["0"])
    rng = np.random.default_rng([record["demo_seed"], draw])
    add_noise(clean, cfg.problem.dynamics.space, noise, rng).save(out)


def _demos_file(folder: Path, noise: float, draw: int = 0) -> Path:
    return folder / (f"demos_{_key(noise)}" + (f"_draw{draw}" if draw else "") + ".npz")


def _round(value: float) -> float:
    """Four significant digits: configurations a reader can copy."""
    return float(f"{value:.4g}")


def _list(values) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=float)]


def _key(noise: float) -> str:
    return f"{noise:g}"


# ---------------------------------------------------------------------------------------------
# Fits


def fit_command(method: str, fit_toml: str, demos: str, out: str, options=()) -> None:
    """One fit as a user runs it: ``ioc fit fit.toml --demos ... --method M [--option ...]``.

    Exit status 1 (the fit ran, but its ``fit.json`` says it is not to be trusted) is a result:
    the row takes the status of ``fit.json``.

    Raises:
        RuntimeError: If ``ioc fit`` exits with an error (the message is its one line).
    """
    argv = ["fit", fit_toml, "--demos", demos, "--method", method, "--out", out, "--quiet"]
    argv += [arg for option in options for arg in ("--option", option)]
    status, message = _run_cli(argv)
    if status not in (0, 1) or (status == 1 and not Path(out).is_file()):
        raise RuntimeError(message)


STARTS = {"neutral": ("fit", ()), "truth": ("truth", ("init=none",))}
"""Where a fit starts: the configuration it reads (``fit.toml``, neutral weights, or
``truth/<name>.toml``, the true ones) and its learner options. ``--start truth`` fits from the
true weights with no initial estimate (for the learners that take one): the recovery that the
learner's objective allows on these demonstrations (a ceiling for the default start), the wrong
basins taken out."""


def _run_cli(argv: list[str]) -> tuple[int, str]:
    """Runs the ``ioc`` command line in this process; returns its exit status and last line."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            status = cli.main(argv)
        except SystemExit as done:  # argparse rejected the arguments
            status = done.code if isinstance(done.code, int) else 2
    lines = [line for line in err.getvalue().splitlines() if line.strip()]
    return status, (lines[-1] if lines else "")


def run_cell(problem: dict, noise: float, method: str, folder: str, timeout, origin="neutral"):
    """Fits one problem at one noise level with one learner from :data:`STARTS` ``[origin]``;
    never raises.

    Returns:
        The fit's row without scores: problem, learner, noise, ``status``, one-line ``message``,
        wall ``time`` and the ``report`` (``fit.json`` without its history), or None.
    """
    out = Path(folder) / "fits" / problem["name"] / f"{method}_{_key(noise)}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.unlink(missing_ok=True)
    row = {"problem": problem["name"], "learner": method, "noise": noise,
           "status": "exception", "message": "", "time": None, "report": None}  # fmt: skip
    start = time.perf_counter()
    try:
        with _alarm(timeout):
            config, options = STARTS[origin]
            known = learner_registry.options(method)
            options = [o for o in options if o.split("=", 1)[0] in known]
            fit_command(method, problem["files"][config],
                        problem["files"]["demos"][_key(noise)], str(out), options)  # fmt: skip
        row["time"] = time.perf_counter() - start
        report = json.loads(out.read_text())
        report.pop("history", None)
        row.update(status=report["status"], message=_one_line(report.get("message", "")),
                   report=report)  # fmt: skip
    except FitTimeout:
        row["time"] = time.perf_counter() - start
        row["status"], row["message"] = "timeout", f"stopped after {timeout:g} s"
    except Exception as error:  # a failing fit is a result of the zoo
        row["time"] = time.perf_counter() - start
        row["message"] = _one_line(f"{type(error).__name__}: {error}")
    return row


def score(row: dict, problem: dict) -> dict:
    """The row with the problem's description and the scores of its weights.

    ``rel_error`` is ``|s w - w*| / |w*|`` with ``s = w*_fixed / w_fixed``; ``cost_error`` the
    same difference weighted by each feature's count on the clean demonstrations,
    ``sum_k |s w_k - w*_k| phi_k / sum_k w*_k phi_k``: the share of the demonstrations' cost that
    the learned weights misattribute, in no feature's units.
    """
    names = problem["features"]
    truth = np.array([problem["weights_true"][k] for k in names])
    counts = np.array([problem["counts"][k] for k in names])
    out = {"problem": row["problem"], "family": problem["family"], "robot": problem["robot"],
           "features": len(names), "demos": problem["demos"], "noise": row["noise"],
           "learner": row["learner"], "status": row["status"],
           "message": row["message"],
           "recovered": False, "rel_error": None, "cost_error": None, "cosine": None,
           "std_error": None, "within_3se": None, "recovered_or_noise": False, "doubted": False,
           "time": row["time"], "learn_time": None, "iterations": None, "inner_solves": None,
           "weights": None, "recovery_chance": recovery_chance(problem, row["noise"])}  # fmt: skip
    report = row.get("report")
    if report is None:
        return out
    w = np.array([report["weights"][k] for k in names], dtype=float)
    fixed = names.index(FIXED)
    error = cost_error = cosine = None  # no finite weights to score
    if np.all(np.isfinite(w)) and w[fixed] > 0:
        scaled = w * (truth[fixed] / w[fixed])
        error = _json(np.linalg.norm(scaled - truth) / np.linalg.norm(truth))
        cost_error = _json(np.abs(scaled - truth) @ counts / (truth @ counts))
    if np.all(np.isfinite(w)) and np.linalg.norm(w) > 0:
        cosine = _json(w @ truth / (np.linalg.norm(w) * np.linalg.norm(truth)))
    std_error = _std_error(report.get("standard_errors"), names, w, fixed)
    within = None if error is None or std_error is None else error <= 3.0 * std_error
    recovered = error is not None and error <= RECOVERY_TOL
    # In a wrong basin the residuals are misfit, so the standard errors are inflated by it.
    doubts = report.get("doubts") or ()
    missed = any(d.startswith(MISS_DOUBT) for d in doubts)
    timing = report.get("timing", {})
    out.update(
        recovered=recovered, rel_error=error, cost_error=cost_error, std_error=std_error,
        within_3se=within, recovered_or_noise=recovered or (bool(within) and not missed),
        doubted=bool(doubts),
        cosine=cosine, learn_time=timing.get("learn", timing.get("total")),
        iterations=report.get("iterations"),
        inner_solves=report.get("inner_solves", timing.get("inner_solves")),
        weights=dict(zip(names, map(_json, w), strict=True)),
    )  # fmt: skip
    return out


def recovery_chance(problem: dict, noise: float) -> float | None:
    """The chance that an efficient estimator recovers the problem's weights at ``noise``
    (:func:`_precision`; 1 without noise), None where it could not be computed."""
    if not noise:
        return 1.0
    return (problem.get("precision") or {}).get(_key(noise), {}).get("recovery_chance")


def _std_error(errors: dict | None, names, w: np.ndarray, fixed: int) -> float | None:
    """The standard error of ``rel_error`` that the fit reports: with relative standard errors
    ``e_k`` of the weights (``fit.json``'s ``standard_errors``, the fixed weight exact), the
    error vector is ``w_k e_k z_k`` to first order, whose expected squared norm is
    ``sum_k (w_k e_k)^2`` whatever the correlations; relative to ``|w|``. None without them.
    """
    if not errors or not np.all(np.isfinite(w)) or not w[fixed] > 0:
        return None
    e = np.array([np.nan if errors.get(k) is None else errors[k] for k in names], dtype=float)
    return _json(np.linalg.norm(w * e) / np.linalg.norm(w))


@contextlib.contextmanager
def _alarm(timeout: float | None):
    """Raises :class:`FitTimeout` in the block after ``timeout`` seconds (main thread only).

    Each ring arms the next, :data:`RING_AGAIN` seconds later: a single ring's exception was
    dropped somewhere in a warm ``ioc fit`` (after the fuzz tests, in two clean-clone CI runs,
    with a 1 ms timeout; where is not known, perhaps in a finalizer, which prints and drops
    what it raises), and the fit ran to its end. Leaving the block disarms it.
    """
    if not timeout:
        yield
        return

    def ring(signum, frame):
        signal.setitimer(signal.ITIMER_REAL, RING_AGAIN)
        raise FitTimeout

    previous = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


# ---------------------------------------------------------------------------------------------
# Tables


def summarize(rows: list[dict], learners, noises) -> list[dict]:
    """One row per (learner, noise): recovery, median error, times and statuses."""
    out = []
    for method in learners:
        for noise in noises:
            cell = [r for r in rows if r["learner"] == method and r["noise"] == noise]
            if not cell:
                continue
            errors = [_inf(r["rel_error"]) for r in cell]
            cost_errors = [_inf(r["cost_error"]) for r in cell]
            times = [r["time"] for r in cell if r["time"] is not None]
            statuses = Counter(r["status"] for r in cell)
            chances = [r["recovery_chance"] for r in cell if r["recovery_chance"] is not None]
            determined = [r for r in cell if (r["recovery_chance"] or 0) >= DETERMINED]
            out.append({
                "learner": method, "noise": noise, "fits": len(cell),
                "recovered": sum(r["recovered"] for r in cell),
                "rate": sum(r["recovered"] for r in cell) / len(cell),
                "recovered_or_noise": sum(r["recovered_or_noise"] for r in cell),
                "efficient": _json(np.sum(chances)) if chances else None,
                "determined": len(determined),
                "recovered_determined": sum(r["recovered"] for r in determined),
                "with_std_error": sum(r["within_3se"] is not None for r in cell),
                "within_3se": sum(bool(r["within_3se"]) for r in cell),
                "median_std_error": _json(np.median([_inf(r["std_error"]) for r in cell])),
                "median_error": _json(np.median(errors)),
                "median_cost_error": _json(np.median(cost_errors)),
                "median_time": float(np.median(times)) if times else None,
                "total_time": float(np.sum(times)) if times else None,
                "silent": sum(r["status"] == "converged" and not r["recovered"]
                              and not r["doubted"] for r in cell),
                "statuses": dict(sorted(statuses.items())),
            })  # fmt: skip
    return out


def over_draws(runs: list[dict]) -> dict:
    """What several noise draws of one zoo say (``runs``: what :func:`main` returns per draw).

    Returns:
        ``settings`` (of the first draw, with ``draws``), ``cells``: per (learner, noise) the
        recoveries in each draw, their mean rate, the same among the determined problems and the
        efficient estimator's expectation; ``problems``: per problem and cell the chance, the
        errors in each draw and the share of draws recovered; and their ``markdown``.
    """
    # results written before --draw existed are draw 0
    settings = {**runs[0]["settings"], "draws": [r["settings"].get("draw", 0) for r in runs]}
    keys = list(dict.fromkeys((s["learner"], s["noise"]) for r in runs for s in r["summary"]))
    names = list(dict.fromkeys(p["name"] for r in runs for p in r["problems"] if p["built"]))
    fits = {(f["problem"], f["learner"], f["noise"], i): f
            for i, r in enumerate(runs) for f in r["fits"]}  # fmt: skip
    cells, problems = [], []
    for method, noise in keys:
        per_draw = [[f for f in r["fits"] if f["learner"] == method and f["noise"] == noise]
                    for r in runs]  # fmt: skip
        counts = [sum(f["recovered"] for f in drawn) for drawn in per_draw]
        rates = [c / len(drawn) for c, drawn in zip(counts, per_draw, strict=True) if drawn]
        rows = []
        for name in names:
            mine = [fits.get((name, method, noise, i)) for i in range(len(runs))]
            mine = [f for f in mine if f is not None]
            if not mine:  # not built in any draw of this cell
                continue
            rows.append({"problem": name, "learner": method, "noise": noise,
                         "robot": mine[0]["robot"], "chance": mine[0]["recovery_chance"],
                         "errors": [f["rel_error"] for f in mine],
                         "recovered": sum(f["recovered"] for f in mine) / len(mine)})  # fmt: skip
        determined = [r for r in rows if (r["chance"] or 0) >= DETERMINED]
        chances = [r["chance"] for r in rows if r["chance"] is not None]
        cells.append({
            "learner": method, "noise": noise, "problems": len(rows), "recovered": counts,
            "rate": _json(np.mean(rates)),
            "determined": len(determined),
            "rate_determined": _json(np.mean([r["recovered"] for r in determined]))
            if determined else None,
            "efficient": _json(np.sum(chances)) if chances else None,
        })  # fmt: skip
        problems += rows
    lines = [
        f"Zoo `{settings['split']}` (salt {settings['salt']}), noise draws "
        f"{', '.join(map(str, settings['draws']))}: {len(names)} problems, fits from "
        f"{settings.get('start', 'neutral')} weights, recovery: relative weight error <= "
        f"{RECOVERY_TOL:.0%}; code {settings['commit']}.",
        "",
        "| learner | noise | recovered in each draw | mean rate | determined | mean rate of "
        "the determined | an efficient estimator's expected recoveries |",
        "|---|---:|---|---:|---:|---:|---:|",
    ]
    for c in cells:
        lines.append(
            f"| {c['learner']} | {c['noise']:g} | {' '.join(map(str, c['recovered']))} "
            f"(of {c['problems']}) | {_number(c['rate'], '.0%')} | {c['determined']} | "
            f"{_number(c['rate_determined'], '.0%')} | {_number(c['efficient'], '.1f')} |"
        )
    lines += ["", "Share of the draws recovered per problem (median relative error), and the "
              "chance that an efficient estimator recovers the weights:", "",
              "| problem | robot | " + " | ".join(f"{m} {n:g}" for m, n in keys) + " |",
              "|---|---|" + "---:|" * len(keys)]  # fmt: skip
    for name in names:
        entries = []
        for method, noise in keys:
            row = next((r for r in problems if r["problem"] == name and r["learner"] == method
                        and r["noise"] == noise), None)  # fmt: skip
            if row is None:
                entries.append("-")
                continue
            median = np.median([_inf(e) for e in row["errors"]])
            chance = f", chance {row['chance']:.2f}" if row["chance"] is not None else ""
            entries.append(f"{row['recovered']:.0%} ({median:.1e}{chance})")
        robot = next(r["robot"] for r in problems if r["problem"] == name)
        lines.append(f"| {name} | {robot} | " + " | ".join(entries) + " |")
    markdown_text = "\n".join(lines) + "\n"
    return {"settings": settings, "cells": cells, "problems": problems,
            "markdown": markdown_text}  # fmt: skip


def markdown(summary: list[dict], rows: list[dict], problems: list[dict], settings: dict) -> str:
    lines = [
        f"Zoo `{settings['split']}` (salt {settings['salt']}, noise draw "
        f"{settings.get('draw', 0)}): {settings['built']} problems, "
        f"zoo {settings['zoo_fingerprint'][:12]}, demos {settings['demos_fingerprint'][:12]}, "
        f"fits from {settings.get('start', 'neutral')} weights, "
        f"recovery: relative weight error <= {RECOVERY_TOL:.0%}; code {settings['commit']}; "
        f"path: {settings['path']}; BLAS: {settings.get('blas', 'not recorded')}.",
        "",
        "| learner | noise | fits | recovered | rate | an efficient estimator's expected "
        "recoveries | recovered of the determined | recovered or within 3 SE, no miss | "
        "within 3 SE (of those with SE) | median error | median SE | median cost error | "
        "median time (s) | total time (s) | silent | statuses |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for s in summary:
        statuses = ", ".join(f"{k} {v}" for k, v in s["statuses"].items())
        lines.append(
            f"| {s['learner']} | {s['noise']:g} | {s['fits']} | {s['recovered']} | "
            f"{s['rate']:.0%} | {_number(s['efficient'], '.1f')} | "
            f"{s['recovered_determined']}/{s['determined']} | {s['recovered_or_noise']} | "
            f"{s['within_3se']}/{s['with_std_error']} | {_number(s['median_error'], '.2e')} | "
            f"{_number(s['median_std_error'], '.2e')} | "
            f"{_number(s['median_cost_error'], '.2e')} | "
            f"{_number(s['median_time'], '.3g')} | "
            f"{_number(s['total_time'], '.4g')} | {s['silent']} | {statuses} |"
        )
    families = list(dict.fromkeys(p["family"] for p in problems if p["built"]))
    cells = list(dict.fromkeys((s["learner"], s["noise"]) for s in summary))
    lines += ["", "Recovered per family, median time:", "",
              "| family | " + " | ".join(f"{m} {n:g}" for m, n in cells) + " |",
              "|---|" + "---:|" * len(cells)]  # fmt: skip
    for family in families:
        entries = []
        for method, noise in cells:
            group = [r for r in rows if r["family"] == family and r["learner"] == method
                     and r["noise"] == noise]  # fmt: skip
            times = [r["time"] for r in group if r["time"] is not None]
            median = f", {np.median(times):.3g} s" if times else ""
            entries.append(f"{sum(r['recovered'] for r in group)}/{len(group)}{median}")
        lines.append(f"| {family} | " + " | ".join(entries) + " |")
    noisy = [n for n in dict.fromkeys(n for _, n in cells) if n]
    lines += ["", "Relative error per problem (status when not converged), and the chance that "
              "an efficient estimator recovers the weights at each noise:", "",
              "| problem | robot | features | demos | separation | "
              + "".join(f"chance {n:g} | " for n in noisy)
              + " | ".join(f"{m} {n:g}" for m, n in cells) + " |",
              "|---|---|---:|---:|---:|" + "---:|" * (len(noisy) + len(cells))]  # fmt: skip
    by_key = {(r["problem"], r["learner"], r["noise"]): r for r in rows}
    for p in problems:
        if not p["built"]:
            continue
        entries = []
        for method, noise in cells:
            r = by_key.get((p["name"], method, noise))
            if r is None:
                entries.append("")
                continue
            text = _number(r["rel_error"], ".1e")
            entries.append(text if r["status"] == "converged" else f"{text} {r['status']}")
        robot = p["robot"] + "".join(f" {k}={v}" for k, v in p["robot_options"].items())
        separation = p["identifiability"]["separation"]
        chances = "".join(f"{_number(recovery_chance(p, n), '.2f')} | " for n in noisy)
        lines.append(f"| {p['name']} | {robot} | {len(p['features'])} | {p['demos']} | "
                     f"{separation:.1e} | {chances}" + " | ".join(entries) + " |")  # fmt: skip
    messages = Counter(
        (r["learner"], r["status"], r["message"]) for r in rows if r["status"] != "converged"
    )
    if messages:
        lines += ["", "Messages of the fits that did not converge:", ""]
        for (method, status, message), count in sorted(messages.items()):
            lines.append(f"- {method}, {status} ({count}x): {message or '-'}")
    unbuilt = [p for p in problems if not p["built"]]
    redrawn = sum(len(p["rejected"]) for p in problems)
    lines += ["", f"{redrawn} draws rejected and redrawn; {len(unbuilt)} problems unbuilt."]
    return "\n".join(lines) + "\n"


def _inf(value) -> float:
    return math.inf if value is None else value


def _json(value) -> float | None:
    """A float for JSON: None when not finite (JSON has no NaN or infinity)."""
    value = float(value)
    return value if math.isfinite(value) else None


def _number(value, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return format(value, fmt)


def write_csv(path: Path, rows: list[dict]) -> None:
    """One line per fit; the weights as a JSON object."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows({**r, "weights": json.dumps(r["weights"])} for r in rows)
    write_text(path, buffer.getvalue())


def fingerprints(problems: list[dict]) -> tuple[str, str]:
    """SHA-256 of the true configurations, and of the demonstrations, of the built problems."""
    zoo, demos = hashlib.sha256(), hashlib.sha256()
    for p in problems:
        if p["built"]:
            zoo.update(p["sha256"]["truth"].encode())
            for key in sorted(p["sha256"]["demos"]):
                demos.update(p["sha256"]["demos"][key].encode())
    return zoo.hexdigest(), demos.hexdigest()


def _sha256(record: dict) -> dict:
    """SHA-256 of a problem's true configuration and of each demonstration set's arrays."""
    demos = {}
    for key, path in record["files"]["demos"].items():
        digest = hashlib.sha256()
        for demo in DemoSet.load(path):
            for array in (demo.t, demo.q, demo.v, demo.u):
                digest.update(np.ascontiguousarray(array).tobytes())
        demos[key] = digest.hexdigest()
    truth = hashlib.sha256(Path(record["files"]["truth"]).read_bytes()).hexdigest()
    return {"truth": truth, "demos": demos}


def toml(raw: dict) -> str:
    """``raw`` as TOML text (tables, arrays of tables, inline tables, numbers, strings).

    Raises:
        AssertionError: If the text does not read back as ``raw``.
    """

    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(item) for item in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(item)}" for k, item in v.items()) + " }"
        raise TypeError(f"no TOML for {type(v).__name__}")

    def pairs(table: dict) -> list[str]:
        return [f"{k} = {value(v)}" for k, v in table.items()]

    lines = pairs({k: v for k, v in raw.items() if not _section(v)})
    for key, v in raw.items():
        if isinstance(v, dict):
            lines += ["", f"[{key}]", *pairs(v)]
        elif _section(v):
            for table in v:
                lines += ["", f"[[{key}]]", *pairs(table)]
    text = "\n".join(lines) + "\n"
    assert tomllib.loads(text) == raw, "the TOML text does not read back as the configuration"
    return text


def _section(v) -> bool:
    """Whether a top-level value is written as a [table] or an [[array of tables]]."""
    if isinstance(v, dict):
        return True
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


# ---------------------------------------------------------------------------------------------
# Driver


def code_fingerprint() -> str:
    """SHA-256 of the code measured: the ``.py`` and ``.cpp`` files of ``ioc`` and ``robots``."""
    root = Path(ioc.__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for package in ("ioc", "robots"):
        for path in sorted((root / package).rglob("*")):
            if path.suffix in (".py", ".cpp") and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def _commit() -> str | None:
    """The checked-out commit of the code measured, ``+dirty`` if ``ioc`` has local changes."""
    root = Path(__file__).resolve().parent.parent

    def git(*args) -> str:
        done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True)
        return done.stdout.strip()

    try:
        head, dirty = git("rev-parse", "HEAD"), git("status", "--porcelain", "ioc", "robots")
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+dirty" if dirty else "")


BLAS_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _pool(workers: int):
    """Where the fits run, with BLAS on one thread per fit (a threaded BLAS on a loaded machine
    made one small solve 15x slower): here under ``threadpoolctl`` when ``workers`` is 1 and it
    is installed (or the thread variables were 1 when this process started), otherwise in
    ``workers`` spawned processes that inherit the thread variables
    (set before they import numpy). Returns the executor's context (None: here) and what ran.
    """
    try:
        import threadpoolctl
    except ImportError:
        threadpoolctl = None
    if workers <= 1 and threadpoolctl is not None:
        return _here(threadpoolctl.threadpool_limits(1)), "threadpoolctl, 1 thread"
    if workers <= 1 and all(os.environ.get(v) == "1" for v in BLAS_VARIABLES[:2]):
        return _here(contextlib.nullcontext()), "OMP_NUM_THREADS=OPENBLAS_NUM_THREADS=1 at start"
    for variable in BLAS_VARIABLES:
        os.environ.setdefault(variable, "1")  # the workers inherit it: one thread each
    pinned = ", ".join(f"{v}={os.environ[v]}" for v in BLAS_VARIABLES)
    executor = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
    return executor, f"{workers} spawned process(es) with {pinned}"


@contextlib.contextmanager
def _here(limits):
    with limits:
        yield None


def _map(executor, function, tasks, log, describe):
    """``function(*task)`` for every task, on the executor or here; results in task order."""
    results = [None] * len(tasks)
    if executor is None:
        for i, task in enumerate(tasks):
            results[i] = function(*task)
            log(describe(results[i]))
        return results
    futures = {executor.submit(function, *task): i for i, task in enumerate(tasks)}
    for future in as_completed(futures):
        results[futures[future]] = future.result()
        log(describe(results[futures[future]]))
    return results


def _describe_problem(p: dict) -> str:
    if not p["built"]:
        return f"{p['name']}: unbuilt after {len(p['rejected'])} draws"
    report = p["identifiability"]
    return (f"{p['name']}: {p['robot']} {p['robot_options'] or ''} {len(p['features'])} features, "
            f"{p['demos']} demos, separation {report['separation']:.1e}, "
            f"{len(p['rejected'])} redraws")  # fmt: skip


def _describe_row(r: dict) -> str:
    return (f"{r['problem']} {r['learner']:<12} noise {r['noise']:<5g} {r['status']:<18} "
            f"error {_number(r['rel_error'], '.2e'):>9}  {r['time']:8.2f} s")  # fmt: skip


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    splits = "dev (default), test, or speed: issue 13's timing problem"
    parser.add_argument("--split", choices=("dev", "test", "speed"), default="dev", help=splits)
    parser.add_argument("--problems", type=int, help="problems 0 .. N-1 of the split (30)")
    parser.add_argument("--noise", nargs="+", type=float, help="noise levels (0 0.01 0.03)")
    parser.add_argument("--learners", nargs="+", help=f"learner names ({' '.join(LEARNERS)})")
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1: serial)")
    parser.add_argument("--timeout", type=float, help="stop a fit after this many seconds")
    parser.add_argument("--salt", type=int, default=0, help="draw a fresh zoo (default 0)")
    parser.add_argument("--out", type=Path, help="results folder (results/zoo-<split>)")
    parser.add_argument("--resume", action="store_true", help="keep the finished fits in --out")
    parser.add_argument("--draw", type=int, default=0,
                        help="0 (default): the noise ioc generate adds; K > 0: draw K")  # fmt: skip
    parser.add_argument("--draws", type=int,
                        help="noise draws 0 .. N-1, each in --out/drawK, compared")  # fmt: skip
    parser.add_argument("--start", choices=sorted(STARTS), default="neutral",
                        help="neutral weights (default: as a user) or the true ones")  # fmt: skip
    parser.add_argument("--quick", action="store_true",
                        help="3 small problems of the quick split, noise 0 and 0.01")  # fmt: skip
    args = parser.parse_args(argv)
    split = "quick" if args.quick else args.split
    n_problems = args.problems or {"quick": 3, "speed": 3}.get(split, 30)
    noises = args.noise or {"quick": [0.0, 0.01], "speed": [0.01]}.get(split, list(NOISES))
    learners = args.learners or (["dlm"] if split == "speed" else list(LEARNERS))
    known = set(learner_registry.names())
    unknown = [m for m in learners if m not in known]
    if unknown:
        parser.error(f"unknown learner {unknown[0]!r}; known: {sorted(known)}")
    if n_problems < 1 or min(noises) < 0 or args.workers < 1:
        parser.error("--problems and --workers must be >= 1 and --noise >= 0")
    if args.draw < 0:
        parser.error(f"--draw must be >= 0; got {args.draw}")
    if args.draws is not None and (args.draws < 1 or args.draw):
        parser.error(f"--draws must be >= 1, without --draw; got {args.draws}")
    out = args.out or Path(f"results/zoo-{split}")
    if args.draws is None:
        return _run(args, split, n_problems, noises, learners, out, args.draw)
    runs = [_run(args, split, n_problems, noises, learners, out / f"draw{draw}", draw)
             for draw in range(args.draws)]  # fmt: skip
    report = over_draws(runs)
    write_text(out / "draws.md", report["markdown"])
    write_json(out / "draws.json", report)
    print(report["markdown"])
    print(f"{args.draws} noise draws; wrote draws.{{md,json}} to {out}")
    return report


def _run(args, split: str, n_problems: int, noises, learners, out: Path, draw: int) -> dict:
    """One zoo run of noise draw ``draw`` into ``out`` (the fits, their scores and tables)."""
    out.mkdir(parents=True, exist_ok=True)

    def log(line):
        print(line, file=sys.stderr, flush=True)

    log(f"path: {ioc.native.path()}")
    start, commit = time.perf_counter(), _commit()  # the code the fits import, not the end's
    pool, blas = _pool(args.workers)
    log(f"BLAS: {blas}")
    with pool as executor:
        code = code_fingerprint()
        script = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
        generator = f"{code} {script} draw {draw}"  # a problem is reused in its draw only
        tasks = [(split, i, args.salt, noises, out, generator, args.resume, draw)
                 for i in range(n_problems)]  # fmt: skip
        problems = _map(executor, build_problem, tasks, log, _describe_problem)
        zoo, demos = fingerprints(problems)
        built = [p for p in problems if p["built"]]
        by_name = {p["name"]: p for p in built}
        cells = [(p, noise, m) for p in built for noise in noises for m in learners]
        # Largest problems first: the pool's last fits are short ones.
        cells.sort(key=lambda c: -c[0]["demos"] * c[0]["horizon"] * len(c[0]["features"]))
        (out / "cells").mkdir(exist_ok=True)
        done, todo = {}, {}
        for p, noise, method in cells:
            key = (p["name"], method, noise)
            path = out / "cells" / f"{p['name']}_{method}_{_key(noise)}.json"
            saved = json.loads(path.read_text()) if args.resume and path.exists() else {}
            inputs = [code, p["sha256"]["truth"], p["sha256"]["demos"][_key(noise)], args.start]
            if saved.get("inputs") == inputs:
                done[key] = saved["row"]
            else:
                todo[key] = path

        def finish(row):
            key = (row["problem"], row["learner"], row["noise"])
            p = by_name[row["problem"]]
            inputs = [code, p["sha256"]["truth"], p["sha256"]["demos"][_key(row["noise"])],
                      args.start]  # fmt: skip
            write_json(todo[key], {"inputs": inputs, "row": row})
            done[key] = row
            return _describe_row(score(row, by_name[row["problem"]]))

        tasks = [(by_name[name], noise, method, str(out), args.timeout, args.start)
                 for name, method, noise in todo]  # fmt: skip
        _map(executor, run_cell, tasks, log, finish)
    rows = [score(done[p["name"], m, n], p) for p in built for m in learners for n in noises]
    summary = summarize(rows, learners, noises)
    settings = {"split": split, "salt": args.salt, "draw": draw, "problems": n_problems,
                "built": len(built),
                "noise": noises, "learners": learners, "timeout": args.timeout,
                "workers": args.workers, "recovery_tol": RECOVERY_TOL, "start": args.start,
                "zoo_fingerprint": zoo, "demos_fingerprint": demos, "commit": commit,
                "code_fingerprint": code, "path": ioc.native.path(), "blas": blas,
                "wall": time.perf_counter() - start}  # fmt: skip
    table = markdown(summary, rows, problems, settings)
    write_text(out / "results.md", table)
    if rows:
        write_csv(out / "results.csv", rows)
    write_json(out / "results.json", {"settings": settings, "summary": summary,
               "problems": problems, "fits": rows})  # fmt: skip
    print(table)
    print(f"{len(built)} problems, {len(rows)} fits in {settings['wall']:.0f} s; wrote "
          f"results.{{md,csv,json}} to {out}")  # fmt: skip
    return {"settings": settings, "summary": summary, "problems": problems, "fits": rows}


if __name__ == "__main__":
    main()
