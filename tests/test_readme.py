"""The README's snippets run as written, in order, on the files the earlier ones made.

Every ```python and ```bash block of README.md is run, in the order of the README, from a
fresh folder laid out as the checkout's root (its ``demos/`` configurations, the shared data
folder next to it), bash blocks with the environment's programs first on ``PATH`` (as after
``source .venv/bin/activate``) and each Python block in a fresh interpreter. A block holding
``# not run`` is left out (the set-up commands, which CI runs itself, and the activation).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ioc.data import shared_data_dir

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
BLOCK = re.compile(r"^```(python|bash)\n(.*?)\n```", re.S | re.M)
NOT_RUN = "# not run"


def blocks() -> list[tuple[str, str]]:
    """The README's runnable blocks, in order: ``(language, code)``."""
    return [(lang, code) for lang, code in BLOCK.findall(README) if NOT_RUN not in code]


def test_the_readme_has_runnable_blocks_and_marks_the_others():
    every = BLOCK.findall(README)
    runnable = blocks()
    assert {lang for lang, _ in runnable} == {"python", "bash"}
    assert len(every) - len(runnable) <= 4, "few blocks may be left out"
    for lang, code in runnable:
        if lang == "bash":
            assert not re.search(r"\[--\w", code), f"a placeholder is not a command:\n{code}"


def test_the_python_blocks_define_every_name_they_use(tmp_path):
    """The Learning and Scale snippets used demos, template and solver without defining them."""
    for i, (lang, code) in enumerate(blocks()):
        if lang == "python":
            (tmp_path / f"block_{i}.py").write_text(code + "\n")
    ruff = [sys.executable, "-m", "ruff", "check", "--no-cache", "--isolated", "--select", "F",
            str(tmp_path)]  # fmt: skip
    result = subprocess.run(ruff, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout


@pytest.mark.slow
@pytest.mark.skipif(shared_data_dir() is None, reason="no shared data folder (the letters)")
def test_the_readme_runs_as_written_in_order(tmp_path):
    checkout = tmp_path / "checkout"
    checkout.mkdir()
    (checkout / "demos").symlink_to(ROOT / "demos")
    (tmp_path / "shared").mkdir()
    (tmp_path / "shared" / "data").symlink_to(shared_data_dir())
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env.pop("IOC_SHARED_DATA", None)  # the README's paths, not an override
    for i, (lang, code) in enumerate(blocks()):
        command = (
            ["bash", "-e", "-o", "pipefail", "-c", code] if lang == "bash"
            else [sys.executable, "-c", code]
        )  # fmt: skip
        result = subprocess.run(command, cwd=checkout, env=env, capture_output=True, text=True)
        assert result.returncode == 0, (
            f"README block {i} ({lang}) failed:\n{code}\n--- stderr:\n{result.stderr[-4000:]}"
        )
    written = ("demos.npz", "fit.json", "fit2.json", "intended.npz", "letter.npz", "replay.html",
               "results/results.csv", "ioc-demo/fit.json", "ckpt-api")  # fmt: skip
    for name in written:
        assert (checkout / name).exists(), f"the README's commands did not write {name}"
