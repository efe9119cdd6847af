"""scripts/bench_zoo.py: seeded problems, fits through ``ioc fit``, failures as rows, tables."""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "scripts" / "bench_zoo.py"


@pytest.fixture
def zoo(monkeypatch):
    spec = importlib.util.spec_from_file_location("bench_zoo", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)
    spec.loader.exec_module(module)
    return module


def test_zoo_quick_subset(zoo, tmp_path, capsys, monkeypatch):
    fit_command = zoo.fit_command

    def broken_maxent(method, *args):
        if method == "maxent":
            raise RuntimeError("broken on purpose")
        return fit_command(method, *args)

    monkeypatch.setattr(zoo, "fit_command", broken_maxent)
    argv = ["--quick", "--problems", "2", "--noise", "0", "--learners", "dlm", "inverse_kkt",
            "maxent", "--out", str(tmp_path)]  # fmt: skip
    result = zoo.main(argv)
    assert "| learner | noise |" in capsys.readouterr().out

    problems = result["problems"]
    assert [p["built"] for p in problems] == [True, True]
    for p in problems:
        assert 3 <= len(p["features"]) <= 8 and p["features"][-1] == zoo.FIXED
        assert p["identifiability"]["identifiable"]
        truth = tomllib.loads(Path(p["files"]["truth"]).read_text())
        fit = tomllib.loads(Path(p["files"]["fit"]).read_text())
        assert [f["weight"] for f in truth["features"]] == list(p["weights_true"].values())
        assert [f["weight"] for f in fit["features"]][:-1] == [1.0] * (len(p["features"]) - 1)
        assert fit["features"][-1] == truth["features"][-1]  # the fixed weight keeps its value
        assert {k: v for k, v in fit.items() if k != "features"} == {
            k: v for k, v in truth.items() if k != "features"
        }  # no solver or learner settings: ioc fit's defaults
        assert Path(p["files"]["truth"]).parent != Path(p["files"]["fit"]).parent

    rows = {(r["problem"], r["learner"]): r for r in result["fits"]}
    assert len(rows) == len(result["fits"]) == 2 * 3
    for p in problems:
        kkt, dlm, maxent = (rows[p["name"], m] for m in ("inverse_kkt", "dlm", "maxent"))
        assert kkt["status"] == "converged" and kkt["recovered"], kkt  # exact demos: exact fit
        assert kkt["rel_error"] < 1e-3 and kkt["cost_error"] < 1e-3
        assert dlm["time"] > 0 and set(dlm["weights"]) == set(p["features"])
        assert (tmp_path / "fits" / p["name"] / "dlm_0.json").exists()
        assert maxent["status"] == "exception" and not maxent["recovered"]
        assert maxent["message"] == "RuntimeError: broken on purpose"

    summary = {s["learner"]: s for s in result["summary"]}
    assert summary["maxent"]["statuses"] == {"exception": 2}
    assert summary["inverse_kkt"]["rate"] == 1.0
    with open(tmp_path / "results.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 6
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["settings"]["zoo_fingerprint"] == result["settings"]["zoo_fingerprint"]
    assert "broken on purpose" in (tmp_path / "results.md").read_text()

    def no_fit(*args):
        raise AssertionError("--resume refitted a finished cell")

    monkeypatch.setattr(zoo, "fit_command", no_fit)
    again = zoo.main([*argv, "--resume"])
    assert again["settings"]["zoo_fingerprint"] == result["settings"]["zoo_fingerprint"]
    assert again["fits"] == result["fits"]


def test_zoo_problems_are_seeded_and_splits_disjoint(zoo, tmp_path):
    first = zoo.build_problem("quick", 1, 0, [0.0], tmp_path / "a")
    second = zoo.build_problem("quick", 1, 0, [0.0], tmp_path / "b")
    salted = zoo.build_problem("quick", 1, 5, [0.0], tmp_path / "a")
    text = [Path(p["files"]["truth"]).read_text() for p in (first, second, salted)]
    assert text[0] == text[1] != text[2]
    seeds = {split: zoo.problem_seed(split, 0) for split in zoo.SPLITS}
    assert zoo.problem_seed("dev", zoo.SPLIT_SIZE - 1) < seeds["test"] < seeds["quick"]
    with pytest.raises(ValueError, match="out of range"):
        zoo.problem_seed("dev", zoo.SPLIT_SIZE)


def test_a_noise_draw_keeps_the_problem_and_draws_the_noise_again(zoo, tmp_path):
    from ioc.data import DemoSet

    built = {draw: zoo.build_problem("quick", 0, 0, [0.0, 0.01], tmp_path / str(draw), draw=draw)
             for draw in (0, 1, 2)}  # fmt: skip
    truth = {d: Path(p["files"]["truth"]).read_text() for d, p in built.items()}
    assert truth[0] == truth[1] == truth[2]
    assert built[0]["precision"] == built[1]["precision"]
    sets = {d: DemoSet.load(p["files"]["demos"]["0.01"]) for d, p in built.items()}
    clean = DemoSet.load(built[1]["files"]["demos"]["0"])
    for a, b, c, z in zip(sets[0], sets[1], sets[2], clean, strict=True):
        for draw in (a, b, c):  # every draw is the clean motion plus noise of about 0.01
            assert 0.005 < np.std(draw.u - z.u) < 0.02
            assert 0.005 < np.std(draw.q - z.q) < 0.02
        assert not np.allclose(b.u, a.u) and not np.allclose(b.u, c.u)
    again = zoo.build_problem("quick", 0, 0, [0.0, 0.01], tmp_path / "again", draw=1)
    assert DemoSet.load(again["files"]["demos"]["0.01"]) == sets[1], "seeded by the draw"
    assert built[1]["sha256"]["demos"]["0"] == built[0]["sha256"]["demos"]["0"]


def test_zoo_draws_compare_the_same_fits_over_fresh_noise(zoo, tmp_path):
    argv = ["--quick", "--problems", "2", "--noise", "0.01", "--learners", "inverse_kkt",
            "--draws", "3", "--out", str(tmp_path)]  # fmt: skip
    report = zoo.main(argv)
    runs = [json.loads((tmp_path / f"draw{k}" / "results.json").read_text()) for k in range(3)]
    assert [r["settings"]["draw"] for r in runs] == report["settings"]["draws"] == [0, 1, 2]
    assert len({r["settings"]["demos_fingerprint"] for r in runs}) == 3
    assert len({r["settings"]["zoo_fingerprint"] for r in runs}) == 1
    (cell,) = report["cells"]
    assert cell["recovered"] == [r["summary"][0]["recovered"] for r in runs]
    for row in report["problems"]:
        fits = [next(f for f in r["fits"] if f["problem"] == row["problem"]) for r in runs]
        assert row["errors"] == [f["rel_error"] for f in fits]
        assert row["recovered"] == pytest.approx(np.mean([f["recovered"] for f in fits]))
    assert cell["rate"] == pytest.approx(np.mean(cell["recovered"]) / 2)
    assert (tmp_path / "draws.md").read_text() == report["markdown"]
    with pytest.raises(SystemExit):
        zoo.main([*argv, "--draw", "1"])


def test_zoo_draws_count_a_problem_only_in_the_draws_that_built_it(zoo):
    def run(draw, fits):
        settings = {"split": "dev", "salt": 0, "draw": draw, "start": "truth", "commit": "x"}
        return {"settings": settings, "summary": [{"learner": "dlm", "noise": 0.01}],
                "problems": [{"name": f["problem"], "built": True} for f in fits],
                "fits": [{"learner": "dlm", "noise": 0.01, "robot": "ur5",
                          "recovery_chance": 0.5, **f} for f in fits]}  # fmt: skip

    a, b = ({"problem": "a", "rel_error": 0.01, "recovered": True},
            {"problem": "b", "rel_error": 0.5, "recovered": False})  # fmt: skip
    report = zoo.over_draws([run(0, [a, b]), run(1, [a])])
    (cell,) = report["cells"]
    assert cell["recovered"] == [1, 1] and cell["problems"] == 2 and cell["rate"] == 0.75
    shares = {r["problem"]: (r["recovered"], r["errors"]) for r in report["problems"]}
    assert shares == {"a": (1.0, [0.01, 0.01]), "b": (0.0, [0.5])}
    assert "| b | ur5 | 0% (5.0e-01, chance 0.50) |" in report["markdown"]


def test_zoo_precision_is_the_bound_of_each_noise_level(zoo, tmp_path):
    """Each noisy level of a problem carries an efficient estimator's standard errors at the
    true weights (linear in the noise) and its chance to recover them (lower at more noise)."""
    problem = zoo.build_problem("quick", 0, 0, [0.0, 0.01, 0.03], tmp_path)
    low, high = problem["precision"]["0.01"], problem["precision"]["0.03"]
    assert set(problem["precision"]) == {"0.01", "0.03"}
    for name in problem["features"][:-1]:
        assert high["standard_errors"][name] == pytest.approx(3 * low["standard_errors"][name])
    assert high["standard_errors"][zoo.FIXED] == 0.0
    assert 0 <= high["recovery_chance"] <= low["recovery_chance"] <= 1
    assert zoo.recovery_chance(problem, 0.0) == 1.0


def test_zoo_timeout_is_a_row(zoo, tmp_path, monkeypatch):
    """A fit past its timeout is a "timeout" row. The fit is a sleep here: a real fit given
    1 ms went on to converge after the fuzz tests had run in the same process (the alarm's
    exception dropped where it landed), twice in clean-clone CI runs."""
    problem = zoo.build_problem("quick", 0, 0, [0.0], tmp_path)
    monkeypatch.setattr(zoo, "fit_command", lambda *args: time.sleep(30))
    row = zoo.run_cell(problem, 0.0, "dlm", str(tmp_path), 0.2)
    assert row["status"] == "timeout" and row["report"] is None and row["time"] < 10
    assert not zoo.score(row, problem)["recovered"]


def test_a_dropped_ring_rings_again(zoo):
    dropped = 0
    with pytest.raises(zoo.FitTimeout), zoo._alarm(0.05):
        try:
            time.sleep(5)
        except zoo.FitTimeout:  # dropped, as an exception raised in a finalizer is
            dropped += 1
        time.sleep(5)
    assert dropped == 1


def test_zoo_fits_from_the_truth(zoo, tmp_path, monkeypatch):
    problem = zoo.build_problem("quick", 0, 0, [0.0], tmp_path)
    fit_command, calls = zoo.fit_command, []

    def recorded(method, config, demos, out, options):
        calls.append((method, config, list(options)))
        return fit_command(method, config, demos, out, options)

    monkeypatch.setattr(zoo, "fit_command", recorded)
    rows = [zoo.run_cell(problem, 0.0, m, str(tmp_path), None, "truth")
            for m in ("dlm", "inverse_kkt")]  # fmt: skip
    truth = problem["files"]["truth"]
    assert calls == [("dlm", truth, ["init=none"]), ("inverse_kkt", truth, [])]
    for row in rows:  # exact demonstrations, started at their weights: recovered
        assert row["status"] == "converged" and zoo.score(row, problem)["rel_error"] < 1e-3, row


@pytest.mark.slow
def test_zoo_quick(zoo, tmp_path):
    result = zoo.main(["--quick", "--out", str(tmp_path)])
    assert {(s["learner"], s["noise"]) for s in result["summary"]} == {
        (m, n) for m in zoo.LEARNERS for n in (0.0, 0.01)
    }
    assert all(r["status"] != "exception" for r in result["fits"]), result["fits"]


def test_zoo_scores_standard_errors(zoo):
    problem = {"name": "p", "family": "f", "robot": "r", "demos": 3,
               "features": ["a", zoo.FIXED], "weights_true": {"a": 2.0, zoo.FIXED: 1.0},
               "counts": {"a": 1.0, zoo.FIXED: 1.0},
               "precision": {"0.01": {"recovery_chance": 0.75}}}  # fmt: skip

    def scored(error_a, doubts=()):
        report = {"weights": {"a": 2.1, zoo.FIXED: 1.0}, "timing": {}, "doubts": list(doubts),
                  "standard_errors": {"a": error_a, zoo.FIXED: 0.0}}  # fmt: skip
        row = {"problem": "p", "noise": 0.01, "learner": "dlm", "status": "converged",
               "message": "", "time": 1.0, "report": report}  # fmt: skip
        return zoo.score(row, problem)

    loose, tight = scored(0.03), scored(0.005)
    # error |(0.1, 0)| / |(2, 1)|; its standard error |(2.1 * e_a, 0)| / |(2.1, 1)|
    assert loose["rel_error"] == pytest.approx(0.1 / 5**0.5)
    assert loose["std_error"] == pytest.approx(2.1 * 0.03 / (2.1**2 + 1) ** 0.5)
    assert not loose["recovered"] and loose["within_3se"] and loose["recovered_or_noise"]
    assert tight["within_3se"] is False and not tight["recovered_or_noise"]
    # a wrong basin: the misfit inflates the standard errors, which then say nothing
    missed = scored(0.03, [f"{zoo.MISS_DOUBT} by 1e-1 RMS, 10x the noise they show"])
    assert missed["within_3se"] and not missed["recovered_or_noise"]
    summary = zoo.summarize([loose, tight], ["dlm"], [0.01])[0]
    assert (summary["recovered"], summary["recovered_or_noise"], summary["within_3se"],
            summary["with_std_error"]) == (0, 1, 1, 2)  # fmt: skip
    # what an efficient estimator would do: 0.75 + 0.75 expected recoveries, both determined
    assert (summary["efficient"], summary["determined"], summary["recovered_determined"]) == (
        1.5, 2, 0)
    # silent: converged, not recovered, and no doubt said so
    assert summary["silent"] == 2 and zoo.summarize([missed], ["dlm"], [0.01])[0]["silent"] == 0
