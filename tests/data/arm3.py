"""The hand-written arm of tests/data/arm3.urdf in a fit configuration, and motions to record.

``write_config`` lays out ``models/arm3.urdf`` and ``configs/fit.toml`` (the URDF path is
relative to the configuration); ``motions`` solves the configuration's problem with its true
weights from a few starts: the optimal ``t``, ``q``, ``v``, ``u`` that the recorded-data tests
write into CSV, HDF5 and bag files.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ioc.app import config
from ioc.app.generate import generate

URDF = Path(__file__).parent / "arm3.urdf"
JOINTS = ("yaw", "shoulder", "elbow")
"""The arm's joints once the finger is locked, in model order."""
TRUE_WEIGHTS = {"frame_position": 100.0, "joint_velocity": 0.1, "control": 0.001}

CONFIG = """
robot = { urdf = "../models/arm3.urdf", frame = "tool0", locked_joints = ["finger_joint"] }
dt = 0.05
horizon = 20

[x0]
q = [0.1, 0.3, -0.2]

[[features]]
name = "frame_position"
params = { target = [0.3, 0.2, 0.7], terminal = true }
weight = 100.0

[[features]]
name = "joint_velocity"
weight = 0.1

[[features]]
name = "control_effort"
label = "control"
weight = 0.001

[solver]
max_iter = 100
tol = 1e-12

[learner]
fixed = "control"
"""


def write_config(folder: Path, text: str = CONFIG) -> Path:
    (folder / "models").mkdir(exist_ok=True)
    shutil.copy(URDF, folder / "models" / "arm3.urdf")
    (folder / "configs").mkdir(exist_ok=True)
    path = folder / "configs" / "fit.toml"
    path.write_text(text)
    return path


def motions(path: Path, n: int = 3, seed: int = 0):
    """Optimal motions of the configuration from ``n`` starts: a DemoSet at the config's dt."""
    cfg = config.load(path)
    rng = np.random.default_rng(seed)
    x0 = cfg.problem.x0
    starts = [np.concatenate((x0[:3] + 0.3 * rng.standard_normal(3), x0[3:])) for _ in range(n)]
    return generate(cfg.problem, np.array(starts), cfg.weights, solver=cfg.solver,
                    robot=cfg.robot.name)  # fmt: skip


def refined(demo, factor: int = 2):
    """``t, q, v, u`` sampled ``factor`` times finer (linear between the samples; efforts held),
    with one more effort sample: what a recorder logs (an effort at every sample)."""
    t = np.interp(np.arange((demo.K - 1) * factor + 1) / factor, np.arange(demo.K), demo.t)
    q = np.stack([np.interp(t, demo.t, c) for c in demo.q.T], axis=1)
    v = np.stack([np.interp(t, demo.t, c) for c in demo.v.T], axis=1)
    held = np.minimum(np.searchsorted(demo.t, t, side="right") - 1, demo.K - 2)
    u = demo.u[held]
    return t, q, v, u
