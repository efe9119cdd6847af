"""Fuzzing the demonstration-set reader and the MAT importers with random and corrupt files.

Every input must end either in a valid result or in the library's own error (an ``IOCError``)
whose message names the file, never in another exception type, a hang, a large allocation or
an unpickling, within the budget of ``budget.py`` (5 s, 500 MB a case). The seeds are the
library's own files and the shared recorded data (the PbDlib letters and ds-opt files,
corrupted whole and inside their compressed variables); bombs and special files are cases too.
Each test runs a subset by default and ten times as many cases under ``-m slow``.
"""

from __future__ import annotations

import io
import json
import math
import os
import pickle
import random
import shutil
import struct
import tracemalloc
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import robots
from ioc.data import (
    DemoFileError,
    Demonstration,
    DemoSet,
    load_ds_opt,
    load_pbdlib_letter,
    shared_data_dir,
)
from ioc.errors import IOCError
from tests.fuzz.budget import SCALES, case


def fuzz(examples: int):
    """Hypothesis settings of a fuzz test: ``examples`` cases, the same ones every run."""
    return settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


READER, MAT = "demo-set reader", "MAT importers"
DATA = shared_data_dir()
MAT_FILES = sorted(DATA.glob("*/*.mat")) if DATA else []
LETTER = DATA / "pbdlib_2Dletters" / "A.mat" if DATA else None
T5 = 0.1 * np.arange(5)


@pytest.fixture(scope="module", autouse=True)
def no_pickle():
    """Fails the test if anything unpickles or asks numpy for pickled data."""

    def refuse(*args, **kwargs):
        raise AssertionError("a reader unpickled data")

    def guarded(function):
        def call(*args, **kwargs):
            assert not kwargs.get("allow_pickle", False), f"{function.__name__}(allow_pickle=True)"
            return function(*args, **kwargs)

        return call

    with pytest.MonkeyPatch.context() as patch:
        for name in ("load", "loads", "Unpickler"):
            patch.setattr(pickle, name, refuse)
        patch.setattr(np, "load", guarded(np.load))
        patch.setattr(np.lib.format, "read_array", guarded(np.lib.format.read_array))
        yield


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz_demos")


def load_or_error(path, loader=DemoSet.load, target=READER):
    """The loaded set, or the IOCError raised (checked to name the file), as one budgeted case.

    Anything else (another exception, a hang, a large allocation) fails the test.
    """
    with case(target) as outcome:
        try:
            result = loader(path)
        except IOCError as error:
            assert str(path) in str(error), f"message does not name the file: {error}"
            assert str(error).strip() and "\n" not in str(error).strip(), repr(str(error))
            outcome.refused()
            return error
        outcome.result()
        return result


def sample_set() -> DemoSet:
    rng = np.random.default_rng(0)
    t = 0.05 * np.arange(6)
    full = Demonstration(
        "full",
        t,
        q=rng.standard_normal((6, 2)),
        v=rng.standard_normal((6, 2)),
        u=rng.standard_normal((5, 2)),
        p=rng.standard_normal((6, 3)),
    )
    joints = Demonstration("joints", t[:4], q=rng.standard_normal((4, 2)))
    return DemoSet([full, joints], robot="double_pendulum", frame="tip", dt=0.05, source="fuzz")


def entries(demo_set: DemoSet) -> dict[str, np.ndarray]:
    """The archive entries of a set, as the format writes them."""
    out = {"meta": np.array(json.dumps(demo_set.meta)), "names": np.array(demo_set.names)}
    for demo in demo_set:
        for key in ("t", "q", "v", "u", "p"):
            if getattr(demo, key) is not None:
                out[f"{demo.name}/{key}"] = getattr(demo, key)
    return out


def archive_bytes(arrays: dict[str, np.ndarray], compress: bool = False) -> bytes:
    buffer = io.BytesIO()
    (np.savez_compressed if compress else np.savez)(buffer, **arrays)
    return buffer.getvalue()


VALID = entries(sample_set())
VALID_BYTES = archive_bytes(VALID)
COMPRESSED_BYTES = archive_bytes(VALID, compress=True)


def test_the_baseline_file_loads(folder):
    path = folder / "valid.npz"
    path.write_bytes(VALID_BYTES)
    assert DemoSet.load(path) == sample_set()
    path.write_bytes(COMPRESSED_BYTES)
    assert DemoSet.load(path) == sample_set()


@pytest.mark.parametrize("scale", SCALES)
def test_truncated_files_are_refused(folder, scale):
    @fuzz(100 * scale)
    @given(data=st.data(), compressed=st.booleans())
    def check(data, compressed):
        raw = COMPRESSED_BYTES if compressed else VALID_BYTES
        cut = data.draw(st.integers(0, len(raw) - 1), label="cut")
        path = folder / "truncated.npz"
        path.write_bytes(raw[:cut])
        assert isinstance(load_or_error(path), DemoFileError)

    check()


RANDOM_BYTES = st.one_of(
    st.binary(max_size=600),
    st.binary(max_size=600).map(lambda b: b"PK\x03\x04" + b),
    st.binary(max_size=600).map(lambda b: np.lib.format.MAGIC_PREFIX + b),
    st.binary(max_size=600).map(lambda b: b"\x80\x04" + b),  # a pickle's opening bytes
)


@pytest.mark.parametrize("scale", SCALES)
def test_random_bytes_are_refused(folder, scale):
    @fuzz(50 * scale)
    @given(raw=RANDOM_BYTES)
    def check(raw):
        path = folder / "random.npz"
        path.write_bytes(raw)
        assert isinstance(load_or_error(path), DemoFileError)

    check()


@pytest.mark.parametrize("scale", SCALES)
def test_flipped_bytes_load_or_are_refused(folder, scale):
    @fuzz(100 * scale)
    @given(data=st.data(), compressed=st.booleans())
    def check(data, compressed):
        raw = bytearray(COMPRESSED_BYTES if compressed else VALID_BYTES)
        for _ in range(data.draw(st.integers(1, 4), label="flips")):
            at = data.draw(st.integers(0, len(raw) - 1), label="offset")
            raw[at] ^= data.draw(st.integers(1, 255), label="mask")
        path = folder / "flipped.npz"
        path.write_bytes(bytes(raw))
        assert isinstance(load_or_error(path), DemoSet | IOCError)

    check()


SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
JSON = st.recursive(
    SCALARS,
    lambda children: (
        st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=6), children, max_size=3)
    ),
    max_leaves=8,
)
META_KEYS = ("format", "version", "robot", "frame", "dt", "units", "source")


def bad_arrays():
    """Arrays of every dtype and shape a corrupt or foreign file could hold."""
    shapes = st.sampled_from(
        [(), (0,), (1,), (5,), (6,), (4, 2), (5, 2), (6, 2), (6, 3), (6, 2, 1)]
    )

    def build(kind, shape, fill):
        count = math.prod(shape)
        values = np.full(count, fill)
        if kind == "int":
            return np.arange(count, dtype=np.int64).reshape(shape)
        if kind == "bool":
            return np.ones(shape, dtype=bool)
        if kind == "complex":
            return (values + 1j).reshape(shape)
        if kind == "str":
            return np.full(shape, "x")
        if kind == "bytes":
            return np.full(shape, b"x")
        if kind == "object":
            array = np.empty(shape, dtype=object)
            array[...] = None
            return array
        if kind == "datetime":
            return np.zeros(shape, dtype="datetime64[s]")
        if kind == "structured":
            return np.zeros(shape, dtype=[("a", "<f8"), ("b", "<i4")])
        if kind == "float16":
            with np.errstate(over="ignore"):
                return values.astype(np.float16).reshape(shape)
        return values.reshape(shape)

    kinds = st.sampled_from(
        ["float", "int", "bool", "complex", "str", "bytes", "object", "datetime", "structured",
         "float16"]
    )  # fmt: skip
    fills = st.sampled_from([0.0, 1.0, math.nan, math.inf, -math.inf, 1e308, -1e-308])
    return st.builds(build, kinds, shapes, fills)


@st.composite
def mutated_entries(draw):
    """The valid entries with one to three corruptions of the content (not of the bytes)."""
    arrays = dict(VALID)
    meta = json.loads(str(arrays["meta"]))
    for _ in range(draw(st.integers(1, 3))):
        action = draw(
            st.sampled_from(
                ["replace", "drop", "extra", "meta value", "meta drop", "meta raw", "names",
                 "time order", "length", "nan"]
            )
        )  # fmt: skip
        key = draw(st.sampled_from(sorted(arrays)))
        if action == "replace":
            arrays[key] = draw(bad_arrays())
        elif action == "drop":
            arrays.pop(key)
        elif action == "extra":
            arrays[draw(st.sampled_from(["full/w", "ghost/t", "x", "meta2"]))] = np.zeros(6)
        elif action == "meta value":
            meta[draw(st.sampled_from(META_KEYS + ("fps",)))] = draw(JSON)
        elif action == "meta drop":
            meta.pop(draw(st.sampled_from(META_KEYS)), None)
        elif action == "meta raw":
            arrays["meta"] = draw(
                st.sampled_from(
                    [np.array("{"), np.array("[" * 5000), np.array("1" * 5000), np.array(b"{}"),
                     np.array(["{}", "{}"]), np.array('{"dt": ' + "9" * 400 + "}"),
                     np.array(json.dumps({**meta, "dt": 10**400}))]
                )
            )  # fmt: skip
            continue
        elif action == "names":
            arrays["names"] = draw(
                st.sampled_from(
                    [np.array(["full", "full"]), np.array(["", "joints"]), np.array([1, 2]),
                     np.array([["full", "joints"]]), np.array("full"), np.array(["ghost"]),
                     np.array(["full", "joints", "full/t"])]
                )
            )  # fmt: skip
        elif action == "time order":
            t = np.array(arrays.get("full/t", VALID["full/t"]))
            if t.ndim != 1 or t.size < 2 or t.dtype.kind not in "fiu":  # replaced: start again
                t = np.array(VALID["full/t"])
            t = t.astype(float)
            i = draw(st.integers(1, len(t) - 1))
            t[i] = t[i - 1] - draw(st.sampled_from([0.0, 1e-12, 1.0]))
            arrays["full/t"] = t
        elif action == "length":
            demo_key = draw(st.sampled_from(["full/q", "full/v", "full/u", "full/p", "joints/q"]))
            rows = draw(st.sampled_from([0, 1, 3, 7]))
            arrays[demo_key] = np.zeros((rows, draw(st.sampled_from([1, 2, 3]))))
        else:
            demo_key = draw(st.sampled_from(["full/t", "full/q", "full/u", "joints/q"]))
            array = np.array(VALID[demo_key], dtype=float)
            array.flat[draw(st.integers(0, array.size - 1))] = draw(
                st.sampled_from([math.nan, math.inf, -math.inf])
            )
            arrays[demo_key] = array
        if "meta" in arrays and arrays["meta"].dtype.kind == "U" and arrays["meta"].ndim == 0:
            arrays["meta"] = np.array(json.dumps(meta))
    return arrays


@pytest.mark.parametrize("scale", SCALES)
def test_corrupt_content_loads_or_is_refused_naming_the_file(folder, scale):
    @fuzz(100 * scale)
    @given(arrays=mutated_entries())
    def check(arrays):
        path = folder / "mutated.npz"
        path.write_bytes(archive_bytes(arrays))
        result = load_or_error(path)
        if isinstance(result, DemoSet):  # accepted: then every entry was used and is valid
            for demo in result:
                assert np.all(np.diff(demo.t) > 0) and np.all(np.isfinite(demo.t))

    check()


def test_each_kind_of_corruption_names_the_entry(folder):
    cases = {
        "full/q": (np.full((6, 2), 1 + 1j), r"key 'q' has dtype complex128"),
        "full/v": (np.ones((6, 2), dtype=bool), r"key 'v' has dtype bool"),
        "full/u": (np.empty((5, 2), dtype=object), r"entry 'full/u' holds Python objects"),
        "full/p": (np.zeros((6, 3), dtype=[("a", "<f8")]), r"entry 'full/p' declares dtype"),
        "names": (np.array([1, 2]), r"entry 'names' has dtype int64"),
        "meta": (np.array('{"dt": ' + "9" * 5000 + "}"), r"entry 'meta' is not valid JSON"),
    }
    for key, (value, match) in cases.items():
        path = folder / "case.npz"
        path.write_bytes(archive_bytes({**VALID, key: value}))
        with pytest.raises(DemoFileError, match=match):
            DemoSet.load(path)
    path.write_bytes(
        archive_bytes({**VALID, "meta": np.array(json.dumps({**VALID_META, "dt": 10**400}))})
    )
    with pytest.raises(DemoFileError, match="meta dt is 1000"):
        DemoSet.load(path)
    t = np.array(VALID["full/t"])
    t[3] = t[2]
    path.write_bytes(archive_bytes({**VALID, "full/t": t}))
    with pytest.raises(
        IOCError, match="demo 'full': key 't' is not strictly increasing at index 3"
    ):
        DemoSet.load(path)


VALID_META = json.loads(str(VALID["meta"]))


def npy_with_header(shape: tuple[int, ...], dtype: str = "<f8", data: bytes = b"") -> bytes:
    """An .npy entry whose header declares ``shape`` and which holds ``data`` only."""
    header = repr({"descr": dtype, "fortran_order": False, "shape": shape})
    header += " " * (-(len(header) + 11) % 64) + "\n"
    return (
        np.lib.format.MAGIC_PREFIX
        + b"\x01\x00"
        + struct.pack("<H", len(header))
        + header.encode()
        + data
    )


def _write_valid_except_q(archive) -> None:
    for key, value in VALID.items():
        if key != "full/q":
            archive.writestr(f"{key}.npy", _npy(value))


def _load_measuring_memory(path):
    tracemalloc.start()
    try:
        error = load_or_error(path)
        return error, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("shape", [(10**12,), (10**6, 10**6), (10**9, 2), (2**62, 4)])
def test_huge_declared_sizes_are_refused_without_allocating(folder, shape):
    path = folder / "huge.npz"
    with zipfile.ZipFile(path, "w") as archive:
        _write_valid_except_q(archive)
        archive.writestr("full/q.npy", npy_with_header(shape, data=b"\0" * 64))
    error, peak = _load_measuring_memory(path)
    assert isinstance(error, DemoFileError) and "entry 'full/q' declares shape" in str(error)
    assert peak < 20e6, f"peak allocation {peak / 1e6:.0f} MB"


def test_a_lying_zip_directory_is_refused_without_allocating(folder):
    """Zip size fields and .npy header both claim far more data than the entry holds."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        _write_valid_except_q(archive)
        archive.writestr("full/q.npy", npy_with_header((10**12,)))
    raw = bytearray(buffer.getvalue())
    name = b"full/q.npy"
    for offset in (i for i in range(len(raw)) if raw.startswith(name, i)):
        sizes = struct.pack("<II", 2**32 - 1, 2**32 - 1)  # compressed and uncompressed: 4 GB
        if raw[offset - 46 : offset - 42] == b"PK\x01\x02":
            raw[offset - 46 + 20 : offset - 46 + 28] = sizes
        elif raw[offset - 30 : offset - 26] == b"PK\x03\x04":
            raw[offset - 30 + 18 : offset - 30 + 26] = sizes
    path = folder / "lying.npz"
    path.write_bytes(bytes(raw))
    error, peak = _load_measuring_memory(path)
    assert isinstance(error, DemoFileError), error
    assert peak < 20e6, f"peak allocation {peak / 1e6:.0f} MB"


def _npy(value: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, value)
    return buffer.getvalue()


def test_a_set_for_another_robot_is_refused_by_name(folder):
    path = folder / "valid.npz"
    path.write_bytes(VALID_BYTES)
    with pytest.raises(IOCError, match="for robot 'double_pendulum'; got robot 'point_mass'"):
        DemoSet.load(path).check_robot(robots.load("point_mass"))


needs_letter = pytest.mark.skipif(LETTER is None or not LETTER.is_file(), reason="no shared data")


@needs_letter
@pytest.mark.parametrize("scale", SCALES)
def test_corrupt_mat_files_load_or_are_refused(folder, scale):
    @fuzz(50 * scale)
    @given(data=st.data(), how=st.sampled_from(["truncate", "flip", "append"]))
    def check(data, how):
        raw = bytearray(LETTER.read_bytes())
        if how == "truncate":
            raw = raw[: data.draw(st.integers(0, len(raw) - 1), label="cut")]
        elif how == "flip":
            for _ in range(data.draw(st.integers(1, 4), label="flips")):
                at = data.draw(st.integers(0, len(raw) - 1), label="offset")
                raw[at] ^= data.draw(st.integers(1, 255), label="mask")
        else:
            raw += data.draw(st.binary(min_size=1, max_size=64), label="tail")
        path = folder / "A.mat"
        path.write_bytes(bytes(raw))
        for loader in (load_pbdlib_letter, load_ds_opt):
            assert isinstance(load_or_error(path, loader, MAT), DemoSet | IOCError)

    check()


@needs_letter
def test_truncated_mat_file_is_a_demo_file_error(folder):
    path = folder / "A.mat"
    shutil.copy(LETTER, path)
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(DemoFileError, match=r"A\.mat: not a readable MATLAB v5 file"):
        load_pbdlib_letter(path)


@pytest.mark.parametrize("scale", SCALES)
def test_random_mat_bodies_are_refused(folder, scale):
    @fuzz(25 * scale)
    @given(
        raw=st.binary(max_size=400).map(
            lambda b: b"MATLAB 5.0 MAT-file".ljust(116) + bytes(8) + b"\x00\x01IM" + b
        )
    )
    def check(raw):
        path = folder / "Z.mat"
        path.write_bytes(raw)
        for loader in (load_pbdlib_letter, load_ds_opt):
            assert isinstance(load_or_error(path, loader, MAT), DemoFileError)

    check()


def _inflate(raw: bytes) -> bytes:
    """A MAT-5 file with every compressed variable inflated in place."""
    out, offset = bytearray(raw[:128]), 128
    while offset + 8 <= len(raw):
        kind, size = struct.unpack_from("<II", raw, offset)
        body = raw[offset + 8 : offset + 8 + size]
        out += zlib.decompress(body) if kind == 15 else raw[offset : offset + 8 + size]
        offset += 8 + size
    return bytes(out)


def _deflate(raw: bytes) -> bytes:
    """The inverse of :func:`_inflate`: every top-level matrix compressed again."""
    out, offset = bytearray(raw[:128]), 128
    while offset + 8 <= len(raw):
        _, size = struct.unpack_from("<II", raw, offset)
        body = zlib.compress(raw[offset : offset + 8 + size])
        out += struct.pack("<II", 15, len(body)) + body
        offset += 8 + size
    return bytes(out)


def _mutate_mat(raw: bytes, inflated: bytes, rng: random.Random) -> bytes:
    """A corruption of a shared MAT file, mostly inside its (inflated) variables.

    Flips in the compressed bytes mostly make zlib fail; the crashes of scipy's reader came
    from sizes and tags inside the variables, so those are corrupted and compressed again.
    """
    how = rng.choice(["flip", "truncate", "word", "flip-deflated", "compressed", "cut-deflated"])
    if how == "compressed":
        out = bytearray(raw)
        for _ in range(rng.randint(1, 4)):
            out[rng.randrange(len(out))] ^= rng.randint(1, 255)
        return bytes(out)
    out = bytearray(inflated)
    end = min(len(out), 2000)
    if how.endswith("deflated"):
        out = out[:end]  # the variables' tags and sizes are in the first kilobytes
    if how in ("flip", "flip-deflated"):
        for _ in range(rng.randint(1, 4)):
            out[rng.randrange(128, end)] ^= rng.randint(1, 255)
    elif how == "word":  # a size or tag field replaced by an extreme value
        at = rng.randrange(128, end - 4) & ~3
        values = [0, 1, 7, 8, 576, 2**31 - 1, 2**31, 2**32 - 1, rng.randrange(2**32)]
        out[at : at + 4] = struct.pack("<I", rng.choice(values))
    else:
        out = out[: rng.randrange(129, len(out))]
    if how.endswith("deflated"):
        try:
            return _deflate(bytes(out))
        except (struct.error, zlib.error):
            return bytes(out)
    return bytes(out)


needs_shared = pytest.mark.skipif(not MAT_FILES, reason="no shared data")


@needs_shared
@pytest.mark.parametrize("scale", SCALES)
def test_shared_mat_files_corrupted_inside_their_variables(folder, scale):
    """Made like the campaign's corruptions of the letters files that segfaulted scipy."""
    originals = [(raw, _inflate(raw)) for raw in (path.read_bytes() for path in MAT_FILES)]
    for seed in range(100 * scale):
        rng = random.Random(seed)
        path = folder / "corrupt.mat"
        path.write_bytes(_mutate_mat(*rng.choice(originals), rng))
        for loader in (load_pbdlib_letter, load_ds_opt):
            assert isinstance(load_or_error(path, loader, MAT), DemoSet | IOCError)


@pytest.fixture(scope="module")
def shared_sets(folder):
    """Demo sets of the shared recordings, as the reader's seeds: letters and 3-D task space."""
    if not MAT_FILES:
        return []
    out = []
    for name, load in (("pbdlib_2Dletters/C.mat", load_pbdlib_letter),
                       ("ds_opt_demos/3D_sink.mat", load_ds_opt)):  # fmt: skip
        path = folder / (Path(name).stem + ".npz")
        load(DATA / name).save(path)
        out.append(path.read_bytes())
    return out


@needs_shared
@pytest.mark.parametrize("scale", SCALES)
def test_demo_sets_of_the_shared_recordings_corrupted(folder, shared_sets, scale):
    for seed in range(50 * scale):
        rng = random.Random(seed)
        raw = bytearray(rng.choice(shared_sets))
        if rng.random() < 0.3:
            raw = raw[: rng.randrange(len(raw))]
        for _ in range(rng.randint(0 if len(raw) < len(shared_sets[0]) else 1, 6)):
            raw[rng.randrange(len(raw))] ^= rng.randint(1, 255)
        path = folder / "shared.npz"
        path.write_bytes(bytes(raw))
        assert isinstance(load_or_error(path), DemoSet | IOCError)


def _npy_header(shape, dtype="<f8") -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": dtype, "fortran_order": False, "shape": shape}
    )
    return buffer.getvalue()


def _zip_with(folder, name, members, compression=zipfile.ZIP_STORED):
    path = folder / name
    with zipfile.ZipFile(path, "w", compression=compression, compresslevel=1) as archive:
        for key, data in members.items():
            if callable(data):
                with archive.open(f"{key}.npy", "w", force_zip64=True) as member:
                    data(member)
            else:
                archive.writestr(f"{key}.npy", data)
    return path


def _lying(path, key: str, size: int):
    """``path`` with the zip's sizes of entry ``key`` replaced by ``size`` (a bomb's claim)."""
    raw = bytearray(path.read_bytes())
    name = f"{key}.npy".encode()
    for offset in (i for i in range(len(raw)) if raw.startswith(name, i)):
        if raw[offset - 46 : offset - 42] == b"PK\x01\x02":  # central directory: uncompressed
            raw[offset - 46 + 24 : offset - 46 + 28] = struct.pack("<I", size)
        elif raw[offset - 30 : offset - 26] == b"PK\x03\x04":  # local header
            raw[offset - 30 + 22 : offset - 30 + 26] = struct.pack("<I", size)
    path.write_bytes(bytes(raw))
    return path


def _zeros(shape):
    """A member writer: an .npy header of ``shape`` float64 followed by its zeros."""

    def write(member):
        member.write(_npy_header(shape))
        left = 8 * math.prod(shape)
        chunk = bytes(min(left, 2**24))
        while left:
            member.write(chunk[: min(left, len(chunk))])
            left -= min(left, len(chunk))

    return write


@pytest.fixture(scope="module")
def hostile(folder):
    """Bombs, lying sizes and special files: each is one case of both readers."""
    meta, names = _npy(VALID["meta"]), _npy(np.array(["a"]))
    base = {"meta": meta, "names": names, "a/t": _npy(np.arange(3.0))}
    paths = [
        _zip_with(folder, "bzip2.npz", {**base, "a/q": _npy(np.zeros((2**17, 2)))},
                  zipfile.ZIP_BZIP2),
        _zip_with(folder, "lzma.npz", {**base, "a/q": _npy(np.zeros((2**17, 2)))},
                  zipfile.ZIP_LZMA),
        _lying(_zip_with(folder, "deflate_bomb.npz",
                         {**base, "a/q": _npy_header((2**24, 2)) + bytes(2**10)},
                         zipfile.ZIP_DEFLATED), "a/q", 8 * 2**25 + 128),  # claims 256 MiB
        _zip_with(folder, "foreign_bomb.npz", {"x": _zeros((2**22,))}, zipfile.ZIP_DEFLATED),
        _zip_with(folder, "many_names.npz", {"meta": meta, "names": _npy(np.array(
            [f"d{i}" for i in range(20_000)]))}),
        _zip_with(folder, "huge_header.npz", {**base, "a/q": _npy_header((10**15, 2))}),
    ]  # fmt: skip
    header = b"MATLAB 5.0 MAT-file".ljust(116) + bytes(8) + struct.pack("<H", 0x0100) + b"IM"
    compressor = zlib.compressobj(1)
    matrix = struct.pack("<II", 14, 2**28) + bytes(2**10)  # claims 256 MiB: checked first
    bomb = compressor.compress(matrix) + compressor.flush()
    mat_bomb = folder / "bomb.mat"
    mat_bomb.write_bytes(header + struct.pack("<II", 15, len(bomb)) + bomb)
    cells = struct.pack("<II", 14, 2**31)  # a matrix declaring 2 GB in a 200-byte file
    mat_liar = folder / "liar.mat"
    mat_liar.write_bytes(header + cells + bytes(64))
    fifo = folder / "fifo"
    os.mkfifo(fifo)
    loop = folder / "loop.npz"
    loop.symlink_to(loop)
    empty = folder / "empty.npz"
    empty.write_bytes(b"")
    return [*paths, mat_bomb, mat_liar, fifo, loop, empty, folder, "/dev/zero", "/dev/urandom"]


@pytest.mark.parametrize("scale", SCALES)
def test_bombs_lying_sizes_and_special_files_are_refused(hostile, scale):
    """A 1 KB bzip2 member, 1 MB deflate and 522 KB MAT bombs, /dev/zero, a FIFO, a folder."""
    for path in hostile:
        assert isinstance(load_or_error(path), DemoFileError), path
        for loader in (load_pbdlib_letter, load_ds_opt):
            assert isinstance(load_or_error(path, loader, MAT), DemoFileError), path
