"""``.npz`` archives of plain arrays, read within bounds and without pickle.

``numpy.load`` trusts an archive: it inflates a member whatever its size, reads entries in any
compression ``zipfile`` knows (a 1 KB bzip2 member can mean 256 MiB), and allocates what an
``.npy`` header declares. :class:`Archive` reads the demonstration sets and checkpoints instead:

- regular files only (:func:`ioc.files.open_regular`), entries named ``NAME.npy``, each once,
  stored or deflated (what ``numpy.savez`` and ``numpy.savez_compressed`` write), within the file;
- an entry's ``.npy`` header is checked before its data (no Python objects, a numeric or string
  dtype, as many bytes as the shape needs), and its data is read to the declared size only;
- deflated entries expand to :data:`ioc.files.MAX_INFLATED_BYTES` in all at most;
- entries are read on demand, so a caller checks what identifies the file first.

Stored entries, the library's own format, are read straight from the file at their offset and
checked against their CRC-32, which is about ten times faster than ``zipfile``'s member streams
on sets of many small demos.
"""

from __future__ import annotations

import functools
import io
import math
import os
import struct
import tokenize
import zipfile
import zlib

import numpy as np
import numpy.lib.format as npy_format

from ioc.errors import IOCError
from ioc.files import MAX_INFLATED_BYTES, open_regular

__all__ = ["Archive"]

CORRUPT = (
    ValueError, TypeError, OSError, EOFError, OverflowError, NotImplementedError, RuntimeError,
    zipfile.BadZipFile, zlib.error, struct.error, SyntaxError, tokenize.TokenError, RecursionError,
)  # fmt: skip
"""What ``zipfile`` and ``numpy.lib.format`` raise on corrupt bytes (bad headers, CRC, EOF,
encryption; a header too short for its own text makes numpy's parser raise ``TokenError``)."""

_COMPRESSIONS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
_METHOD_NAMES = {zipfile.ZIP_BZIP2: "bzip2", zipfile.ZIP_LZMA: "lzma"}
_MAX_HEADER = 10_000
"""Longest ``.npy`` header read (numpy's own limit for untrusted files)."""
_LOCAL_HEADER = struct.Struct("<4s22xHH")
"""A zip local file header: signature, then (after 22 bytes) name and extra field lengths."""


class Archive:
    """An open ``.npz`` archive whose entries are read on demand (module docstring).

    Args:
        path: The file.
        error: Exception class of every refusal (``DemoFileError``, ``CheckpointError``); its
            messages start with the path.

    Raises:
        FileNotFoundError: If there is no such file.
        error: If the file is not a regular file or not an ``.npz`` archive, an entry is not
            ``NAME.npy``, appears twice, uses another compression or lies beyond the file.
    """

    def __init__(self, path: str | os.PathLike, error: type[IOCError]) -> None:
        self.where, self.error = os.fspath(path), error
        self.inflated = 0
        """Bytes of deflated entries read so far."""
        self.data: memoryview | None = None
        """The file's bytes, once a stored entry is read."""
        self.handle = open_regular(path, error)
        try:
            self.size = size = os.fstat(self.handle.fileno()).st_size
            try:
                self.zip = zipfile.ZipFile(self.handle)
            except CORRUPT as cause:
                self.handle.seek(0)
                if self.handle.read(len(npy_format.MAGIC_PREFIX)) == npy_format.MAGIC_PREFIX:
                    raise error(f"{self.where}: a single .npy array, not an .npz archive") from None
                raise error(f"{self.where}: not an .npz archive ({cause})") from None
            self.members = self._members(size)
            """Entries by key (the name without ``.npy``), in file order."""
        except BaseException:
            self.handle.close()
            raise

    def __enter__(self) -> Archive:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.zip.close()
        self.handle.close()

    def fail(self, text: str) -> IOCError:
        """The refusal ``text``, prefixed with the path."""
        return self.error(f"{self.where}: {text}")

    def _members(self, size: int) -> dict[str, zipfile.ZipInfo]:
        members: dict[str, zipfile.ZipInfo] = {}
        for info in sorted(self.zip.infolist(), key=lambda i: i.header_offset):
            if not info.filename.endswith(".npy"):
                raise self.fail(
                    f"entry {info.filename!r} is not an .npy array (an .npz archive holds only "
                    "NAME.npy entries)"
                )
            key = info.filename[: -len(".npy")]
            if key in members:
                raise self.fail(f"entry {key!r} appears twice")
            if info.compress_type not in _COMPRESSIONS:
                method = _METHOD_NAMES.get(info.compress_type, f"method {info.compress_type}")
                raise self.fail(
                    f"entry {key!r} is compressed with {method}; expected stored or deflated "
                    "entries (numpy.savez, numpy.savez_compressed)"
                )
            if info.header_offset + info.compress_size > size:
                raise self.fail(
                    f"entry {key!r} declares {info.compress_size} bytes beyond the end of the "
                    "file (truncated or corrupt file)"
                )
            members[key] = info
        return members

    def read(self, key: str) -> np.ndarray:
        """The array of entry ``key``, checked (module docstring).

        Raises:
            error: If the entry is corrupt, truncated, holds Python objects or another amount
                of data than its header declares, or would inflate beyond the bound.
        """
        info = self.members[key]
        try:
            if info.compress_type == zipfile.ZIP_STORED:
                return self._read_stored(info, key)
            return self._read_deflated(info, key)
        except IOCError:
            raise
        except CORRUPT as cause:
            raise self.fail(f"entry {key!r} is corrupt ({cause})") from None

    def _read_stored(self, info: zipfile.ZipInfo, key: str) -> np.ndarray:
        if self.data is None:  # the whole file, once: stored arrays become views into it
            self.handle.seek(0)
            self.data = memoryview(bytearray(self.size))
            if self.handle.readinto(self.data) != self.size:
                raise self.fail("the file changed size while being read")
        data, at = self.data, info.header_offset
        local = data[at : at + _LOCAL_HEADER.size]
        if len(local) != _LOCAL_HEADER.size or local[:4] != b"PK\x03\x04":
            raise self.fail(f"entry {key!r} has a corrupt local header")
        _, name_length, extra_length = _LOCAL_HEADER.unpack(local)
        start = at + _LOCAL_HEADER.size + name_length + extra_length
        end = start + info.compress_size
        if info.compress_size != info.file_size or end > self.size:
            raise self.fail(f"entry {key!r} is cut short or its sizes disagree (corrupt file)")
        if zlib.crc32(data[start:end]) != info.CRC:
            raise self.fail(f"entry {key!r} fails its CRC-32 check (corrupt file)")
        head = io.BytesIO(data[start : min(end, start + 16 + _MAX_HEADER)])
        shape, fortran_order, dtype = self._header(head.read, key)
        offset, count = start + head.tell(), math.prod(shape)
        self._check_held(key, shape, dtype, count * dtype.itemsize, end - offset)
        array = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
        return array.reshape(shape, order="F" if fortran_order else "C")

    def _read_deflated(self, info: zipfile.ZipInfo, key: str) -> np.ndarray:
        with self.zip.open(info) as member:
            shape, fortran_order, dtype = self._header(member.read, key)
            declared = math.prod(shape) * dtype.itemsize
            self._check_held(key, shape, dtype, declared, info.file_size - member.tell())
            self.inflated += declared
            if self.inflated > MAX_INFLATED_BYTES:
                raise self.fail(
                    f"the deflated entries expand to more than {MAX_INFLATED_BYTES} bytes (entry "
                    f"{key!r} declares {declared}); save large sets uncompressed"
                )
            array = np.empty(math.prod(shape), dtype=dtype)
            buffer = memoryview(array).cast("B") if declared else memoryview(bytearray())
            got = 0
            while got < declared:  # to the declared size only, whatever the directory claims
                n = member.readinto(buffer[got:])
                if not n:
                    break
                got += n
            if got != declared or member.read(1):  # reading the end checks the CRC
                raise self.fail(
                    f"entry {key!r} holds other than the {declared} bytes of data its header "
                    "declares (truncated or corrupt file)"
                )
        return array.reshape(shape, order="F" if fortran_order else "C")

    def _check_held(self, key: str, shape, dtype, declared: int, held: int) -> None:
        if declared != held:
            raise self.fail(
                f"entry {key!r} declares shape {shape} of {dtype} ({declared} bytes) but holds "
                f"{held} bytes of data (truncated or corrupt file)"
            )

    def _header(self, read, key: str) -> tuple:
        """``(shape, fortran_order, dtype)`` of the ``.npy`` header that ``read`` returns."""
        magic = read(len(npy_format.MAGIC_PREFIX) + 2)
        if len(magic) != len(npy_format.MAGIC_PREFIX) + 2 or not magic.startswith(
            npy_format.MAGIC_PREFIX
        ):
            raise self.fail(f"entry {key!r} is not an .npy array (no .npy magic string)")
        version = (magic[-2], magic[-1])
        if version not in ((1, 0), (2, 0)):
            raise self.fail(f"entry {key!r} has .npy format version {version}; expected 1.0 or 2.0")
        length_format = "<H" if version == (1, 0) else "<I"
        raw_length = read(struct.calcsize(length_format))
        if len(raw_length) != struct.calcsize(length_format):
            raise self.fail(f"entry {key!r} ends inside its .npy header")
        (length,) = struct.unpack(length_format, raw_length)
        if length > _MAX_HEADER:
            raise self.fail(f"entry {key!r} has a {length}-byte .npy header")
        text = read(length)
        if len(text) != length:
            raise self.fail(f"entry {key!r} ends inside its .npy header")
        shape, fortran_order, dtype = _parse_header(version, raw_length + text)
        if dtype.hasobject:
            raise self.fail(
                f"entry {key!r} holds Python objects (pickled data), which is not allowed; "
                "files are read with allow_pickle=False"
            )
        if dtype.itemsize == 0 or dtype.names or dtype.subdtype or any(n < 0 for n in shape):
            raise self.fail(
                f"entry {key!r} declares dtype {dtype} and shape {shape}; expected a numeric or "
                "string array"
            )
        return shape, fortran_order, dtype


@functools.lru_cache(maxsize=256)
def _parse_header(version: tuple[int, int], text: bytes) -> tuple:
    """The parse by numpy of an ``.npy`` header (cached: the demos of a set share a few headers)."""
    if version == (1, 0):
        return npy_format.read_array_header_1_0(io.BytesIO(text))
    return npy_format.read_array_header_2_0(io.BytesIO(text))
