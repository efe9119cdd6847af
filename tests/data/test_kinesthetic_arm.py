"""The kinesthetic-arm story in quick mode: learned plans beat the baselines on held-out demos.

Quick mode (seed 0) learns the weights on 4 demos of ``3D_viapoint_1`` (5 L-BFGS iterations)
and plans from the starts of 2 held-out ones. The bounds below hold with margins measured on
that run: RMSE of the learned plans 48.0 mm, initial weights 62.3, nearest shifted demo 61.3,
minimum-jerk line 140.3; final-point errors 22-34 mm for every method (the target is the mean
training end point), learned plans within a few mm of that target. The faded mean training path
(43.7 mm) beats the learned plans in quick mode, so nothing is asserted against it.
"""

from __future__ import annotations

import importlib.util
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ioc.data.importers import shared_data_dir
from ioc.errors import ValidationError

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "demos" / "kinesthetic_arm_ioc.py"
CONFIG = ROOT / "demos" / "configs" / "kinesthetic_arm.toml"
DATA = shared_data_dir()
needs_data = pytest.mark.skipif(
    DATA is None or not (DATA / "ds_opt_demos").is_dir(),
    reason="shared data folder with ds_opt_demos absent",
)


def _load():
    spec = importlib.util.spec_from_file_location("kinesthetic_arm_ioc", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def story():
    return _load()


@pytest.fixture(scope="module")
def quick(story, tmp_path_factory):
    out = tmp_path_factory.mktemp("kinesthetic_arm")
    summary = story.main(["--quick", "--seed", "0", "--out", str(out)])
    return summary, out


def test_defaults_equal_the_config_file(story):
    with open(CONFIG, "rb") as handle:
        assert tomllib.load(handle) == story.DEFAULTS
    assert story.load_config(CONFIG) == story.load_config(None)
    assert story.load_config(CONFIG, quick=True)["tasks"] == ["3D_viapoint_1"]


def test_unknown_config_keys_are_errors(story, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[placement]\nscal = 0.5\n")
    with pytest.raises(ValidationError, match="unknown key 'scal'; allowed keys: center"):
        story.load_config(path)
    path.write_text('goal = "nowhere"\n')
    with pytest.raises(ValidationError, match="goal must be"):
        story.load_config(path)
    path.write_text('loss = "both"\n')
    with pytest.raises(ValidationError, match="loss must be 'task_space' or 'joint'"):
        story.load_config(path)


def test_minimum_jerk_line_starts_and_ends_at_rest(story):
    line = story.minimum_jerk_line(np.zeros(3), np.array([1.0, 2.0, 0.0]), 50)
    assert line.shape == (51, 3)
    np.testing.assert_allclose(line[[0, -1]], [[0, 0, 0], [1, 2, 0]])
    steps = np.linalg.norm(np.diff(line, axis=0), axis=1)
    assert steps[0] < 1e-3 and steps[-1] < 1e-3 and steps.argmax() in (24, 25)
    np.testing.assert_allclose(np.cross(line[1:] - line[0], [1.0, 2.0, 0.0]), 0, atol=1e-12)


def test_placement_is_a_similarity(story):
    placement = {"scale": 0.5, "yaw_deg": 180.0, "center": [0.4, 0.0, 0.3]}
    p = np.array([[1.0, 2.0, 3.0], [1.5, 2.0, 3.0]])
    placed = story.place(p, p[0], placement)
    np.testing.assert_allclose(placed, [[0.4, 0.0, 0.3], [0.15, 0.0, 0.3]], atol=1e-15)


@needs_data
def test_quick_story_learned_plans_beat_the_baselines(quick):
    summary, _ = quick
    assert not summary["skipped"] and list(summary["tasks"]) == ["3D_viapoint_1"]
    m = summary["tasks"]["3D_viapoint_1"]
    assert len(m["train"]) == 4 and len(m["held_out"]) == 2
    assert not set(m["train"]) & set(m["held_out"])
    for method in ("learned", "initial", "line", "nearest", "mean"):
        values = [m[method]["rmse"], m[method]["final"], *m[method]["rmse_per_demo"]]
        assert all(math.isfinite(v) and v >= 0 for v in values)
    assert all(math.isfinite(w) and w >= 0 for w in m["weights"].values())
    assert m["learned_target_error"] < 5e-3  # m: the plans reach their target
    assert m["learned_plans_converged"] == 2
    assert m["learned"]["final"] < 0.04  # m: the target is the mean training end point
    assert m["learned"]["rmse"] < 0.9 * m["initial"]["rmse"]  # learning helps
    assert m["learned"]["rmse"] < 0.9 * m["nearest"]["rmse"]
    assert m["learned"]["rmse"] < 0.5 * m["line"]["rmse"]


@needs_data
def test_quick_story_writes_its_metrics(quick):
    summary, out = quick
    written = json.loads((out / "metrics.json").read_text())
    task = summary["tasks"]["3D_viapoint_1"]
    assert written["tasks"]["3D_viapoint_1"]["learned"] == task["learned"]
    assert written["config"]["dt"] == 0.1 and written["seed"] == 0


def test_story_skips_without_data(story, monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("IOC_SHARED_DATA", str(tmp_path / "absent"))
    assert story.main(["--quick"]) == {"skipped": True}
    assert "skipped" in capsys.readouterr().out
