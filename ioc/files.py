"""Reading user files within bounds, and writing results atomically.

Reading: :func:`open_regular` and :func:`read_regular` accept regular files only (a folder, a
FIFO, a device such as ``/dev/zero`` or a socket is refused before a byte is read, and opening
never blocks), and :func:`read_regular` reads no more than a stated size. Writing: results,
checkpoints and exports go through a temporary file renamed into place, so they are never left
half-written.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import stat
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from ioc.errors import IOCError

MAX_INFLATED_BYTES = 128 * 2**20
"""Largest amount of data a compressed input (a deflated ``.npz`` entry, a compressed MAT
variable) may expand to, in bytes: a small file cannot make a reader allocate gigabytes. The
library writes its own files uncompressed, which this bound does not limit."""

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def open_regular(path: str | os.PathLike, error: type[IOCError]) -> IO[bytes]:
    """Opens a regular file for reading in binary mode, refusing anything else without blocking.

    The file is opened with ``O_NONBLOCK`` (a FIFO without a writer would block ``open``), then
    checked with ``fstat`` on the open descriptor (so the check and the read are of one file).

    Args:
        path: The file.
        error: Exception class raised for something that is not a regular file.

    Returns:
        The open file (the caller closes it).

    Raises:
        FileNotFoundError: If there is no such file.
        error: If ``path`` is a folder, a FIFO, a device or a socket, or cannot be opened (no
            permission, a loop of symbolic links); the message names it.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise
    except IsADirectoryError:
        raise error(f"{os.fspath(path)}: is a folder; expected a file") from None
    except OSError as cause:  # permission, a symbolic link loop, a socket, a long name
        reason = (cause.strerror or str(cause)).lower()
        raise error(f"{os.fspath(path)}: cannot be opened ({reason})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
            raise error(f"{os.fspath(path)}: is {kind}; expected a regular file")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: str | os.PathLike, limit: int, error: type[IOCError]) -> bytes:
    """The content of a regular file of at most ``limit`` bytes (see :func:`open_regular`).

    Raises:
        FileNotFoundError: If there is no such file.
        error: If ``path`` is not a regular file, or holds more than ``limit`` bytes.
    """
    with open_regular(path, error) as handle:
        size = os.fstat(handle.fileno()).st_size
        if size > limit:
            raise error(
                f"{os.fspath(path)}: {size} bytes; this reader accepts at most {limit} bytes"
            )
        data = handle.read(limit + 1)
    if len(data) > limit:  # grew while being read
        raise error(f"{os.fspath(path)}: more than {limit} bytes; this reader accepts no more")
    return data


def write_atomic(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> None:
    """Writes a file through a temporary file in the same folder, then renames it into place.

    The data is flushed and ``fsync``-ed before ``os.replace``; on any error the temporary file
    is removed and a previous file at ``path`` is left as it was.

    Args:
        path: Target file.
        write: Called with the open binary temporary file.
    """
    target = Path(path)
    tmp = target.with_name(f".{target.name}.{secrets.token_hex(8)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as error:  # name the target, not the temporary file
        raise type(error)(error.errno, error.strerror, os.fspath(path)) from None
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        try:
            os.replace(tmp, target)
        except OSError as error:  # e.g. the target is a folder
            raise type(error)(error.errno, error.strerror, os.fspath(path)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_directory(target.parent)


def write_json(path: str | os.PathLike, data: Any) -> None:
    """Writes ``data`` as indented JSON, atomically; NaN and infinite floats become ``null``.

    JSON has no NaN or Infinity, so a non-finite number is written as ``null`` (a result that
    holds one says why in its own fields, such as a status and a message).
    """
    text = json.dumps(_finite(data), indent=2, sort_keys=False, allow_nan=False).encode()
    write_atomic(path, lambda handle: handle.write(text + b"\n"))


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (lists, tuples and dicts walked)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _finite(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(item) for item in value]
    return value


def write_text(path: str | os.PathLike, text: str) -> None:
    """Writes a text file, atomically."""
    write_atomic(path, lambda handle: handle.write(text.encode()))


def _fsync_directory(directory: Path) -> None:
    """Makes the rename durable where the platform allows opening a directory."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
