"""Start-up times: `import ioc` and `ioc --help`, this checkout against a baseline, interleaved.

    python scripts/bench_import.py --baseline main --repeats 15 --json import.json

Each sample is a fresh interpreter (`python -c "import ioc"`, `python -m ioc.app.cli --help`)
with `PYTHONPATH` set to the checkout, so the same interpreter and site-packages time both
checkouts; the baseline is a detached `git worktree` of `--baseline` in a temporary folder
(removed at the end). Runs alternate baseline / current so that machine load hits both alike;
one untimed warm-up run per command and checkout first fills `__pycache__` and numba's caches
("warm"). The table gives medians, the interquartile range and the ratio current / baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COMMANDS = {
    "import ioc": ["-c", "import ioc"],
    "ioc --help": ["-m", "ioc.app.cli", "--help"],
    "from ioc import *": ["-c", "from ioc import *"],  # every public name: the whole library
    "python -c pass": ["-c", "pass"],  # the interpreter's own start-up, for scale
}


def sample(checkout: Path, argv: list[str]) -> float:
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    start = time.perf_counter()
    subprocess.run([sys.executable, *argv], cwd=checkout, env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    return time.perf_counter() - start


def quartiles(times: list[float]) -> tuple[float, float, float]:
    q1, q2, q3 = statistics.quantiles(times, n=4) if len(times) > 1 else (times[0],) * 3
    return q1, statistics.median(times), q3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", help="git ref to compare with (e.g. main); none by default")
    parser.add_argument("--repeats", type=int, default=15, help="timed runs per command")
    parser.add_argument("--json", help="write the samples and medians to this file")
    args = parser.parse_args(argv)
    checkouts = {"current": ROOT}
    with tempfile.TemporaryDirectory(prefix="ioc-bench-import-") as folder:
        if args.baseline:
            base = Path(folder) / "baseline"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base),
                            args.baseline], check=True, capture_output=True)  # fmt: skip
            checkouts = {"baseline": base, **checkouts}
        try:
            times = {(c, name): [] for c in checkouts for name in COMMANDS}
            for checkout in checkouts.values():
                for argv_ in COMMANDS.values():
                    sample(checkout, argv_)  # warm-up: bytecode and numba caches
            for _ in range(args.repeats):
                for name, argv_ in COMMANDS.items():
                    for label, checkout in checkouts.items():
                        times[label, name].append(sample(checkout, argv_))
        finally:
            if args.baseline:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(base)], check=False, capture_output=True)  # fmt: skip
    load = os.getloadavg()[0]
    print(f"{args.repeats} interleaved runs each, load average {load:.1f} on {os.cpu_count()} "
          f"cores; seconds: median [q1, q3]")  # fmt: skip
    header = f"{'command':<18}" + "".join(f"{label:>26}" for label in checkouts)
    print(header + ("  ratio" if args.baseline else ""))
    report = {"repeats": args.repeats, "load": load, "baseline": args.baseline, "results": {}}
    for name in COMMANDS:
        cells, medians = [], {}
        for label in checkouts:
            q1, q2, q3 = quartiles(times[label, name])
            medians[label] = q2
            cells.append(f"{q2:10.3f} [{q1:6.3f}, {q3:6.3f}]")
        ratio = f"  {medians['current'] / medians['baseline']:.3f}" if args.baseline else ""
        print(f"{name:<18}" + "".join(f"{c:>26}" for c in cells) + ratio)
        report["results"][name] = {
            label: {"median": medians[label], "samples": times[label, name]} for label in checkouts
        }
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
