"""Every demo runs end to end in quick mode and reports sane numbers."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

DEMOS = sorted((Path(__file__).parent.parent / "demos").glob("*.py"))
TESTED_ELSEWHERE = {
    "letters_alignment": "tests/test_letters_story.py",
    "kinesthetic_arm_ioc": "tests/data/test_kinesthetic_arm.py",
}
"""Demos whose quick run has a test of its own numbers: running them here again would only
double the suite's longest cases."""


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module  # dataclasses of the story look their module up there
    spec.loader.exec_module(module)
    return module


def _helicopter_hover_rollout(summary):
    assert summary["derivative_error"] < 1e-6
    assert summary["roll_rate"] > 0.1  # the pulse really rolls the body


def _ur5_reach_fddp(summary):
    assert summary["converged"] and summary["boxed_converged"]
    assert summary["final_error"] < 5e-3  # metres
    assert summary["bounds_respected"]


NUMBERS = {"helicopter_hover_rollout": _helicopter_hover_rollout, "ur5_reach_fddp": _ur5_reach_fddp}


def test_every_demo_is_run_here_or_elsewhere():
    names = {path.stem for path in DEMOS}
    assert set(TESTED_ELSEWHERE) <= names and set(NUMBERS) <= names
    root = Path(__file__).parent.parent
    assert all((root / test).is_file() for test in TESTED_ELSEWHERE.values())


@pytest.mark.parametrize(
    "path", [p for p in DEMOS if p.stem not in TESTED_ELSEWHERE], ids=lambda p: p.stem
)
def test_demo_runs_quick(path, capsys):
    summary = _load(path).main(["--quick"])
    assert capsys.readouterr().out.strip(), "a demo prints a summary"
    assert isinstance(summary, dict) and summary
    NUMBERS.get(path.stem, lambda _: None)(summary)


def test_import_ioc_does_not_import_meshcat():
    code = "import ioc, sys; assert 'meshcat' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
