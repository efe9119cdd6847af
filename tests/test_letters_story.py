"""The handwritten-letters story: EM alignment vs the DTW-barycenter baseline on real demos."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

DEMO = Path(__file__).parent.parent / "demos" / "letters_alignment.py"


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_letters_alignment_quick_numbers(capsys):
    summary = _load(DEMO).main(["--quick"])
    if summary.get("skipped"):
        pytest.skip("shared data folder with pbdlib_2Dletters absent")
    assert "leave-one-out" in capsys.readouterr().out
    (letter,) = summary["letters"]
    result = summary["letters"][letter]
    assert result["folds"] == 3
    em, dba, naive = summary["em"], summary["dba"], summary["mean"]
    # Leave-one-out DTW RMSE in tablet units (letters span about 16 units). EM does NOT beat
    # DBA on this criterion: DBA minimises exactly the DTW cost it is scored with. Full run
    # (all 13 letters, every fold, seed 0): EM 0.559, DBA 0.529, sample mean 0.582; EM wins 33
    # of 180 folds. Quick run (letter C, 3 folds, seed 0): EM 0.5625, DBA 0.5490, mean 0.5894.
    # What holds: EM is within 25 % of DBA and both are well below one unit; EM beats the naive
    # sample-wise mean here and in 12 of 13 letters (not for every fold choice: --seed 2 of
    # the quick run has EM 0.472 vs mean 0.455).
    assert 0.1 < dba < 1.0 and 0.1 < em < 1.0
    assert em < 1.25 * dba
    assert em < naive
    # EM's intended trajectory is smooth (smoother than the demos); DBA's average is jagged
    # (quick run: roughness EM 0.009, DBA 0.30, demos 0.015; full run 0.026, 0.30, 0.030).
    assert summary["roughness_em"] < result["roughness_demos"]
    assert summary["roughness_em"] < 0.2 * summary["roughness_dba"]
