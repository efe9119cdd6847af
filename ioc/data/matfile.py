"""MATLAB v5 (MAT-5) files, checked element by element before SciPy parses them.

``scipy.io.loadmat`` trusts the sizes a file declares: a corrupt element (a data element shorter
than its dimensions say, a malformed tag) can make its compiled reader read out of bounds and
crash the process, and a cell array declaring millions of cells or a small compressed variable
expanding to gigabytes can hang it or exhaust memory. :func:`load` therefore walks the file's
element tags first (MAT-File Format, The MathWorks, 2021, chapter 1 "Version 5 MAT-File
Format"), checking every size against the bytes that hold it:

- the 128-byte header says MATLAB 5.0 with version 0x0100 and an endian indicator;
- each top-level element is a matrix (``miMATRIX``) or a compressed matrix (``miCOMPRESSED``,
  inflated with a cap of :data:`ioc.files.MAX_INFLATED_BYTES` in all);
- a matrix holds its array flags (``miUINT32``, 8 bytes), dimensions (``miINT32``, >= 2, each
  >= 0), name, and: for a numeric or char class, data of exactly ``prod(dims)`` elements of the
  declared type (and as many imaginary ones when complex); for a cell, ``prod(dims)`` matrices;
  for a struct, its field names and ``prod(dims) * fields`` matrices; its sub-elements fill its
  declared size exactly, and small data elements hold at most 4 bytes;
- sparse matrices, objects, function handles and opaque classes are refused (no importer reads
  them), as are more than :data:`MAX_ELEMENTS` elements or nesting deeper than
  :data:`MAX_DEPTH`.

Only then is the checked, inflated byte stream handed to SciPy (never the file again, so what
was checked is what is parsed). Validation was chosen over parsing in a child process with
limits: it needs no process per file (the fuzz suite reads thousands of files), works the same
on every platform and inside worker processes, bounds time and memory by construction, and
names the byte offset and the element that is wrong instead of reporting a dead child.
"""

from __future__ import annotations

import io
import math
import os
import struct
import zlib

import scipy.io

from ioc.data.io import DemoFileError
from ioc.files import MAX_INFLATED_BYTES, read_regular

__all__ = ["MAX_FILE_BYTES", "load"]

MAX_FILE_BYTES = 64 * 2**20
"""Largest MAT file read, in bytes (the shared recordings are below 0.5 MB)."""
MAX_ELEMENTS = 100_000
"""Most data elements in one file (a letters file holds about 200)."""
MAX_DEPTH = 16
"""Deepest nesting of cells and structs."""

_HEADER = 128
_MATRIX, _COMPRESSED = 14, 15
_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1, 17: 2, 18: 4}
"""Bytes per value of each data type (miINT8 .. miUTF32)."""
_NUMERIC = {1, 2, 3, 4, 5, 6, 7, 9, 12, 13}
_TEXT = {1, 2, 4, 16, 17, 18}
_CELL, _STRUCT, _CHAR = 1, 2, 4
_NUMERIC_CLASSES = set(range(6, 16))
_REFUSED_CLASSES = {
    3: "an object", 5: "a sparse matrix", 16: "a function handle", 17: "an opaque object",
}  # fmt: skip
_COMPLEX = 0x800


def load(path: str | os.PathLike) -> dict:
    """Reads a MAT-5 file after checking its structure (module docstring).

    Args:
        path: The ``.mat`` file.

    Returns:
        Its variables, as ``scipy.io.loadmat`` returns them.

    Raises:
        FileNotFoundError: If there is no such file.
        DemoFileError: If it is not a regular file, is larger than :data:`MAX_FILE_BYTES`, is
            not a MAT-5 file, or an element is malformed (the message names the byte offset).
    """
    where = os.fspath(path)
    raw = read_regular(path, MAX_FILE_BYTES, DemoFileError)
    checked = _Checker(where, raw).stream()
    try:
        return scipy.io.loadmat(io.BytesIO(checked))
    except MemoryError:
        raise DemoFileError(f"{where}: not a readable MATLAB v5 file (out of memory)") from None
    except Exception as error:  # scipy raises many undocumented types on odd content
        raise DemoFileError(
            f"{where}: not a readable MATLAB v5 file ({type(error).__name__}: {error})"
        ) from None


class _Checker:
    """Walks the elements of one file (``raw``), building the inflated stream it checked."""

    def __init__(self, where: str, raw: bytes) -> None:
        self.where, self.raw = where, raw
        self.elements = 0
        self.inflated = 0

    def fail(self, text: str) -> DemoFileError:
        return DemoFileError(f"{self.where}: not a readable MATLAB v5 file: {text}")

    def stream(self) -> bytes:
        raw = self.raw
        if len(raw) < _HEADER or not raw.startswith(b"MATLAB 5.0 MAT-file"):
            if raw.startswith(b"MATLAB 7.3 MAT-file"):
                raise self.fail("version 7.3 (HDF5) is not supported; save with -v7")
            raise self.fail("no MATLAB 5.0 header (the file starts with other bytes)")
        indicator = raw[126:128]
        if indicator not in (b"IM", b"MI"):
            raise self.fail(f"endian indicator {indicator!r}; expected b'IM' or b'MI'")
        self.order = "<" if indicator == b"IM" else ">"
        (version,) = struct.unpack_from(self.order + "H", raw, 124)
        if version != 0x0100:
            raise self.fail(f"header version {version:#06x}; expected 0x0100")
        out = [raw[:_HEADER]]
        offset = _HEADER
        while offset < len(raw):
            kind, size, body = self.tag(raw, offset, len(raw), "top-level element")
            if body != offset + 8:
                raise self.fail(f"element at byte {offset} is a small data element, not a matrix")
            if kind == _COMPRESSED:
                element = self.inflate(raw[body : body + size], offset)
                base = f"compressed element at byte {offset}, inflated: "
                if self.matrix(element, 0, len(element), depth=0, base=base) != len(element):
                    raise self.fail(f"{base}bytes after its matrix")
                out.append(element)
                offset = body + size
            elif kind == _MATRIX:
                end = self.matrix(raw, offset, len(raw), depth=0)
                out.append(raw[offset:end])
                offset = end
            else:
                raise self.fail(f"element at byte {offset} has type {kind}; expected a matrix")
        return b"".join(out)

    def tag(self, data: bytes, offset: int, end: int, what: str) -> tuple[int, int, int]:
        """``(type, size, start of the data)`` of the element at ``offset``, within ``end``."""
        self.elements += 1
        if self.elements > MAX_ELEMENTS:
            raise self.fail(f"more than {MAX_ELEMENTS} data elements")
        if offset + 8 > end:
            raise self.fail(f"{what} at byte {offset}: tag cut short ({end - offset} bytes left)")
        (word,) = struct.unpack_from(self.order + "I", data, offset)
        if word >> 16:  # small data element: type and size in one word, data in the next four
            kind, size = word & 0xFFFF, word >> 16
            if size > 4:
                raise self.fail(f"{what} at byte {offset}: small element of {size} bytes (max 4)")
            return kind, size, offset + 4
        (size,) = struct.unpack_from(self.order + "I", data, offset + 4)
        if offset + 8 + size > end:
            raise self.fail(
                f"{what} at byte {offset} declares {size} bytes; {end - offset - 8} remain"
            )
        return word, size, offset + 8

    def inflate(self, body: bytes, offset: int) -> bytes:
        """The matrix a compressed element holds, its declared size checked before inflating."""
        decompressor = zlib.decompressobj()
        try:
            head = decompressor.decompress(body, 8)
            if len(head) < 8:
                raise self.fail(f"compressed element at byte {offset} holds no matrix tag")
            (size,) = struct.unpack_from(self.order + "I", head, 4)
            total = 8 + size
            if self.inflated + total > MAX_INFLATED_BYTES:
                raise self.fail(
                    f"compressed element at byte {offset} declares {total} bytes: the compressed "
                    f"elements would expand to more than {MAX_INFLATED_BYTES} bytes"
                )
            rest = decompressor.decompress(decompressor.unconsumed_tail, total - 8)
        except zlib.error as error:
            raise self.fail(f"compressed element at byte {offset}: {error}") from None
        if len(rest) != total - 8 or decompressor.unconsumed_tail:
            raise self.fail(
                f"compressed element at byte {offset} inflates to other than the {total} bytes "
                "its matrix declares"
            )
        self.inflated += total
        return head + rest

    def element(self, data, offset: int, end: int, what: str, kinds: set[int]) -> tuple:
        """A data element of one of ``kinds``: ``(type, size, data start, next offset)``."""
        kind, size, body = self.tag(data, offset, end, what)
        if kind not in kinds:
            raise self.fail(
                f"{what} at byte {offset} has type {kind}; expected one of {sorted(kinds)}"
            )
        small = body == offset + 4
        following = offset + 8 if small else body + size + (-size % 8)
        if following > end:
            raise self.fail(f"{what} at byte {offset}: padding runs past its matrix")
        return kind, size, body, following

    def matrix(self, data, offset: int, end: int, depth: int, base: str = "") -> int:
        """Checks the matrix element at ``offset``; returns the offset after it.

        ``base`` prefixes messages about elements inside an inflated compressed element, whose
        offsets count from its start.
        """
        where = f"{base}matrix at byte {offset}"
        if depth > MAX_DEPTH:
            raise self.fail(f"{where}: cells or structs nested deeper than {MAX_DEPTH}")
        kind, size, body = self.tag(data, offset, end, f"{base}matrix")
        if kind != _MATRIX or body != offset + 8:
            raise self.fail(f"{where} has type {kind}; expected a matrix (14)")
        stop = body + size
        if size == 0:  # an empty matrix
            return stop
        _, n, at, cursor = self.element(data, body, stop, f"{where}: array flags", {6})
        if n != 8:
            raise self.fail(f"{where}: array flags hold {n} bytes; expected 8")
        (flags,) = struct.unpack_from(self.order + "I", data, at)
        cls = flags & 0xFF
        if cls in _REFUSED_CLASSES:
            raise self.fail(f"{where} is {_REFUSED_CLASSES[cls]}, which no importer reads")
        if cls not in _NUMERIC_CLASSES | {_CELL, _STRUCT, _CHAR}:
            raise self.fail(f"{where} has array class {cls}; expected 1 to 15")
        _, n, at, cursor = self.element(data, cursor, stop, f"{where}: dimensions", {5})
        if n < 8 or n % 4:
            raise self.fail(f"{where}: dimensions hold {n} bytes; expected 4 per dimension, >= 2")
        dims = struct.unpack_from(f"{self.order}{n // 4}i", data, at)
        if min(dims) < 0:
            raise self.fail(f"{where}: negative dimension in {dims}")
        count = math.prod(dims)
        _, _, _, cursor = self.element(data, cursor, stop, f"{where}: name", {1, 2})
        if cls == _CELL:
            for _ in range(count):
                cursor = self.matrix(data, cursor, stop, depth + 1, base)
        elif cls == _STRUCT:
            cursor = self.struct(data, cursor, stop, count, depth, where, base)
        else:
            cursor = self.values(data, cursor, stop, cls, flags, dims, where)
        if cursor != stop:
            raise self.fail(f"{where}: its elements end at byte {cursor}, its size at {stop}")
        return stop

    def values(self, data, cursor: int, stop: int, cls: int, flags: int, dims, where) -> int:
        """The data of a numeric or char matrix: ``prod(dims)`` values of the declared type."""
        count = math.prod(dims)
        parts = 2 if flags & _COMPLEX and cls != _CHAR else 1
        kinds = _TEXT if cls == _CHAR else _NUMERIC
        for part in ("real part", "imaginary part")[:parts]:
            what = f"{where}: {part}"
            kind, n, _, cursor = self.element(data, cursor, stop, what, kinds)
            expected = count * _SIZES[kind]
            if kind in (16, 17) and expected <= n <= 4 * count:  # UTF-8 and UTF-16 text
                continue
            if n != expected:
                raise self.fail(
                    f"{what} holds {n} bytes; dimensions {dims} of type {kind} need {expected}"
                )
        return cursor

    def struct(
        self, data, cursor: int, stop: int, count: int, depth: int, where: str, base: str
    ) -> int:
        _, n, at, cursor = self.element(data, cursor, stop, f"{where}: field name length", {5})
        if n != 4:
            raise self.fail(f"{where}: field name length holds {n} bytes; expected 4")
        (length,) = struct.unpack_from(self.order + "i", data, at)
        _, n, _, cursor = self.element(data, cursor, stop, f"{where}: field names", {1, 2})
        if length <= 0 or n % length:
            raise self.fail(f"{where}: {n} bytes of field names are not a multiple of {length}")
        for _ in range(count * (n // length)):
            cursor = self.matrix(data, cursor, stop, depth + 1, base)
        return cursor
