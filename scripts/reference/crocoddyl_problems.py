"""Shared construction of the Crocoddyl manipulator reaching problems.

Maintainer-only helper for ``reaching.py`` and ``bench.py``.  It must be run
with the *Crocoddyl* virtual environment (see ``setup_venv.sh``): it imports
``crocoddyl``, ``pinocchio`` (pin 4.0.0) and ``example_robot_data``, none of
which is a dependency of the ``ioc`` library.  It deliberately does not import
anything from ``ioc`` or ``robots``.

The problem ("classic manipulator reaching"):

* fully actuated free forward dynamics (``DifferentialActionModelFreeFwdDynamics``
  with ``ActuationModelFull``), explicit (semi-implicit) Euler integration
  ``IntegratedActionModelEuler(dam, dt)`` with ``dt = 0.01`` and ``T`` running
  knots; terminal model ``IntegratedActionModelEuler(dam_T, 0.0)``;
* running cost  ``w_goal * 0.5 |p_frame(q) - goal|^2
  + w_x * 0.5 |x (-) x0|^2 + w_u * 0.5 |u|^2`` (multiplied by ``dt``);
* terminal cost ``w_goal_T * 0.5 |p_frame(q) - goal|^2 + w_x_T * 0.5 |x (-) x0|^2``
  (not multiplied by dt);
* initial guess: gravity compensation ``us = [rnea(q0, 0, 0)] * T``,
  ``xs = [x0] * (T + 1)``.
"""

from __future__ import annotations

import math
import time

import crocoddyl
import example_robot_data
import numpy as np
import pinocchio

DT = 0.01
T_DEFAULT = 100
MAXITER = 200
# ``is_feasible`` argument of solver.solve().  The initial guess is a rollout
# of us_init (max |rollout - [x0]*(T+1)| ~ 1e-14), so it is declared feasible.
# (crocoddyl's default is False; with False, DDP accepts its first step without
# the Armijo test and BoxFDDP uses unconstrained gains until a full step is
# accepted; with the bounds below that path ends BoxFDDP at non-KKT points,
# e.g. panda: projected gradient 4e-4.  See CROCODDYL_CONVENTIONS.md.)
IS_FEASIBLE = True
# ShootingProblem.nthreads (crocoddyl is built with OpenMP; its default is the
# number of cores).  1 = deterministic, single-threaded reference timings.
NTHREADS = 1

# Cost weights (see module docstring).  These are the values asked for in the
# brief; they give a well-posed problem (the arm moves ~0.2-0.3 m and all
# solvers converge), so they were not changed.
WEIGHTS = {
    "running": {"goal": 1.0, "x_reg": 1e-2, "u_reg": 1e-4},
    "terminal": {"goal": 1e3, "x_reg": 1e-2},
}

# Per-robot definition.  ``goal_offset`` is added to the frame position at q0.
ROBOTS = {
    "ur5": {
        "loader": "ur5",
        "frame": "tool0",
        "lock_joints": [],
        # q0 = 0 is the fully stretched arm (reach ~0.82 m), so the goal is
        # taken inwards (+x would be out of reach).
        "goal_offset": [-0.2, 0.1, -0.15],
    },
    "talos_arm": {
        "loader": "talos_arm",
        "frame": "gripper_left_joint",
        "lock_joints": [],
        # the arm hangs down at q0; reach forward and up (+[0.2, 0.1, -0.15]
        # is out of reach: DDP stalls at 25 cm error).
        "goal_offset": [0.1, 0.1, 0.15],
    },
    "panda": {
        "loader": "panda",
        "frame": "panda_hand_tcp",
        # the two finger joints are locked at the loader's q0
        "lock_joints": ["panda_finger_joint1", "panda_finger_joint2"],
        "goal_offset": [0.2, 0.1, -0.15],
    },
}

SOLVERS = ("ddp", "fddp", "boxfddp")
SOLVER_CLASSES = {
    "ddp": "SolverDDP",
    "fddp": "SolverFDDP",
    "boxfddp": "SolverBoxFDDP",
}

# Box bounds for SolverBoxFDDP: b_j = max(BOX_FRACTION * max_t |u*_j|,
# BOX_GRAVITY_MARGIN * |g_j(q0)|, BOX_FLOOR), with u* the unconstrained FDDP
# optimum, rounded *up* to 3 significant digits.
BOX_FRACTION = 0.65
BOX_GRAVITY_MARGIN = 1.2
BOX_FLOOR = 0.05


def versions() -> dict:
    return {
        "crocoddyl": crocoddyl.__version__,
        "pinocchio": pinocchio.__version__,
        "example_robot_data": getattr(example_robot_data, "__version__", "5.0.0"),
        "numpy": np.__version__,
    }


def load_robot(name: str):
    """Return (pinocchio model, q0, frame name) for one of ROBOTS."""
    spec = ROBOTS[name]
    robot = example_robot_data.load(spec["loader"])
    model = robot.model
    q0 = np.array(robot.q0, dtype=float)
    if spec["lock_joints"]:
        lock_ids = [model.getJointId(j) for j in spec["lock_joints"]]
        model = pinocchio.buildReducedModel(model, lock_ids, q0)
        # keep the configuration entries of the joints that remain
        keep = []
        full = robot.model
        for jid in range(1, model.njoints):
            jfull = full.getJointId(model.names[jid])
            idx = full.joints[jfull].idx_q
            keep.extend(range(idx, idx + full.joints[jfull].nq))
        q0 = q0[keep]
    return model, q0, spec["frame"]


def round_up_sig(x: float, sig: int = 3) -> float:
    if x <= 0.0:
        return 0.0
    e = math.floor(math.log10(x)) - (sig - 1)
    mantissa = math.ceil(x / 10.0**e - 1e-9)
    return float(f"{mantissa}e{e}")  # exact decimal, e.g. 8.01 not 8.0100..2


class Reaching:
    """The reaching problem for one robot (everything needed to record it)."""

    def __init__(
        self,
        robot: str,
        T: int = T_DEFAULT,
        dt: float = DT,
        weights: dict | None = None,
        goal_offset=None,
        nthreads: int = NTHREADS,
    ):
        self.robot = robot
        self.nthreads = int(nthreads)
        self.T = int(T)
        self.dt = float(dt)
        self.weights = weights or WEIGHTS
        self.model, self.q0, self.frame = load_robot(robot)
        model = self.model
        self.nq, self.nv = model.nq, model.nv
        self.x0 = np.concatenate([self.q0, np.zeros(self.nv)])
        self.frame_id = model.getFrameId(self.frame)
        data = model.createData()
        pinocchio.framesForwardKinematics(model, data, self.q0)
        self.p0 = data.oMf[self.frame_id].translation.copy()
        off = ROBOTS[robot]["goal_offset"] if goal_offset is None else goal_offset
        self.goal_offset = np.asarray(off, dtype=float)
        self.goal = self.p0 + self.goal_offset
        self.gravity_torque = pinocchio.rnea(
            model, data, self.q0, np.zeros(self.nv), np.zeros(self.nv)
        ).copy()
        self._build()

    # -- problem -------------------------------------------------------------
    def _costs(self, state, nu, terminal: bool):
        w = self.weights["terminal" if terminal else "running"]
        costs = crocoddyl.CostModelSum(state, nu)
        goal = crocoddyl.CostModelResidual(
            state, crocoddyl.ResidualModelFrameTranslation(state, self.frame_id, self.goal, nu)
        )
        xreg = crocoddyl.CostModelResidual(
            state,
            crocoddyl.ActivationModelQuad(state.ndx),
            crocoddyl.ResidualModelState(state, self.x0, nu),
        )
        costs.addCost("goal", goal, w["goal"])
        costs.addCost("x_reg", xreg, w["x_reg"])
        if not terminal:
            ureg = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu))
            costs.addCost("u_reg", ureg, w["u_reg"])
        return costs

    def _build(self):
        self.state = crocoddyl.StateMultibody(self.model)
        self.actuation = crocoddyl.ActuationModelFull(self.state)
        nu = self.actuation.nu
        self.nu = nu
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(
            self.state, self.actuation, self._costs(self.state, nu, False)
        )
        dam_T = crocoddyl.DifferentialActionModelFreeFwdDynamics(
            self.state, self.actuation, self._costs(self.state, nu, True)
        )
        self.running = [crocoddyl.IntegratedActionModelEuler(dam, self.dt) for _ in range(self.T)]
        self.terminal = crocoddyl.IntegratedActionModelEuler(dam_T, 0.0)
        self.problem = crocoddyl.ShootingProblem(self.x0, self.running, self.terminal)
        self.problem.nthreads = self.nthreads
        # the crocoddyl default control limits (from the URDF effortLimit);
        # ignored by DDP/FDDP, overwritten for BoxFDDP by set_box().
        self.default_u_lb = np.array(self.running[0].u_lb)
        self.default_u_ub = np.array(self.running[0].u_ub)
        self.u_lb = None
        self.u_ub = None

    def set_box(self, u_lb, u_ub):
        self.u_lb = np.asarray(u_lb, dtype=float)
        self.u_ub = np.asarray(u_ub, dtype=float)
        for m in self.running:
            m.u_lb = self.u_lb
            m.u_ub = self.u_ub

    def initial_guess(self):
        us = list(self.problem.quasiStatic([self.x0] * self.T))
        xs = [self.x0.copy() for _ in range(self.T + 1)]
        return xs, [np.array(u) for u in us]

    def make_solver(self, kind: str, th_stop: float | None = None):
        solver = getattr(crocoddyl, SOLVER_CLASSES[kind])(self.problem)
        if th_stop is not None:
            solver.th_stop = th_stop
        return solver

    def frame_position(self, x):
        data = self.model.createData()
        pinocchio.framesForwardKinematics(self.model, data, x[: self.nq])
        return data.oMf[self.frame_id].translation.copy()

    def box_from_solution(self, us):
        """Symmetric bounds active on the unconstrained solution ``us``."""
        umax = np.max(np.abs(np.asarray(us)), axis=0)
        b = np.maximum.reduce(
            [
                BOX_FRACTION * umax,
                BOX_GRAVITY_MARGIN * np.abs(self.gravity_torque),
                np.full(self.nu, BOX_FLOOR),
            ]
        )
        b = np.array([round_up_sig(v) for v in b])
        return -b, b


class IterationLog(crocoddyl.CallbackAbstract):
    """Read-only per-iteration log (unlike crocoddyl.CallbackLogger it does
    not call solver.stoppingCriteria()/expectedImprovement())."""

    def __init__(self):
        crocoddyl.CallbackAbstract.__init__(self)
        self.rows = []

    def __call__(self, solver):
        d = np.array(solver.d).ravel()
        self.rows.append(
            {
                "iter": solver.iter,
                "cost": solver.cost,
                "stop": solver.stop,
                "step": solver.stepLength,
                "preg": solver.preg,
                "d1": float(d[0]),
                "d2": float(d[1]),
                "dV": solver.dV,
                "dVexp": solver.dVexp,
                "ffeas": solver.ffeas,
                "is_feasible": bool(solver.isFeasible),
            }
        )


def solve_once(
    reaching: Reaching,
    kind: str,
    maxiter: int = MAXITER,
    is_feasible: bool = IS_FEASIBLE,
    log: bool = True,
    th_stop: float | None = None,
):
    """Solve from the standard initial guess; return (solver, converged, log)."""
    solver = reaching.make_solver(kind, th_stop)
    cb = IterationLog() if log else None
    if cb is not None:
        solver.setCallbacks([cb])
    xs, us = reaching.initial_guess()
    converged = solver.solve(xs, us, maxiter, is_feasible)
    return solver, converged, cb


def time_solves(
    reaching: Reaching,
    kind: str,
    repeats: int,
    maxiter: int = MAXITER,
    is_feasible: bool = IS_FEASIBLE,
    th_stop: float | None = None,
    warmup: int = 1,
    clock=time.perf_counter,
):
    """Repeat the same solve (fresh solver each time, no callbacks).

    ``warmup`` untimed solves first, then ``repeats`` timed ones.  Only the
    ``solver.solve`` call is timed (``clock``: time.perf_counter, or
    time.process_time for the CPU time, which a loaded machine disturbs less);
    building the solver (memory allocation) is not.  Returns a dict with the list of wall times,
    the iteration count (see n_iterations), the cost, and the medians.
    """
    xs, us = reaching.initial_guess()
    for _ in range(warmup):
        reaching.make_solver(kind, th_stop).solve(xs, us, maxiter, is_feasible)
    times, iters, costs, conv = [], [], [], []
    for _ in range(repeats):
        solver = reaching.make_solver(kind, th_stop)
        t0 = clock()
        ok = solver.solve(xs, us, maxiter, is_feasible)
        t1 = clock()
        times.append(t1 - t0)
        iters.append(n_iterations(solver, ok, maxiter))
        costs.append(solver.cost)
        conv.append(bool(ok))
    n_it = iters[0]
    med = float(np.median(times))
    return {
        "times": times,
        "iterations": n_it,
        "iterations_all_equal": len(set(iters)) == 1,
        "cost": costs[0],
        "converged": conv[0],
        "time_to_convergence_median": med,
        "time_per_iteration_median": float(
            np.median([t / max(i, 1) for t, i in zip(times, iters, strict=True)])
        ),
    }


def reduced_gradient(reaching: Reaching, xs, us) -> np.ndarray:
    """Exact gradient dJ/du_t (T, nu) of the total cost along the rollout,
    by the adjoint recursion on crocoddyl's derivatives (Lx, Lu, Fx, Fu are
    exact; only the Hessians are Gauss-Newton).  Assumes xs is the rollout
    of us (gaps ~ 0)."""
    P = reaching.problem
    xs, us = list(xs), list(us)
    P.calc(xs, us)
    P.calcDiff(xs, us)
    lam = np.array(P.terminalData.Lx)
    g = np.zeros((reaching.T, reaching.nu))
    for t in reversed(range(reaching.T)):
        d = P.runningDatas[t]
        g[t] = np.array(d.Lu) + np.array(d.Fu).T @ lam
        lam = np.array(d.Lx) + np.array(d.Fx).T @ lam
    return g


def kkt_violation(g, us, u_lb=None, u_ub=None, tol=1e-9) -> float:
    """max |g| on free controls, max(g, 0) at an upper bound, max(-g, 0) at a
    lower bound (first-order optimality of the box-constrained problem)."""
    g = np.asarray(g)
    us = np.asarray(us)
    if u_lb is None:
        return float(np.abs(g).max())
    at_lb = np.isclose(us, u_lb[None, :], rtol=0, atol=tol)
    at_ub = np.isclose(us, u_ub[None, :], rtol=0, atol=tol)
    free = ~(at_lb | at_ub)
    return float(
        max(
            np.abs(g[free]).max(initial=0.0),
            np.maximum(g[at_ub], 0.0).max(initial=0.0),
            np.maximum(-g[at_lb], 0.0).max(initial=0.0),
        )
    )


def reference_box(robot: str, nthreads: int = NTHREADS):
    """Box bounds used for SolverBoxFDDP: from the unconstrained FDDP optimum
    of the T=100 reference problem (independent of the horizon used later)."""
    ref = Reaching(robot, T=T_DEFAULT, nthreads=nthreads)
    solver, _, _ = solve_once(ref, "fddp", log=False)
    return ref.box_from_solution(solver.us)


def n_iterations(solver, converged: bool, maxiter: int) -> int:
    """Number of completed iterations (backward pass + line search).

    crocoddyl returns from inside the loop on convergence *before* ++iter_, so
    solver.iter is the 0-based index of the last iteration; when maxiter is
    reached solver.iter == maxiter.  Hence min(iter + 1, maxiter) in all
    cases (also for an early ``return false`` when preg hits reg_max).
    """
    return min(int(solver.iter) + 1, int(maxiter))
