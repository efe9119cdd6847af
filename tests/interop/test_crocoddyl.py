"""ioc.interop.crocoddyl: Crocoddyl's problems solved by ioc, and learned weights written back.

The reaching problems are rebuilt with Crocoddyl from the definitions stored in
tests/data/crocoddyl_reaching_*.json (as scripts/reference/crocoddyl_problems.py builds them);
their optima are the stored reference solutions of Crocoddyl's FDDP.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

crocoddyl = pytest.importorskip("crocoddyl")

import example_robot_data  # noqa: E402

from ioc.interop.crocoddyl import (  # noqa: E402
    CrocoddylConversionError,
    from_crocoddyl,
    to_crocoddyl,
)
from ioc.learn import DirectLossMinimization  # noqa: E402
from ioc.solvers import FDDP  # noqa: E402
from ioc.types import Trajectory  # noqa: E402

DATA = Path(__file__).parent.parent / "data"
ROBOTS = ["ur5", "talos_arm", "panda"]


def reference(name):
    meta = json.loads((DATA / f"crocoddyl_reaching_{name}.json").read_text())
    arrays = dict(np.load(DATA / f"crocoddyl_reaching_{name}.npz", allow_pickle=False))
    return meta, arrays


def robot_model(meta):
    loader = example_robot_data.load(meta["robot"])
    model = loader.model
    if meta["locked_joints"]:
        ids = [model.getJointId(j) for j in meta["locked_joints"]]
        model = pin.buildReducedModel(model, ids, loader.q0)
    return model


def costs(state, nu, frame_id, goal, x0, w, terminal):
    total = crocoddyl.CostModelSum(state, nu)
    translation = crocoddyl.ResidualModelFrameTranslation(state, frame_id, goal, nu)
    total.addCost("goal", crocoddyl.CostModelResidual(state, translation), w["goal"])
    x_reg = crocoddyl.ResidualModelState(state, x0, nu)
    total.addCost("x_reg", crocoddyl.CostModelResidual(state, x_reg), w["x_reg"])
    if not terminal:
        u_reg = crocoddyl.ResidualModelControl(state, nu)
        total.addCost("u_reg", crocoddyl.CostModelResidual(state, u_reg), w["u_reg"])
    return total


def crocoddyl_reaching(name, *, T=None, dt=None, weights=None):
    """The Crocoddyl shooting problem of a stored reference (its T, dt, weights by default)."""
    meta, arrays = reference(name)
    model = robot_model(meta)
    assert list(model.names[1:]) == meta["joint_names"]
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    frame_id, x0 = model.getFrameId(meta["frame"]), arrays["x0"]
    weights = weights or meta["weights"]
    T, dt = T or meta["T"], dt or meta["dt"]
    models = []
    for terminal in (False, True):
        cost = costs(state, actuation.nu, frame_id, arrays["goal"], x0,
                     weights["terminal" if terminal else "running"], terminal)  # fmt: skip
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, cost)
        models.append(crocoddyl.IntegratedActionModelEuler(dam, 0.0 if terminal else dt))
    problem = crocoddyl.ShootingProblem(x0, [models[0]] * T, models[1])
    problem.nthreads = 1
    return problem, meta, arrays


def crocoddyl_solve(problem, th_stop=1e-9):
    solver = crocoddyl.SolverFDDP(problem)
    solver.th_stop = th_stop
    us = list(problem.quasiStatic([problem.x0] * problem.T))
    assert solver.solve([problem.x0] * (problem.T + 1), us, 500, True)
    return np.array(solver.xs), np.array(solver.us), solver.cost


def random_trajectory(problem, rng, scale=0.1):
    T, x0 = problem.T, np.array(problem.x0)
    xs = x0 + scale * rng.standard_normal((T + 1, x0.size))
    us = rng.standard_normal((T, problem.runningModels[0].nu))
    return xs, us


@pytest.mark.parametrize("name", ROBOTS)
def test_same_optimum_as_the_crocoddyl_references(name):
    croc, meta, arrays = crocoddyl_reaching(name)
    problem = from_crocoddyl(croc)
    assert problem.horizon == meta["T"] and problem.dynamics.dt == meta["dt"]
    assert problem.cost.names == ("goal", "u_reg", "x_reg", "terminal/goal", "terminal/x_reg")
    expected = meta["results"]["fddp"]
    result = FDDP(max_iter=200).solve(problem, us_init=arrays["us_init"])
    assert result.success, result.message
    assert result.cost == pytest.approx(expected["cost"], rel=1e-9, abs=0)
    np.testing.assert_allclose(result.us, arrays["fddp/us"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.xs, arrays["fddp/xs"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ROBOTS)
def test_same_cost_and_dynamics_everywhere(name, rng):
    croc, _, _ = crocoddyl_reaching(name, T=10)
    problem = from_crocoddyl(croc)
    for _ in range(3):
        xs, us = random_trajectory(croc, rng)
        total = croc.calc(list(xs), list(us))
        assert problem.cost.value(xs, us) == pytest.approx(total, rel=1e-12)
        model, data = croc.runningModels[0], croc.runningDatas[0]
        model.calc(data, xs[0], us[0])
        np.testing.assert_allclose(problem.dynamics.step(xs[0], us[0]), data.xnext, atol=1e-12)


def test_control_bounds_are_taken_on_request():
    croc, _, arrays = crocoddyl_reaching("ur5", T=5)
    for model in croc.runningModels:
        model.u_lb, model.u_ub = arrays["u_lb"], arrays["u_ub"]
    assert from_crocoddyl(croc).u_bounds is None  # DDP and FDDP ignore them
    lower, upper = from_crocoddyl(croc, control_bounds=True).u_bounds
    np.testing.assert_array_equal(lower, arrays["u_lb"])
    np.testing.assert_array_equal(upper, arrays["u_ub"])


def test_weights_round_trip(rng):
    croc, _, _ = crocoddyl_reaching("panda", T=10)
    problem = from_crocoddyl(croc)
    new = problem.cost.weights * rng.uniform(0.5, 2.0, problem.cost.weights.size)
    learned = problem.with_cost(problem.cost.with_weights(new))
    assert to_crocoddyl(learned, croc) is croc
    for model in croc.runningModels:
        assert model.differential.costs.costs["u_reg"].weight == new[1]
    assert croc.terminalModel.differential.costs.costs["goal"].weight == new[3]
    np.testing.assert_array_equal(from_crocoddyl(croc).cost.weights, new)
    xs, us = random_trajectory(croc, rng)
    assert learned.cost.value(xs, us) == pytest.approx(croc.calc(list(xs), list(us)), rel=1e-12)


def other_costs(state, nu, model, frame_id, x0, dt):
    """Every covered residual and activation, with non-trivial references."""
    total = crocoddyl.CostModelSum(state, nu)
    target = pin.SE3(pin.utils.rpyToMatrix(0.3, -0.2, 0.5), np.array([0.4, 0.1, 0.3]))
    residuals = {
        "placement": crocoddyl.ResidualModelFramePlacement(state, frame_id, target, nu),
        "rotation": crocoddyl.ResidualModelFrameRotation(state, frame_id, target.rotation, nu),
        "velocity": crocoddyl.ResidualModelFrameVelocity(
            state, frame_id, pin.Motion(np.arange(6.0) / 10), pin.LOCAL_WORLD_ALIGNED, nu
        ),
        "posture": crocoddyl.ResidualModelState(state, x0 + 0.1, nu),
        "effort": crocoddyl.ResidualModelControl(state, np.linspace(-1, 1, nu)),
    }
    for i, (name, residual) in enumerate(residuals.items()):
        activation = crocoddyl.ActivationModelWeightedQuad(np.linspace(1, 2, residual.nr))
        cost = crocoddyl.CostModelResidual(state, activation, residual)
        total.addCost(name, cost, 0.1 * (i + 1))
    return total


def test_every_covered_residual_activation_and_armature(rng):
    meta, arrays = reference("ur5")
    model = robot_model(meta)
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    frame_id, x0, nu = model.getFrameId("tool0"), arrays["x0"], actuation.nu
    running = crocoddyl.DifferentialActionModelFreeFwdDynamics(
        state, actuation, other_costs(state, nu, model, frame_id, x0, 0.02)
    )
    running.armature = np.linspace(0.05, 0.1, model.nv)
    empty = crocoddyl.CostModelSum(state, nu)
    final = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, empty)
    final.armature = running.armature
    item = other_costs(state, nu, model, frame_id, x0, 0.02).costs["placement"].cost
    final.costs.addCost("placement", item, 5.0)
    croc = crocoddyl.ShootingProblem(
        x0, [crocoddyl.IntegratedActionModelEuler(running, 0.02)] * 15,
        crocoddyl.IntegratedActionModelEuler(final, 0.0),
    )  # fmt: skip
    problem = from_crocoddyl(croc)
    assert problem.cost.names == (
        "effort", "placement", "posture", "rotation", "velocity", "terminal/placement"
    )  # fmt: skip
    for _ in range(3):
        xs, us = random_trajectory(croc, rng, scale=0.3)
        assert problem.cost.value(xs, us) == pytest.approx(croc.calc(list(xs), list(us)), rel=1e-12)
        data = croc.runningDatas[0]
        np.testing.assert_allclose(problem.dynamics.step(xs[0], us[0]), data.xnext, atol=1e-12)
    # ioc's optimum is Crocoddyl's: started there, Crocoddyl's FDDP stays. (From its own start
    # this problem has two stationary points 1.4e-6 apart in cost; each solver finds one.)
    result = FDDP(max_iter=200, tol=1e-12).solve(problem)
    assert result.success, result.message
    solver = crocoddyl.SolverFDDP(croc)
    solver.th_stop = 1e-12
    assert solver.solve(list(result.xs), list(result.us), 100, True)
    assert solver.cost == pytest.approx(result.cost, rel=1e-12)
    np.testing.assert_allclose(np.array(solver.us), result.us, atol=1e-7)


def test_a_floating_base(rng, tmp_path):
    import robots

    text = (DATA / "arm3.urdf").read_text()  # a 2 kg base, so that the flying arm is not stiff
    inertial = '<inertial><mass value="2"/><inertia ixx="0.02" iyy="0.02" izz="0.02" ixy="0" '
    inertial += 'ixz="0" iyz="0"/></inertial>'
    (tmp_path / "flying.urdf").write_text(
        text.replace('<link name="base_link">', f'<link name="base_link">{inertial}')
    )
    robot = robots.from_urdf(
        tmp_path / "flying.urdf", free_flyer=True, locked_joints=["finger_joint"]
    )
    model = robot.model
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFloatingBase(state)
    cost = crocoddyl.CostModelSum(state, actuation.nu)

    def random_state():
        q = pin.integrate(model, pin.neutral(model), 0.5 * rng.standard_normal(model.nv))
        return np.concatenate((q, rng.standard_normal(model.nv)))

    x_ref = random_state()
    cost.addCost("x_reg", crocoddyl.CostModelResidual(
        state, crocoddyl.ResidualModelState(state, x_ref, actuation.nu)), 1.0)  # fmt: skip
    cost.addCost("u_reg", crocoddyl.CostModelResidual(
        state, crocoddyl.ResidualModelControl(state, actuation.nu)), 0.1)  # fmt: skip
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, cost)
    running = crocoddyl.IntegratedActionModelEuler(dam, 0.01)
    final = crocoddyl.CostModelSum(state, actuation.nu)
    final.addCost("x_reg", cost.costs["x_reg"].cost, 10.0)
    terminal = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, final)
    croc = crocoddyl.ShootingProblem(
        state.zero(), [running] * 3, crocoddyl.IntegratedActionModelEuler(terminal, 0.0)
    )
    problem = from_crocoddyl(croc)
    assert problem.nu == 3 and problem.dynamics.space.nq == 10
    for _ in range(3):
        xs = np.array([random_state() for _ in range(4)])
        us = rng.standard_normal((3, 3))
        assert problem.cost.value(xs, us) == pytest.approx(croc.calc(list(xs), list(us)), rel=1e-12)
        np.testing.assert_allclose(
            problem.dynamics.step(xs[0], us[0]), croc.runningDatas[0].xnext, atol=1e-10
        )


def test_what_is_not_covered_is_refused_by_name():
    croc, _, arrays = crocoddyl_reaching("ur5", T=4)
    state = croc.runningModels[0].state
    dam = croc.runningModels[0].differential
    gravity = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControlGrav(state, 6))
    dam.costs.addCost("gravity", gravity, 1.0)
    with pytest.raises(CrocoddylConversionError, match="'gravity' has a ResidualModelControlGrav"):
        from_crocoddyl(croc)
    dam.costs.changeCostStatus("gravity", False)  # inactive costs are not features
    assert "gravity" not in from_crocoddyl(croc).cost.names
    smooth = crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelSmooth1Norm(6),
                                         crocoddyl.ResidualModelControl(state, 6))  # fmt: skip
    dam.costs.addCost("smooth", smooth, 1.0)
    with pytest.raises(CrocoddylConversionError, match="ActivationModelSmooth1Norm; .* covers"):
        from_crocoddyl(croc)
    dam.costs.removeCost("smooth")

    rk = crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.four, 0.01)
    with pytest.raises(
        CrocoddylConversionError, match="running model 0 is a IntegratedActionModelRK"
    ):
        from_crocoddyl(crocoddyl.ShootingProblem(croc.x0, [rk] * 3, croc.terminalModel))

    other = crocoddyl_reaching("ur5", T=4)[0].runningModels[0]  # the same model, another goal
    other.differential.costs.costs["goal"].cost.residual.reference = np.zeros(3)
    varying = crocoddyl.ShootingProblem(croc.x0, [croc.runningModels[0], other],
                                        croc.terminalModel)  # fmt: skip
    with pytest.raises(CrocoddylConversionError, match="running model 1 differs from running"):
        from_crocoddyl(varying)


def test_to_crocoddyl_refuses_other_names():
    croc, _, _ = crocoddyl_reaching("ur5", T=4)
    problem = from_crocoddyl(croc)
    other = crocoddyl_reaching("ur5", T=4)[0]
    other.terminalModel.differential.costs.removeCost("x_reg")
    with pytest.raises(CrocoddylConversionError, match=r"unknown \['terminal/x_reg'\]"):
        to_crocoddyl(problem, other)
    with pytest.raises(TypeError, match="takes a Problem, a LearnResult or a LinearCost"):
        to_crocoddyl(np.ones(5), croc)


# A better-conditioned UR5 reaching problem than the reference's (u_reg 1e-4 there), so that
# exact demonstrations pin the weights down to 1e-6 with a short horizon.
LEARNING_WEIGHTS = {
    "running": {"goal": 1.0, "x_reg": 0.1, "u_reg": 0.01},
    "terminal": {"goal": 100.0, "x_reg": 0.1},
}


@pytest.mark.slow  # about 5 s on a quiet 2-core machine, 30 s loaded
def test_dlm_recovers_the_weights_of_a_crocoddyl_problem_from_its_own_demos(rng):
    croc, _, arrays = crocoddyl_reaching("ur5", T=20, dt=0.03, weights=LEARNING_WEIGHTS)
    x0 = np.array(croc.x0)
    demos = []
    for start in np.random.default_rng(1).standard_normal((2, 6)):
        croc.x0 = np.concatenate((x0[:6] + 0.3 * start, x0[6:]))
        xs, us, _ = crocoddyl_solve(croc, th_stop=1e-16)  # Crocoddyl's own optimal motions
        demos.append(Trajectory(xs, us))
    croc.x0 = x0
    template = from_crocoddyl(croc)
    w_true = template.cost.weights.copy()
    w_init = w_true * np.array([1.4, 0.6, 1.3, 1.0, 0.7])  # terminal/goal is held: the scale
    learner = DirectLossMinimization(
        FDDP(max_iter=200, tol=1e-16), fixed="terminal/goal", tol=1e-15
    )
    fit = learner.fit(demos, template, weights_init=w_init)
    assert fit.success, fit.message
    np.testing.assert_allclose(fit.weights, w_true, rtol=1e-6)
    for model in croc.runningModels:  # wrong weights in Crocoddyl, then the learned ones
        model.differential.costs.costs["goal"].weight = 3.0
    to_crocoddyl(fit, croc)
    for name, weight in LEARNING_WEIGHTS["running"].items():
        assert croc.runningModels[7].differential.costs.costs[name].weight == pytest.approx(
            weight, rel=1e-6
        )
    for name, weight in LEARNING_WEIGHTS["terminal"].items():
        terminal = croc.terminalModel.differential.costs.costs[name].weight
        assert terminal == pytest.approx(weight, rel=1e-6)
