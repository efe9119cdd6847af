from __future__ import annotations

import io
import json
import os
import struct
import tracemalloc
import zipfile

import numpy as np
import pytest

from ioc.data import DemoFileError, Demonstration, DemoSet
from ioc.errors import NonFiniteError, ShapeError


def sample_set(rng):
    t = 0.05 * np.arange(8)
    full = Demonstration(
        "full",
        t,
        q=rng.standard_normal((8, 2)),
        v=rng.standard_normal((8, 2)),
        u=rng.standard_normal((7, 2)),
        p=rng.standard_normal((8, 3)),
    )
    joints = Demonstration("joints only", t[:5], q=rng.standard_normal((5, 2)))
    task = Demonstration("task/space", t, p=rng.standard_normal((8, 3)))  # no q; "/" in a name
    return DemoSet(
        [full, joints, task],
        robot="double_pendulum",
        frame="tip",
        dt=0.05,
        units={"t": "s", "q": "rad"},
        source="unit test",
    )


def write_raw(path, meta, names, **entries):
    """An archive written without the library, to build foreign and corrupt files."""
    arrays = {"names": np.array(names)}
    if meta is not None:
        arrays["meta"] = np.array(json.dumps(meta))
    arrays.update({key.replace("__", "/"): value for key, value in entries.items()})
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


META = {"format": "ioc-demos", "version": 1, "robot": "double_pendulum"}
T5 = 0.1 * np.arange(5)


def test_round_trip_preserves_every_key_and_the_meta(tmp_path, rng):
    demo_set = sample_set(rng)
    path = tmp_path / "demos.npz"
    demo_set.save(path)
    loaded = DemoSet.load(path)
    assert loaded == demo_set
    assert loaded.meta == demo_set.meta
    assert loaded.names == ("full", "joints only", "task/space")
    assert loaded["task/space"].q is None and loaded["task/space"].frame == "tip"
    assert loaded["joints only"].v is None and loaded["joints only"].frame is None
    np.testing.assert_array_equal(loaded["full"].u, demo_set["full"].u)
    assert all(d.robot == "double_pendulum" for d in loaded)
    # The file follows the contract, read by plain numpy without pickle.
    with np.load(path, allow_pickle=False) as raw:
        assert json.loads(str(raw["meta"]))["format"] == "ioc-demos"
        assert list(raw["names"]) == ["full", "joints only", "task/space"]
        assert set(raw.files) == {
            "meta", "names", "full/t", "full/q", "full/v", "full/u", "full/p",
            "joints only/t", "joints only/q", "task/space/t", "task/space/p",
        }  # fmt: skip
    assert not list(tmp_path.glob(".*tmp")), "no temporary file is left behind"


def test_save_writes_exactly_at_the_path_and_requires_a_robot(tmp_path, rng):
    demo_set = sample_set(rng)
    demo_set.save(tmp_path / "demos.data")
    assert (tmp_path / "demos.data").exists() and not (tmp_path / "demos.data.npz").exists()
    with pytest.raises(ValueError, match="without a robot name"):
        DemoSet([Demonstration("a", T5, q=np.zeros((5, 2)))]).save(tmp_path / "x.npz")


def test_object_arrays_are_refused(tmp_path):
    path = tmp_path / "pickled.npz"
    write_raw(path, META, ["a"], a__t=T5, a__q=np.array([None, "x"], dtype=object))
    with pytest.raises(DemoFileError, match="entry 'a/q' holds Python objects.*allow_pickle=False"):
        DemoSet.load(path)


@pytest.mark.parametrize(
    ("meta", "match"),
    [
        ({**META, "format": "crocoddyl"}, "meta format is 'crocoddyl'; expected 'ioc-demos'"),
        ({**META, "version": 2}, "meta version is 2; this reader supports version 1"),
        ({k: v for k, v in META.items() if k != "robot"}, "meta robot is None"),
        ({**META, "fps": 100}, "unknown meta key 'fps'"),
        ({**META, "dt": -0.1}, "meta dt is -0.1"),
        (None, "missing entry 'meta'"),
    ],
)
def test_foreign_meta_is_refused(tmp_path, meta, match):
    path = tmp_path / "foreign.npz"
    write_raw(path, meta, ["a"], a__t=T5, a__q=np.zeros((5, 2)))
    with pytest.raises(DemoFileError, match=match):
        DemoSet.load(path)


@pytest.mark.parametrize(
    ("names", "entries", "error", "match"),
    [
        (["a"], {"a__q": np.zeros((5, 2))}, DemoFileError, "demo 'a': missing key 'a/t'"),
        (
            ["a"],
            {"a__t": T5, "a__v": np.zeros((5, 2))},
            DemoFileError,
            "demo 'a': missing key 'a/q'",
        ),
        (
            ["a", "b"],
            {"a__t": T5, "a__q": np.zeros((5, 2))},
            DemoFileError,
            "demo 'b': missing key 'b/t'",
        ),
        (
            ["a", "a"],
            {"a__t": T5, "a__q": np.zeros((5, 2))},
            DemoFileError,
            "duplicate demo name 'a'",
        ),
        (
            ["a"],
            {"a__t": T5, "a__q": np.zeros((5, 2)), "a__w": T5},
            DemoFileError,
            "unexpected entry 'a/w'",
        ),
        (
            ["a"],
            {"a__t": T5[[0, 1, 3, 2, 4]], "a__q": np.zeros((5, 2))},
            ValueError,
            "demo 'a': key 't' is not strictly increasing at index 3",
        ),
        (
            ["a"],
            {"a__t": T5, "a__q": np.array([[0, 0], [0, np.nan], [0, 0], [0, 0], [0, 0]])},
            NonFiniteError,
            r"demo 'a': key 'q' has non-finite entries in rows \[1\]",
        ),
        (
            ["a"],
            {"a__t": T5, "a__q": np.zeros((5, 2)), "a__u": np.zeros((5, 2))},
            ShapeError,
            r"demo 'a': key 'u' has shape \(5, 2\); expected \(K - 1, nu\)",
        ),
        (
            ["a"],
            {"a__t": T5, "a__q": np.array(["x"] * 10).reshape(5, 2)},
            DemoFileError,
            "demo 'a': key 'q' has dtype <U1",
        ),
    ],
)
def test_corrupt_demos_are_refused_naming_demo_and_key(tmp_path, names, entries, error, match):
    path = tmp_path / "corrupt.npz"
    write_raw(path, META, names, **entries)
    with pytest.raises(error, match=match) as info:
        DemoSet.load(path)
    assert str(path) in str(info.value)


def test_files_that_are_not_archives_are_refused(tmp_path):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(DemoFileError, match="not an .npz archive"):
        DemoSet.load(garbage)
    single = tmp_path / "single.npy"
    np.save(single, np.zeros(3))
    with pytest.raises(DemoFileError, match="not an .npz archive"):
        DemoSet.load(single)
    with pytest.raises(FileNotFoundError):
        DemoSet.load(tmp_path / "missing.npz")


def test_a_failed_save_leaves_the_previous_file_intact(tmp_path, rng, monkeypatch):
    path = tmp_path / "demos.npz"
    original = sample_set(rng)
    original.save(path)
    before = path.read_bytes()

    def savez_failing_midway(file, *args, **kwds):
        file.write(b"PK\x03\x04 half an archive")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", savez_failing_midway)
    other = DemoSet([original["full"]], robot="double_pendulum")
    with pytest.raises(OSError, match="disk full"):
        other.save(path)
    assert path.read_bytes() == before
    assert DemoSet.load(path) == original
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.npz"], "temporary file removed"


# Hardening (issue 19): bounded, pickle-free reading.

META_JSON = json.dumps({"format": "ioc-demos", "version": 1, "robot": "point_mass"})


def _npy(array) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def _npy_header(shape, dtype="<f8") -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": dtype, "fortran_order": False, "shape": shape}
    )
    return buffer.getvalue()


def test_a_header_length_too_short_for_its_text_is_a_demo_file_error(tmp_path):
    """numpy's header parser raised tokenize.TokenError here (a traceback, exit 1)."""
    header = _npy_header((5,))
    short = header[:8] + struct.pack("<H", 20) + header[10:]  # the text is cut inside the dict
    path = tmp_path / "short.npz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("meta.npy", _npy(np.array(META_JSON)))
        archive.writestr("names.npy", _npy(np.array(["a"])))
        archive.writestr("a/t.npy", short + bytes(40))
    with pytest.raises(DemoFileError, match="entry 'a/t'"):
        DemoSet.load(path)


def test_only_stored_and_deflated_entries_are_read(tmp_path):
    """A 1 KB bzip2 member meant a 256 MiB read: other compressions are refused unread."""
    path = tmp_path / "bzip2.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_BZIP2) as archive:
        archive.writestr("meta.npy", _npy(np.array(META_JSON)))
        archive.writestr("names.npy", _npy(np.array(["a"])))
        archive.writestr("a/t.npy", _npy(np.zeros(2**22)))
    assert path.stat().st_size < 10_000
    with pytest.raises(DemoFileError, match="compressed with bzip2; expected stored or deflated"):
        DemoSet.load(path)


def _deflate_bomb(path, meta=True, declared=2**27):
    """An archive with a deflated entry of ``declared`` float64 zeros (about 1 MB on disk)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        if meta:
            archive.writestr("meta.npy", _npy(np.array(META_JSON)))
            archive.writestr("names.npy", _npy(np.array(["a"])))
        archive.writestr("a/t.npy" if meta else "x.npy", _npy(np.arange(3.0)))
        with archive.open("a/q.npy", "w", force_zip64=True) as member:
            member.write(_npy_header((declared // 2, 2)))
            chunk = bytes(2**22)
            for _ in range(declared * 8 // len(chunk)):
                member.write(chunk)


@pytest.fixture(scope="module")
def bombs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bombs")
    _deflate_bomb(folder / "bomb.npz", declared=2**25)
    _deflate_bomb(folder / "foreign.npz", meta=False, declared=2**25)
    return folder


def _peak_mb(load, path):
    tracemalloc.start()
    try:
        with pytest.raises(DemoFileError) as caught:
            load(path)
        return caught.value, tracemalloc.get_traced_memory()[1] / 1e6
    finally:
        tracemalloc.stop()


def test_a_deflate_bomb_is_refused_before_it_is_inflated(bombs):
    """A 1 MB deflate bomb meant 2.39 GB and 44.6 s; here 256 MiB, refused before inflating."""
    assert (bombs / "bomb.npz").stat().st_size < 1e6
    error, peak = _peak_mb(DemoSet.load, bombs / "bomb.npz")
    assert "expand to more than" in str(error) and peak < 20


def test_the_meta_is_checked_before_any_other_entry_is_read(bombs):
    error, peak = _peak_mb(DemoSet.load, bombs / "foreign.npz")
    assert "missing entry 'meta'" in str(error) and peak < 5


def test_special_files_are_refused_without_reading(tmp_path):
    """/dev/zero read without limit and a FIFO blocked forever: only regular files are read."""
    fifo = tmp_path / "fifo.npz"
    os.mkfifo(fifo)
    for path, kind in ((fifo, "FIFO"), ("/dev/zero", "character device"), (tmp_path, "folder")):
        with pytest.raises(DemoFileError, match=kind):
            DemoSet.load(path)


def test_a_stored_entry_with_a_wrong_crc_is_refused(tmp_path, rng):
    path = tmp_path / "set.npz"
    sample_set(rng).save(path)
    raw = bytearray(path.read_bytes())
    at = raw.rindex(b"\x93NUMPY") + 200  # inside the data of the last entry
    raw[at] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(DemoFileError, match="CRC-32"):
        DemoSet.load(path)
