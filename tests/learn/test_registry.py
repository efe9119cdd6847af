"""Every registered learner from the command line, with the shipped arm configuration."""

from __future__ import annotations

import json
import warnings
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from ioc.app import config as config_module
from ioc.app.cli import main
from ioc.learn import DirectLossMinimization, InverseKKT, registry
from ioc.learn.registry import LearnerOptionError
from tests.learn.arm import SOLVER

CONFIG = Path(__file__).resolve().parents[2] / "demos" / "configs" / "arm_fit.toml"


@cache
def _demos(folder: str) -> str:
    path = Path(folder) / "demos.npz"
    assert main(["generate", str(CONFIG), "--starts", "2", "--noise", "0.01", "--seed", "4",
                 "--out", str(path), "--quiet"]) == 0  # fmt: skip
    return str(path)


SLOW = {"dlm_blackbox", "maxent_dlm"}
"""CMA-ES samples a population per iteration: 30 s here; MaxEnt's DLM start runs DLM to its
end (``max_iter`` is MaxEnt's): 2 s."""


@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in registry.names()],
)
def test_ioc_fit_runs_every_registered_learner_on_the_arm_config(tmp_path_factory, capsys, name):
    """``--method M`` with the config written for DLM: its ``fixed`` is ignored with a warning
    where it does not apply; a few iterations keep the test short."""
    demos = _demos(str(tmp_path_factory.getbasetemp()))
    out = tmp_path_factory.mktemp(name) / "fit.json"
    few = ["--option", "max_iter=3"] if "max_iter" in registry.options(name) else []
    if name == "dagger":
        few = ["--option", "iterations=1"]
    status = main(["fit", str(CONFIG), "--demos", demos, "--method", name, "--out", str(out),
                   *few])  # fmt: skip
    err = capsys.readouterr().err
    assert status == 0, err
    if "fixed" not in registry.options(name):
        assert "ioc: warning: [learner] option 'fixed' does not apply" in err
    report = json.loads(out.read_text())
    assert report["method"] == name and report["status"] in {"converged", "max_iter"}
    assert len(report["demo_losses"]) == 2 and np.isfinite(report["loss"])
    if not registry.entry(name).policy:
        weights = report["weights"]
        assert set(weights) == {"q1", "q2", "velocity", "final_state", "control"}
        assert all(v >= 0 for v in weights.values()) and weights["control"] > 0
        assert report["history"] and report["iterations"] == len(report["history"])
    if registry.entry(name).presets.get("init") == "dlm":  # a candidate start, named
        assert "the dlm estimate" in report["message"], report["message"]


def test_an_option_that_does_not_apply_is_an_error_when_explicit(tmp_path, capsys):
    demos = _demos(str(tmp_path))
    status = main(["fit", str(CONFIG), "--demos", demos, "--method", "inverse_kkt",
                   "--option", "max_iter=3", "--out", str(tmp_path / "f.json")])  # fmt: skip
    err = capsys.readouterr().err
    assert status == 2 and "learner 'inverse_kkt' has no option 'max_iter'" in err
    assert "it takes ['fixed', 'nonnegative']" in err and err.count("\n") == 1


def test_options_are_checked_by_type_and_name():
    with pytest.raises(LearnerOptionError, match=r"max_iter: expected an integer >= 1; got 0"):
        registry.create("dlm", SOLVER, {"max_iter": 0})
    with pytest.raises(LearnerOptionError, match=r"gradient: expected one of \['exact'"):
        registry.create("dlm", SOLVER, {"gradient": "magic"})
    with pytest.raises(LearnerOptionError, match="unknown learner 'nope'; known learners: dlm"):
        registry.create("nope", SOLVER)
    with pytest.raises(LearnerOptionError, match="unknown option 'max_itr' in \\[learner\\]"):
        registry.create("dlm", SOLVER, shared={"max_itr": 3})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        learner = registry.create("max_margin", SOLVER, shared={"fixed": "control", "margin": 2})
    assert learner.margin == 2.0 and "does not apply to learner 'max_margin'" in str(
        caught[0].message
    )


def test_maxent_may_start_from_dlm_with_the_fit_s_solver_and_dlm_not_from_itself():
    assert isinstance(registry.create("maxent", SOLVER).init, InverseKKT)
    for learner in (registry.create("maxent", SOLVER, {"init": "dlm"}),
                    registry.create("maxent_dlm", SOLVER)):  # fmt: skip
        assert isinstance(learner.init, DirectLossMinimization) and learner.init.solver is SOLVER
    assert registry.create("maxent_dlm", SOLVER, {"init": "none"}).init is None
    expected = r"init: expected one of \['inverse_kkt', 'none'\]; got 'dlm'"
    with pytest.raises(LearnerOptionError, match=expected):  # DLM would start from itself
        registry.create("dlm", SOLVER, {"init": "dlm"})


def test_the_config_checks_the_chosen_learner_and_names_the_allowed_keys(tmp_path):
    text = CONFIG.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('fixed = "control"', 'fixed = "control"\nmargn = 2'))
    with pytest.raises(config_module.ConfigError, match="unknown key 'margn' in \\[learner\\]"):
        config_module.load(bad)
    bad.write_text(text.replace('method = "dlm"', 'method = "dlm"\ngradient = "fast"'))
    with pytest.raises(config_module.ConfigError, match="gradient: expected one of"):
        config_module.load(bad)
