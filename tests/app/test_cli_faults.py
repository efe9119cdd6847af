"""Bad input and faults at the command line: one line, the right exit status, nothing lost."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import CancelledError
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from ioc.app import executors, outcome
from ioc.app.cli import main
from ioc.data import Demonstration, DemoSet

CONFIG = Path(__file__).resolve().parents[2] / "demos" / "configs" / "arm_fit.toml"


def run(capsys, *argv):
    status = main([str(a) for a in argv])
    out = capsys.readouterr()
    return status, out.out, out.err


def one_line_error(err: str) -> bool:
    return err.startswith("ioc: error: ") and err.count("\n") == 1


@contextmanager
def within(seconds: float):
    """Fails instead of blocking (a FIFO opened for reading waits for a writer)."""

    def timeout(signum, frame):
        raise AssertionError(f"took more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, timeout)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "demos.npz"
    assert main(["generate", str(CONFIG), "--starts", "2", "--out", str(path), "--quiet"]) == 0
    return path


@pytest.fixture
def no_fit(monkeypatch):
    """Fails the test if a learner starts: the checks must come before any computation."""
    from ioc.learn import DirectLossMinimization

    def refuse(*args, **kwargs):
        raise AssertionError("the fit ran before the paths were checked")

    monkeypatch.setattr(DirectLossMinimization, "fit", refuse)


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["nope"],
        ["fit"],
        ["fit", "c.toml"],
        ["fit", "c.toml", "--demos", "d.npz", "--out", "f.json", "--method", "magic"],
        ["generate", "c.toml", "--starts", "many", "--out", "x.npz"],
        ["fit", "c.toml", "--demos", "d", "--out", "f", "--workers", "2", "--scheduler", "x"],
        ["view"],
        ["align", "--out"],
        ["convert", "pbdlib"],
    ],
)
def test_usage_errors_are_one_line(capsys, argv):
    """argparse's usage errors took several lines (164 of 440 fuzzed argument lists)."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and one_line_error(err), err
    assert "--help)" in err


def test_output_paths_are_checked_before_any_computation(capsys, demos, tmp_path, no_fit):
    """--out in a missing folder, or a folder, failed after the whole fit, naming a .tmp file."""
    cases = [
        (["--out", tmp_path / "no" / "fit.json"], "--out .*: folder .*no. does not exist"),
        (["--out", tmp_path], "--out .*: is a folder; expected a file name"),
        (["--out", tmp_path / "f.json", "--plot", tmp_path / "curve.pdf"], "expected a .png file"),
        (["--out", demos], "--demos and --out are the same file"),
    ]  # fmt: skip
    for extra, match in cases:
        status, _, err = run(capsys, "fit", CONFIG, "--demos", demos, *extra)
        assert status == 2 and one_line_error(err), err
        assert ".tmp" not in err and re.search(match, err), err


def test_checkpoint_folders_are_checked_before_any_computation(capsys, demos, tmp_path, no_fit):
    out = tmp_path / "fit.json"
    status, _, err = run(capsys, "fit", CONFIG, "--demos", demos, "--out", out,
                         "--checkpoint", tmp_path / "none", "--resume")  # fmt: skip
    assert status == 2 and one_line_error(err)  # it exited 0 and silently started afresh
    assert "does not exist, so there is nothing to resume" in err
    assert not (tmp_path / "none").exists()
    a_file = tmp_path / "file"
    a_file.write_text("x")
    status, _, err = run(capsys, "fit", CONFIG, "--demos", demos, "--out", out,
                         "--checkpoint", a_file)  # fmt: skip
    assert status == 2 and "is a file; expected a folder" in err and "Errno" not in err
    held = tmp_path / "held"
    held.mkdir()
    (held / "manifest.json").write_text("{}")
    status, _, err = run(capsys, "fit", CONFIG, "--demos", demos, "--out", out,
                         "--checkpoint", held)  # fmt: skip
    assert status == 2 and "already holds a checkpoint" in err and "--resume" in err


def test_special_files_and_folders_are_refused_without_blocking(capsys, demos, tmp_path):
    """A FIFO as --demos or as the config blocked forever; a folder gave raw errno text."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    out = tmp_path / "fit.json"
    cases = [
        (["fit", CONFIG, "--demos", fifo, "--out", out], "is not a regular file"),
        (["fit", fifo, "--demos", demos, "--out", out], "is not a regular file"),
        (["fit", CONFIG, "--demos", tmp_path, "--out", out], "is a folder; expected a file"),
        (["view", "/dev/zero", "--html", tmp_path / "r.html"], "is not a regular file"),
        (["solve", tmp_path, "--out", out], "is a folder; expected a file"),
    ]
    for argv, match in cases:
        with within(10):
            status, _, err = run(capsys, *argv)
        assert status == 2 and one_line_error(err) and match in err, err
        assert "Errno" not in err


def test_an_empty_html_path_is_refused(capsys, demos):
    """--html '' silently started a live server that never exits."""
    status, _, err = run(capsys, "view", demos, "--html", "")
    assert status == 2 and "--html: empty path" in err


def test_align_never_writes_its_sidecar_over_its_result(capsys, demos, tmp_path):
    """ioc align --out X.json overwrote its own .npz result with the sidecar, and exited 0."""
    out = tmp_path / "intended.json"
    status, _, err = run(capsys, "align", "--demos", demos, "--robot", "planar_arm", "--out", out)
    assert status == 2 and "name it" in err and str(out.with_suffix(".npz")) in err
    assert not out.exists()


def test_a_non_finite_loss_is_a_numerical_error_with_valid_json(capsys, demos, tmp_path):
    """A demo with one sample of 1e300 ended 'converged' with Infinity in fit.json, exit 0."""
    loaded = DemoSet.load(demos)
    q = loaded[0].q.copy()
    q[5, 0] = 1e300
    first = Demonstration(loaded[0].name, loaded[0].t, q=q, v=loaded[0].v, u=loaded[0].u)
    big = tmp_path / "big.npz"
    DemoSet([first, *loaded[1:]], robot=loaded.robot, dt=loaded.dt).save(big)
    out = tmp_path / "fit.json"
    status, _, err = run(capsys, "fit", CONFIG, "--demos", big, "--out", out, "--quiet")
    assert status == 1 and one_line_error(err), err
    assert "not to be trusted" in err and "RuntimeWarning" not in err
    report = json.loads(out.read_text())  # strict JSON: no NaN or Infinity
    assert report["status"] == "numerical_error" and report["loss"] is None
    assert "not finite" in report["message"]


def _broken_pool(args, outputs):
    with executors.executor(2, None) as pool:
        pool.submit(os._exit, 1).result()


def test_a_lost_worker_says_that_resume_continues(capsys):
    """One --workers process killed ended in a BrokenProcessPool traceback."""
    args = type("Args", (), {"verbose": False})()

    def with_checkpoint(args, outputs):
        outputs.checkpoint = ("ckpt", "manifest.json")
        _broken_pool(args, outputs)

    assert outcome.run(with_checkpoint, args) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "a worker process died" in err
    assert "rerun with --resume to continue from the checkpoint in ckpt" in err

    def scheduler_died(args, outputs):
        raise CancelledError()

    assert outcome.run(scheduler_died, args) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "scheduler or a worker was lost" in err and "--resume" in err

    def out_of_memory(args, outputs):
        raise MemoryError()

    assert outcome.run(out_of_memory, args) == 2
    assert "out of memory" in capsys.readouterr().err


def test_huge_problems_are_refused_naming_the_figure(capsys, tmp_path):
    """horizon = 1e10 and n_links = 1000 ended in MemoryError tracebacks."""
    text = CONFIG.read_text()
    for old, new, figure in [
        ("horizon = 35", "horizon = 10000000000", "TB of memory"),
        ("n_links = 2", "n_links = 1000", "nv = 1000 (Pinocchio data grows as nv^3)"),
    ]:
        path = tmp_path / "huge.toml"
        path.write_text(text.replace(old, new))
        status, _, err = run(capsys, "solve", path, "--out", tmp_path / "plan.npz")
        assert status == 2 and one_line_error(err) and figure in err, err


def _ioc(*argv, **kwargs):
    """``ioc`` in a process of its own, with Ctrl-C's default disposition: a shell that runs the
    tests in the background (``&`` without job control) ignores SIGINT, and the child would
    inherit that and finish its fit instead of stopping (exit 0, not 130).
    """
    return subprocess.Popen([sys.executable, "-m", "ioc.app.cli", *map(str, argv)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint, **kwargs)  # fmt: skip


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _long_config(tmp_path) -> Path:
    """The arm fit by CMA-ES with a thousand samples a generation: minutes, for the signal tests.

    With the default population CMA-ES converged in 4 s, before the first progress line (5 s),
    and the test that waits for that line read an empty standard error on a fast machine.
    """
    path = tmp_path / "long.toml"
    text = CONFIG.read_text()
    assert "[learner]" in text
    long = '[learner]\ngradient = "blackbox"\nmax_iter = 1000\npopulation = 1000'
    path.write_text(text.replace("[learner]", long))
    return path


def _wait_for(condition, seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} within {seconds} s")
        time.sleep(0.1)


@pytest.mark.slow
def test_ctrl_c_keeps_the_checkpoint_and_exits_130(demos, tmp_path):
    """Ctrl-C printed a 61-line KeyboardInterrupt traceback."""
    folder = tmp_path / "ckpt"
    process = _ioc("fit", _long_config(tmp_path), "--demos", demos, "--out", tmp_path / "f.json",
                   "--checkpoint", folder)  # fmt: skip
    try:
        _wait_for(lambda: (folder / "manifest.json").exists(), 120, "checkpoint")
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 130
    assert err.strip().splitlines()[-1] == f"ioc: interrupted; checkpoint kept in {folder}"
    assert "Traceback" not in err


@pytest.mark.slow
def test_ctrl_c_without_a_checkpoint_says_nothing_was_written(demos, tmp_path):
    process = _ioc("fit", _long_config(tmp_path), "--demos", demos, "--out", tmp_path / "f.json")
    try:
        first = process.stderr.readline()  # the first progress line: the fit is running
        assert first.startswith("fit: "), first
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 130 and "Traceback" not in err
    assert err.strip().splitlines()[-1] == "ioc: interrupted; nothing written"
    assert not (tmp_path / "f.json").exists()


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    status = Path(f"/proc/{pid}/stat")
    return not (status.exists() and status.read_text().split()[2] == "Z")


def _kill_parent_and_check_children(process, children: list[int]) -> None:
    process.kill()  # SIGKILL: no cleanup runs in the parent
    process.wait()
    time.sleep(5)
    left = [pid for pid in children if _alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"children {left} outlived their SIGKILLed parent by 5 s"


@pytest.mark.slow
def test_workers_exit_when_the_fit_is_killed(demos, tmp_path):
    """A SIGKILLed ioc fit --workers N left its N pool processes alive indefinitely."""
    process = _ioc("fit", _long_config(tmp_path), "--demos", demos, "--out", tmp_path / "f.json",
                   "--workers", "2")  # fmt: skip
    try:
        _wait_for(lambda: len(_children(process.pid)) >= 2, 120, "pool workers")
        children = _children(process.pid)
    finally:
        _kill_parent_and_check_children(process, children)


@pytest.mark.slow
def test_the_meshcat_server_exits_when_view_is_killed(demos):
    """A killed ioc view left its meshcat server running."""
    pytest.importorskip("meshcat")
    process = _ioc("view", demos)
    try:
        line = process.stdout.readline()
        assert line.startswith("open http://"), line
        children = _children(process.pid)
        assert children, "no server process"
    finally:
        _kill_parent_and_check_children(process, children)


def test_nan_and_infinity_are_written_as_null(tmp_path):
    from ioc.files import write_json

    write_json(tmp_path / "x.json", {"a": [1.0, float("nan")], "b": float("-inf")})
    assert json.loads((tmp_path / "x.json").read_text()) == {"a": [1.0, None], "b": None}
    write_json(tmp_path / "y.json", {"c": np.float64("inf")})
    assert json.loads((tmp_path / "y.json").read_text()) == {"c": None}


@pytest.mark.slow
def test_maxent_on_demonstrations_far_off_the_dynamics_exits_1(capsys, tmp_path):
    """Noise 10 on the arm: scipy's 'array must not contain infs or NaNs' (a ValueError from
    the Laplace expansion) ended the fit with exit 2 instead of a status (2 s). Since the
    smoothing goes through a stabilizing feedback, noise 10 keeps the expansion finite (MaxEnt
    fits a noise level of 752, every weight doubtful); noise 1e5 still overflows it."""
    wild, out = tmp_path / "wild.npz", tmp_path / "fit.json"
    assert run(capsys, "generate", CONFIG, "--starts", "3", "--noise", "1e5", "--seed", "0",
               "--out", wild, "--quiet")[0] == 0  # fmt: skip
    status, _, err = run(capsys, "fit", CONFIG, "--demos", wild, "--method", "maxent",
                         "--option", "max_iter=5", "--out", out, "--quiet")  # fmt: skip
    assert status == 1 and one_line_error(err), err
    assert json.loads(out.read_text())["status"] == "numerical_error"
