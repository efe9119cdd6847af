"""Benchmark of demonstration alignment: EM (Coates et al. 2008) vs barycenter baselines.

Systems: a 2-D point mass flying a loop and a two-link planar arm (``robots.planar_arm``), each
intended trajectory rolled out through the robot's dynamics from the inverse-dynamics controls
of a smooth path (4 s, dt = 0.01). Generators (``ioc.align.synthetic``), 5 demos each:

- ``warped``: ``warped_demonstrations``, close to the EM's own model (zero-mean biases);
- ``paced``: ``paced_demonstrations``, written from a description of human pacing (three-phase
  pace warps, smoothed-random-walk biases with offsets, durations +-25 %), not from the EM;
- ``paced+pause`` (demo 0 pauses for 10 % of its length), ``paced+outliers`` (a 5 % burst).

Noise levels (fixed before any result was seen): loop noise 0.01 m, drift 0.03 m, offset
0.05 m; arm noise 0.005 rad, drift 0.015 rad, offset 0.025 rad; velocity noise 5x.

Metrics: RMSE of the estimate to the true path after the best monotone re-timing (DTW to a
dense sampling of the truth), its ratio to the best tslearn barycenter's, the kinematic residual
(RMS of velocity minus central position differences, relative to the RMS velocity; EM only),
the share of EM runs reporting CONVERGED and the median wall time. ``floor`` is the error of the
truth plus the demos' mean bias, which no method can remove from positions alone without
priors; the velocities see no bias and pin its slow part (its mean offset stays), so EM (q, v)
can go below it. Baselines: naive
resample-and-average, the medoid demo, DBA (ioc), tslearn DBA and soft-DTW barycenters at three
gammas (``pip install -e .[bench]``).

Seeds: instance ``i`` of a system uses ``default_rng([seed0 + i, system, generator])``. The EM
defaults were developed on ``--seed0 0``; the reported tables use ``--seed0 1000``.

    python scripts/bench_align.py [--seed0 1000] [--instances 10] [--generators paced,...]
        [--speed] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
import tracemalloc

import numpy as np
import pinocchio as pin

import robots
from ioc import MultibodyDynamics, Status
from ioc.align import AlignPriors, align_demonstrations, dtw, dtw_barycenter
from ioc.align.synthetic import airshow_maneuver, paced_demonstrations, warped_demonstrations
from robots import helicopter

DT = 0.01
DURATION = 4.0
NOISE = {"loop": (0.01, 0.03, 0.05), "arm": (0.005, 0.015, 0.025)}
"""(noise, drift, offset) per system, in metres or radians."""
GENERATORS = ("warped", "paced", "paced+pause", "paced+outliers")


def loop_path(s):
    a = 2 * np.pi * s
    return np.column_stack([np.sin(a) + 0.3 * np.sin(2 * a), np.cos(a) - 1.0 + 0.2 * s])


def arm_path(s):
    return np.column_stack(
        [0.9 * np.sin(np.pi * s) ** 2 + 0.4 * s - 0.2, 1.1 * np.sin(1.5 * np.pi * s) - 0.5 * s]
    )


def system(name):
    """(space, intended states (M, 4)) rolled out through the robot's dynamics."""
    robot = robots.load("point_mass" if name == "loop" else "planar_arm")
    dynamics = MultibodyDynamics.from_robot(robot, dt=DT)
    path = loop_path if name == "loop" else arm_path
    s = DT * np.arange(int(round(DURATION / DT))) / DURATION
    h = 1e-4
    q = path(s)
    v = (path(s + h) - path(s - h)) / (2 * h) / DURATION
    a = (path(s + h) - 2 * q + path(s - h)) / h**2 / DURATION**2
    data = robot.model.createData()
    us = np.array([pin.rnea(robot.model, data, q[i], v[i], a[i]) for i in range(len(s))])
    return dynamics.space, dynamics.rollout(np.r_[q[0], v[0]], us)


def make_demos(generator, name, space, xs, rng):
    noise, drift, offset = NOISE[name]
    if generator == "warped":
        return warped_demonstrations(space, xs, DT, rng, noise=noise, drift=drift, offset=offset)
    return paced_demonstrations(
        space,
        xs,
        DT,
        rng,
        noise=noise,
        drift=drift,
        offset=offset,
        pause=0.1 if generator.endswith("pause") else 0.0,
        outliers=0.05 if generator.endswith("outliers") else 0.0,
    )


def dense_truth(xs, n=3000):
    grid = np.linspace(0, xs.shape[0] - 1, n)
    return np.column_stack([np.interp(grid, np.arange(xs.shape[0]), c) for c in xs[:, :2].T])


def floor_error(demos, xs, truth):
    """Retimed RMSE of the truth plus the demos' mean bias (as a function of the phase)."""
    grid = np.linspace(0, 1, truth.shape[0])
    mean_bias = np.mean(
        [np.column_stack([np.interp(grid, d.phase, b) for b in d.bias.T]) for d in demos], axis=0
    )
    return retimed_rmse(truth + mean_bias, truth)


def retimed_rmse(estimate, truth):
    p = dtw(estimate, truth)
    return float(np.sqrt(np.mean(np.sum((estimate[p.index_a] - truth[p.index_b]) ** 2, 1))))


def resample(q, H):
    g = np.linspace(0, 1, H)
    return np.column_stack([np.interp(g, np.linspace(0, 1, len(q)), c) for c in q.T])


def kinematic_residual(result, space=None):
    """RMS of v minus position differences, relative to the RMS of v.

    Kinematic model: second-order central differences of q. With dynamics (``space``): the
    integrator's own relation, ``(q_t (-) q_{t+1}) / h`` against ``v_{t+1}`` (semi-implicit
    Euler); central differences would measure its O(h a) truncation instead.
    """
    h = result.times[1] - result.times[0]
    v = result.velocities
    if space is None:
        kin = v - np.gradient(result.intended, h, axis=0, edge_order=2)
    else:
        xs = result.states
        rate = [space.difference(xs[t], xs[t + 1])[: v.shape[1]] / h for t in range(len(xs) - 1)]
        kin = v[1:] - np.array(rate)
    return float(np.sqrt(np.mean(kin**2)) / np.sqrt(np.mean(v**2)))


def em_methods(truth):
    def em(demos, use_v, priors=None):
        inputs = demos if use_v else [d.q for d in demos]
        r = align_demonstrations(inputs, dt=2 * DT, priors=priors)
        return r.intended, kinematic_residual(r) if use_v else None, r.status

    known = AlignPriors(start=truth[0], end=truth[-1], std=1e-3)
    return {
        "EM (q, v)": lambda d: em(d, True),
        "EM (q only)": lambda d: em(d, False),
        "EM (q, v), start/end": lambda d: em(d, True, known),
    }


def baselines():
    from tslearn.barycenters import dtw_barycenter_averaging, softdtw_barycenter

    def naive(demos):
        H = round(np.mean([d.K for d in demos]))
        return np.mean([resample(d.q, H) for d in demos], axis=0)

    def medoid(demos):
        qs = [d.q for d in demos]
        cost = [[dtw(a, b, metric="sqeuclidean").distance for b in qs] for a in qs]
        return qs[int(np.argmin(np.sum(cost, axis=1)))]

    def ts_dba(demos):
        qs = [d.q for d in demos]
        return dtw_barycenter_averaging(qs, barycenter_size=round(np.mean([len(q) for q in qs])))

    def ts_soft(gamma):
        def run(demos):
            qs = [d.q for d in demos]
            size = round(np.mean([len(q) for q in qs]))
            return softdtw_barycenter(qs, gamma=gamma, max_iter=100, init=naive(demos)[:size])

        return run

    return {
        "naive average": naive,
        "medoid demo": medoid,
        "DBA (ioc)": lambda d: dtw_barycenter([x.q for x in d]),
        "DBA (tslearn)": ts_dba,
        "soft-DTW g=0.01 (tslearn)": ts_soft(0.01),
        "soft-DTW g=0.1 (tslearn)": ts_soft(0.1),
        "soft-DTW g=1 (tslearn)": ts_soft(1.0),
    }


def accuracy(args):
    rows = []
    for g_index, generator in enumerate(args.generators):
        for s_index, name in enumerate(("loop", "arm")):
            space, xs = system(name)
            truth = dense_truth(xs)
            table = {**em_methods(truth), **baselines()}
            results = {label: [] for label in table}
            floors = []
            for i in range(args.instances):
                rng = np.random.default_rng([args.seed0 + i, s_index, g_index])
                demos = make_demos(generator, name, space, xs, rng)
                floors.append(floor_error(demos, xs, truth))
                for label, method in table.items():
                    start = time.perf_counter()
                    out = method(demos)
                    wall = time.perf_counter() - start
                    estimate, resid, status = out if isinstance(out, tuple) else (out, None, None)
                    results[label].append((retimed_rmse(estimate, truth), resid, status, wall))
            best = min(np.mean([r[0] for r in v]) for k, v in results.items() if "tslearn" in k)
            for label, values in results.items():
                rmse, resid, status, wall = zip(*values, strict=True)
                rows.append(
                    {
                        "generator": generator,
                        "system": name,
                        "method": label,
                        "rmse": float(np.mean(rmse)),
                        "ratio": float(np.mean(rmse) / best),
                        "kinematic_residual": None if resid[0] is None else float(np.max(resid)),
                        "converged": None
                        if status[0] is None
                        else float(np.mean([s is Status.CONVERGED for s in status])),
                        "wall_s": float(np.median(wall)),
                        "floor": float(np.mean(floors)),
                    }
                )
            print_rows([r for r in rows if r["generator"] == generator and r["system"] == name])
    return rows


def print_rows(rows):
    r0 = rows[0]
    print(
        f"\n{r0['generator']} / {r0['system']}: floor (truth + mean bias) {r0['floor']:.4f}; "
        f"ratio to the best tslearn barycenter"
    )
    print(f"{'method':28s} {'RMSE':>8s} {'ratio':>6s} {'kin.res':>8s} {'conv':>5s} {'wall s':>7s}")
    for r in rows:
        kin = "-" if r["kinematic_residual"] is None else f"{r['kinematic_residual']:.1e}"
        conv = "-" if r["converged"] is None else f"{100 * r['converged']:.0f}%"
        print(
            f"{r['method']:28s} {r['rmse']:8.4f} {r['ratio']:6.2f} {kin:>8s} {conv:>5s} "
            f"{r['wall_s']:7.3f}"
        )


def timed(f, repeats):
    """Wall and CPU (process) seconds of each of ``repeats`` calls of ``f``."""
    walls, cpus = [], []
    for _ in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        f()
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - cpu)
    return walls, cpus


def speed(args):
    """The speed bars: medians over interleaved repeats, wall and CPU time, with the load.

    On a loaded machine the wall time measures the other processes; the CPU time of this one
    is the estimate of the wall time on a quiet machine (single-threaded code).
    """
    out = {"load_average_before": os.getloadavg()}
    space, xs = system("loop")
    for K, N, repeats in ((5, 300, args.repeats), (10, 5000, 1)):
        rng = np.random.default_rng([args.seed0, K, N])
        demos = paced_demonstrations(space, xs, DT, rng, n_demos=K, period=DURATION / N)
        align_demonstrations(demos[:2], max_iter=1)  # compile the kernels
        walls, cpus = timed(lambda d=demos: align_demonstrations(d), repeats)
        tracemalloc.start()  # a run of its own: tracing slows every allocation
        result = align_demonstrations(demos)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        samples = sum(d.K for d in demos)
        out[f"{K}x{N}"] = {
            "wall_s": walls,
            "cpu_s": cpus,
            "samples": samples,
            "peak_traced_mb": peak / 2**20,
            "bytes_per_sample": peak / samples,
            "iterations": result.iterations,
            "status": result.status.name,
        }
        print(
            f"EM (q, v) {K} x {N} samples ({samples} in all): median wall {np.median(walls):.3f} "
            f"s, CPU {np.median(cpus):.3f} s over {repeats} ({result.iterations} iterations, "
            f"{result.status.name}); peak traced memory {peak / 2**20:.1f} MB "
            f"({peak / samples:.0f} B per sample)"
        )
    robot = robots.load("helicopter")
    dynamics = MultibodyDynamics.from_robot(robot, dt=DT)
    heli, _ = airshow_maneuver(dynamics, helicopter.hover_control(robot))
    demos = warped_demonstrations(dynamics.space, heli, DT, np.random.default_rng(args.seed0))
    qs = [d.q for d in demos]
    ekf, kin = ([], []), ([], [])
    for _ in range(args.repeats):  # interleaved
        # the kinematic model on the raw configurations (q only: nv != nq)
        for store, inputs, options in ((ekf, demos, {"dynamics": dynamics}), (kin, qs, {})):
            wall, cpu = timed(lambda i=inputs, o=options: align_demonstrations(i, **o), 1)
            store[0].extend(wall)
            store[1].extend(cpu)
    ratio = [float(np.median(e) / np.median(k)) for e, k in zip(ekf, kin, strict=True)]
    out["helicopter"] = {
        "ekf": ekf,
        "kinematic": kin,
        "ratio_wall": ratio[0],
        "ratio_cpu": ratio[1],
    }
    out["load_average_after"] = os.getloadavg()
    print(
        f"helicopter airshow, 5 demos: EKF median wall {np.median(ekf[0]):.2f} s (CPU "
        f"{np.median(ekf[1]):.2f}), kinematic {np.median(kin[0]):.2f} s (CPU "
        f"{np.median(kin[1]):.2f}); ratio {ratio[0]:.2f} wall, {ratio[1]:.2f} CPU"
    )
    print(f"load average before {out['load_average_before']}, after {out['load_average_after']}")
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed0", type=int, default=1000, help="first seed (develop on 0)")
    parser.add_argument("--instances", type=int, default=10, help="seeded instances per system")
    parser.add_argument("--generators", default=",".join(GENERATORS))
    parser.add_argument("--speed", action="store_true", help="only the speed bars")
    parser.add_argument("--repeats", type=int, default=5, help="repeats of the speed runs")
    parser.add_argument("--json", default=None, help="write the rows to this file")
    args = parser.parse_args(argv)
    args.generators = [g for g in args.generators.split(",") if g]
    unknown = set(args.generators) - set(GENERATORS)
    if unknown:
        parser.error(f"unknown generators {sorted(unknown)}; expected some of {GENERATORS}")
    report = speed(args) if args.speed else accuracy(args)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2, default=str)


if __name__ == "__main__":
    main()
