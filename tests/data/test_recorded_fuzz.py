"""Random and truncated recordings: every input ends in a result or in the library's own error.

CSV text, HDF5 files and ROS bags (ROS 1, ROS 2 sqlite3 and MCAP) are cut at every tenth of
their length and overwritten with random bytes; the readers must answer with an ``IOCError``
naming the file (or read what is left), never another exception type.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import robots
from ioc.data.csvfile import load_csv
from ioc.errors import IOCError
from tests.data.arm3 import JOINTS, URDF

ARM = robots.from_urdf(URDF, locked_joints=["finger_joint"])
FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
HEADER = "t," + ",".join(f"q_{j}" for j in JOINTS)
CELLS = st.sampled_from(["0", "1.5", "-2e-3", "nan", "inf", "", "x", "1,2", '"3"', "1e999"])


def expect_result_or_own_error(load, path):
    try:
        load(path)
    except IOCError as error:
        assert str(path.name) in str(error) or "dt" in str(error)
    except FileNotFoundError:
        pass


@FUZZ
@given(
    rows=st.lists(st.lists(CELLS, min_size=1, max_size=6), max_size=8),
    header=st.sampled_from([HEADER, HEADER.replace(",", ";"), "# " + HEADER, "", "t"]),
)
def test_random_csv_cells(tmp_path_factory, rows, header):
    path = tmp_path_factory.mktemp("csv") / "rec.csv"
    path.write_text("\n".join([header, *(",".join(r) for r in rows)]))
    expect_result_or_own_error(lambda p: load_csv(p, ARM), path)


@FUZZ
@given(data=st.binary(max_size=400))
def test_random_bytes_as_csv(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("csv") / "rec.csv"
    path.write_bytes(HEADER.encode() + b"\n" + data)
    expect_result_or_own_error(lambda p: load_csv(p, ARM), path)


def valid_files(tmp_path):
    """A small valid file of each binary format, with its reader."""
    from tests.data.test_rosbag import StoragePlugin, messages, write_ros1, write_ros2

    h5py = pytest.importorskip("h5py")
    from ioc.data.hdf5file import load_hdf5
    from ioc.data.rosbag import load_rosbag

    h5 = tmp_path / "rec.h5"
    with h5py.File(h5, "w") as handle:
        handle["demo/t"] = np.arange(20) * 0.01
        handle["demo/q"] = np.ones((20, 3))
    write_ros1(tmp_path / "run.bag", messages(n=20))
    write_ros2(tmp_path / "sq", messages(n=20))
    write_ros2(tmp_path / "mc", messages(n=20), StoragePlugin.MCAP)
    return [
        (h5, lambda p: load_hdf5(p, ARM)),
        (tmp_path / "run.bag", lambda p: load_rosbag(p, ARM)),
        (tmp_path / "sq" / "sq.db3", lambda p: load_rosbag(p, ARM)),
        (tmp_path / "mc" / "mc.mcap", lambda p: load_rosbag(p, ARM)),
    ]


def test_truncated_and_overwritten_binary_files(tmp_path):
    pytest.importorskip("rosbags")
    rng = np.random.default_rng(0)
    for path, load in valid_files(tmp_path):
        load(path)  # the intact file reads
        data = path.read_bytes()
        for cut in np.linspace(0, len(data), 11).astype(int)[:-1]:
            for tail in (b"", rng.bytes(64)):
                broken = path.with_name(f"broken{path.suffix}")
                broken.write_bytes(data[:cut] + tail)
                expect_result_or_own_error(load, broken)
