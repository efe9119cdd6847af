from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import robots
from ioc.data import Demonstration, DemoSet
from ioc.errors import NonFiniteError, ShapeError
from ioc.types import Trajectory


def make_demo(name="a", K=6, nq=2, nv=2, nu=2, rng=None, **overrides):
    rng = rng or np.random.default_rng(0)
    fields = dict(
        t=0.1 * np.arange(K),
        q=rng.standard_normal((K, nq)),
        v=rng.standard_normal((K, nv)),
        u=rng.standard_normal((K - 1, nu)),
    )
    fields.update(overrides)
    return Demonstration(name, **fields)


@pytest.fixture(scope="module")
def kinova():
    return robots.load("kinova")


def test_demonstration_arrays_are_read_only_copies():
    q = np.zeros((3, 2))
    demo = Demonstration("a", [0.0, 0.1, 0.2], q=q)
    q[0, 0] = 1.0
    assert demo.q[0, 0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        demo.q[0, 0] = 2.0
    assert demo.K == 3 and demo.duration == pytest.approx(0.2)
    assert (demo.nq, demo.nv, demo.nu) == (2, None, None)


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("q", np.zeros((5, 2)), r"demo 'reach_3': key 'q' has shape \(5, 2\); expected \(K, nq\)"),
        ("v", np.zeros((6,)), r"demo 'reach_3': key 'v' has shape \(6,\); expected \(K, nv\)"),
        ("u", np.zeros((6, 2)), r"key 'u' has shape \(6, 2\); expected \(K - 1, nu\) = \(5, nu\)"),
        ("p", np.zeros((6, 2)), r"key 'p' has shape \(6, 2\); expected \(K, 3\) = \(6, 3\)"),
    ],
)
def test_demonstration_shape_errors_name_demo_and_key(key, value, match):
    with pytest.raises(ShapeError, match=match):
        make_demo("reach_3", **{key: value})


def test_demonstration_rejects_non_monotone_time_nan_and_missing_observations():
    t = 0.1 * np.arange(20)
    t[17] = t[16]
    with pytest.raises(
        ValueError, match="demo 'reach_3': key 't' is not strictly increasing at index 17"
    ):
        Demonstration("reach_3", t, q=np.zeros((20, 2)))
    q = np.zeros((20, 2))
    q[4, 1] = np.nan
    with pytest.raises(
        NonFiniteError, match=r"demo 'b': key 'q' has non-finite entries in rows \[4\]"
    ):
        Demonstration("b", 0.1 * np.arange(20), q=q)
    with pytest.raises(ValueError, match="demo 'c': needs key 'q'"):
        Demonstration("c", [0.0, 1.0], v=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="frame 'tip' given without key 'p'"):
        Demonstration("d", [0.0, 1.0], q=np.zeros((2, 2)), frame="tip")
    with pytest.raises(ShapeError, match="K >= 2"):
        Demonstration("e", [0.0], q=np.zeros((1, 2)))


def test_task_space_only_demonstration():
    demo = Demonstration("p", [0.0, 0.5, 1.0], p=np.ones((3, 3)), frame="tip")
    assert demo.q is None
    with pytest.raises(ValueError, match="demo 'p': key 'q' is missing"):
        demo.states()


def test_states_stack_q_and_v_and_to_trajectory():
    demo = make_demo()
    xs = demo.states()
    np.testing.assert_array_equal(xs, np.hstack((demo.q, demo.v)))
    trajectory = demo.to_trajectory()
    assert isinstance(trajectory, Trajectory) and len(trajectory) == demo.K - 1
    np.testing.assert_array_equal(trajectory.us, demo.u)
    with pytest.raises(ValueError, match="demo 'a': key 'u' is missing"):
        make_demo(u=None).to_trajectory()


def test_velocity_estimate_is_exact_for_quadratic_q_on_non_uniform_grid():
    t = np.array([0.0, 0.1, 0.25, 0.3, 0.5, 0.55])
    a, b, c = np.array([1.0, -2.0]), np.array([0.5, 3.0]), np.array([-1.0, 2.0])
    q = a + np.outer(t, b) + np.outer(t**2, c)
    xs = Demonstration("a", t, q=q).states()
    v_true = b + 2 * np.outer(t, c)
    # Interior samples: second order, exact on quadratics; ends: one-sided, exact on lines.
    np.testing.assert_allclose(xs[1:-1, 2:], v_true[1:-1], atol=1e-12)
    line = Demonstration("b", t, q=a + np.outer(t, b)).states()
    np.testing.assert_allclose(line[:, 2:], np.broadcast_to(b, (6, 2)), atol=1e-12)


def test_velocity_estimate_on_continuous_joints_uses_the_tangent_space(kinova, rng):
    model = kinova.model
    q0 = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    v = rng.uniform(-2, 2, model.nv)
    t = 0.02 * np.arange(40)
    q = np.array([pin.integrate(model, q0, s * v) for s in t])
    xs = Demonstration("k", t, q=q).states(kinova)  # a RobotModel holding the model
    assert xs.shape == (40, model.nq + model.nv)
    np.testing.assert_allclose(xs[:, model.nq :], np.broadcast_to(v, (40, model.nv)), atol=1e-9)
    with pytest.raises(
        ShapeError, match=r"key 'v' has shape \(40, 5\); expected \(K, nv\) = \(40, 6\)"
    ):
        Demonstration("k", t, q=q, v=np.zeros((40, 5))).states(model)


def test_resample_of_linear_in_time_signals_is_exact():
    t = np.array([0.0, 0.07, 0.2, 0.33, 0.4, 1.0])
    a, b = np.array([0.3, -1.0]), np.array([2.0, 0.5])
    p = np.outer(t, [1.0, 2.0, 3.0])
    u = np.arange(5.0)[:, None] * np.ones((1, 2))
    demo = Demonstration("a", t, q=a + np.outer(t, b), v=np.outer(t, b), u=u, p=p, frame="tip")
    new = demo.resample(0.1)
    s = 0.1 * np.arange(11)
    np.testing.assert_array_equal(new.t, s)
    np.testing.assert_allclose(new.q, a + np.outer(s, b), rtol=0, atol=1e-14)
    np.testing.assert_allclose(new.v, np.outer(s, b), rtol=0, atol=1e-14)
    np.testing.assert_allclose(new.p, np.outer(s, [1.0, 2.0, 3.0]), rtol=0, atol=1e-14)
    # Zero-order hold: the control of the old interval containing each new start time.
    expected = np.searchsorted(t, s[:-1], side="right") - 1
    np.testing.assert_array_equal(new.u[:, 0], expected.astype(float))
    assert (new.name, new.frame) == ("a", "tip")


def test_resample_keeps_whole_steps_only_and_rejects_too_large_dt():
    demo = make_demo(K=6)  # t = 0 .. 0.5
    assert demo.resample(0.2).K == 3  # 0, 0.2, 0.4
    assert demo.resample(0.05).K == 11  # the end point despite rounding in 0.5 / 0.05
    with pytest.raises(ValueError, match="exceeds the duration"):
        demo.resample(0.6)
    with pytest.raises(ValueError, match="dt must be a positive"):
        demo.resample(0.0)


def test_resample_on_continuous_joints_interpolates_on_the_manifold(kinova, rng):
    model = kinova.model
    circles = [j.idx_q for j in model.joints[1:] if j.nq == 2]
    assert circles, "kinova has continuous joints"
    qs = [pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq)) for _ in range(3)]
    demo = Demonstration("k", [0.0, 1.0, 2.0], q=np.array(qs))
    new = demo.resample(0.25, model)
    for i in circles:
        np.testing.assert_allclose(np.hypot(new.q[:, i], new.q[:, i + 1]), 1.0, atol=1e-12)
    np.testing.assert_allclose(new.q[2], pin.interpolate(model, qs[0], qs[1], 0.5), atol=1e-12)
    np.testing.assert_allclose(new.q[4], qs[1], atol=1e-12)
    # The same data interpolated as a vector leaves the unit circle.
    flat = demo.resample(0.25)
    assert max(abs(np.hypot(flat.q[2, i], flat.q[2, i + 1]) - 1) for i in circles) > 1e-3


def test_demo_set_indexing_iteration_and_meta():
    demos = [make_demo(name) for name in ("a", "b", "c")]
    demo_set = DemoSet(demos, robot="double_pendulum", dt=0.1, units="SI", source="test")
    assert len(demo_set) == 3 and demo_set.names == ("a", "b", "c")
    assert demo_set[1] is demo_set["b"] and demo_set[-1].name == "c"
    assert [d.name for d in demo_set] == ["a", "b", "c"]
    assert "a" in demo_set and "z" not in demo_set
    sub = demo_set[1:]
    assert isinstance(sub, DemoSet) and sub.names == ("b", "c") and sub.meta == demo_set.meta
    assert demo_set.meta == {
        "format": "ioc-demos",
        "version": 1,
        "robot": "double_pendulum",
        "dt": 0.1,
        "units": "SI",
        "source": "test",
    }
    assert all(d.robot == "double_pendulum" for d in demo_set)  # normalised to the set's robot
    assert (demo_set.nq, demo_set.nv, demo_set.nu) == (2, 2, 2)
    with pytest.raises(KeyError, match="no demo named 'z'"):
        demo_set["z"]
    with pytest.raises(AttributeError):
        demo_set.robot = "ur5"


def test_demo_set_rejects_duplicates_foreign_robots_and_inconsistent_sizes():
    with pytest.raises(ValueError, match="duplicate demo name 'a'"):
        DemoSet([make_demo("a"), make_demo("a")])
    foreign = Demonstration("b", [0.0, 1.0], q=np.zeros((2, 2)), robot="ur5")
    with pytest.raises(ValueError, match="demo 'b' is from robot 'ur5'"):
        DemoSet([make_demo("a"), foreign], robot="double_pendulum")
    with pytest.raises(ValueError, match="demo 'b' is from robot 'ur5' but demo 'a'"):
        DemoSet([make_demo("a", robot="panda"), foreign])
    with pytest.raises(
        ShapeError,
        match=r"demo 'reach_3': key 'v' has shape \(50, 5\); expected \(K, nv\) = \(50, 6\)",
    ):
        DemoSet(
            [make_demo("a", K=50, nq=6, nv=6, nu=6), make_demo("reach_3", K=50, nq=6, nv=5, nu=6)]
        )
    with pytest.raises(ValueError, match="demo 'a': key 't' is not sampled at dt = 0.2"):
        DemoSet([make_demo("a")], dt=0.2)


def test_check_robot(double_pendulum):
    demo_set = DemoSet([make_demo("a")], robot="double_pendulum")
    assert demo_set.check_robot(double_pendulum) is demo_set
    with pytest.raises(ValueError, match="for robot 'double_pendulum'; got robot 'kinova'"):
        demo_set.check_robot(robots.load("kinova"))
    wrong = DemoSet([make_demo("a", nq=3)])  # no robot name: only the sizes are checked
    with pytest.raises(
        ShapeError,
        match=r"demo 'a': key 'q' has shape \(6, 3\); expected \(K, nq\) = \(6, 2\) for robot",
    ):
        wrong.check_robot(double_pendulum)
    with pytest.raises(ValueError, match="frame 'hand' is not a frame of robot"):
        DemoSet([Demonstration("p", [0.0, 1.0], p=np.zeros((2, 3)), frame="hand")]).check_robot(
            double_pendulum
        )
