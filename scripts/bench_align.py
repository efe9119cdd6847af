"""Benchmark of demonstration alignment: EM (Coates et al. 2008) vs averaging baselines.

Three seeded instances: a 2-D point mass flying a loop, a two-link-arm-like 2-D joint path, and
the helicopter airshow maneuver (``ioc.align.synthetic.airshow_maneuver`` on
``robots.helicopter``, free-flyer states). Each has 5 demonstrations whose local speed varies in
0.7-1.4x (velocities scaled by it), with a drifting bias (zero mean over the demos at each
phase, the identifiability assumption of ``align_demonstrations``), white noise and different
lengths (about 90-140 samples, 190-260 for the helicopter).

Metrics: RMSE of the estimate to the true path after the best monotone re-timing (DTW to a dense
sampling of the truth; on the helicopter over the raw configuration, position and quaternion),
its ratio to the best baseline's, the kinematic residual of the estimate (RMS of velocity minus
second-order central position differences, relative to the RMS velocity; with dynamics the
semi-implicit Euler relation ``q_{t+1} = q_t (+) h v_{t+1}`` in the tangent space instead; EM
only), the mean pairwise time-alignment error (samples of the other demo) and the wall time.
EM rows: the kinematic model on (q, v) or q only, with known start and end (``AlignPriors``,
the true first and last configuration), and on the helicopter the extended Kalman smoother
through the helicopter's dynamics (``dynamics=``). Baselines: naive resample-and-average, DBA
(ioc.align.dtw_barycenter), and tslearn's DBA and soft-DTW barycenter when tslearn is installed.

    python scripts/bench_align.py [--seed 0] [--repeats 3] [--no-helicopter] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import robots
from ioc import MultibodyDynamics
from ioc.align import AlignPriors, align_demonstrations, dtw, dtw_barycenter
from ioc.align.synthetic import airshow_maneuver, warped_demonstrations
from ioc.data import Demonstration
from robots import helicopter

DT = 0.01
HELI_DT = 0.01
"""Hidden step of the helicopter's dynamics; its demos are sampled at 2 * HELI_DT."""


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


def helicopter_instance(rng):
    """The airshow demos (q (N, 7), v (N, 6)), true phases, dense true q, and the dynamics."""
    robot = robots.load("helicopter")
    dynamics = MultibodyDynamics.from_robot(robot, dt=HELI_DT)
    xs, _ = airshow_maneuver(dynamics, helicopter.hover_control(robot))
    demos = warped_demonstrations(
        dynamics.space, xs, HELI_DT, rng, noise=0.02, drift=0.05, offset=0.1
    )
    dense = np.linspace(0, xs.shape[0] - 1, 2000)
    truth = np.array([_geodesic(dynamics.space, xs, p)[: robot.nq] for p in dense])
    return list(demos), [d.phase for d in demos], truth, dynamics


def _geodesic(space, xs, position):
    i = min(int(position), xs.shape[0] - 2)
    return space.integrate(xs[i], (position - i) * space.difference(xs[i], xs[i + 1]))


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


def methods(drift_per_step, truth, dynamics=None):
    def em(demos, use_v, priors=None):
        inputs = demos if use_v else [d.q for d in demos]
        r = align_demonstrations(inputs, max_iter=30, drift=drift_per_step, dt=DT, priors=priors)
        return r.intended, [a.astype(float) for a in r.alignments], kinematic_residual(r), None

    def em_dynamics(demos, priors=None):
        r = align_demonstrations(demos, dynamics=dynamics, max_iter=15, priors=priors)
        resid = kinematic_residual(r, dynamics.space)
        return r.intended, [a.astype(float) for a in r.alignments], resid, None

    known = AlignPriors(start=truth[0], end=truth[-1], std=1e-3)
    if dynamics is not None:
        table = {
            "EM + dynamics (q, v)": em_dynamics,
            "EM + dynamics, start/end": lambda d: em_dynamics(d, known),
            "EM kinematic (q only)": lambda d: em(d, False),
        }
    else:
        table = {
            "EM (q, v)": lambda d: em(d, True),
            "EM (q only)": lambda d: em(d, False),
            "EM (q, v), start/end": lambda d: em(d, True, known),
        }

    def naive(demos):
        H = round(2 * np.mean([d.K for d in demos]))
        avg = np.mean([resample(d.q, H) for d in demos], axis=0)
        idx = [np.linspace(0, H - 1, d.K) for d in demos]
        return avg, idx, None, None

    def dba(demos):
        avg = dtw_barycenter([d.q for d in demos])
        return avg, dtw_indices(avg, [d.q for d in demos]), None, None

    table["naive average"] = naive
    table["DBA (ioc)"] = dba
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
    parser.add_argument("--no-helicopter", action="store_true", help="skip the helicopter")
    args = parser.parse_args(argv)
    drift = 0.02
    rows = []
    instances = [("point-mass loop", loop), ("two-link arm", arm)]
    if not args.no_helicopter:
        instances.append(("helicopter", None))
    for name, path in instances:
        results: dict[str, list] = {}
        for rep in range(args.repeats if path is not None else 1):
            rng = np.random.default_rng([args.seed, rep, len(name)])
            if path is None:
                demos, maps, truth, dynamics = helicopter_instance(rng)
                table = methods(None, truth, dynamics)
            else:
                demos, maps, truth = make_instance(path, rng, drift=drift)
                H = round(2 * np.mean([d.K for d in demos]))
                table = methods(drift / np.sqrt(H), truth)
            for label, method in table.items():
                start = time.perf_counter()
                estimate, indices, resid, _ = method(demos)
                wall = time.perf_counter() - start
                results.setdefault(label, []).append(
                    (retimed_rmse(estimate, truth), resid, pairwise_error(indices, maps), wall)
                )
        best = min(
            float(np.mean([v[0] for v in values]))
            for label, values in results.items()
            if not label.startswith("EM")
        )
        for label, values in results.items():
            rmse, resid, terr, wall = zip(*values, strict=True)
            rows.append(
                {
                    "instance": name,
                    "method": label,
                    "rmse": float(np.mean(rmse)),
                    "rmse_ratio": float(np.mean(rmse)) / best,
                    "kinematic_residual": None if resid[0] is None else float(np.mean(resid)),
                    "time_error_samples": float(np.mean(terr)),
                    "wall_s": float(np.median(wall)),
                }
            )
    header = (
        f"{'instance':16s} {'method':26s} {'RMSE':>9s} {'/best':>6s} {'kin.res':>8s} "
        f"{'t-err':>7s} {'wall s':>8s}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        kin = "-" if r["kinematic_residual"] is None else f"{r['kinematic_residual']:.1e}"
        print(
            f"{r['instance']:16s} {r['method']:26s} {r['rmse']:9.5f} {r['rmse_ratio']:6.2f} "
            f"{kin:>8s} {r['time_error_samples']:7.3f} {r['wall_s']:8.3f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
