"""robots.from_urdf on the hand-written test arm, example-robot-data's own URDFs and bad files."""

from __future__ import annotations

import shutil
from pathlib import Path

import example_robot_data
import numpy as np
import pinocchio as pin
import pytest

import robots
from robots import urdf as urdf_module

ARM3 = Path(__file__).parent.parent / "data" / "arm3.urdf"
ERD = Path(example_robot_data.getModelPath("ur_description/urdf/ur5_robot.urdf"))
"""example-robot-data's ``robots`` folder; ``package://example-robot-data/robots/...`` URIs
resolve from its grandparent."""


def erd_urdf(name: str) -> tuple[Path, object]:
    loader = example_robot_data.ROBOTS[name]
    return ERD / loader.path / loader.urdf_subpath / loader.urdf_filename, loader


def frame_position(robot, q, frame=None):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    return data.oMf[robot.frame_id(frame)].translation.copy()


def test_test_arm_kinematics_match_the_hand_computed_ones():
    robot = robots.from_urdf(ARM3, locked_joints=["finger_joint"])
    assert (robot.nq, robot.nv, robot.nu) == (3, 3, 3)
    assert robot.frame == "tool0"
    assert robot.name.startswith("urdf:arm3@")
    np.testing.assert_array_equal(robot.u_upper, [20, 15, 5])
    np.testing.assert_array_equal(robot.actuation, np.eye(3))
    # yaw about z, then pitch about y at heights 0.35 and 0.75; tool 0.3 beyond the elbow.
    yaw, a, b = 0.4, 0.7, -0.5
    reach = 0.4 * np.sin(a) + 0.3 * np.sin(a + b)
    height = 0.35 + 0.4 * np.cos(a) + 0.3 * np.cos(a + b)
    expected = [reach * np.cos(yaw), reach * np.sin(yaw), height]
    np.testing.assert_allclose(frame_position(robot, [yaw, a, b]), expected, atol=1e-12)
    # gravity on the rods: the elbow carries link3 (1 kg, centre 0.15 m out)
    tau = pin.rnea(robot.model, robot.model.createData(), np.array([0, 0, np.pi / 2]),
                   np.zeros(3), np.zeros(3))  # fmt: skip
    assert tau[2] == pytest.approx(-9.81 * 0.15 * 1.0 - 9.81 * 0.05 * 0.3, rel=1e-9)


def test_unlocked_joints_q0_inside_limits_and_locked_values():
    robot = robots.from_urdf(ARM3)
    assert robot.nq == 4 and robot.q0[3] == pytest.approx(0.01)  # neutral 0 moved to the limit
    locked = robots.from_urdf(ARM3, locked_joints={"finger_joint": 0.03}, frame="finger")
    np.testing.assert_allclose(frame_position(locked, np.zeros(3))[0], 0.05, atol=1e-12)
    assert robots.from_urdf(ARM3, q0=[0.1, 0.2, 0.3, 0.02]).q0[2] == pytest.approx(0.3)


def test_free_flyer_adds_an_unactuated_base():
    robot = robots.from_urdf(ARM3, free_flyer=True, locked_joints=["finger_joint"])
    assert (robot.nq, robot.nv, robot.nu) == (10, 9, 3)
    assert robot.frame == "base_link"
    np.testing.assert_array_equal(robot.actuation[:6], 0.0)
    np.testing.assert_array_equal(robot.actuation[6:], np.eye(3))


@pytest.mark.parametrize(
    "name, registry",
    [("ur5", "ur5"),
     pytest.param("panda", "panda", marks=pytest.mark.slow),  # meshes: 5-15 s each
     pytest.param("kinova", "kinova", marks=pytest.mark.slow)],
)  # fmt: skip
def test_example_robot_data_urdfs_match_the_registry_robots(name, registry, rng):
    path, _ = erd_urdf(name)
    locked = {}
    if name == "panda":  # the registry locks the fingers at the loader's q0
        wrapper = example_robot_data.load("panda")
        locked = {j: wrapper.q0[wrapper.model.idx_qs[wrapper.model.getJointId(j)]]
                  for j in robots.panda.LOCKED_JOINTS}  # fmt: skip
    reference = robots.load(registry)
    robot = robots.from_urdf(
        path, package_dirs=[ERD.parent.parent], locked_joints=locked, frame=reference.frame
    )
    assert list(robot.model.names) == list(reference.model.names)
    assert (robot.nq, robot.nv, robot.nu) == (reference.nq, reference.nv, reference.nu)
    assert robot.visual_model is not None and robot.visual_model.ngeoms > 0  # meshes found
    for _ in range(3):
        q = pin.randomConfiguration(reference.model)
        p, p_ref = frame_position(robot, q), frame_position(reference, q)
        np.testing.assert_allclose(p, p_ref, atol=1e-12)
        v = rng.standard_normal(robot.nv)
        tau = rng.standard_normal(robot.nv)
        np.testing.assert_allclose(
            pin.aba(robot.model, robot.model.createData(), q, v, tau),
            pin.aba(reference.model, reference.model.createData(), q, v, tau),
            rtol=1e-9, atol=1e-9,
        )  # fmt: skip


@pytest.mark.slow
def test_a_free_flyer_robot_of_example_robot_data():
    path, loader = erd_urdf("solo12")
    assert loader.free_flyer
    robot = robots.from_urdf(path, package_dirs=[ERD.parent.parent], free_flyer=True)
    reference = example_robot_data.load("solo12").model
    assert (robot.nq, robot.nv, robot.nu) == (reference.nq, reference.nv, reference.nv - 6)
    q = pin.randomConfiguration(reference)
    q[:3] = 0.0
    data, ref_data = robot.model.createData(), reference.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    pin.framesForwardKinematics(reference, ref_data, q)
    for frame in ("FL_FOOT", "HR_FOOT"):
        np.testing.assert_allclose(
            data.oMf[robot.model.getFrameId(frame)].translation,
            ref_data.oMf[reference.getFrameId(frame)].translation,
            atol=1e-12,
        )


def test_missing_meshes_warn_and_kinematics_still_work(tmp_path):
    path, _ = erd_urdf("ur5")
    copy = tmp_path / "ur5.urdf"
    shutil.copy(path, copy)
    missing = r"no visual model: Mesh .* not be found; no collision model: .*searched"
    with pytest.warns(UserWarning, match=missing):
        robot = robots.from_urdf(copy, frame="tool0")  # no package_dirs: meshes not found
    assert robot.visual_model is None and robot.collision_model is None
    reference = robots.load("ur5")
    q = np.array([0.3, -0.5, 0.8, 0.1, -0.2, 0.4])
    np.testing.assert_allclose(frame_position(robot, q), frame_position(reference, q), atol=1e-12)


def test_the_name_follows_the_joints_not_the_file(tmp_path):
    base = robots.from_urdf(ARM3, locked_joints=["finger_joint"])
    moved = tmp_path / "elsewhere.urdf"
    moved.write_text(ARM3.read_text().replace('length="0.1"', 'length="0.2"'))  # geometry edit
    assert robots.from_urdf(moved, locked_joints=["finger_joint"]).name == base.name
    assert robots.from_urdf(ARM3).name != base.name  # the finger joint is a column of q
    renamed = tmp_path / "renamed.urdf"
    renamed.write_text(ARM3.read_text().replace('"elbow"', '"knee"'))
    assert robots.from_urdf(renamed, locked_joints=["finger_joint"]).name != base.name


def bad(tmp_path, text):
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    return path


def edited(old, new):
    text = ARM3.read_text()
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    "text, message",
    [
        ("<robot name='x'><link name='a'/>", r"not valid XML \(no element found: line 1"),
        ("<model/>", r"root element is <model>; a URDF has <robot>"),
        ("<robot name='x'/>", "no <link>"),
        (edited('type="prismatic"', 'type="ball"'), r"joint 'finger_joint' has type 'ball'"),
        (edited('<parent link="link2"/>', '<parent link="link9"/>'),
         r"joint 'elbow': parent link 'link9' is not a <link>"),
        (edited('<link name="tool0"/>', '<link name="tool0"/><link name="spare"/>'),
         r"2 trees \(roots: base_link, spare\)"),
        (edited('<link name="tool0"/>', '<link name="link1"/>'), "two links are named 'link1'"),
    ],
)  # fmt: skip
def test_bad_files_give_one_clear_error(tmp_path, text, message):
    with pytest.raises(robots.URDFError, match=message):
        robots.from_urdf(bad(tmp_path, text))


def test_bad_paths_and_options(tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        robots.from_urdf(tmp_path / "none.urdf")
    with pytest.raises(FileNotFoundError, match="is a folder"):
        robots.from_urdf(tmp_path)
    with pytest.raises(ValueError, match="has no frame 'hand'; its frames are: universe"):
        robots.from_urdf(ARM3, frame="hand")
    with pytest.raises(robots.URDFError, match="locked joint 'wrist' is not a joint.*yaw"):
        robots.from_urdf(ARM3, locked_joints=["wrist"])
    with pytest.raises(robots.URDFError, match="has 2 coordinates; expected 1"):
        robots.from_urdf(ARM3, locked_joints={"finger_joint": [0.0, 1.0]})
    with pytest.raises(robots.URDFError, match=r"q0 has shape \(3,\); expected \(nq,\) = \(4,\)"):
        robots.from_urdf(ARM3, q0=[0, 0, 0])
    (tmp_path / "binary.urdf").write_bytes(b"\xff\xfe<robot/>")
    with pytest.raises(robots.URDFError, match="not UTF-8"):
        robots.from_urdf(tmp_path / "binary.urdf")
    monkeypatch.setattr(urdf_module, "MAX_URDF_BYTES", 100)
    with pytest.raises(robots.URDFError, match="a URDF file is at most 100 bytes"):
        robots.from_urdf(ARM3)
