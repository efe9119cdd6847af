"""Damaged checkpoint manifests that keep the right identity are refused, never followed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ioc.checkpoint import CheckpointError, Journal


def _checkpoint(folder):
    journal = Journal(folder, "identity")
    for i in range(2):
        journal.batch("plan", f"inputs {i}", lambda i=i: [{"x": np.arange(3.0) + i}])
    return json.loads((folder / "manifest.json").read_text())


def _resume(folder):
    journal = Journal(folder, "identity", resume=True)
    return [journal.batch("plan", f"inputs {i}", lambda: []) for i in range(2)]


def test_an_intact_checkpoint_replays(tmp_path):
    _checkpoint(tmp_path)
    replayed = _resume(tmp_path)
    np.testing.assert_array_equal(replayed[1][0]["x"], [1.0, 2.0, 3.0])


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        (lambda m: m["entries"].__setitem__(0, 7), "entry 0 is '7'; expected an object"),
        (lambda m: m["entries"].__setitem__(0, []), "expected an object with the strings"),
        (lambda m: m["entries"][0].pop("file"), "expected an object with the strings file"),
        (lambda m: m["entries"][0].__setitem__("sha256", 5), "expected an object"),
        (lambda m: m.__setitem__("entries", {"0": {}}), "has no list of entries"),
        (lambda m: m.__setitem__("state", [1, 2]), "state is a list; expected an object"),
        (lambda m: m.__setitem__("version", "1"), "has version '1'"),
    ],
)
def test_malformed_manifests_of_the_right_run_are_checkpoint_errors(tmp_path, damage, match):
    """These ended in AttributeError or IndexError tracebacks."""
    manifest = _checkpoint(tmp_path)
    damage(manifest)
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match=match):
        _resume(tmp_path)


@pytest.mark.parametrize("name", ["/etc/passwd", "../outside.npz", "sub/entry.npz", "..", ""])
def test_entries_outside_the_folder_are_refused_unread(tmp_path, name):
    """A manifest named an absolute path outside the checkpoint folder, and it was read."""
    folder = tmp_path / "checkpoint"
    manifest = _checkpoint(folder)
    manifest["entries"][0]["file"] = name
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="expected a plain file name inside the checkpoint"):
        _resume(folder)


def test_a_symlinked_entry_is_refused(tmp_path):
    folder = tmp_path / "checkpoint"
    manifest = _checkpoint(folder)
    entry = folder / manifest["entries"][0]["file"]
    outside = tmp_path / "outside.npz"
    entry.rename(outside)
    entry.symlink_to(outside)
    with pytest.raises(CheckpointError, match="missing, truncated or altered"):
        _resume(folder)


def test_an_oversized_or_special_manifest_is_refused(tmp_path):
    _checkpoint(tmp_path)
    manifest = tmp_path / "manifest.json"
    manifest.unlink()
    manifest.symlink_to("/dev/zero")
    with pytest.raises(CheckpointError, match="character device"):
        _resume(tmp_path)
