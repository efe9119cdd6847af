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


@pytest.mark.slow  # a few seconds: the default run keeps under its 3-minute budget
def test_letters_alignment_quick_numbers(capsys):
    summary = _load(DEMO).main(["--quick"])
    if summary.get("skipped"):
        pytest.skip("shared data folder with pbdlib_2Dletters absent")
    assert "leave-one-out" in capsys.readouterr().out
    (letter,) = summary["letters"]
    result = summary["letters"][letter]
    assert result["folds"] == 3
    # Leave-one-out on letter C, 3 folds, seed 0 (`python demos/letters_alignment.py --quick`),
    # tablet units (letters span about 16 units):
    #   DTW RMSE (DBA's criterion)   EM 0.562, DBA 0.549, sample mean 0.589
    #   uniform-time RMSE (mean's)   EM 1.323, DBA 1.740, sample mean 1.316
    #   log-likelihood per sample    EM -1.12, the mean's i.i.d. Gaussian -2.85
    #   roughness                    EM 0.009, DBA 0.303, demos 0.015
    # Each reference wins its own criterion or comes within 2 % of it: DBA on DTW, the mean on
    # uniform time (EM does NOT beat it there), EM on the likelihood.
    assert 0.1 < summary["dtw_dba"] < 1.0 and summary["dtw_em"] < 1.1 * summary["dtw_dba"]
    assert summary["dtw_em"] < summary["dtw_mean"]
    assert summary["uniform_em"] < 1.02 * summary["uniform_mean"]
    assert summary["uniform_em"] < summary["uniform_dba"]
    assert summary["loglik_em"] > summary["loglik_mean"] + 1.0
    # EM's references are smooth (as the demos); DBA's average is jagged
    assert summary["roughness_em"] < result["roughness_demos"]
    assert summary["roughness_em"] < 0.2 * summary["roughness_dba"]
