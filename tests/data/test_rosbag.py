"""ioc.data.rosbag: JointState topics of ROS 1 and ROS 2 bags written by rosbags itself."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from ioc.data import DemoFileError
from tests.data.arm3 import JOINTS, URDF

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from ioc.data.rosbag import load_rosbag  # noqa: E402

ARM = robots.from_urdf(URDF, locked_joints=["finger_joint"])
STEP = 10_000_000  # 10 ms in ns
START = 1_765_000_000 * 10**9


def messages(n=40, names=(*JOINTS, "finger_joint"), shuffle=False, effort=True, pause=None):
    """(ns, names, position, velocity, effort) of a motion at 100 Hz."""
    out, t = [], START
    for k in range(n):
        if pause is not None and k == n // 2:
            t += pause
        order = list(names)[::-1] if shuffle and k % 2 else list(names)
        q = {j: 0.01 * k * (i + 1) for i, j in enumerate(names)}
        position = np.array([q[j] for j in order])
        out.append((t, order, position, 0.5 * position, position if effort else np.zeros(0)))
        t += STEP
    return out


def write_ros2(path, rows, storage=StoragePlugin.SQLITE3, topic="/joint_states", stamp=True):
    store = get_typestore(Stores.ROS2_HUMBLE)
    _write(Writer(path, version=8, storage_plugin=storage), store, rows, topic, stamp, "cdr")


def write_ros1(path, rows, topic="/joint_states"):
    _write(Writer1(path), get_typestore(Stores.ROS1_NOETIC), rows, topic, True, "ros1")


def _write(writer, store, rows, topic, stamp, kind):
    types = store.types
    state = types["sensor_msgs/msg/JointState"]
    header, time = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    serialize = store.serialize_cdr if kind == "cdr" else store.serialize_ros1
    with writer:
        connection = writer.add_connection(topic, state.__msgtype__, typestore=store)
        other = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for ns, names, position, velocity, effort in rows:
            sec, nanosec = (ns // 10**9, ns % 10**9) if stamp else (0, 0)
            fields = {"stamp": time(sec=sec, nanosec=nanosec), "frame_id": ""}
            if kind == "ros1":
                fields["seq"] = 0
            message = state(header=header(**fields), name=names, position=position,
                            velocity=velocity, effort=effort)  # fmt: skip
            writer.write(connection, ns, serialize(message, state.__msgtype__))
        text = types["std_msgs/msg/String"](data="hello")
        writer.write(other, START, serialize(text, "std_msgs/msg/String"))


def expected_q(n=40):
    return 0.01 * np.arange(n)[:, None] * np.arange(1, 4)


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap", "mcap file"])
def test_every_bag_format(tmp_path, kind):
    rows = messages()
    if kind == "ros1":
        path = tmp_path / "run.bag"
        write_ros1(path, rows)
    else:
        storage = StoragePlugin.MCAP if kind.startswith("mcap") else StoragePlugin.SQLITE3
        path = tmp_path / "run"
        write_ros2(path, rows, storage)
        if kind == "mcap file":
            path = path / "run.mcap"
    demos = load_rosbag(path, ARM)
    assert demos.names == ("run",) and demos.dt == pytest.approx(0.01)
    np.testing.assert_allclose(demos[0].q, expected_q(), atol=1e-12)
    np.testing.assert_allclose(demos[0].v, 0.5 * expected_q(), atol=1e-12)
    np.testing.assert_allclose(demos[0].u, expected_q()[:-1], atol=1e-12)
    assert "ignored recorded joints: finger_joint" in demos.source


def test_split_gap_name_order_and_missing_stamps(tmp_path):
    path = tmp_path / "run"
    write_ros2(path, messages(shuffle=True, effort=False, pause=3 * 10**9), stamp=False)
    demos = load_rosbag(path, ARM, split_gap=1.0, dt=0.02)
    assert demos.names == ("run_0", "run_1") and demos[0].u is None
    np.testing.assert_allclose(demos[0].q, expected_q()[:20:2], atol=1e-12)
    np.testing.assert_allclose(demos[1].q, expected_q()[20::2], atol=1e-12)


def test_joint_map_renames_recorded_joints(tmp_path):
    path = tmp_path / "run"
    write_ros2(path, messages(names=("j1", "j2", "j3")))
    with pytest.raises(DemoFileError, match=r"no recorded values for joint\(s\) yaw, shoulder"):
        load_rosbag(path, ARM)
    demos = load_rosbag(path, ARM, joint_map={"j1": "yaw", "j2": "shoulder", "j3": "elbow"})
    np.testing.assert_allclose(demos[0].q, expected_q(), atol=1e-12)


def test_refusals(tmp_path):
    path = tmp_path / "two"
    rows = messages(n=4)
    write_ros2(path, rows, topic="/a")
    with pytest.raises(DemoFileError, match="no topic '/b'; its topics: .*/a"):
        load_rosbag(path, ARM, topic="/b")
    with pytest.raises(DemoFileError, match="topic '/chatter' carries std_msgs/msg/String"):
        load_rosbag(path, ARM, topic="/chatter")
    parts = tmp_path / "parts"
    rows[1] = (rows[1][0], list(JOINTS[:2]), rows[1][2][:2], rows[1][3][:2], rows[1][4][:2])
    write_ros2(parts, rows)
    with pytest.raises(DemoFileError, match="message 1 names the joints yaw, shoulder but"):
        load_rosbag(parts, ARM)
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)))
    with pytest.raises(DemoFileError, match="not a readable ROS bag"):
        load_rosbag(tmp_path / "junk.bag", ARM)
    with pytest.raises(FileNotFoundError, match="no such bag"):
        load_rosbag(tmp_path / "none.bag", ARM)
