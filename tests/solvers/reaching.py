"""The Crocoddyl reaching problems of tests/data, rebuilt with ``ioc.app.tasks.reaching_problem``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import robots
from ioc.app.tasks import ReachingWeights
from ioc.app.tasks import reaching_problem as build_reaching_problem

DATA = Path(__file__).parent.parent / "data"


def load_reference(name):
    meta = json.loads((DATA / f"crocoddyl_reaching_{name}.json").read_text())
    arrays = dict(np.load(DATA / f"crocoddyl_reaching_{name}.npz", allow_pickle=False))
    return meta, arrays


def reaching_problem(name, bounded=False):
    meta, arrays = load_reference(name)
    robot = robots.load(name)
    assert list(robot.model.names[1:]) == meta["joint_names"], "the registry model differs"
    np.testing.assert_array_equal(robot.model.armature, meta["armature"])
    bounds = (arrays["u_lb"], arrays["u_ub"]) if bounded else None
    w = meta["weights"]
    weights = ReachingWeights(
        goal=w["running"]["goal"],
        state=w["running"]["x_reg"],
        control=w["running"]["u_reg"],
        terminal_goal=w["terminal"]["goal"],
        terminal_state=w["terminal"]["x_reg"],
    )
    problem = build_reaching_problem(
        robot,
        arrays["goal"],
        dt=meta["dt"],
        horizon=meta["T"],
        weights=weights,
        x0=arrays["x0"],
        u_bounds=bounds,
    )
    return problem, meta, arrays
