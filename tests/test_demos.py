"""Every demo runs end to end in quick mode and reports sane numbers."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

DEMOS = sorted((Path(__file__).parent.parent / "demos").glob("*.py"))


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module  # dataclasses of the story look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("path", DEMOS, ids=lambda p: p.stem)
def test_demo_runs_quick(path, capsys):
    summary = _load(path).main(["--quick"])
    assert capsys.readouterr().out.strip(), "a demo prints a summary"
    assert isinstance(summary, dict) and summary


def test_helicopter_demo_numbers():
    summary = _load(Path(__file__).parent.parent / "demos" / "helicopter_hover_rollout.py").main(
        ["--quick"]
    )
    assert summary["derivative_error"] < 1e-6
    assert summary["roll_rate"] > 0.1  # the pulse really rolls the body


def test_import_ioc_does_not_import_meshcat():
    code = "import ioc, sys; assert 'meshcat' not in sys.modules"
    import subprocess

    subprocess.run([sys.executable, "-c", code], check=True)


def test_ur5_reach_demo_numbers():
    summary = _load(Path(__file__).parent.parent / "demos" / "ur5_reach_fddp.py").main(["--quick"])
    assert summary["converged"] and summary["boxed_converged"]
    assert summary["final_error"] < 5e-3  # metres
    assert summary["bounds_respected"]
