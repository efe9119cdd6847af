"""Checkpoints that make a killed fit resumable with the same result as an uninterrupted run.

A fit's expensive steps are batches of inner solves and their derivatives. A :class:`Journal`
writes the outputs of every batch to its folder as it finishes (an ``.npz`` of plain arrays,
written atomically) and then rewrites ``manifest.json`` (atomically too) listing the entries in
order with their SHA-256 and a digest of the batch's inputs. Resuming re-runs the learner from
the start, deterministic as it is: each batch whose inputs match the next recorded entry takes
the recorded outputs instead of solving, so the outer optimiser's internal state (scipy's trust
region, L-BFGS memory, CMA-ES's distribution and random state) is rebuilt exactly, and the fit
goes on computing from where it was killed. The state that the manifest also holds (weights and
loss per outer iteration) is for people and tools reading the folder.

Refused with :class:`CheckpointError`, never overwritten: a folder holding a checkpoint when not
resuming, a checkpoint of another fit (its fingerprint: learner, problem, demonstrations, initial
weights), a batch whose inputs differ from the recorded one, a truncated or altered entry.
Nothing is loaded with pickle.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from ioc.errors import IOCError
from ioc.files import read_regular, write_atomic, write_json
from ioc.npz import Archive

FORMAT = "ioc-checkpoint"
VERSION = 1
MANIFEST = "manifest.json"
MAX_MANIFEST_BYTES = 256 * 2**20
"""Largest manifest read (a fit of thousands of batches writes a few megabytes)."""

__all__ = ["CheckpointError", "Journal", "fingerprint", "read_manifest"]


class CheckpointError(IOCError, ValueError):
    """A checkpoint is missing, corrupt, truncated or belongs to another run."""


def fingerprint(*parts: Any) -> str:
    """SHA-256 of arrays and numpy scalars (their dtype, shape and bytes) and of the ``repr`` of
    anything else: inputs by value, the same in every process.
    """
    digest = hashlib.sha256()
    _feed(digest, parts)
    return digest.hexdigest()


def _feed(digest, value: Any) -> None:
    if isinstance(value, np.generic):  # by value: a numpy scalar digests as its 0-d array
        value = np.asarray(value)
    if isinstance(value, np.ndarray):
        array = np.ascontiguousarray(value)
        digest.update(f"array{array.dtype.str}{array.shape}".encode())
        digest.update(array.tobytes())
    elif isinstance(value, (list, tuple)):
        digest.update(f"seq{len(value)}".encode())
        for item in value:
            _feed(digest, item)
    elif isinstance(value, dict):
        digest.update(f"map{len(value)}".encode())
        for key in sorted(value, key=str):
            _feed(digest, str(key))
            _feed(digest, value[key])
    else:
        digest.update(repr(value).encode())


class Journal:
    """The record of a fit's batches in a folder (see the module docstring).

    Args:
        folder: Checkpoint folder (created).
        identity: Fingerprint of the fit (:func:`fingerprint` of its inputs).
        resume: Continue the checkpoint in ``folder``; an empty folder starts a new one.

    Raises:
        CheckpointError: If the folder holds a checkpoint and ``resume`` is false, or the
            checkpoint is of another fit, corrupt or truncated.
    """

    def __init__(self, folder: str | os.PathLike, identity: str, *, resume: bool = False) -> None:
        self.folder = Path(folder)
        self.identity = identity
        self.folder.mkdir(parents=True, exist_ok=True)
        manifest = self.folder / MANIFEST
        self.entries: list[dict] = []
        self.state: dict = {}
        if manifest.exists():
            if not resume:
                raise CheckpointError(
                    f"{self.folder} already holds a checkpoint; resume it (--resume) or choose "
                    "an empty folder"
                )
            self.entries = self._load(manifest)
        self.position = 0
        """Index of the next batch: below ``len(entries)`` the fit is replaying."""

    @property
    def replaying(self) -> bool:
        """Whether the next batch comes from the record."""
        return self.position < len(self.entries)

    def _load(self, manifest: Path) -> list[dict]:
        content = read_manifest(manifest, FORMAT, self.identity)
        if content.get("version") != VERSION:
            raise CheckpointError(
                f"{manifest} has version {content.get('version')!r}; expected {VERSION}"
            )
        entries = content.get("entries")
        if not isinstance(entries, list):
            raise CheckpointError(f"{manifest} has no list of entries")
        for i, entry in enumerate(entries):
            _check_entry(manifest, i, entry)
            path = self.folder / entry["file"]
            if path.is_symlink() or not path.is_file() or _sha256(path) != entry["sha256"]:
                raise CheckpointError(
                    f"checkpoint entry {path.name} is missing, truncated or altered (its SHA-256 "
                    "differs from the manifest's)"
                )
        state = content.get("state", {})
        if not isinstance(state, dict):
            raise CheckpointError(
                f"{manifest}: state is a {type(state).__name__}; expected an object"
            )
        self.state = state
        return entries

    def batch(self, name: str, inputs: str, compute) -> list[dict[str, np.ndarray]]:
        """The outputs of the next batch: recorded, or computed by ``compute()`` and recorded.

        Args:
            name: Kind of the batch (for the manifest and the replay check).
            inputs: Digest of the batch's inputs.
            compute: Returns the outputs, a list of dictionaries of arrays.

        Raises:
            CheckpointError: If the recorded batch at this position had other inputs.
        """
        if self.replaying:
            entry = self.entries[self.position]
            if entry.get("name") != name or entry.get("inputs") != inputs:
                raise CheckpointError(
                    f"checkpoint entry {self.position} was recorded for other inputs: the run is "
                    "not the one that wrote the checkpoint (or is not deterministic)"
                )
            self.position += 1
            return _read(self.folder / entry["file"])
        outputs = compute()
        file = f"entry-{self.position:06d}.npz"
        path = self.folder / file
        write_atomic(path, lambda handle: np.savez(handle, **_flatten(outputs)))
        self.entries.append({"file": file, "name": name, "inputs": inputs, "sha256": _sha256(path)})
        self.position += 1
        self._write_manifest()
        return outputs

    def update(self, **state: Any) -> None:
        """Records JSON-serialisable state (e.g. the weights of the last outer iteration)."""
        self.state.update(state)
        if not self.replaying:
            self._write_manifest()

    def _write_manifest(self) -> None:
        write_json(
            self.folder / MANIFEST,
            {
                "format": FORMAT,
                "version": VERSION,
                "identity": self.identity,
                "entries": self.entries,
                "state": self.state,
            },
        )


def read_manifest(path: Path, format: str, identity: str) -> dict:
    """A checkpoint's JSON manifest, checked to be of ``format`` and of the run ``identity``.

    Raises:
        CheckpointError: If it is not a regular file of at most :data:`MAX_MANIFEST_BYTES`, not
            JSON, of another format, or of another run.
    """
    raw = read_regular(path, MAX_MANIFEST_BYTES, CheckpointError)
    try:
        content = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise CheckpointError(f"{path} is corrupt or truncated: {error}") from None
    if not isinstance(content, dict) or content.get("format") != format:
        raise CheckpointError(f"{path} is not an ioc checkpoint of this kind ({format})")
    if content.get("identity") != identity:
        raise CheckpointError(
            f"{path} holds the checkpoint of another run (different configuration, learner, "
            "problem, demonstrations or initial weights); refusing to resume or overwrite it"
        )
    return content


def _check_entry(manifest: Path, i: int, entry: object) -> None:
    """Checks an entry of the manifest: an object with string fields, its file a plain name."""
    fields = ("file", "sha256")
    if not isinstance(entry, dict) or not all(isinstance(entry.get(k), str) for k in fields):
        raise CheckpointError(
            f"{manifest}: entry {i} is {str(entry)[:80]!r}; expected an object with the strings "
            f"{', '.join(fields)}"
        )
    file = entry["file"]
    if file in ("", ".", "..") or Path(file).name != file or "\\" in file or "\0" in file:
        raise CheckpointError(
            f"{manifest}: entry {i} names the file {file[:80]!r}; expected a plain file name "
            "inside the checkpoint folder"
        )


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _flatten(outputs: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    flat = {}
    for i, record in enumerate(outputs):
        for key, value in record.items():
            flat[f"{i}/{key}"] = np.asarray(value)
    flat["count"] = np.array(len(outputs))
    return flat


def _read(path: Path) -> list[dict[str, np.ndarray]]:
    with Archive(path, CheckpointError) as archive:
        if "count" not in archive.members:
            raise CheckpointError(f"checkpoint entry {path.name} has no count")
        count = archive.read("count")
        if (
            count.shape != ()
            or count.dtype.kind not in "iu"
            or not 0 <= count <= len(archive.members)
        ):
            raise CheckpointError(f"checkpoint entry {path.name} has a malformed count")
        outputs: list[dict[str, np.ndarray]] = [{} for _ in range(int(count))]
        for key in archive.members:
            if key == "count":
                continue
            i, _, name = key.partition("/")
            if not (i.isdigit() and int(i) < len(outputs) and name):
                raise CheckpointError(f"checkpoint entry {path.name} holds a stray array {key!r}")
            outputs[int(i)][name] = archive.read(key)
    return outputs
