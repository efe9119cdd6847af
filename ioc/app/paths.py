"""Checks of a command's files and folders, made before any computation, and OS errors in words.

A command checks every path it will read or write first, so that a typo in ``--out`` fails in a
second with one line instead of after an hour of fitting: inputs must be regular files, outputs
must go to an existing, writable folder and not be a folder themselves, no two paths of a
command may be the same file, and a checkpoint folder must be a folder (holding a checkpoint
exactly when resuming). :func:`os_error_text` turns an ``OSError`` into a sentence without the
``[Errno N]`` of its ``str``.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Mapping
from pathlib import Path

from ioc.errors import ValidationError

_ERRNO_TEXT = {
    errno.ENOENT: "does not exist",
    errno.EISDIR: "is a folder, not a file",
    errno.ENOTDIR: "has a part that is not a folder",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EEXIST: "already exists",
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "is on a read-only file system",
    errno.EFBIG: "would exceed the file-size limit",
    errno.ENAMETOOLONG: "has a name that is too long",
    errno.ELOOP: "has too many levels of symbolic links",
    errno.EMFILE: "cannot be opened: too many open files",
}


def os_error_text(error: OSError) -> str:
    """An ``OSError`` as one sentence naming the file, without the errno code."""
    reason = _reason(error)
    return f"{os.fspath(error.filename)}: {reason}" if error.filename is not None else reason


def _reason(error: OSError) -> str:
    return _ERRNO_TEXT.get(error.errno or -1) or (error.strerror or str(error)).lower()


def check_input(path: str, what: str) -> None:
    """``path`` is an existing regular file (``what`` names it in messages: ``"--demos"``)."""
    _nonempty(path, what)
    try:
        mode = os.stat(path).st_mode
    except OSError as error:
        raise ValidationError(f"{what} {path}: {_reason(error)}") from None
    if stat.S_ISDIR(mode):
        raise ValidationError(f"{what} {path}: is a folder; expected a file")
    if not stat.S_ISREG(mode):
        raise ValidationError(f"{what} {path}: is not a regular file (a device, FIFO or socket)")


def check_output(path: str, what: str, *, suffix: str | None = None) -> None:
    """``path`` can be written: its folder exists and is writable, it is not a folder.

    Args:
        path: The file to be written.
        what: The option, for messages (``"--out"``).
        suffix: Required suffix (``".png"``), or None.
    """
    _nonempty(path, what)
    target = Path(path)
    if suffix is not None and target.suffix.lower() != suffix:
        raise ValidationError(f"{what} {path}: expected a {suffix} file")
    if target.is_dir():
        raise ValidationError(f"{what} {path}: is a folder; expected a file name")
    if target.exists() and not target.is_file():
        raise ValidationError(f"{what} {path}: is not a regular file (a device, FIFO or socket)")
    _writable_folder(target.parent, what, path)


def check_folder(path: str, what: str) -> None:
    """``path`` is a folder, or can be created in a writable folder."""
    _nonempty(path, what)
    folder = Path(path)
    if folder.exists():
        if not folder.is_dir():
            raise ValidationError(f"{what} {path}: is a file; expected a folder")
        _writable_folder(folder, what, path)
        return
    ancestor = folder.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    _writable_folder(ancestor, what, path)


def check_checkpoint(folder: str, marker: str, *, resume: bool, what: str) -> None:
    """A checkpoint folder: holding ``marker`` (its manifest) exactly when resuming.

    Raises:
        ValidationError: If ``folder`` is a file or cannot be created, holds a checkpoint when
            not resuming, or holds none when resuming.
    """
    check_folder(folder, what)
    held = (Path(folder) / marker).is_file()
    if resume and not held:
        state = "does not exist" if not Path(folder).exists() else f"holds no {marker}"
        raise ValidationError(
            f"--resume: {what} {folder} {state}, so there is nothing to resume; run without "
            "--resume to start"
        )
    if held and not resume:
        raise ValidationError(
            f"{what} {folder} already holds a checkpoint ({marker}); continue it with --resume "
            "or choose another folder"
        )


def check_distinct(paths: Mapping[str, str | None]) -> None:
    """No two of ``paths`` (by option) are the same file; None entries are skipped."""
    seen: dict[str, str] = {}
    for what, path in paths.items():
        if path is None:
            continue
        key = os.path.normcase(os.path.realpath(path))
        if key in seen:
            raise ValidationError(f"{seen[key]} and {what} are the same file ({path})")
        seen[key] = what


def _nonempty(path: str, what: str) -> None:
    if not isinstance(path, str) or not path.strip():
        raise ValidationError(f"{what}: empty path; expected a file name")


def _writable_folder(folder: Path, what: str, path: str) -> None:
    folder = folder if str(folder) else Path(".")
    if not folder.is_dir():
        raise ValidationError(f"{what} {path}: folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValidationError(f"{what} {path}: folder {str(folder)!r} is not writable")
