from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio
import pytest

import robots
from robots import RobotModel, helicopter, quadrotor

ALL_NAMES = robots.names()
FREE_FLYERS = {"quadrotor": quadrotor, "helicopter": helicopter}


@pytest.fixture(scope="module")
def loaded() -> dict[str, RobotModel]:
    return {name: robots.load(name) for name in ALL_NAMES}


def frame_position(robot: RobotModel, q: np.ndarray, frame: str | None = None) -> np.ndarray:
    data = robot.model.createData()
    pinocchio.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.frame_id(frame)].translation.copy()


def test_names_are_sorted_and_complete():
    expected = {
        "ur5",
        "talos_arm",
        "panda",
        "kinova",
        "double_pendulum",
        "planar_arm",
        "cartpole",
        "point_mass",
        "quadrotor",
        "helicopter",
    }
    assert set(ALL_NAMES) == expected
    assert list(ALL_NAMES) == sorted(ALL_NAMES)


@pytest.mark.parametrize("name", ALL_NAMES)
def test_every_robot_loads_with_consistent_shapes(loaded, name):
    robot = loaded[name]
    assert isinstance(robot, RobotModel)
    assert robot.name == name
    assert robot.description and "\n" not in robot.description
    assert robot.q0.shape == (robot.nq,)
    assert robot.actuation.shape == (robot.nv, robot.nu)
    assert robot.damping.shape == (robot.nv,)
    assert robot.u_lower.shape == robot.u_upper.shape == (robot.nu,)
    for array in (robot.q0, robot.actuation, robot.damping, robot.u_lower, robot.u_upper):
        assert array.dtype == np.float64
        assert np.all(np.isfinite(array))
    assert np.all(robot.u_lower < robot.u_upper)
    assert np.all(robot.damping >= 0.0)


@pytest.mark.parametrize("name", ALL_NAMES)
def test_reference_configuration_is_valid(loaded, name):
    robot = loaded[name]
    np.testing.assert_allclose(pinocchio.normalize(robot.model, robot.q0), robot.q0, atol=1e-12)


@pytest.mark.parametrize("name", ALL_NAMES)
def test_default_frame_exists(loaded, name):
    robot = loaded[name]
    frame_id = robot.frame_id()
    assert robot.model.frames[frame_id].name == robot.frame
    assert np.all(np.isfinite(frame_position(robot, robot.q0)))


@pytest.mark.parametrize("name", ALL_NAMES)
def test_arrays_are_read_only(loaded, name):
    robot = loaded[name]
    with pytest.raises(ValueError, match="read-only"):
        robot.q0[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        robot.actuation[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        robot.frame = "other"  # type: ignore[misc]


def test_construction_copies_caller_arrays(loaded):
    robot = loaded["point_mass"]
    q0 = np.array([0.5, -0.5])
    variant = dataclasses.replace(robot, q0=q0)
    q0[0] = 3.0
    assert variant.q0[0] == 0.5


def test_unknown_robot_lists_known_names():
    with pytest.raises(ValueError, match="unknown robot 'ur6'") as error:
        robots.load("ur6")
    for name in ALL_NAMES:
        assert name in str(error.value)


def test_unknown_option_is_a_type_error():
    with pytest.raises(TypeError, match="n_link"):
        robots.load("planar_arm", n_link=3)
    with pytest.raises(TypeError, match="payload"):
        robots.load("ur5", payload=1.0)


def test_unknown_frame_lists_frames(loaded):
    robot = loaded["ur5"]
    with pytest.raises(ValueError, match="no frame 'tool1'.*tool0"):
        robot.frame_id("tool1")


def test_bad_shapes_name_the_field(loaded):
    robot = loaded["ur5"]
    with pytest.raises(ValueError, match=r"q0 has shape \(5,\); expected \(nq,\) = \(6,\)"):
        dataclasses.replace(robot, q0=np.zeros(5))
    with pytest.raises(ValueError, match=r"actuation has shape \(6, 6, 1\)"):
        dataclasses.replace(robot, actuation=np.zeros((6, 6, 1)))
    with pytest.raises(ValueError, match=r"u_upper has shape \(5,\); expected \(nu,\)"):
        dataclasses.replace(robot, u_upper=np.ones(5))
    with pytest.raises(ValueError, match="no frame"):
        dataclasses.replace(robot, frame="nowhere")


def test_loads_are_independent():
    first, second = robots.load("double_pendulum"), robots.load("double_pendulum")
    assert first.model is not second.model
    assert first.model.nframes == second.model.nframes


def test_arms_are_fully_actuated_and_undamped(loaded):
    for name in ("ur5", "talos_arm", "panda", "kinova", "double_pendulum", "planar_arm"):
        robot = loaded[name]
        np.testing.assert_array_equal(robot.actuation, np.eye(robot.nv))
        np.testing.assert_array_equal(robot.damping, np.zeros(robot.nv))
        np.testing.assert_array_equal(robot.u_lower, -robot.u_upper)


def test_urdf_effort_limits_become_bounds(loaded):
    np.testing.assert_array_equal(loaded["ur5"].u_upper, [150, 150, 150, 28, 28, 28])
    # the double pendulum's URDF declares effort 0: the documented default applies
    np.testing.assert_array_equal(loaded["double_pendulum"].u_upper, [5.0, 5.0])


def test_talos_arm_keeps_the_gripper_joint(loaded):
    robot = loaded["talos_arm"]
    assert robot.nq == robot.nv == 7
    assert "gripper_left_joint" in list(robot.model.names)
    assert robot.frame == "gripper_left_joint"


def test_panda_is_reduced_to_the_arm(loaded):
    robot = loaded["panda"]
    assert robot.nq == robot.nv == robot.nu == 7
    assert robot.frame == "panda_hand_tcp"
    assert not any("finger_joint" in name for name in robot.model.names)
    for geometry in (robot.visual_model, robot.collision_model):
        assert geometry is not None and geometry.ngeoms > 0
        assert max(obj.parentJoint for obj in geometry.geometryObjects) < robot.model.njoints
    np.testing.assert_allclose(robot.q0, [0, -0.785398, 0, -2.35619, 0, 1.5707, 0.785398])


def test_kinova_has_continuous_joints(loaded):
    robot = loaded["kinova"]
    assert (robot.nq, robot.nv, robot.nu) == (9, 6, 6)
    assert robot.frame == "j2s6s200_end_effector"


def test_double_pendulum_tip_is_beyond_the_elbow(loaded):
    robot = loaded["double_pendulum"]
    tip = frame_position(robot, robot.q0)
    elbow = frame_position(robot, robot.q0, "link2")
    np.testing.assert_allclose(tip - elbow, [0.0, 0.0, 0.22], atol=1e-12)


@pytest.mark.parametrize("n_links", [1, 2, 3])
def test_planar_arm_tip_at_zero_is_the_sum_of_link_lengths(n_links):
    robot = robots.load("planar_arm", n_links=n_links, link_length=0.7)
    assert robot.model.njoints - 1 == n_links
    assert robot.nq == robot.nv == robot.nu == n_links
    np.testing.assert_allclose(
        frame_position(robot, np.zeros(n_links)), [0.7 * n_links, 0.0, 0.0], atol=1e-12
    )


def test_planar_arm_defaults_match_the_ioc_two_link_arm(loaded):
    robot = loaded["planar_arm"]
    assert robot.nq == 2
    np.testing.assert_array_equal(robot.model.gravity.linear, [0.0, 0.0, 0.0])
    assert pinocchio.computeTotalMass(robot.model) == pytest.approx(2.0)
    np.testing.assert_allclose(
        frame_position(robot, np.array([np.pi / 2, 0.0])), [0, 2, 0], atol=1e-12
    )


def test_planar_arm_gravity_pulls_along_minus_y():
    robot = robots.load("planar_arm", n_links=3, gravity=9.81)
    np.testing.assert_array_equal(robot.model.gravity.linear, [0.0, -9.81, 0.0])
    # holding the stretched arm horizontal needs m g l n^2 / 2 at the shoulder
    data = robot.model.createData()
    tau = pinocchio.rnea(robot.model, data, np.zeros(3), np.zeros(3), np.zeros(3))
    assert tau[0] == pytest.approx(9.81 * 3**2 / 2)
    assert robot.u_upper[0] > tau[0]


def test_cartpole_actuates_only_the_cart(loaded):
    robot = loaded["cartpole"]
    assert (robot.nq, robot.nv, robot.nu) == (2, 2, 1)
    np.testing.assert_array_equal(robot.actuation, [[1.0], [0.0]])
    np.testing.assert_allclose(frame_position(robot, np.array([0.3, 0.0])), [0.3, 0.0, 0.5])
    np.testing.assert_allclose(
        frame_position(robot, np.array([0.0, np.pi / 2])), [0.5, 0.0, 0.0], atol=1e-12
    )
    np.testing.assert_allclose(robot.model.gravity.linear, [0.0, 0.0, -9.81])
    assert pinocchio.computeTotalMass(robot.model) == pytest.approx(1.1)


@pytest.mark.parametrize("dim", [2, 3])
def test_point_mass_is_a_double_integrator(dim):
    robot = robots.load("point_mass", dim=dim, mass=2.5)
    assert robot.nq == robot.nv == robot.nu == dim
    np.testing.assert_array_equal(robot.model.gravity.vector, np.zeros(6))
    rng = np.random.default_rng(0)
    data = robot.model.createData()
    for _ in range(3):
        q, v, u = rng.normal(size=(3, dim))
        a = pinocchio.aba(robot.model, data, q, v, robot.actuation @ u - robot.damping * v)
        np.testing.assert_allclose(a, u / 2.5, atol=1e-12)
    np.testing.assert_allclose(
        frame_position(robot, np.arange(1.0, dim + 1)), [1, 2, 3][:dim] + [0] * (3 - dim)
    )


def test_point_mass_rejects_other_dimensions():
    with pytest.raises(ValueError, match="dim"):
        robots.load("point_mass", dim=4)


@pytest.mark.parametrize("name", sorted(FREE_FLYERS))
def test_free_flyer_hovers_with_the_hover_control(loaded, name):
    robot = loaded[name]
    assert robot.model.joints[1].shortname() == "JointModelFreeFlyer"
    assert (robot.nq, robot.nv) == (7, 6)
    np.testing.assert_array_equal(robot.q0, [0, 0, 0, 0, 0, 0, 1])
    u_hover = FREE_FLYERS[name].hover_control(robot)
    assert u_hover.shape == (robot.nu,)
    assert np.all(u_hover > robot.u_lower) and np.all(u_hover < robot.u_upper)
    data = robot.model.createData()
    a = pinocchio.aba(robot.model, data, robot.q0, np.zeros(6), robot.actuation @ u_hover)
    np.testing.assert_allclose(a, np.zeros(6), atol=1e-9)


@pytest.mark.parametrize("name", sorted(FREE_FLYERS))
def test_free_flyer_thrust_is_along_body_z(loaded, name):
    # tau is the body wrench in the local frame: tilting the body tilts the thrust with it
    robot = loaded[name]
    rotation = pinocchio.utils.rpyToMatrix(0.3, -0.2, 0.5)
    q = np.concatenate([[1.0, 2.0, 3.0], pinocchio.Quaternion(rotation).coeffs()])
    u = FREE_FLYERS[name].hover_control(robot)
    data = robot.model.createData()
    a = pinocchio.aba(robot.model, data, q, np.zeros(6), robot.actuation @ u)
    mass = pinocchio.computeTotalMass(robot.model)
    thrust = robot.actuation[:3] @ u
    world_acceleration = rotation @ a[:3]
    np.testing.assert_allclose(
        world_acceleration, rotation @ thrust / mass + robot.model.gravity.linear, atol=1e-9
    )
    np.testing.assert_allclose(a[3:], 0.0, atol=1e-9)


def test_quadrotor_rotor_layout(loaded):
    robot = loaded["quadrotor"]
    d, k = quadrotor.ARM_LENGTH, quadrotor.TORQUE_COEFFICIENT / quadrotor.THRUST_COEFFICIENT
    rotors = np.array([[d, 0, 0], [0, d, 0], [-d, 0, 0], [0, -d, 0]])
    spin = np.array([-1.0, 1.0, -1.0, 1.0])
    for i, (position, direction) in enumerate(zip(rotors, spin, strict=True)):
        force = np.array([0.0, 0.0, 1.0])
        torque = np.cross(position, force) + direction * k * force
        np.testing.assert_allclose(robot.actuation[:, i], np.concatenate([force, torque]))
    np.testing.assert_allclose(quadrotor.hover_control(robot), 1.477 * 9.81 / 4)
    np.testing.assert_array_equal(robot.u_lower, np.zeros(4))


def test_helicopter_parameters(loaded):
    robot = loaded["helicopter"]
    assert pinocchio.computeTotalMass(robot.model) == pytest.approx(5.0)
    assert robot.frame == "body"
    assert np.all(robot.damping > 0.0)
    np.testing.assert_allclose(
        helicopter.hover_control(robot), [0, 0, 0, helicopter.HOVER_COLLECTIVE]
    )
    assert 0.2 < helicopter.HOVER_COLLECTIVE < 0.6
    # one control per axis: roll, pitch, yaw torques and body-z thrust
    wrench_axes = [int(np.flatnonzero(column)[0]) for column in robot.actuation.T]
    assert wrench_axes == [3, 4, 5, 2]
    assert np.count_nonzero(robot.actuation) == 4


def test_helicopter_damping_opposes_body_velocity(loaded):
    robot = loaded["helicopter"]
    u = helicopter.hover_control(robot)
    v = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    data = robot.model.createData()
    a = pinocchio.aba(robot.model, data, robot.q0, v, robot.actuation @ u - robot.damping * v)
    # forward flight decelerates and the yaw rate decays, each at damping / inertia
    assert a[0] == pytest.approx(-helicopter.LINEAR_DAMPING[0] * 2.0 / helicopter.MASS)
    assert a[5] == pytest.approx(-helicopter.ANGULAR_DAMPING[2] * 3.0 / helicopter.INERTIA[2])
