"""Atomic file writing: results, checkpoints and exports are never left half-written."""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any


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
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_directory(target.parent)


def write_json(path: str | os.PathLike, data: Any) -> None:
    """Writes ``data`` as indented JSON, atomically."""
    text = json.dumps(data, indent=2, sort_keys=False).encode()
    write_atomic(path, lambda handle: handle.write(text + b"\n"))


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
