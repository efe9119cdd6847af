"""The ioc command line end to end, and its error messages."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ioc.app.cli import main
from ioc.data import DemoSet, shared_data_dir

CONFIG = Path(__file__).resolve().parents[2] / "demos" / "configs" / "arm_fit.toml"


def run(capsys, *argv):
    status = main(list(argv))
    out = capsys.readouterr()
    return status, out.out, out.err


def test_generate_fit_solve_end_to_end(tmp_path, capsys):
    demos, fit, plan = tmp_path / "demos.npz", tmp_path / "fit.json", tmp_path / "plan.npz"
    status, out, _ = run(capsys, "generate", str(CONFIG), "--starts", "4", "--noise", "0",
                         "--seed", "3", "--out", str(demos))  # fmt: skip
    assert status == 0 and "wrote 4 demonstrations" in out
    loaded = DemoSet.load(demos)
    assert len(loaded) == 4 and loaded.robot == "planar_arm"
    assert loaded[0].q.shape == (36, 2) and loaded[0].u.shape == (35, 2)

    status, _, _ = run(capsys, "fit", str(CONFIG), "--demos", str(demos), "--out", str(fit))
    assert status == 0
    report = json.loads(fit.read_text())
    assert report["method"] == "dlm" and report["status"] == "converged"
    truth = {"q1": 2.0, "q2": 2.0, "velocity": 1.0, "final_state": 2.0, "control": 0.02}
    for name, value in truth.items():
        assert report["weights"][name] == pytest.approx(value, rel=1e-3)
    assert report["history"] and report["inner_solves"] > 0
    assert report["timing"]["plans"] >= 0 and report["timing"]["learn"] > 0

    status, _, _ = run(capsys, "solve", str(CONFIG), "--out", str(plan))
    assert status == 0
    solved = DemoSet.load(plan)
    np.testing.assert_allclose(solved[0].q[0], [0.2, -0.5])
    assert abs(solved[0].q[-1, 0] - np.pi / 2) < 0.1  # the plan reaches the posture target


@pytest.mark.slow  # CI also runs the quickstart itself; the default run keeps under 3 minutes
def test_quickstart_demo(tmp_path, capsys):
    status, out, _ = run(capsys, "demo", "--out", str(tmp_path / "q"))
    assert status == 0
    report = json.loads((tmp_path / "q" / "fit.json").read_text())
    assert report["weight_error_percent"] < 2 and report["held_out_rmse"] < 5e-3
    assert report["status"] == "converged" and report["history"] and report["iterations"] > 0
    assert report["loss"] > 0  # fit.json as ioc fit writes it, plus the truth
    assert "relative weight error" in out
    for name in ("learning.png", "weights.png", "plans.png"):  # dev installs matplotlib
        data = (tmp_path / "q" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def _config(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return str(path)


BASE = CONFIG.read_text()


@pytest.mark.parametrize(
    "change, message",
    [
        (('robot = "planar_arm"', 'robot = "nope"'), "unknown robot 'nope'"),
        (('name = "joint_velocity"', 'name = "jerk"'), "unknown feature 'jerk'"),
        (("dt = 0.1", "dt = 0.1\nspeed = 3"), "unknown key 'speed' in the top level; allowed:"),
        (('method = "ilqr"', 'method = "newton"'), "[solver] method: unknown 'newton'"),
        (("max_iter = 200", "max_iters = 200"), "unknown key 'max_iters' in [solver]; allowed: ["),
        (("q = [0.2, -0.5]", "q = [0.2]"), "[x0]: q has shape (1,)"),
    ],
)
def test_config_errors_are_one_line(tmp_path, capsys, change, message):
    path = _config(tmp_path, BASE.replace(*change))
    status, _, err = run(capsys, "solve", path, "--out", str(tmp_path / "x.npz"))
    assert status == 2
    assert err.startswith("ioc: error: ") and message in err and err.count("\n") == 1


def test_missing_files_and_foreign_demos(tmp_path, capsys):
    status, _, err = run(capsys, "solve", str(tmp_path / "none.toml"), "--out", "x.npz")
    assert status == 2 and "does not exist" in err
    status, _, err = run(capsys, "fit", str(CONFIG), "--demos", str(tmp_path / "no.npz"),
                         "--out", "f.json")  # fmt: skip
    assert status == 2 and "does not exist" in err
    # A demo set recorded on another robot (same state size: only the name tells them apart).
    other = _config(tmp_path, BASE.replace('robot = "planar_arm"\nrobot_options = { n_links = 2 }',
                                           'robot = "point_mass"'))  # fmt: skip
    demos = tmp_path / "dp.npz"
    assert run(capsys, "solve", other, "--out", str(demos))[0] == 0
    status, _, err = run(capsys, "fit", str(CONFIG), "--demos", str(demos), "--out", "f.json")
    assert status == 2 and "point_mass" in err and "planar_arm" in err


def test_unknown_method_is_refused(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", str(CONFIG), "--demos", "d.npz", "--method", "magic", "--out", "f.json"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'magic'" in capsys.readouterr().err


def test_console_script_help():
    out = subprocess.run([sys.executable, "-m", "ioc.app.cli", "fit", "--help"], capture_output=True,
                         text=True, check=True).stdout  # fmt: skip
    assert "example: ioc fit" in out


def test_align_writes_the_intended_trajectory_and_time_indices(tmp_path, capsys):
    demos, intended = tmp_path / "demos.npz", tmp_path / "intended.npz"
    assert run(capsys, "generate", str(CONFIG), "--starts", "3", "--spread", "0.02",
               "--noise", "0.001", "--out", str(demos))[0] == 0  # fmt: skip
    status, out, err = run(capsys, "align", "--demos", str(demos), "--robot", "planar_arm",
                           "--out", str(intended))  # fmt: skip
    assert status == 0, err
    result = DemoSet.load(intended)
    assert result.names == ("intended",) and result[0].q.shape[1] == 2
    sidecar = json.loads(intended.with_suffix(".json").read_text())
    indices = sidecar["time_indices"]
    assert sorted(indices) == sorted(DemoSet.load(demos).names)
    assert all(np.all(np.diff(v) >= 1) for v in indices.values())
    objective = sidecar["objective"]
    assert all(b >= a - 1e-9 for a, b in zip(objective, objective[1:], strict=False))
    status, _, err = run(capsys, "align", "--demos", str(demos), "--robot", "ur5", "--out", "x.npz")
    assert status == 2 and "ur5" in err


def test_view_writes_a_self_contained_replay(tmp_path, capsys):
    pytest.importorskip("meshcat")
    demos, page = tmp_path / "demos.npz", tmp_path / "replay.html"
    assert run(capsys, "generate", str(CONFIG), "--starts", "2", "--out", str(demos))[0] == 0
    status, out, err = run(capsys, "view", str(demos), "--html", str(page))
    assert status == 0, err
    text = page.read_text()
    assert "set_animation" in text and 'src="http' not in text
    assert "36 frames" in out
    status, _, err = run(capsys, "view", str(tmp_path / "none.npz"), "--html", str(page))
    assert status == 2 and "does not exist" in err


def test_experiment_writes_results_csv_and_plot(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    config = (CONFIG.parent / "compare_learners.toml").read_text()
    config = config.replace("noise = [0.0, 0.01]", "noise = [0.0]").replace(
        "seeds = 2", "seeds = 1"
    )
    learners = config.split("learners = ")[1].split("\n")[0]
    config = config.replace(learners, '["dlm", "dlm_starts", "inverse_kkt"]')
    path = _config(tmp_path, config)
    status, out, err = run(capsys, "experiment", path, "--out", str(tmp_path / "exp"))
    assert status == 0, err
    results = json.loads((tmp_path / "exp" / "results.json").read_text())
    rows = {r["learner"]: r for r in results["rows"]}
    assert set(rows) == {"dlm", "dlm_starts", "inverse_kkt"}
    assert rows["dlm"]["weight_error_percent"] < 1e-4 and rows["dlm"]["cosine"] > 1 - 1e-12
    csv_lines = (tmp_path / "exp" / "results.csv").read_text().splitlines()
    assert (
        csv_lines[0].startswith("learner,noise,seed,status,weight_error_percent,cosine,")
        and len(csv_lines) == 4
        and ",time_s," in csv_lines[0]
    )
    assert (tmp_path / "exp" / "errors.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "exp" / "config.json").read_text())["robot"] == "planar_arm"
    bad = _config(tmp_path, config.replace("seeds = 1", "seeds = 1\nrepeat = 2"))
    status, _, err = run(capsys, "experiment", bad, "--out", str(tmp_path / "x"))
    assert status == 2 and "unknown key 'repeat' in [experiment]" in err


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_fit_on_workers_with_a_plot_equals_the_serial_fit(tmp_path, capsys):
    demos = tmp_path / "demos.npz"
    run(capsys, "generate", str(CONFIG), "--starts", "3", "--noise", "0.01", "--seed", "2",
        "--out", str(demos))  # fmt: skip
    serial, pooled, png = tmp_path / "serial.json", tmp_path / "pooled.json", tmp_path / "fit.png"
    status, _, err = run(capsys, "fit", str(CONFIG), "--demos", str(demos), "--out", str(serial),
                         "--plot", str(png))  # fmt: skip
    assert status == 0, err
    assert _png_size(png)[0] > 300
    status, _, err = run(capsys, "fit", str(CONFIG), "--demos", str(demos), "--out", str(pooled),
                         "--workers", "2")  # fmt: skip
    assert status == 0, err
    a, b = json.loads(serial.read_text()), json.loads(pooled.read_text())
    assert a["weights"] == b["weights"] and a["iterations"] == b["iterations"]
    status, _, err = run(capsys, "fit", str(CONFIG), "--demos", str(demos), "--out", str(pooled),
                         "--resume")  # fmt: skip
    assert status == 2 and "--resume needs --checkpoint DIR" in err
    status, _, err = run(capsys, "fit", str(CONFIG), "--demos", str(demos), "--out", str(pooled),
                         "--workers", "0")  # fmt: skip
    assert status == 2 and "--workers must be >= 1; got 0" in err


LETTERS = (shared_data_dir() or Path("/nonexistent")) / "pbdlib_2Dletters"


@pytest.mark.skipif(not LETTERS.is_dir(), reason="no shared pbdlib_2Dletters data")
def test_convert_and_align_a_letter_with_the_example_config(tmp_path, capsys):
    letter, intended = tmp_path / "C.npz", tmp_path / "intended.npz"
    status, out, err = run(capsys, "convert", "pbdlib", str(LETTERS / "C.mat"), "--out",
                           str(letter))  # fmt: skip
    assert status == 0, err
    demos = DemoSet.load(letter)
    assert demos.robot == "point_mass" and len(demos) >= 10 and demos[0].q.shape == (200, 2)
    config = CONFIG.parent / "align_letters.toml"
    png = tmp_path / "alignment.png"
    status, out, err = run(capsys, "align", str(config), "--demos", str(letter), "--out",
                           str(intended), "--max-iter", "4", "--plot", str(png))  # fmt: skip
    assert status == 0, err
    result = DemoSet.load(intended)[0]
    sidecar = json.loads(intended.with_suffix(".json").read_text())
    assert len(sidecar["time_indices"]) == len(demos)
    assert 1 <= len(sidecar["objective"]) <= 5  # --max-iter 4: at most one per EM iteration + 1
    # the intended letter lies among the demonstrations: start and end within their spread
    starts = np.array([d.q[0] for d in demos])
    assert np.all(np.abs(result.q[0] - starts.mean(axis=0)) < 3 * starts.std(axis=0) + 0.1)
    assert _png_size(png)[0] > 300

    bad = tmp_path / "bad.toml"
    bad.write_text('robot = "point_mass"\n[align]\nwindows = 3\n')
    status, _, err = run(capsys, "align", str(bad), "--demos", str(letter), "--out",
                         str(intended))  # fmt: skip
    assert status == 2 and "unknown key 'windows' in [align]" in err and "'window'" in err
    status, _, err = run(capsys, "align", "--demos", str(letter), "--out", str(intended))
    assert status == 2 and "no robot: pass --robot NAME" in err
