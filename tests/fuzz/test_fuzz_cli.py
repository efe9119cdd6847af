"""Fuzzing the command line's arguments: every list ends in a result or one line and exit 2.

Argument lists are drawn from the commands, their options (and misspelt ones) and values of
every kind: valid inputs (a small configuration, its demonstrations, a shared letters file),
corrupt ones, special files (a FIFO, ``/dev/zero``), folders, missing paths, empty strings,
output paths in missing folders, on folders or on the inputs, and numbers out of range. Each
list runs ``ioc.app.cli.main`` in this process within the budget of ``budget.py``; it must exit
0 (a valid command that ran) or 2 with exactly one line, ``ioc: error: ...``.

Not drawn, by design: a live ``ioc view`` (it serves until Ctrl-C: every ``view`` gets an
``--html``), a valid ``ioc demo`` (it runs the quickstart) and reachable ``--scheduler``
addresses (connecting waits up to 30 s).
"""

from __future__ import annotations

import contextlib
import io
import os
import random
from pathlib import Path

import pytest

from ioc.app.cli import main
from ioc.data import shared_data_dir
from tests.fuzz.budget import SCALES, case

CONFIGS = Path(__file__).resolve().parents[2] / "demos" / "configs"
TARGET = "command line"
COMMANDS = ["solve", "generate", "fit", "align", "convert", "view", "experiment", "demo"]
OPTIONS = [
    "--out", "--demos", "--method", "--checkpoint", "--resume", "--plot", "--workers",
    "--scheduler", "--starts", "--noise", "--seed", "--spread", "--robot", "--max-iter", "--html",
    "--dt", "--quiet", "--verbose", "--robot-option", "--outt", "--bogus", "-x",
]  # fmt: skip
FLAGS = {"--resume", "--quiet", "--verbose"}
NUMBERS = ["-1", "0", "1", "2", "3", "1000000000", "nan", "inf", "-inf", "1e300", "x", "", "0.01"]


def _tiny_config(folder: Path) -> Path:
    """The arm fit, short: horizon 8, few iterations, a one-cell experiment."""
    text = (CONFIGS / "arm_fit.toml").read_text()
    text = text.replace("horizon = 35", "horizon = 8").replace("max_iter = 200", "max_iter = 30")
    text = text.replace("[learner]", "[learner]\nmax_iter = 5")
    text += '\n[experiment]\nlearners = ["inverse_kkt"]\nnoise = [0.0]\nseeds = 1\nstarts = 2\n'
    text += "held_out = 0\n"
    path = folder / "tiny.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The values of file arguments: valid, corrupt, special and missing ones, and outputs."""
    folder = tmp_path_factory.mktemp("fuzz_cli")
    config = _tiny_config(folder)
    demos = folder / "demos.npz"
    assert main(["generate", str(config), "--starts", "2", "--out", str(demos), "--quiet"]) == 0
    corrupt = folder / "corrupt.npz"
    corrupt.write_bytes(demos.read_bytes()[:300])
    fifo = folder / "fifo"
    os.mkfifo(fifo)
    inputs = [config, demos, corrupt, fifo, "/dev/zero", folder, folder / "missing.npz", "",
              CONFIGS / "align_letters.toml"]  # fmt: skip
    shared = shared_data_dir()
    if shared is not None:
        inputs.append(shared / "pbdlib_2Dletters" / "C.mat")
    outputs = folder / "outputs"
    outputs.mkdir()
    return {"inputs": [str(p) for p in inputs], "outputs": outputs, "folder": folder,
            "demos": str(demos)}  # fmt: skip


def _value(option: str, rng: random.Random, files: dict, command: str, i: int) -> str:
    folder, outputs = files["folder"], files["outputs"]
    if option in ("--out", "--plot", "--html", "--checkpoint"):
        invalid = [str(folder / "no" / "x.json"), str(folder), "/dev/null", "", files["demos"],
                   str(outputs / "x.json")]  # fmt: skip
        suffix = {"--plot": ".png", "--html": ".html", "--checkpoint": ""}.get(option, ".npz")
        valid = str(outputs / f"case{i}_{option[2:]}{suffix}")
        if command == "demo":  # never a folder: a valid ioc demo would run the quickstart
            return rng.choice(["/dev/null", "", files["demos"]])
        if rng.random() < 0.5:
            return rng.choice(invalid)
        return valid
    if option in ("--demos", "--robot"):
        pool = files["inputs"] + (["planar_arm", "nope", "ur5"] if option == "--robot" else [])
        return rng.choice(pool)
    if option == "--method":
        return rng.choice(["dlm", "max_margin", "magic", ""])
    if option == "--scheduler":
        return rng.choice(["x", "tcp://", "inproc://", ""])
    if option == "--robot-option":
        return rng.choice(["n_links=3", "n_links=100000", "x", "=", "n_links=nan"])
    return rng.choice(NUMBERS)


def arguments(rng: random.Random, files: dict, i: int) -> list[str]:
    """One argument list (module docstring)."""
    command = rng.choice([*COMMANDS, "nope", ""]) if rng.random() < 0.95 else "--help"
    argv = [command]
    if command in ("solve", "generate", "fit", "experiment", "align") and rng.random() < 0.9:
        argv.append(rng.choice(files["inputs"]))
    if command == "convert":
        argv.append(rng.choice(["pbdlib", "ds_opt", "csv", "nope"]))
        argv.append(rng.choice(files["inputs"]))
    if command == "view":
        argv += [rng.choice(files["inputs"]) for _ in range(rng.randint(1, 2))]
        argv += ["--html", _value("--html", rng, files, command, i)]
    if command == "demo":
        argv += ["--out", _value("--out", rng, files, command, i)]
    for _ in range(rng.randint(0, 6)):
        option = rng.choice(OPTIONS)
        argv.append(option)
        if option not in FLAGS and rng.random() < 0.95:
            argv.append(_value(option, rng, files, command, i))
    if command == "fit" and rng.random() < 0.5:  # often a near-valid fit: the required options
        argv += ["--demos", rng.choice(files["inputs"]), "--out", _value("--out", rng, files,
                                                                         command, i)]  # fmt: skip
    return argv


def run(argv: list[str]) -> tuple[int, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            status = main(argv)
        except SystemExit as exit_info:
            status = exit_info.code
    return status, err.getvalue()


@pytest.mark.parametrize("scale", SCALES)
def test_every_argument_list_ends_in_a_result_or_one_line(files, scale, monkeypatch):
    """argparse's usage errors took several lines (164 of 440 fuzzed argument lists)."""
    monkeypatch.chdir(files["outputs"])  # default outputs (ioc-demo, results) land here
    for i in range(150 * scale):
        argv = arguments(random.Random(i), files, i)
        with case(TARGET) as outcome:
            status, err = run(argv)
            if status == 0:
                outcome.result()
                continue
            lines = err.strip().splitlines()
            assert status == 2, f"exit {status} for {argv}: {err[-2000:]}"
            assert len(lines) == 1 and lines[0].startswith("ioc: error: "), (argv, err[-2000:])
            outcome.refused()
