"""The Crocoddyl reaching problem of tests/data, rebuilt with a test-local cost.

running:  dt * (w_goal 0.5|p(q) - goal|^2 + w_x 0.5|x (-) x0|^2 + w_u 0.5|u|^2)
terminal:        w_goal_T 0.5|p(q) - goal|^2 + w_x_T 0.5|x (-) x0|^2
(scripts/reference/CROCODDYL_CONVENTIONS.md), Gauss-Newton derivatives.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin

import robots
from ioc.dynamics import MultibodyDynamics
from ioc.solvers import Problem

DATA = Path(__file__).parent.parent / "data"


def load_reference(name):
    meta = json.loads((DATA / f"crocoddyl_reaching_{name}.json").read_text())
    arrays = dict(np.load(DATA / f"crocoddyl_reaching_{name}.npz", allow_pickle=False))
    return meta, arrays


class ReachingCost:
    def __init__(self, model, frame, goal, x0, dt, w):
        self.model, self.data = model, model.createData()
        self.fid = model.getFrameId(frame)
        self.goal, self.x0, self.dt = goal, x0, dt
        self.w = w

    def _kinematics(self, xs, jacobians):
        nq, nv = self.model.nq, self.model.nv
        P = np.empty((xs.shape[0], 3))
        J = np.empty((xs.shape[0], 3, nv)) if jacobians else None
        for t, x in enumerate(xs):
            q = x[:nq]
            if jacobians:
                pin.computeJointJacobians(self.model, self.data, q)
                pin.updateFramePlacements(self.model, self.data)
                J[t] = pin.getFrameJacobian(
                    self.model, self.data, self.fid, pin.LOCAL_WORLD_ALIGNED
                )[:3]
            else:
                pin.framesForwardKinematics(self.model, self.data, q)
            P[t] = self.data.oMf[self.fid].translation
        return P, J

    def _scales(self, T):
        w = self.w
        goal = np.full(T + 1, self.dt * w["running"]["goal"])
        goal[-1] = w["terminal"]["goal"]
        xreg = np.full(T + 1, self.dt * w["running"]["x_reg"])
        xreg[-1] = w["terminal"]["x_reg"]
        return goal, xreg, self.dt * w["running"]["u_reg"]

    def value(self, xs, us, check=True):
        T = us.shape[0]
        P, _ = self._kinematics(xs, False)
        goal, xreg, ureg = self._scales(T)
        r = P - self.goal
        dx = xs - self.x0
        return float(
            0.5 * goal @ np.sum(r * r, 1)
            + 0.5 * xreg @ np.sum(dx * dx, 1)
            + 0.5 * ureg * np.sum(us * us)
        )

    def derivatives(self, xs, us, check=True):
        T, nu = us.shape
        nv = self.model.nv
        P, J = self._kinematics(xs, True)
        goal, xreg, ureg = self._scales(T)
        r = P - self.goal
        dx = xs - self.x0
        lx = xreg[:, None] * dx
        lx[:, :nv] += goal[:, None] * np.einsum("tij,ti->tj", J, r)
        lxx = np.zeros((T + 1, 2 * nv, 2 * nv))
        lxx[:, np.arange(2 * nv), np.arange(2 * nv)] = xreg[:, None]
        lxx[:, :nv, :nv] += goal[:, None, None] * np.einsum("tij,tik->tjk", J, J)
        return SimpleNamespace(
            lx=lx,
            lu=ureg * us,
            lxx=lxx,
            lux=np.zeros((T, nu, 2 * nv)),
            luu=np.tile(ureg * np.eye(nu), (T, 1, 1)),
        )


def reaching_problem(name, bounded=False):
    meta, arrays = load_reference(name)
    robot = robots.load(name)
    assert list(robot.model.names[1:]) == meta["joint_names"], "the registry model differs"
    dynamics = MultibodyDynamics.from_robot(robot, meta["dt"])
    cost = ReachingCost(
        robot.model, meta["frame"], arrays["goal"], arrays["x0"], meta["dt"], meta["weights"]
    )
    bounds = (arrays["u_lb"], arrays["u_ub"]) if bounded else None
    return Problem(dynamics, cost, arrays["x0"], meta["T"], u_bounds=bounds), meta, arrays
