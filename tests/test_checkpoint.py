"""Checkpoint and resume: a killed fit or experiment ends as the uninterrupted one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from ioc.app import config as config_module
from ioc.app.experiment import run_experiment
from ioc.checkpoint import CheckpointError
from ioc.learn import BlackBox, DirectLossMinimization, Runner
from tests.learn.arm import SOLVER, noisy_demos, perturbed_weights, template

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "demos" / "configs" / "arm_fit.toml"


def _blackbox():
    return DirectLossMinimization(SOLVER, gradient=BlackBox(seed=4), max_iter=6)


@cache
def _demos():
    return tuple(noisy_demos(0.02, np.random.default_rng(0)))


@cache
def _uninterrupted():
    w0 = perturbed_weights(np.random.default_rng(2))
    return _blackbox().fit(_demos(), template(), weights_init=w0), w0


def _stop_after(n):
    def callback(info):
        if info.iteration >= n:
            raise StopIteration

    return callback


@pytest.mark.slow
def test_a_stopped_fit_resumes_to_the_uninterrupted_result(tmp_path):
    full, w0 = _uninterrupted()
    folder = tmp_path / "checkpoint"
    stopped = _blackbox().fit(
        _demos(),
        template(),
        weights_init=w0,
        runner=Runner(checkpoint=folder),
        callback=_stop_after(2),
    )
    assert stopped.iterations == 2
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["state"]["iteration"] == 2
    resumed = _blackbox().fit(
        _demos(), template(), weights_init=w0, runner=Runner(checkpoint=folder, resume=True)
    )
    np.testing.assert_array_equal(resumed.weights, full.weights)  # CMA-ES's random state too
    assert resumed.iterations == full.iterations
    assert resumed.inner_solves == full.inner_solves  # replayed solves are counted


@pytest.mark.slow  # about 18 s of fits
def test_checkpoints_are_refused_unless_they_are_this_fits_and_intact(tmp_path):
    _, w0 = _uninterrupted()
    folder = tmp_path / "checkpoint"
    learner = DirectLossMinimization(SOLVER, max_iter=3)
    learner.fit(_demos(), template(), weights_init=w0, runner=Runner(checkpoint=folder))
    with pytest.raises(CheckpointError, match="already holds a checkpoint; resume it"):
        learner.fit(_demos(), template(), weights_init=w0, runner=Runner(checkpoint=folder))
    with pytest.raises(CheckpointError, match="checkpoint of another run"):
        learner.fit(
            _demos(),
            template(),
            weights_init=1.1 * w0,
            runner=Runner(checkpoint=folder, resume=True),
        )
    with pytest.raises(CheckpointError, match="checkpoint of another run"):
        DirectLossMinimization(SOLVER, max_iter=4).fit(
            _demos(), template(), weights_init=w0, runner=Runner(checkpoint=folder, resume=True)
        )
    entry = sorted(folder.glob("entry-*.npz"))[1]
    content = entry.read_bytes()
    entry.write_bytes(content[: len(content) // 2])
    with pytest.raises(CheckpointError, match=f"{entry.name} is missing, truncated or altered"):
        learner.fit(
            _demos(), template(), weights_init=w0, runner=Runner(checkpoint=folder, resume=True)
        )
    entry.write_bytes(content)
    manifest = folder / "manifest.json"
    manifest.write_bytes(manifest.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        learner.fit(
            _demos(), template(), weights_init=w0, runner=Runner(checkpoint=folder, resume=True)
        )


def _ioc(*args, **kwargs):
    return subprocess.Popen(
        [sys.executable, "-m", "ioc.app.cli", *map(str, args)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=kwargs.get("cwd"),
    )  # fmt: skip


def _finish(process, timeout=300):
    out, err = process.communicate(timeout=timeout)
    assert process.returncode == 0, err
    return out


@pytest.mark.slow
def test_sigkilled_cli_fit_resumes_to_the_uninterrupted_weights(tmp_path):
    demos = tmp_path / "demos.npz"
    _finish(_ioc("generate", ARM, "--starts", 4, "--noise", 0.02, "--seed", 1, "--out", demos))
    text = (
        ARM.read_text()
        .replace("weight = 2.0", "weight = 3.0")
        .replace('fixed = "control"', 'fixed = "control"\ngradient = "blackbox"\nmax_iter = 20')
    )
    config = tmp_path / "fit.toml"
    config.write_text(text)
    fit = ("fit", config, "--demos", demos, "--quiet")
    _finish(_ioc(*fit, "--out", tmp_path / "full.json"))

    folder = tmp_path / "checkpoint"
    process = _ioc(*fit, "--out", tmp_path / "killed.json", "--checkpoint", folder)
    manifest = folder / "manifest.json"
    deadline = time.monotonic() + 120
    while True:  # kill it part-way: after some generations, before the end
        assert process.poll() is None, "the fit ended before it could be killed"
        assert time.monotonic() < deadline
        try:
            if json.loads(manifest.read_text())["state"].get("iteration", 0) >= 2:
                break
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            pass
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=30)
    assert not (tmp_path / "killed.json").exists()
    done = json.loads(manifest.read_text())["state"]["iteration"]
    assert 2 <= done < 20

    _finish(_ioc(*fit, "--out", tmp_path / "resumed.json", "--checkpoint", folder, "--resume"))
    full = json.loads((tmp_path / "full.json").read_text())
    resumed = json.loads((tmp_path / "resumed.json").read_text())
    assert resumed["weights"] == full["weights"]
    assert resumed["iterations"] == full["iterations"]


EXPERIMENT = """
[experiment]
learners = ["dlm", "inverse_kkt"]
noise = [0.0, 0.01]
seeds = 1
starts = 2
held_out = 1
"""


def _experiment_config(tmp_path):
    path = tmp_path / "experiment.toml"
    path.write_text(ARM.read_text() + EXPERIMENT)
    return config_module.load(path)


def _without_time(rows):
    return [{k: v for k, v in r.items() if not k.endswith("time_s")} for r in rows]


def test_experiment_resumes_from_its_finished_cells_and_runs_on_a_pool(tmp_path):
    cfg = _experiment_config(tmp_path)
    full = run_experiment(cfg, tmp_path / "full", progress=False)
    assert len(full.rows) == 4
    with pytest.raises(CheckpointError, match="resume it"):
        run_experiment(cfg, tmp_path / "full", progress=False)

    partial = tmp_path / "partial"
    partial.mkdir()
    cells = json.loads((tmp_path / "full" / "cells.json").read_text())
    kept = {"1": cells["rows"]["1"], "2": cells["rows"]["2"]}
    (partial / "cells.json").write_text(json.dumps({**cells, "rows": kept}))
    resumed = run_experiment(cfg, partial, progress=False, resume=True)
    assert _without_time(resumed.rows) == _without_time(full.rows)
    assert resumed.rows[1]["time_s"] == full.rows[1]["time_s"]  # kept, not recomputed

    with ProcessPoolExecutor(2) as pool:
        pooled = run_experiment(cfg, tmp_path / "pool", progress=False, executor=pool)
    assert _without_time(pooled.rows) == _without_time(full.rows)

    other = config_module.parse({**cfg.raw, "horizon": 30})
    with pytest.raises(CheckpointError, match="checkpoint of another run"):
        run_experiment(other, partial, progress=False, resume=True)
