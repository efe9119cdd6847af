"""Benchmark of demonstration alignment: EM (Coates et al. 2008) vs averaging baselines.

Two seeded instances: a 2-D point mass flying a loop, and a two-link-arm-like 2-D joint path.
Each has 5 demonstrations whose local speed varies in 0.7-1.4x (velocities scaled by it), with a
drifting bias (zero mean over the demos at each phase, the identifiability assumption of
``align_demonstrations``), white noise and different lengths.

Metrics: RMSE of the estimate to the true path after the best monotone re-timing (DTW to a dense
sampling of the truth), the kinematic residual of the estimate (RMS of velocity minus central
position differences, relative to the RMS velocity; EM only), the mean pairwise time-alignment
error (samples of the other demo) and the wall time. Baselines: naive resample-and-average, DBA
(ioc.align.dtw_barycenter), and tslearn's DBA and soft-DTW barycenter when tslearn is installed.

    python scripts/bench_align.py [--seed 0] [--repeats 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from ioc.align import align_demonstrations, dtw, dtw_barycenter
from ioc.demos import Demonstration

DT = 0.01


def loop(s):
    a = 2 * np.pi * s
    return np.column_stack([np.sin(a) + 0.3 * np.sin(2 * a), np.cos(a) - 1.0 + 0.2 * s])


def arm(s):
    return np.column_stack(
        [0.9 * np.sin(np.pi * s) ** 2 + 0.4 * s - 0.2, 1.1 * np.sin(1.5 * np.pi * s) - 0.5 * s]
    )


def derivative(path, s, h=1e-6):
    return (path(s + h) - path(s - h)) / (2 * h)


def make_instance(path, rng, K=5, noise=0.01, drift=0.02):
    """Demos, true phase maps and the truth."""
    grid = np.linspace(0, 1, 400)
    walks = np.cumsum(rng.standard_normal((K, grid.size, 2)), axis=1) * drift / np.sqrt(grid.size)
    walks += rng.uniform(-0.1, 0.1, (K, 1, 2))
    walks -= walks.mean(axis=0)
    demos, maps = [], []
    for k in range(K):
        N = int(rng.integers(90, 140))
        u = np.linspace(0, 1, N)
        speed = 1.05 + 0.33 * np.sin(2 * np.pi * (rng.uniform(0.7, 1.6) * u + rng.uniform()))
        s = np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))]
        s /= s[-1]
        t = DT * np.arange(N)
        ds_dt = np.gradient(s, t)
        bias = np.column_stack([np.interp(s, grid, walks[k, :, i]) for i in range(2)])
        q = path(s) + bias + noise * rng.standard_normal((N, 2))
        v = derivative(path, s) * ds_dt[:, None] + 5 * noise * rng.standard_normal((N, 2))
        demos.append(Demonstration(name=f"demo{k}", t=t, q=q, v=v))
        maps.append(s)
    return demos, maps, path(np.linspace(0, 1, 3000))


def retimed_rmse(estimate, truth):
    p = dtw(estimate, truth)
    return float(np.sqrt(np.mean(np.sum((estimate[p.index_a] - truth[p.index_b]) ** 2, 1))))


def pairwise_error(indices, maps):
    """Mean |estimated - true| index of demo l matched to each sample of demo k (samples)."""
    errors = []
    for k, (a, s_k) in enumerate(zip(indices, maps, strict=True)):
        for l_, (b, s_l) in enumerate(zip(indices, maps, strict=True)):
            if k != l_:
                idx = np.arange(s_l.size)
                errors.append(np.abs(np.interp(a, b, idx) - np.interp(s_k, s_l, idx)))
    return float(np.mean(np.concatenate(errors)))


def dtw_indices(average, qs):
    """Fractional index into the average matched to each sample (mean over the DTW path)."""
    out = []
    for q in qs:
        p = dtw(q, average, metric="sqeuclidean")
        sums = np.bincount(p.index_a, weights=p.index_b, minlength=len(q))
        idx = sums / np.bincount(p.index_a, minlength=len(q))
        out.append(np.maximum.accumulate(idx + 1e-9 * np.arange(len(q))))
    return out


def resample(q, H):
    g = np.linspace(0, 1, H)
    return np.column_stack([np.interp(g, np.linspace(0, 1, len(q)), c) for c in q.T])


def methods(drift_per_step):
    def em(demos, use_v):
        inputs = demos if use_v else [d.q for d in demos]
        r = align_demonstrations(inputs, max_iter=30, drift=drift_per_step, dt=DT)
        h = r.times[1] - r.times[0]
        kin = r.velocities - np.gradient(r.intended, h, axis=0)
        resid = np.sqrt(np.mean(kin**2)) / np.sqrt(np.mean(r.velocities**2))
        return r.intended, [a.astype(float) for a in r.alignments], resid, r.iterations

    def naive(demos):
        H = round(2 * np.mean([d.K for d in demos]))
        avg = np.mean([resample(d.q, H) for d in demos], axis=0)
        idx = [np.linspace(0, H - 1, d.K) for d in demos]
        return avg, idx, None, None

    def dba(demos):
        avg = dtw_barycenter([d.q for d in demos])
        return avg, dtw_indices(avg, [d.q for d in demos]), None, None

    table = {
        "EM (q, v)": lambda d: em(d, True),
        "EM (q only)": lambda d: em(d, False),
        "naive average": naive,
        "DBA (ioc)": dba,
    }
    try:
        from tslearn.barycenters import dtw_barycenter_averaging, softdtw_barycenter
    except ImportError:
        return table

    def ts_dba(demos):
        qs = [d.q for d in demos]
        avg = dtw_barycenter_averaging(qs, barycenter_size=round(np.mean([len(q) for q in qs])))
        return avg, dtw_indices(avg, qs), None, None

    def ts_soft(demos):
        qs = [d.q for d in demos]
        size = round(np.mean([len(q) for q in qs]))
        avg = softdtw_barycenter(qs, gamma=0.01, max_iter=100, init=resample(qs[0], size))
        return avg, dtw_indices(avg, qs), None, None

    table["DBA (tslearn)"] = ts_dba
    table["soft-DTW bary. (tslearn)"] = ts_soft
    return table


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="seeded instances per path")
    parser.add_argument("--json", default=None, help="write the rows to this file")
    args = parser.parse_args(argv)
    drift = 0.02
    rows = []
    for name, path in (("point-mass loop", loop), ("two-link arm", arm)):
        results: dict[str, list] = {}
        for rep in range(args.repeats):
            rng = np.random.default_rng([args.seed, rep, len(name)])
            demos, maps, truth = make_instance(path, rng, drift=drift)
            H = round(2 * np.mean([d.K for d in demos]))
            for label, method in methods(drift / np.sqrt(H)).items():
                start = time.perf_counter()
                estimate, indices, resid, iters = method(demos)
                wall = time.perf_counter() - start
                results.setdefault(label, []).append(
                    (retimed_rmse(estimate, truth), resid, pairwise_error(indices, maps), wall)
                )
        for label, values in results.items():
            rmse, resid, terr, wall = zip(*values, strict=True)
            rows.append(
                {
                    "instance": name,
                    "method": label,
                    "rmse": float(np.mean(rmse)),
                    "kinematic_residual": None if resid[0] is None else float(np.mean(resid)),
                    "time_error_samples": float(np.mean(terr)),
                    "wall_s": float(np.median(wall)),
                }
            )
    header = (
        f"{'instance':16s} {'method':26s} {'RMSE':>9s} {'kin.res':>8s} {'t-err':>7s} {'wall s':>8s}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        kin = "-" if r["kinematic_residual"] is None else f"{r['kinematic_residual']:.3f}"
        print(
            f"{r['instance']:16s} {r['method']:26s} {r['rmse']:9.5f} {kin:>8s} "
            f"{r['time_error_samples']:7.3f} {r['wall_s']:8.3f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
