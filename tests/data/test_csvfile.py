"""ioc.data.csvfile: CSV recordings in the layouts other tools write, and clear errors."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import robots
from ioc.data import DemoFileError
from ioc.data.csvfile import load_csv
from ioc.errors import ValidationError
from tests.data.arm3 import JOINTS, URDF

ARM = robots.from_urdf(URDF, locked_joints=["finger_joint"])
T = np.arange(0.0, 1.0, 0.01)
Q = np.stack([np.sin(T), np.cos(T) - 1, 0.5 * T], axis=1)  # yaw, shoulder, elbow


def columns(prefix="q_", joints=JOINTS):
    return [f"{prefix}{j}" for j in joints]


def test_numpy_savetxt_layout_with_a_hash_header_and_spaces(tmp_path):
    path = tmp_path / "rec.txt"
    np.savetxt(path, np.column_stack([T, Q]), header=" ".join(["t", *columns()]))
    demos = load_csv(path, ARM)
    assert demos.dt == pytest.approx(0.01) and demos[0].name == "rec"
    np.testing.assert_allclose(demos[0].q, Q, atol=1e-12)
    assert demos[0].v is None and demos[0].u is None


def test_csv_module_semicolons_crlf_bom_and_a_pandas_index(tmp_path):
    path = tmp_path / "rec.csv"
    with open(path, "w", newline="", encoding="utf-8-sig") as handle:  # csv writes \r\n
        writer = csv.writer(handle, delimiter=";")
        writer.writerow(["", "time", *columns(), "q_gripper", "note"])  # pandas' unnamed index
        for k, (t, q) in enumerate(zip(T, Q, strict=True)):
            writer.writerow([k, t, *q, 0.0, "free text"])
    demos = load_csv(path, ARM, dt=0.02)  # resampled every other sample
    np.testing.assert_allclose(demos[0].q, Q[::2], atol=1e-12)
    assert demos.dt == 0.02 and "ignored recorded joints: gripper" in demos.source


def test_several_files_a_demo_column_and_other_patterns(tmp_path):
    paths = []
    for name in ("a", "b"):
        path = tmp_path / f"{name}.csv"
        rows = [",".join(["run", "pos_" + ",pos_".join(JOINTS), "tau_" + ",tau_".join(JOINTS)])]
        for run in ("r1", "r2"):
            rows += [",".join([run, *map(str, q), *map(str, 2 * q)]) for q in Q[:50]]
        path.write_text("\n".join(rows) + "\n")
        paths.append(path)
    demos = load_csv(paths, ARM, dt=0.01, demo_column="run",
                     patterns={"q": "pos_*", "u": "tau_*"})  # fmt: skip
    assert demos.names == ("a_r1", "a_r2", "b_r1", "b_r2")
    np.testing.assert_allclose(demos[1].u, 2 * Q[:49], atol=1e-12)  # u[k] from sample k


def test_numbered_columns_are_the_robots_joints_in_order(tmp_path):
    path = tmp_path / "rec.csv"
    header = ["t", "q1", "q2", "q3"]
    path.write_text(",".join(header) + "\n" + "\n".join(
        ",".join(map(str, [t, *q])) for t, q in zip(T, Q, strict=True)))  # fmt: skip
    demos = load_csv(path, ARM, patterns={"q": "q*"})
    np.testing.assert_allclose(demos[0].q, Q, atol=1e-12)


def test_continuous_joints_become_cos_sin():
    kinova = robots.load("kinova")  # joints 1, 4, 6 continuous: nq = 9, nv = 6
    names = list(kinova.model.names[1:])
    from ioc.data.recording import Recording, to_demo_set

    angles = np.outer(np.linspace(0, 1, 5), np.arange(1, 7))
    recording = Recording("k", "test", np.linspace(0, 0.4, 5), {"q": (tuple(names), angles)})
    demo = to_demo_set([recording], kinova)[0]
    joint = kinova.model.joints[1]
    assert joint.nq == 2
    np.testing.assert_allclose(demo.q[:, joint.idx_q], np.cos(angles[:, 0]), atol=1e-12)
    np.testing.assert_allclose(demo.q[:, joint.idx_q + 1], np.sin(angles[:, 0]), atol=1e-12)


def write(tmp_path, header, rows):
    path = tmp_path / "bad.csv"
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


GOOD = ["0.0,0,0,0", "0.1,1,1,1", "0.2,2,2,2"]
HEADER = "t,q_yaw,q_shoulder,q_elbow"


@pytest.mark.parametrize(
    "header, rows, options, message",
    [
        ("", [], {}, "empty file"),
        ("x,q_yaw,q_shoulder,q_elbow", GOOD, {}, r"no time column \(t, time"),
        (HEADER, GOOD, {"time": "clock"}, "no time column 'clock'"),
        ("t,a,b,c", GOOD, {}, "no column matches the position pattern 'q_\\*'"),
        ("t,q_yaw,q_shoulder,q_knee", GOOD, {}, r"no recorded values for joint\(s\) elbow"),
        (HEADER, ["0.0,0,0,0", "0.1,1,x,1"], {}, "data row 2, column 'q_shoulder': 'x' is not"),
        (HEADER, ["0.0,0,0,0", "0.1,1,1"], {}, "data row 2 has 3 fields; the header has 4"),
        (HEADER, ["0.0,0,0,0", "0.0,1,1,1"], {}, "time does not increase at sample 1"),
        (HEADER, ["0.0,0,0,0", "0.1,nan,1,1"], {}, "joint 'yaw' is not finite at sample 1"),
        (HEADER, ["0.0,0,0,0"], {}, r"1 sample\(s\); a demonstration needs at least 2"),
        (HEADER, GOOD, {"demo_column": "run"}, "no demo-id column 'run'"),
    ],
)
def test_bad_files_name_the_file_row_and_column(tmp_path, header, rows, options, message):
    with pytest.raises(DemoFileError, match=message):
        load_csv(write(tmp_path, header, rows), ARM, **options)


def test_bad_arguments_and_paths(tmp_path, monkeypatch):
    path = write(tmp_path, HEADER, GOOD)
    with pytest.raises(ValidationError, match="must hold one '\\*'"):
        load_csv(path, ARM, patterns={"q": "q"})
    with pytest.raises(ValidationError, match="dt must be a positive number"):
        load_csv(path, ARM, dt=-1)
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_csv(tmp_path / "none.csv", ARM)
    (tmp_path / "binary.csv").write_bytes(b"t,q\n\xff\xfe")
    with pytest.raises(DemoFileError, match="not UTF-8"):
        load_csv(tmp_path / "binary.csv", ARM)
    import ioc.data.recording as recording

    monkeypatch.setattr(recording, "MAX_FILE_BYTES", 10)
    with pytest.raises(DemoFileError, match="recorded files are read up to 10 bytes"):
        load_csv(path, ARM)
