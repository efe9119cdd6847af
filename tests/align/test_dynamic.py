from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import robots
from ioc import MultibodyDynamics
from ioc.align import AlignPriors, align_demonstrations, dynamic
from ioc.align.checks import check_demos
from ioc.align.dynamic import DynamicNoise, DynamicParams
from ioc.align.kalman import Observations, smooth
from ioc.align.synthetic import airshow_maneuver, warped_demonstrations
from ioc.errors import ShapeError, ValidationError
from robots import helicopter


@pytest.fixture(scope="module")
def airshow():
    robot = robots.load("helicopter")
    dynamics = MultibodyDynamics.from_robot(robot, dt=0.01)
    xs, us = airshow_maneuver(dynamics, helicopter.hover_control(robot))
    return robot, dynamics, xs[:231], us[:230]  # climb and loop


def rotation(quaternion):
    x, y, z, w = quaternion
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_free_flyer_alignment_keeps_valid_rotations_and_a_monotone_objective(airshow):
    robot, dynamics, xs, _ = airshow
    demos = warped_demonstrations(dynamics.space, xs, 0.01, np.random.default_rng(0), n_demos=4)
    result = align_demonstrations(demos, dynamics=dynamics, max_iter=4)
    H = result.states.shape[0]
    assert result.states.shape == (H, robot.nq + robot.nv)
    assert result.controls.shape == (H - 1, robot.nu)
    assert len(result.trajectory) == H - 1
    for q in [result.intended, *result.aligned]:
        norms = np.linalg.norm(q[:, 3:7], axis=1)
        np.testing.assert_allclose(norms, 1.0, atol=1e-12)
        for quaternion in q[:: max(1, H // 20), 3:7]:
            R = rotation(quaternion)
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    objectives = np.array([info.objective for info in result.history])
    assert len(objectives) >= 3 and np.all(np.diff(objectives) >= 0.0), objectives
    for drift, demo in zip(result.drift, demos, strict=True):
        assert drift.shape == (demo.K, robot.nv)
    # the intended loop is close to the truth after re-timing its phase
    phase = np.linspace(0, len(xs) - 1, H).round().astype(int)
    assert np.sqrt(np.mean(np.sum((result.intended[:, :3] - xs[phase, :3]) ** 2, 1))) < 0.5


def test_known_start_and_end_configurations_are_met(airshow):
    _, dynamics, xs, _ = airshow
    demos = warped_demonstrations(dynamics.space, xs, 0.01, np.random.default_rng(1), n_demos=3)
    priors = AlignPriors(start=xs[0, :7], end=xs[-1, :7], std=1e-4)
    result = align_demonstrations(demos, dynamics=dynamics, max_iter=2, priors=priors)
    np.testing.assert_allclose(result.intended[0], xs[0, :7], atol=2e-3)
    np.testing.assert_allclose(result.intended[-1], xs[-1, :7], atol=2e-3)


def test_extended_smoother_with_linear_dynamics_equals_the_linear_smoother():
    # a point mass under semi-implicit Euler is linear: x' = F x + G u, so the smoother of the
    # deviations about any nominal, moved back onto the nominal, is the plain linear smoother
    robot = robots.load("point_mass")
    dynamics = MultibodyDynamics.from_robot(robot, dt=0.01)
    rng = np.random.default_rng(2)
    K, H, n = 3, 60, 2
    demos = []
    for _ in range(K):
        N = int(rng.integers(30, 40))
        s = np.linspace(0, 1, N)
        q = np.column_stack([np.sin(3 * s), s**2]) + 0.01 * rng.standard_normal((N, n))
        demos.append(SimpleNamespace(q=q, v=np.gradient(q, s, axis=0), t=0.02 * np.arange(N)))
    data = check_demos(demos, None, n)
    model = dynamic.DynamicsModel(dynamics, data, H=H, W=10)
    tau = [np.rint(np.arange(len(d.q)) * (H - 1) / (len(d.q) - 1)).astype(np.int64) for d in demos]
    theta = DynamicNoise(
        q_v=np.array([1e-3, 2e-3]),
        q_u=np.array([0.5, 0.3]),
        drift2=np.array([1e-6, 1e-6]),
        r_q=np.array([1e-4, 2e-4]),
        r_v=np.array([1e-2, 1e-2]),
    )
    d = model.d
    x_start, u_start = np.array([0.1, 0.0, 3.0, 0.0]), np.zeros(n)
    P0 = np.diag(rng.uniform(0.5, 2.0, d))
    results = []
    for scale in (0.0, 1.0):
        xbar = scale * rng.standard_normal((H, 4))
        ubar = scale * rng.standard_normal((H, n))
        m0 = np.zeros(d)
        m0[:4], m0[4:6] = x_start - xbar[0], u_start - ubar[0]
        fit = model.smooth_about(DynamicParams(theta, xbar, ubar), tau, m0, P0)
        xs, us = model.moved(fit, xbar, ubar)
        results.append((xs, us, fit.loglik))
    # the linear smoother built by hand: z = (q, v, u, c), x' = F x + G u
    h, mass = dynamics.dt, 1.0
    eye, zero = np.eye(n), np.zeros((n, n))
    A = np.eye(d)
    A[:4, :4] = np.block([[eye, h * eye], [zero, eye]])
    A[:4, 4:6] = np.vstack([h * h / mass * eye, h / mass * eye])
    C = [np.vstack([model.Cq[k], model.Cv]) for k in range(K)]
    r = np.concatenate([theta.r_q, theta.r_v])
    observations = Observations.stack(
        [
            Observations.repeated(tk, C[k], np.hstack([demos[k].q, demos[k].v]), r)
            for k, tk in enumerate(tau)
        ]
    )
    m0 = np.zeros(d)
    m0[:4], m0[4:6] = x_start, u_start
    linear = smooth(
        np.broadcast_to(A, (H - 1, d, d)),
        np.zeros((H - 1, d)),
        model.Q(theta),
        m0,
        P0,
        observations,
    )
    for xs, us, loglik in results:
        np.testing.assert_allclose(xs, linear.means[:, :4], atol=1e-8)
        np.testing.assert_allclose(us, linear.means[:, 4:6], atol=1e-7)
        assert loglik == pytest.approx(linear.loglik, rel=1e-9)


def test_bad_inputs_with_dynamics_are_rejected(airshow):
    robot, dynamics, xs, _ = airshow
    demos = warped_demonstrations(dynamics.space, xs, 0.01, np.random.default_rng(3), n_demos=2)
    with pytest.raises(ShapeError, match="expected \\(N_k, 7\\)"):
        align_demonstrations([d.q[:, :3] for d in demos], dynamics=dynamics)
    with pytest.raises(ShapeError, match="v has shape .* expected \\(N_k, nv\\)"):
        bad = SimpleNamespace(q=demos[0].q, v=demos[0].v[:, :3], t=demos[0].t)
        align_demonstrations([bad, demos[1]], dynamics=dynamics)
    with pytest.raises(TypeError, match="must be an ioc Dynamics"):
        align_demonstrations(demos, dynamics=object())
    slow = MultibodyDynamics.from_robot(robot, dt=0.002)
    with pytest.raises(ValidationError, match="dynamics.dt = 0.002"):
        align_demonstrations(demos, dynamics=slow)
    with pytest.raises(ShapeError, match="priors.start has shape \\(3,\\)"):
        align_demonstrations(demos, dynamics=dynamics, priors=AlignPriors(start=np.zeros(3)))
    with pytest.raises(ValidationError, match="at least two"):
        align_demonstrations(demos[:1], dynamics=dynamics)
    a = SimpleNamespace(q=demos[0].q, v=None, t=demos[0].t, robot="helicopter", name="a")
    b = SimpleNamespace(q=demos[1].q, v=None, t=demos[1].t, robot="quadrotor", name="b")
    with pytest.raises(ValidationError, match="demo 1 \\('b'\\) is of robot 'quadrotor'"):
        align_demonstrations([a, b], dynamics=dynamics)
