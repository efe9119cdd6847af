"""`ioc fit` end to end on a URDF robot given by path, with demos converted from recordings.

Optimal motions of the arm3 configuration (tests/data/arm3.py) are written twice as finely as
the configuration's dt, under ROS-like absolute times, into a CSV file, an HDF5 file and a ROS 2
bag; `ioc convert` maps the joints by name and resamples them to dt, and `ioc fit` must find the
configuration's weights again.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from ioc.app import config as config_module
from ioc.app.cli import main
from tests.data.arm3 import JOINTS, TRUE_WEIGHTS, motions, refined, write_config

START = 1_765_000_000.0  # seconds since 1970: a recorder's clock


def write_csv(path, demos):
    with open(path, "w") as handle:
        columns = ["demo", "time"] + [f"{k}_{j}" for k in "qvu" for j in JOINTS]
        handle.write(",".join(columns) + "\n")
        for demo in demos:
            for row in zip(*refined(demo), strict=True):
                t, values = row[0], np.concatenate(row[1:])
                handle.write(
                    ",".join([demo.name, f"{START + t:.6f}", *(repr(float(x)) for x in values)])
                    + "\n"
                )


def write_hdf5(path, demos):
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as handle:
        handle.attrs["joint_names"] = list(JOINTS)
        for demo in demos:
            t, q, v, u = refined(demo)
            group = handle.create_group(demo.name)
            group["t"] = START + t
            group["q"], group["v"], group["u"] = q, v, u


def write_bag(path, demos, efforts=True):
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = store.types
    state, header, stamp = (types[n] for n in ("sensor_msgs/msg/JointState",
                            "std_msgs/msg/Header", "builtin_interfaces/msg/Time"))  # fmt: skip
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection("/joint_states", state.__msgtype__, typestore=store)
        offset = 0
        for demo in demos:
            for t, q, v, u in zip(*refined(demo), strict=True):
                ns = int(START * 1e9) + offset + round(t * 1e9)
                message = state(
                    header=header(stamp=stamp(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                    name=list(JOINTS), position=q, velocity=v, effort=u if efforts else np.zeros(0),
                )  # fmt: skip
                writer.write(connection, ns, store.serialize_cdr(message, state.__msgtype__))
            offset += round((demo.t[-1] + 5.0) * 1e9)  # a 5 s pause between demonstrations


FORMATS = {
    "csv": (write_csv, "rec.csv", ["--demo-column", "demo"]),
    "hdf5": (write_hdf5, "rec.h5", []),
    "rosbag": (write_bag, "bag", ["--split-gap", "1.0"]),
    "rosbag without efforts": (
        lambda path, demos: write_bag(path, demos, efforts=False),
        "bag",
        ["--split-gap", "1.0", "--estimate-controls"],
    ),
}


@pytest.mark.parametrize("kind", FORMATS)
def test_fit_on_a_urdf_robot_from_converted_recordings(tmp_path, capsys, kind):
    config = write_config(tmp_path)
    demos = motions(config)
    write, name, options = FORMATS[kind]
    recording = tmp_path / name
    write(recording, demos)
    converted, fit = tmp_path / "demos.npz", tmp_path / "fit.json"
    argv = [kind.split()[0], str(recording), "--robot", str(config), "--dt", "0.05"]
    status = main(["convert", *argv, "--out", str(converted), *options])
    out, err = capsys.readouterr()
    assert status == 0, err
    assert "wrote 3 demonstrations (urdf:arm3@" in out
    w_init = {"frame_position": 60.0, "joint_velocity": 0.3}  # away from the truth
    text = config.read_text().replace("weight = 100.0", f"weight = {w_init['frame_position']}")
    text = text.replace("weight = 0.1", f"weight = {w_init['joint_velocity']}")
    start = write_config(tmp_path, text)
    status = main(["fit", str(start), "--demos", str(converted), "--out", str(fit), "--quiet"])
    assert status == 0, capsys.readouterr().err
    report = json.loads(fit.read_text())
    assert report["status"] == "converged"
    for feature, weight in TRUE_WEIGHTS.items():
        assert report["weights"][feature] == pytest.approx(weight, rel=1e-4)


def test_estimated_controls_are_the_models_own(tmp_path):
    from ioc.data.recording import Recording, to_demo_set

    config = write_config(tmp_path)
    demos = motions(config)
    robot = config_module.load(config).robot
    for demo in demos:
        channels = {"q": (JOINTS, demo.q), "v": (JOINTS, demo.v)}
        recording = Recording(demo.name, "test", demo.t, channels)
        estimated = to_demo_set([recording], robot, dt=0.05, estimate_controls=True)[0]
        np.testing.assert_allclose(estimated.u, demo.u, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["csv", "rec.csv", "--topic", "/js"], "--topic does not apply to csv; it takes --demo"),
        (["csv", "rec.csv"], "convert csv needs --robot NAME|PATH.urdf"),
        (["rosbag", "rec.csv", "rec.csv", "--robot", "ur5"], "convert rosbag takes one file"),
        (["csv", "rec.csv", "--robot", "ur5", "--joint-map", "a"], "--joint-map expects REC"),
        (["csv", "rec.csv", "--robot", "ur5"], "no recorded values for joint.*shoulder_pan"),
        (["pbdlib", "rec.csv", "--robot", "ur5"], "takes one .mat file and no --robot"),
        (["csv", "none.csv", "--robot", "ur5"], "file 'none.csv' does not exist"),
    ],
)
def test_convert_errors_are_one_line(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "rec.csv").write_text("t,q_a\n0,1\n0.1,2\n")
    assert main(["convert", *argv, "--out", "out.npz"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ioc: error: ") and err.count("\n") == 1
    assert re.search(message, err), err
