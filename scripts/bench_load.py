"""Loading demo sets: time per demo of `DemoSet.load`, this checkout against a baseline.

    python scripts/bench_load.py --baseline a546d11 --demos 16000 --repeats 7

A set of `--demos` demonstrations (50 samples of a 2-joint arm: `t`, `q`, `v`, `u`, as `ioc
generate` writes them) is written once; each sample is then a fresh interpreter of one checkout
(`PYTHONPATH` set to it, the same interpreter and site-packages for both) that imports the
library and times `DemoSet.load` of the file, and `read_npz` (the container alone) separately.
The baseline is a detached `git worktree` of `--baseline` in a temporary folder (removed at the
end); runs alternate baseline / current so that machine load hits both alike. The table gives
medians of milliseconds per demo, the interquartile range and the ratio current / baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ioc.data import Demonstration, DemoSet

ROOT = Path(__file__).resolve().parent.parent
CHILD = """
import sys, time
from ioc.data import DemoSet
from ioc.data.io import read_npz
path, n = sys.argv[1], int(sys.argv[2])
start = time.perf_counter(); read_npz(path); container = time.perf_counter() - start
start = time.perf_counter(); DemoSet.load(path); load = time.perf_counter() - start
print(1e3 * container / n, 1e3 * load / n)
"""


def write_set(path: Path, n: int) -> None:
    rng = np.random.default_rng(0)
    t = 0.1 * np.arange(50)
    demos = [
        Demonstration(f"demo_{i}", t, q=rng.standard_normal((50, 2)),
                      v=rng.standard_normal((50, 2)), u=rng.standard_normal((49, 2)))
        for i in range(n)
    ]  # fmt: skip
    DemoSet(demos, robot="planar_arm", dt=0.1).save(path)


def sample(checkout: Path, path: Path, n: int) -> tuple[float, float]:
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    out = subprocess.run([sys.executable, "-c", CHILD, str(path), str(n)], cwd=checkout,
                         env=env, check=True, capture_output=True, text=True)  # fmt: skip
    container, load = map(float, out.stdout.split())
    return container, load


def summary(times: list[float]) -> tuple[float, float, float]:
    q1, q2, q3 = statistics.quantiles(times, n=4) if len(times) > 1 else (times[0],) * 3
    return q1, q2, q3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", help="git ref to compare with; none by default")
    parser.add_argument("--demos", type=int, default=16000, help="demonstrations in the set")
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per checkout")
    parser.add_argument("--json", help="write the samples and medians to this file")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="ioc-bench-load-") as folder:
        path = Path(folder) / "set.npz"
        write_set(path, args.demos)
        checkouts = {"current": ROOT}
        if args.baseline:
            base = Path(folder) / "baseline"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base),
                            args.baseline], check=True, capture_output=True)  # fmt: skip
            checkouts = {"baseline": base, **checkouts}
        try:
            samples = {name: [] for name in checkouts}
            for _ in range(args.repeats):
                for name, checkout in checkouts.items():
                    samples[name].append(sample(checkout, path, args.demos))
        finally:
            if args.baseline:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(base)], check=False, capture_output=True)  # fmt: skip
    print(f"{args.demos} demos of 50 samples, {path.name}; ms per demo, median [q1, q3]")
    print(f"{'checkout':<10} {'read_npz':>24} {'DemoSet.load':>24}")
    medians = {}
    for name, runs in samples.items():
        cells = []
        for k in range(2):
            q1, q2, q3 = summary([r[k] for r in runs])
            cells.append(f"{q2:.3f} [{q1:.3f}, {q3:.3f}]")
        medians[name] = [statistics.median(r[k] for r in runs) for k in range(2)]
        print(f"{name:<10} {cells[0]:>24} {cells[1]:>24}")
    if "baseline" in medians:
        ratio = [c / b for c, b in zip(medians["current"], medians["baseline"], strict=True)]
        print(f"{'ratio':<10} {ratio[0]:>24.3f} {ratio[1]:>24.3f}  (current / baseline)")
    if args.json:
        Path(args.json).write_text(json.dumps({"samples": samples, "medians": medians}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
