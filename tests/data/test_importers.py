"""The importers read every shipped third-party file and reject malformed ones clearly."""

from __future__ import annotations

import os
import struct
import tracemalloc
import zlib

import numpy as np
import pytest
import scipy.io
import scipy.sparse

from ioc.data import DemoFileError, DemoSet
from ioc.data.importers import load_ds_opt, load_pbdlib_letter, shared_data_dir
from ioc.files import MAX_INFLATED_BYTES

DATA = shared_data_dir()
needs_data = pytest.mark.skipif(DATA is None, reason="shared data folder ../shared/data absent")
LETTER_FILES = sorted((DATA / "pbdlib_2Dletters").glob("*.mat")) if DATA else []
DS_OPT_FILES = sorted((DATA / "ds_opt_demos").glob("*.mat")) if DATA else []


def _check_time(demo, dt):
    assert np.all(np.isfinite(demo.t)) and np.all(np.diff(demo.t) > 0)
    np.testing.assert_allclose(np.diff(demo.t), dt, rtol=1e-12)


@needs_data
def test_every_letter_file_is_found():
    assert [p.stem for p in LETTER_FILES] == list("ABCDEFGHIJKLM")
    assert len(DS_OPT_FILES) == 9


@needs_data
@pytest.mark.parametrize("path", LETTER_FILES, ids=lambda p: p.stem)
def test_load_pbdlib_letter(path):
    demos = load_pbdlib_letter(path)
    assert isinstance(demos, DemoSet)
    assert 10 <= len(demos) <= 16
    assert demos.robot == "point_mass" and demos.dt == 0.01 and demos.nq == demos.nv == 2
    assert "GPL-3.0" in demos.source
    for demo in demos:
        assert demo.q.shape == demo.v.shape == (200, 2) and demo.p is None
        assert np.all(np.isfinite(demo.q)) and np.all(np.isfinite(demo.v))
        _check_time(demo, 0.01)
        assert np.abs(demo.q).max() < 12  # tablet units, about [-10, 10]
        assert np.ptp(demo.q, axis=0).max() > 5  # a letter, not a dot (I is thin)
        # vel is the central-difference gradient of pos at the nominal 0.01 s
        np.testing.assert_allclose(np.gradient(demo.q, 0.01, axis=0), demo.v, atol=1e-8)


@needs_data
def test_pbdlib_letter_custom_dt():
    demos = load_pbdlib_letter(DATA / "pbdlib_2Dletters" / "A.mat", dt=0.02)
    assert demos.dt == 0.02 and demos[0].duration == pytest.approx(199 * 0.02)
    with pytest.raises(ValueError, match="positive"):
        load_pbdlib_letter(DATA / "pbdlib_2Dletters" / "A.mat", dt=0.0)


@needs_data
@pytest.mark.parametrize("path", DS_OPT_FILES, ids=lambda p: p.stem)
def test_load_ds_opt(path):
    demos = load_ds_opt(path)
    assert "GPL-3.0" in demos.source and len(demos) >= 3
    assert 0.009 < demos.dt < 0.0125  # about 100 Hz, stored or estimated
    three_d = path.stem.startswith("3D")
    for demo in demos:
        _check_time(demo, demos.dt)
        assert 100 < demo.K < 1000
        if three_d:
            assert demos.robot == "kuka_lwr4" and demo.frame == "end_effector"
            assert demo.q is None and demo.p.shape == (demo.K, 3)
            assert np.all(np.isfinite(demo.p))
            # metres in the robot base frame: within a 1 m cube, the target above the base
            assert np.abs(demo.p).max() < 1.0 and demo.p[:, 2].min() > 0
        else:
            assert demos.robot == "point_mass" and demo.q.shape == demo.v.shape == (demo.K, 2)
            assert np.all(np.isfinite(demo.q)) and np.abs(demo.q).max() < 10
            # the GUI velocities are smoothed: they match the position steps only roughly
            # (relative mismatch 0.07-0.47 measured over the 15 demos)
            step = np.diff(demo.q, axis=0)
            mean_v = 0.5 * (demo.v[1:] + demo.v[:-1]) * demos.dt
            assert np.linalg.norm(step - mean_v) < 0.5 * np.linalg.norm(step)


# Demos per file and samples per demo, from the table of ds_opt_demos/README.md.
DS_OPT_SIZES = {
    "2D_Ashape": (3, 228, 288),
    "2D_Lshape": (3, 228, 288),
    "2D_messy-snake": (3, 451, 637),
    "2D_multi-behavior": (6, 189, 374),
    "3D-cube-pick": (14, 266, 376),
    "3D_Cshape_top": (12, 344, 623),
    "3D_sink": (11, 624, 803),
    "3D_viapoint_1": (21, 399, 683),
    "3D_viapoint_2": (15, 497, 659),
}


@needs_data
def test_ds_opt_sizes_match_the_readme():
    assert sorted(p.stem for p in DS_OPT_FILES) == sorted(DS_OPT_SIZES)
    for path in DS_OPT_FILES:
        demos = load_ds_opt(path)
        count, shortest, longest = DS_OPT_SIZES[path.stem]
        assert len(demos) == count, path.stem
        assert all(shortest <= demo.K <= longest for demo in demos), path.stem


@needs_data
@pytest.mark.parametrize("path", [p for p in DS_OPT_FILES if p.stem.startswith("3D")][:2])
def test_load_ds_opt_3d_as_point_mass_keeps_velocities(path):
    task = load_ds_opt(path)
    demos = load_ds_opt(path, point_mass=True)
    assert demos.robot == "point_mass" and demos.nq == demos.nv == 3 and demos.frame is None
    np.testing.assert_array_equal(demos[0].q, task[0].p)
    assert np.abs(demos[0].v).max() < 1.0  # m/s, about 0.5 at most


@needs_data
def test_ds_opt_stored_dt_is_used():
    stored = float(scipy.io.loadmat(DATA / "ds_opt_demos" / "3D_sink.mat")["dt"].squeeze())
    assert load_ds_opt(DATA / "ds_opt_demos" / "3D_sink.mat").dt == stored
    assert load_ds_opt(DATA / "ds_opt_demos" / "3D_sink.mat", dt=0.01).dt == 0.01


def test_letter_without_demos_variable(tmp_path):
    path = tmp_path / "Z.mat"
    scipy.io.savemat(path, {"trajectories": np.zeros((2, 200))})
    with pytest.raises(DemoFileError, match=r"Z\.mat: no variable 'demos'.*trajectories"):
        load_pbdlib_letter(path)


def test_letter_with_wrong_field_shape(tmp_path):
    path = tmp_path / "Y.mat"
    cells = np.empty((1, 1), dtype=object)
    cells[0, 0] = {"pos": np.zeros((3, 200)), "vel": np.zeros((3, 200))}
    scipy.io.savemat(path, {"demos": cells})
    with pytest.raises(DemoFileError, match=r"Y\.mat: demos\{1\}\.pos has shape \(3, 200\)"):
        load_pbdlib_letter(path)


def test_letter_cell_without_fields(tmp_path):
    path = tmp_path / "X.mat"
    cells = np.empty((1, 1), dtype=object)
    cells[0, 0] = np.zeros((2, 200))
    scipy.io.savemat(path, {"demos": cells})
    with pytest.raises(DemoFileError, match=r"demos\{1\} has fields None; expected a struct"):
        load_pbdlib_letter(path)


def test_ds_opt_without_data_variable(tmp_path):
    path = tmp_path / "3D_none.mat"
    scipy.io.savemat(path, {"Data": np.zeros((6, 100))})
    with pytest.raises(DemoFileError, match=r"3D_none\.mat: no variable 'data'.*Data"):
        load_ds_opt(path)


def test_ds_opt_with_wrong_rows(tmp_path):
    path = tmp_path / "3D_bad.mat"
    cells = np.empty((2, 1), dtype=object)
    cells[0, 0] = np.ones((6, 50))
    cells[1, 0] = np.ones((4, 50))
    scipy.io.savemat(path, {"data": cells, "dt": 0.01})
    with pytest.raises(DemoFileError, match=r"data\{2\} has shape \(4, 50\); expected \(6, N\)"):
        load_ds_opt(path)


def test_ds_opt_matrix_instead_of_cells(tmp_path):
    path = tmp_path / "2D_flat.mat"
    scipy.io.savemat(path, {"data": np.ones((4, 50))})
    with pytest.raises(DemoFileError, match=r"variable 'data' is a float64 array"):
        load_ds_opt(path)


def test_synthetic_ds_opt_file_round_trip(tmp_path):
    path = tmp_path / "2D_line.mat"
    t = 0.01 * np.arange(50)
    X = np.vstack([t, 2 * t, np.ones_like(t), 2 * np.ones_like(t)])
    cells = np.empty((1, 2), dtype=object)
    cells[0, 0], cells[0, 1] = X, X[:, :40]
    scipy.io.savemat(path, {"data": cells})
    demos = load_ds_opt(path)
    assert demos.dt == pytest.approx(0.01) and [d.K for d in demos] == [50, 40]
    np.testing.assert_allclose(demos[1].q, X[:2, :40].T)


def test_not_a_mat_file(tmp_path):
    path = tmp_path / "A.mat"
    path.write_text("not matlab")
    with pytest.raises(DemoFileError, match=r"A\.mat: not a readable MATLAB"):
        load_pbdlib_letter(path)
    with pytest.raises(FileNotFoundError, match="No such file"):
        load_ds_opt(tmp_path / "missing.mat")


def test_shared_data_dir_env_override(tmp_path, monkeypatch):
    monkeypatch.setenv("IOC_SHARED_DATA", str(tmp_path))
    assert shared_data_dir() == tmp_path
    monkeypatch.setenv("IOC_SHARED_DATA", str(tmp_path / "absent"))
    assert shared_data_dir() is None


# Hardening (issue 19): every MAT element is checked before SciPy parses it.


def _inflated(path) -> bytes:
    """A shared MAT file with its compressed variable inflated (header + one matrix)."""
    raw = path.read_bytes()
    kind, size = struct.unpack_from("<II", raw, 128)
    assert kind == 15  # miCOMPRESSED
    return raw[:128] + zlib.decompress(raw[136 : 136 + size])


def _compressed(inflated: bytes) -> bytes:
    body = zlib.compress(inflated[128:])
    return inflated[:128] + struct.pack("<II", 15, len(body)) + body


@pytest.mark.skipif(not DS_OPT_FILES, reason="no shared ds-opt data")
def test_a_matrix_larger_than_its_data_is_refused_before_scipy(tmp_path):
    """Made like the fuzzed 2D_Lshape.mat that segfaulted scipy.io.loadmat (exit 139).

    The first cell's dimensions (4 x 267 doubles) are raised to 4 x 409: the data element
    holds 8544 bytes where 13088 are declared. Written compressed, as the shared files are.
    """
    raw = bytearray(_inflated(DATA / "ds_opt_demos" / "2D_Lshape.mat"))
    assert struct.unpack_from("<ii", raw, 208) == (4, 267)
    raw[212] = 0x99
    path = tmp_path / "cut.mat"
    path.write_bytes(_compressed(bytes(raw)))
    with pytest.raises(DemoFileError, match=r"real part holds 8544 bytes; dimensions \(4, 409\)"):
        load_ds_opt(path)


def test_a_compressed_bomb_is_refused_before_it_is_inflated(tmp_path):
    """A 522 KB MAT file expanded to 2.4 GB and was accepted: inflation is capped."""
    count = 2**25  # 256 MiB of doubles, more than the cap
    name = b"data" + bytes(4)
    dims = struct.pack("<IIii", 5, 8, 1, count)
    body = struct.pack("<IIII", 6, 8, 6, 0) + dims + struct.pack("<II", 1, 4) + name
    body += struct.pack("<II", 9, 8 * count)
    compressor = zlib.compressobj(9)
    chunks = [compressor.compress(struct.pack("<II", 14, len(body) + 8 * count) + body)]
    zeros = bytes(2**22)
    chunks += [compressor.compress(zeros) for _ in range(8 * count // len(zeros))]
    stream = b"".join(chunks) + compressor.flush()
    header = b"MATLAB 5.0 MAT-file".ljust(116) + bytes(8) + struct.pack("<H", 0x0100) + b"IM"
    path = tmp_path / "bomb.mat"
    path.write_bytes(header + struct.pack("<II", 15, len(stream)) + stream)
    assert path.stat().st_size < 1e6
    tracemalloc.start()
    try:
        with pytest.raises(DemoFileError, match="expand to more than"):
            load_ds_opt(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2 * MAX_INFLATED_BYTES


@pytest.mark.parametrize(
    ("variable", "match"),
    [
        (scipy.sparse.eye(3).tocsc(), "is a sparse matrix, which no importer reads"),
        ({"a": np.ones(2)}, None),  # a struct: read, then refused by the layout check
    ],
)
def test_unsupported_classes_are_refused_by_name(tmp_path, variable, match):
    path = tmp_path / "class.mat"
    scipy.io.savemat(path, {"data": variable})
    with pytest.raises(DemoFileError, match=match or "expected a non-empty cell array"):
        load_ds_opt(path)


def test_hdf5_mat_files_and_special_files_are_refused(tmp_path):
    path = tmp_path / "v73.mat"
    path.write_bytes(b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(128, b" "))
    with pytest.raises(DemoFileError, match=r"version 7.3 \(HDF5\) is not supported"):
        load_pbdlib_letter(path)
    fifo = tmp_path / "fifo.mat"
    os.mkfifo(fifo)
    for special, kind in ((fifo, "FIFO"), ("/dev/zero", "character device")):
        with pytest.raises(DemoFileError, match=kind):
            load_pbdlib_letter(special)
