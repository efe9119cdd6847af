"""Configuration values that passed the loader or crashed later are errors naming the key."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

import pytest

from ioc.app import config, resources
from ioc.app.config import ConfigError
from ioc.app.experiment import run_experiment
from ioc.checkpoint import CheckpointError

CONFIGS = Path(__file__).resolve().parents[2] / "demos" / "configs"
RAW = tomllib.loads((CONFIGS / "arm_fit.toml").read_text())


def _parse(change):
    raw = copy.deepcopy(RAW)
    change(raw)
    return config.parse(raw)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda r: r["features"][3]["params"].update(terminal="x"),
         r"features\[3\] \('state_regularization'\): .*parameter 'terminal': expected true or "
         r"false; got str 'x'"),
        (lambda r: r["solver"].update(max_iters=3),
         r"unknown key 'max_iters' in \[solver\]; allowed: \['accept_ratio', 'max_iter', "),
        (lambda r: r["solver"].update(fd_step=1e-6),
         r"unknown key 'fd_step' in \[solver\]"),  # a DDP option, not iLQR's
        (lambda r: r.update(horizon=10**10),
         r"horizon = 10000000000 \(steps\) .* needs about 1\d.\d* TB of memory; this machine "
         r"has 16 GB available"),
        (lambda r: r["robot_options"].update(n_links=1000),
         r"nv = 1000 \(Pinocchio data grows as nv\^3\) needs about 96.\d GB"),
    ],
)  # fmt: skip
def test_bad_values_name_their_key(change, match, monkeypatch):
    monkeypatch.setattr(resources, "available_memory", lambda: 16 * 10**9)  # any machine
    with pytest.raises(ConfigError, match=match):
        _parse(change)


def test_ddp_options_are_allowed_for_ddp():
    cfg = _parse(lambda r: r["solver"].update(method="ddp", fd_step=1e-6))
    assert cfg.solver.fd_step == 1e-6


@pytest.mark.parametrize(
    ("priors", "match"),
    [
        ({"std": -1}, r"\[align.priors\] std: expected a number > 0; got -1"),
        ({"std": 0}, r"\[align.priors\] std: expected a number > 0"),
        ({"bias_std": -0.1}, r"\[align.priors\] bias_std: expected a number > 0"),
    ],
)
def test_align_priors_must_be_positive(tmp_path, priors, match):
    path = tmp_path / "align.toml"
    items = ", ".join(f"{key} = {value}" for key, value in priors.items())
    path.write_text(f'robot = "point_mass"\n[align]\ntol = 1e-6\npriors = {{ {items} }}\n')
    with pytest.raises(ConfigError, match=match):
        config.load_align(path)


def _experiment(settings: str, tmp_path):
    path = tmp_path / "experiment.toml"
    path.write_text((CONFIGS / "arm_fit.toml").read_text() + "\n[experiment]\n" + settings)
    return config.load(path)


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ("seeds = 0", r"\[experiment\] seeds: expected an integer from 1 to 100000; got 0"),
        ("seeds = 1e12", r"\[experiment\] seeds: expected an integer .* got 1000000000000.0"),
        ("seeds = 1000000000000", r"seeds: expected an integer from 1 to 100000"),
        ("learners = []", r"\[experiment\] learners: expected a non-empty list"),
        ('learners = "dlm"', r"\[experiment\] learners: expected a non-empty list"),
        ("noise = [-0.1]", r"\[experiment\] noise: expected a finite number >= 0.0"),
        ("perturbation = 1.5", r"\[experiment\] perturbation: expected a finite number in"),
        ("seeds = 1000\nnoise = [0, 0.1, 0.2]\nlearners = " + json.dumps(["dlm"] * 40),
         r"make 120000 cells; at most 100000"),
    ],
)  # fmt: skip
def test_bad_experiment_settings_are_refused_before_any_cell(tmp_path, settings, match):
    """seeds = 0 and learners = [] ended in IndexError, seeds = 1e12 in MemoryError."""
    cfg = _experiment(settings, tmp_path)
    with pytest.raises(ConfigError, match=match):
        run_experiment(cfg, tmp_path / "out", progress=False)
    assert not (tmp_path / "out" / "cells.json").exists()


def test_an_altered_cell_is_refused_on_resume(tmp_path):
    """A changed digit in a finished cell went silently into results.json."""
    cfg = _experiment('learners = ["inverse_kkt"]\nnoise = [0.0]\nseeds = 1\nheld_out = 0\n'
                      "starts = 2", tmp_path)  # fmt: skip
    result = run_experiment(cfg, tmp_path / "out", progress=False)
    assert result.rows[0]["held_out_rmse"] is None  # no held-out start: null, not NaN
    cells_path = tmp_path / "out" / "cells.json"
    cells = json.loads(cells_path.read_text())
    assert set(cells["sha256"]) == set(cells["rows"]) == {"0"}
    again = run_experiment(cfg, tmp_path / "out", progress=False, resume=True)
    assert again.rows == result.rows
    cells["rows"]["0"]["weight_error_percent"] += 1e-9
    cells_path.write_text(json.dumps(cells))
    with pytest.raises(CheckpointError, match="cell 0 was altered"):
        run_experiment(cfg, tmp_path / "out", progress=False, resume=True)
    cells["rows"]["7"] = cells["rows"].pop("0")
    cells_path.write_text(json.dumps(cells))
    with pytest.raises(CheckpointError, match="cell '7' is not a cell of this grid"):
        run_experiment(cfg, tmp_path / "out", progress=False, resume=True)
