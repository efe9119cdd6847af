"""Scale: parallel fits, solve time against the horizon, memory of a long horizon.

Three measurements on the UR5 (DESIGN.md section 6, "linear in T and M"):

1. Wall time of a DLM fit (exact gradient, UR5 obstacle reaching) on 1, 2 and 4 demonstrations,
   run serially, on a process pool of 1 and on a pool of 2 workers; the configurations are
   interleaved and repeated, medians reported with the ratio to the serial fit of the same size.
   The fits are checked to give the serial weights.
2. Time per solve (ILQR from the quasi-static controls, the Crocoddyl UR5 reaching problem of
   ``bench_solvers.py``) and per iteration against T in
   {100, 200, 400, 800, 1600}: medians of interleaved repeats, with the time per knot
   normalised by T = 100 (1.0 everywhere means linear).
3. Peak memory of one solve at T = 2000 (tracemalloc peak of the solve, which numpy's
   allocations report to, and the process's maximum resident size), with the per-knot bytes.

    python scripts/bench_scale.py [--repeats 3] [--skip-fits]
"""

from __future__ import annotations

import argparse
import resource
import time
import tracemalloc
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from bench_solvers import build as reaching  # the Crocoddyl reaching problem, quasi-static start

import robots
from ioc import native
from ioc.app.specs import ProblemSpec
from ioc.app.tasks import OBSTACLE_REACHING_WEIGHTS
from ioc.learn import DirectLossMinimization, Runner
from ioc.solvers import ILQR
from ioc.types import Trajectory

SOLVER = ILQR(max_iter=300, tol=1e-12)
LONG = ILQR(max_iter=200, tol=1e-9)
"""Crocoddyl's ``th_stop``: the stopping test is absolute, and rounding in a long horizon's
expected improvement reaches 1e-12."""
SPEC = ProblemSpec("ioc.app.tasks:obstacle_reaching_benchmark", robot="ur5")


def _demos(n: int) -> tuple[list[Trajectory], np.ndarray]:
    robot = robots.load("ur5")
    template = SPEC.build()
    rng = np.random.default_rng(0)
    demos = []
    for _ in range(n):
        x0 = np.concatenate((robot.q0 + 0.1 * rng.standard_normal(robot.nq), np.zeros(robot.nv)))
        result = SOLVER.solve(template.with_x0(x0))
        demos.append(Trajectory(result.xs, result.us))
    w_true = np.array(OBSTACLE_REACHING_WEIGHTS)
    w0 = w_true * (1 + np.random.default_rng(1).uniform(-0.3, 0.3, w_true.size))
    w0[3] = w_true[3]
    return demos, w0


def fits(repeats: int) -> None:
    learner = DirectLossMinimization(SOLVER, fixed="control", max_iter=30)
    sizes = (1, 2, 4)
    data = {m: _demos(m) for m in sizes}
    modes = ("serial", "pool 1", "pool 2")
    times: dict = {(m, mode): [] for m in sizes for mode in modes}
    weights: dict = {}
    pools = {"pool 1": ProcessPoolExecutor(1), "pool 2": ProcessPoolExecutor(2)}
    try:
        for pool in pools.values():  # start the workers and build their models before timing
            learner.fit(data[1][0], SPEC, weights_init=data[1][1], runner=Runner(pool))
        for _ in range(repeats):
            for m in sizes:
                demos, w0 = data[m]
                for mode in modes:
                    start = time.perf_counter()
                    fit = learner.fit(demos, SPEC, weights_init=w0, runner=Runner(pools.get(mode)))
                    times[m, mode].append(time.perf_counter() - start)
                    weights.setdefault(m, fit.weights)
                    assert np.allclose(fit.weights, weights[m], rtol=0, atol=1e-10), mode
    finally:
        for pool in pools.values():
            pool.shutdown()
    print(f"DLM fit wall time (UR5 obstacle reaching, exact gradient; medians of {repeats})")
    print("| demos | serial (s) | pool of 1 | pool of 2 | ratio pool 2 / serial |")
    print("|---|---|---|---|---|")
    for m in sizes:
        t = {mode: float(np.median(times[m, mode])) for mode in modes}
        print(
            f"| {m} | {t['serial']:.2f} | {t['pool 1']:.2f} | {t['pool 2']:.2f} | "
            f"{t['pool 2'] / t['serial']:.2f} |"
        )


def horizons(repeats: int) -> None:
    Ts = (100, 200, 400, 800, 1600)
    problems = {T: reaching("ur5", T, False) for T in Ts}
    solve = {T: [] for T in Ts}
    per_iter = {T: [] for T in Ts}
    iterations = {}
    for T in Ts:  # compile and warm up
        LONG.solve(problems[T][0], us_init=problems[T][1])
    for _ in range(repeats):
        for T in Ts:
            start = time.perf_counter()
            result = LONG.solve(problems[T][0], us_init=problems[T][1])
            assert result.success, (T, result.message)
            elapsed = time.perf_counter() - start
            solve[T].append(elapsed)
            per_iter[T].append(elapsed / max(result.iterations, 1))
            iterations[T] = result.iterations
    base = np.median(per_iter[100]) / 100
    print(f"\nILQR solve against the horizon (UR5 reaching, dt 0.01; medians of {repeats})")
    print("| T | iterations | solve (s) | per iteration (ms) | per knot vs T = 100 |")
    print("|---|---|---|---|---|")
    for T in Ts:
        it = float(np.median(per_iter[T]))
        print(
            f"| {T} | {iterations[T]} | {np.median(solve[T]):.3f} | {1e3 * it:.2f} | "
            f"{it / T / base:.2f} |"
        )


def memory() -> None:
    T = 2000
    problem, us_init, _ = reaching("ur5", T, False)
    LONG.solve(*reaching("ur5", 10, False)[:2])  # compile outside the measurement
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    result = LONG.solve(problem, us_init=us_init)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        f"\nMemory of one ILQR solve, UR5 reaching, T = {T} ({result.status.name}, "
        f"{result.iterations} iterations)"
    )
    print(f"  tracemalloc peak during the solve: {peak / 2**20:.1f} MiB ({peak / T:.0f} B/knot)")
    print(
        f"  process max RSS: {rss_after / 1024:.0f} MiB "
        f"(grew {(rss_after - rss_before) / 1024:.0f} MiB)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-fits", action="store_true")
    args = parser.parse_args()
    print(f"path: {native.path()}")  # the times depend on it
    if not args.skip_fits:
        fits(args.repeats)
    horizons(args.repeats)
    memory()


if __name__ == "__main__":
    main()
