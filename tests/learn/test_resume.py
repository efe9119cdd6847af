"""Resume for every learner with inner work: an interrupted fit ends as the uninterrupted one.

A checkpoint records each batch's inputs by value, so a fit resumes whatever executor it runs
on. The fast tests interrupt fits in this process (at batch boundaries); the slow ones SIGKILL
``ioc fit`` at several points, wherever it is, and resume it until it ends.
"""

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

from ioc.learn import (
    AbbeelNgProjection,
    ConstraintGeneration,
    DirectLossMinimization,
    MaxEntIOC,
    MaxMarginPlanning,
    PerturbationGradient,
    Runner,
)
from tests.learn.arm import SOLVER, noisy_demos, perturbed_weights, template

ROOT = Path(__file__).resolve().parents[2]
ARM = ROOT / "demos" / "configs" / "arm_fit.toml"


class Killed(BaseException):
    """Ends a fit from its callback as an interrupt would: no learner catches it."""


def _killer(after):
    def callback(info):
        if info.iteration >= after:
            raise Killed

    return callback


@cache
def _demos():
    return tuple(noisy_demos(0.01, np.random.default_rng(0))[:2])


W0 = perturbed_weights(np.random.default_rng(1))

LEARNERS = {
    "dlm": lambda: DirectLossMinimization(SOLVER, max_iter=4),
    "dlm_perturbation": lambda: DirectLossMinimization(
        SOLVER, gradient=PerturbationGradient(), max_iter=3
    ),
    "max_margin": lambda: MaxMarginPlanning(SOLVER, max_iter=4),
    "constraint_generation": lambda: MaxMarginPlanning(
        SOLVER, method=ConstraintGeneration(), max_iter=3
    ),
    "maxent": lambda: MaxEntIOC(SOLVER, max_iter=8),
    "projection": lambda: AbbeelNgProjection(SOLVER, max_iter=3),
}


SLOW = {"maxent"}
"""The learners whose resume test runs with -m slow (5 s: MaxEnt's restart runs twice)."""


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in LEARNERS]
)
def test_an_interrupted_fit_resumes_to_the_uninterrupted_result(tmp_path, name):
    make = LEARNERS[name]
    full = make().fit(_demos(), template(), weights_init=W0)
    folder = tmp_path / "checkpoint"
    with pytest.raises(Killed):
        make().fit(_demos(), template(), weights_init=W0, callback=_killer(2),
                   runner=Runner(checkpoint=folder))  # fmt: skip
    recorded = json.loads((folder / "manifest.json").read_text())["entries"]
    assert recorded or name == "maxent"  # MaxEnt's only inner work is its final plans
    resumed = make().fit(_demos(), template(), weights_init=W0,
                         runner=Runner(checkpoint=folder, resume=True))  # fmt: skip
    np.testing.assert_array_equal(resumed.weights, full.weights)
    assert resumed.iterations == full.iterations and resumed.status is full.status
    assert resumed.inner_solves == full.inner_solves  # replayed solves are counted
    assert [h.loss for h in resumed.history] == [h.loss for h in full.history]


def test_a_checkpoint_resumes_on_another_executor(tmp_path):
    """Written serially, resumed on two worker processes, and the other way round."""
    make = LEARNERS["dlm"]
    full = make().fit(_demos(), template(), weights_init=W0)
    for first, second in ((None, 2), (2, None)):
        folder = tmp_path / f"checkpoint-{first}-{second}"
        with _pool(first) as pool, pytest.raises(Killed):
            make().fit(_demos(), template(), weights_init=W0, callback=_killer(2),
                       runner=Runner(pool, checkpoint=folder))  # fmt: skip
        with _pool(second) as pool:
            resumed = make().fit(_demos(), template(), weights_init=W0,
                                 runner=Runner(pool, checkpoint=folder, resume=True))  # fmt: skip
        np.testing.assert_array_equal(resumed.weights, full.weights)


class _pool:
    def __init__(self, workers):
        self.pool = None if workers is None else ProcessPoolExecutor(workers)

    def __enter__(self):
        return self.pool

    def __exit__(self, *exc):
        if self.pool is not None:
            self.pool.shutdown()


def _ioc(*args):
    return subprocess.Popen(
        [sys.executable, "-m", "ioc.app.cli", *map(str, args)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _finish(process, timeout=600):
    _, err = process.communicate(timeout=timeout)
    assert process.returncode == 0, err


def _entries(manifest: Path) -> int:
    try:
        return len(json.loads(manifest.read_text())["entries"])
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return 0


def _kill_after(process, manifest: Path, entries: int) -> None:
    deadline = time.monotonic() + 300
    while _entries(manifest) < entries:
        assert process.poll() is None, "the fit ended before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.02)
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=30)


CLI = {
    "dlm": (["--option", "max_iter=4"], (1, 3)),
    "dlm_perturbation": (["--method", "dlm", "--option", "gradient=perturbation",
                          "--option", "max_iter=3"], (1, 3)),
    "dlm_blackbox": (["--option", "max_iter=3"], (2, 5)),
    "max_margin": (["--option", "max_iter=5"], (1, 3)),
    "constraint_generation": (["--method", "max_margin", "--option",
                               "algorithm=constraint_generation", "--option", "max_iter=4"],
                              (1, 2)),
    "maxent": (["--option", "max_iter=10"], (1,)),
    "frank_wolfe": (["--option", "max_iter=4"], (1, 3)),
}  # fmt: skip
"""``ioc fit`` arguments of each case (a case named after a learner chooses it) and the numbers
of recorded batches after which it is killed (MaxEnt records only its final plans)."""


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CLI))
def test_sigkilled_fits_resume_to_the_uninterrupted_weights(tmp_path, case):
    """Killed at several points (after some recorded batches), resumed each time; the last
    resume runs on two workers."""
    arguments, kill_points = CLI[case]
    demos = tmp_path / "demos.npz"
    _finish(_ioc("generate", ARM, "--starts", 2, "--noise", 0.02, "--seed", 3, "--out", demos))
    method = [] if "--method" in arguments else ["--method", case]
    fit = ["fit", ARM, "--demos", demos, "--quiet", *method, *arguments]
    _finish(_ioc(*fit, "--out", tmp_path / "full.json"))
    folder = tmp_path / "checkpoint"
    manifest = folder / "manifest.json"
    for k, entries in enumerate(kill_points):
        resume = ["--resume"] if k else []
        process = _ioc(*fit, "--out", tmp_path / "killed.json", "--checkpoint", folder, *resume)
        _kill_after(process, manifest, entries)
    # MaxEnt records only its final plans, and writes its result right after them: the kill
    # may come too late (a race seen once in two slow runs); the resume must agree either way.
    assert case == "maxent" or not (tmp_path / "killed.json").exists()
    _finish(_ioc(*fit, "--out", tmp_path / "resumed.json", "--checkpoint", folder, "--resume",
                 "--workers", 2))  # fmt: skip
    full = json.loads((tmp_path / "full.json").read_text())
    resumed = json.loads((tmp_path / "resumed.json").read_text())
    assert resumed["weights"] == full["weights"]
    assert resumed["iterations"] == full["iterations"]
    assert [h["loss"] for h in resumed["history"]] == [h["loss"] for h in full["history"]]
