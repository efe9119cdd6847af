"""scripts/compare_learners.py on a small grid: a row per cell, sane numbers, failures recorded."""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
from pathlib import Path

SCRIPT = Path(__file__).parent.parent / "scripts" / "compare_learners.py"


def _load(monkeypatch):
    spec = importlib.util.spec_from_file_location("compare_learners", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)  # its dataclass looks itself up there
    spec.loader.exec_module(module)
    return module


class _Broken:
    def fit(self, demos, template, *, weights_init=None):
        raise RuntimeError("broken on purpose")


def _breaking(make):
    def make_learner(name, solver, task, quick):
        return _Broken() if name == "inverse_kkt" else make(name, solver, task, quick)

    return make_learner


def test_compare_learners_quick_subset(tmp_path, capsys, monkeypatch):
    module = _load(monkeypatch)
    monkeypatch.setattr(module, "make_learner", _breaking(module.make_learner))
    argv = ["--quick", "--learners", "dlm", "bc", "inverse_kkt", "--out", str(tmp_path)]
    rows = module.main(argv)
    assert "| task | learner |" in capsys.readouterr().out

    cells = {(r["learner"], r["noise"], r["demos"]) for r in rows}
    assert len(cells) == len(rows) == 3 * 2 * 2  # learners x noise (0, 0.01) x demos (1, 3)
    with open(tmp_path / "results.csv", newline="") as f:
        table = list(csv.DictReader(f))
    data = json.loads((tmp_path / "results.json").read_text())
    assert len(table) == len(data["rows"]) == len(rows)
    assert {r["task"] for r in table} == {"arm"}
    assert (tmp_path / "results.md").read_text().startswith("| task |")
    assert (tmp_path / "held_out_rmse.png").stat().st_size > 0

    by_cell = {(r["learner"], r["noise"], r["demos"]): r for r in data["rows"]}
    for n in (1, 3):
        dlm, bc = by_cell["dlm", 0.0, n], by_cell["bc", 0.0, n]
        assert dlm["status"] == "converged", dlm["message"]
        assert dlm["cosine"] >= 0.999
        assert dlm["solves"] > 0 and dlm["solves"] == dlm["reported"]
        assert bc["cosine"] is None  # a policy has no weights
        assert bc["held_out_rmse"] > dlm["held_out_rmse"]
    for r in data["rows"]:
        assert r["time"] > 0
        if r["learner"] == "inverse_kkt":
            assert r["status"] == "error"
            assert "broken on purpose" in r["message"]
    assert all(float(r["time"]) > 0 for r in table)
