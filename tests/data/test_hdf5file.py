"""ioc.data.hdf5file: HDF5 recordings in several layouts written by h5py, and refusals."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from ioc.data import DemoFileError
from tests.data.arm3 import JOINTS, URDF

h5py = pytest.importorskip("h5py")
from ioc.data.hdf5file import load_hdf5  # noqa: E402

ARM = robots.from_urdf(URDF, locked_joints=["finger_joint"])
T = np.arange(0.0, 0.5, 0.01)
Q = np.stack([np.sin(T), np.cos(T) - 1, 0.5 * T], axis=1)


def test_matrices_with_joint_names_in_another_order(tmp_path):
    path = tmp_path / "rec.h5"
    order = [2, 0, 1]
    with h5py.File(path, "w") as handle:
        for i in range(2):
            group = handle.create_group(f"demo_{i}")
            group["t"] = 100.0 + T
            group["q"] = Q[:, order] + i
            group["q"].attrs["joint_names"] = [JOINTS[k] for k in order]
            group["v"] = np.ones((T.size, 3))
            group["v"].attrs["joint_names"] = list(JOINTS)
    demos = load_hdf5(path, ARM)
    assert demos.names == ("demo_0", "demo_1") and demos[0].t[0] == 0.0
    np.testing.assert_allclose(demos[1].q, Q + 1, atol=1e-12)
    np.testing.assert_allclose(demos[0].v, 1.0)


def test_robomimic_layout_of_one_dimensional_datasets_and_no_time(tmp_path):
    path = tmp_path / "robomimic.hdf5"
    with h5py.File(path, "w") as handle:
        for i in range(3):
            obs = handle.create_group(f"data/demo_{i}/obs")
            for k, joint in enumerate(JOINTS):
                obs.create_dataset(f"joint_pos_{joint}", data=Q[:, k], compression="gzip")
    demos = load_hdf5(path, ARM, group="data", dt=0.01, patterns={"q": "obs/joint_pos_*"})
    assert len(demos) == 3 and demos.dt == 0.01
    np.testing.assert_allclose(demos[2].q, Q, atol=1e-12)


def test_names_from_the_file_or_the_model_order(tmp_path):
    path = tmp_path / "rec.h5"
    with h5py.File(path, "w") as handle:
        handle.create_group("a")["q"] = Q
        handle["a/time"] = T
    np.testing.assert_allclose(load_hdf5(path, ARM)[0].q, Q)  # no names: model order
    with h5py.File(path, "a") as handle:
        handle.attrs["joint_names"] = ["elbow", "yaw", "shoulder"]
    np.testing.assert_allclose(load_hdf5(path, ARM)[0].q, Q[:, [1, 2, 0]])


def layout(handle, case, tmp_path):
    group = handle.create_group("demo")
    group["t"] = T
    if case == "external":
        with h5py.File(tmp_path / "other.h5", "w") as other:
            other["q"] = Q
        group["q"] = h5py.ExternalLink(str(tmp_path / "other.h5"), "/q")
    elif case == "virtual":
        source = h5py.VirtualSource(tmp_path / "other.h5", "q", shape=Q.shape)
        vlayout = h5py.VirtualLayout(shape=Q.shape, dtype=float)
        vlayout[:] = source
        group.create_virtual_dataset("q", vlayout)
    elif case == "strings":
        group["q"] = np.array([["a", "b", "c"]] * T.size, dtype="S1")
    elif case == "shape":
        group["q"] = np.zeros((T.size, 3, 2))
    elif case == "length":
        group["q"] = Q[:-1]
    elif case == "missing":
        group["v"] = Q


@pytest.mark.parametrize(
    "case, message",
    [
        ("external", "'q' is an external link to '.*other.h5'; links to other files are not"),
        ("virtual", "is a virtual dataset"),
        ("strings", "has dtype |S1; expected real numbers"),
        ("shape", r"has shape \(50, 3, 2\); expected \(K, n\)"),
        ("length", "q has 49 samples; the time dataset has 50"),
        ("missing", "no position dataset 'q_\\*'; the group holds: t, v"),
    ],
)
def test_refusals_name_the_group_and_dataset(tmp_path, case, message):
    path = tmp_path / "bad.h5"
    with h5py.File(path, "w") as handle:
        layout(handle, case, tmp_path)
    with pytest.raises(DemoFileError, match=message):
        load_hdf5(path, ARM)


def test_not_hdf5_and_no_demo_groups(tmp_path):
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(DemoFileError, match="not a readable HDF5 file"):
        load_hdf5(tmp_path / "text.h5", ARM)
    with h5py.File(tmp_path / "flat.h5", "w") as handle:
        handle["q"] = Q
    with pytest.raises(DemoFileError, match="holds no demo group .* it holds: q"):
        load_hdf5(tmp_path / "flat.h5", ARM)
    with pytest.raises(DemoFileError, match="no member 'data'"):
        load_hdf5(tmp_path / "flat.h5", ARM, group="data")
