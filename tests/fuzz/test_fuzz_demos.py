"""Fuzzing the demonstration-set reader and the MAT importers with random and corrupt files.

Every input must end either in a valid result or in the library's own error (an ``IOCError``)
whose message names the file, never in another exception type, a hang, a large allocation or
an unpickling.
"""

from __future__ import annotations

import io
import json
import math
import pickle
import shutil
import signal
import struct
import tracemalloc
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import robots
from ioc.data import DemoFileError, Demonstration, DemoSet, load_ds_opt, load_pbdlib_letter
from ioc.errors import IOCError

FUZZ = settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
LETTER = Path(__file__).resolve().parents[3] / "shared" / "data" / "pbdlib_2Dletters" / "A.mat"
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


@contextmanager
def within(seconds: float):
    """Fails instead of hanging: SIGALRM interrupts the block after ``seconds``."""

    def timeout(signum, frame):
        raise AssertionError(f"took more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, timeout)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def load_or_error(path: Path, loader=DemoSet.load):
    """The loaded set, or the IOCError raised (checked to name the file); anything else fails."""
    try:
        with within(10):
            return loader(path)
    except IOCError as error:
        assert str(path) in str(error), f"message does not name the file: {error}"
        assert str(error).strip(), "empty message"
        return error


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


@FUZZ
@given(data=st.data(), compressed=st.booleans())
def test_truncated_files_are_refused(folder, data, compressed):
    raw = COMPRESSED_BYTES if compressed else VALID_BYTES
    cut = data.draw(st.integers(0, len(raw) - 1), label="cut")
    path = folder / "truncated.npz"
    path.write_bytes(raw[:cut])
    assert isinstance(load_or_error(path), DemoFileError)


@FUZZ
@given(
    raw=st.one_of(
        st.binary(max_size=600),
        st.binary(max_size=600).map(lambda b: b"PK\x03\x04" + b),
        st.binary(max_size=600).map(lambda b: np.lib.format.MAGIC_PREFIX + b),
        st.binary(max_size=600).map(lambda b: b"\x80\x04" + b),  # a pickle's opening bytes
    )
)
def test_random_bytes_are_refused(folder, raw):
    path = folder / "random.npz"
    path.write_bytes(raw)
    assert isinstance(load_or_error(path), DemoFileError)


@FUZZ
@given(data=st.data(), compressed=st.booleans())
def test_flipped_bytes_load_or_are_refused(folder, data, compressed):
    raw = bytearray(COMPRESSED_BYTES if compressed else VALID_BYTES)
    for _ in range(data.draw(st.integers(1, 4), label="flips")):
        at = data.draw(st.integers(0, len(raw) - 1), label="offset")
        raw[at] ^= data.draw(st.integers(1, 255), label="mask")
    path = folder / "flipped.npz"
    path.write_bytes(bytes(raw))
    result = load_or_error(path)
    assert isinstance(result, DemoSet | IOCError)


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
            t = np.array(arrays.get("full/t", VALID["full/t"]), dtype=float)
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


@FUZZ
@given(arrays=mutated_entries())
def test_corrupt_content_loads_or_is_refused_naming_the_file(folder, arrays):
    path = folder / "mutated.npz"
    path.write_bytes(archive_bytes(arrays))
    result = load_or_error(path)
    if isinstance(result, DemoSet):  # accepted: then every entry was used and is valid
        for demo in result:
            assert np.all(np.diff(demo.t) > 0) and np.all(np.isfinite(demo.t))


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


needs_letter = pytest.mark.skipif(not LETTER.is_file(), reason="no shared PbDlib data")


@needs_letter
@FUZZ
@given(data=st.data(), how=st.sampled_from(["truncate", "flip", "append"]))
def test_corrupt_mat_files_load_or_are_refused(folder, data, how):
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
        result = load_or_error(path, loader)
        assert isinstance(result, DemoSet | IOCError)


@needs_letter
def test_truncated_mat_file_is_a_demo_file_error(folder):
    path = folder / "A.mat"
    shutil.copy(LETTER, path)
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(DemoFileError, match=r"A\.mat: not a readable MATLAB v5 file"):
        load_pbdlib_letter(path)


@FUZZ
@given(
    raw=st.binary(max_size=400).map(
        lambda b: b"MATLAB 5.0 MAT-file".ljust(116) + bytes(8) + b"\x00\x01IM" + b
    )
)
def test_random_mat_bodies_are_refused(folder, raw):
    path = folder / "Z.mat"
    path.write_bytes(raw)
    for loader in (load_pbdlib_letter, load_ds_opt):
        assert isinstance(load_or_error(path, loader), DemoFileError)
