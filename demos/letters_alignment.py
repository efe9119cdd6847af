"""Align real handwritten letters with EM and compare with the DTW-barycenter baseline.

The PbDlib 2Dletters set (GPL-3.0, read at run time from the shared data folder, never shipped
with ``ioc``) holds 10-16 human demonstrations of each capital letter A-M, as 2-D point-mass
positions and velocities (200 samples of 0.01 s). For each held-out demonstration, the others
are aligned two ways: the EM alignment of Coates, Abbeel & Ng (``align_demonstrations``) and the
DTW barycenter average (``dtw_barycenter``); the sample-wise mean of the others is a third,
naive reference. Three leave-one-out criteria, in tablet units, and what each method optimises:

- **DTW RMSE**: RMSE per warping-path sample of the DTW match of the held-out demo to the
  reference. DBA minimises exactly this criterion over the training demos. EM is scored here
  with its intended trajectory plus the demos' mean bias (resampled to 200 samples).
- **Uniform RMSE**: RMSE after uniform time normalisation (both resampled to 200 samples, no
  warping). The sample mean minimises this criterion over the training demos. EM is scored
  with the predictive mean of a new demo on the uniform clock under its learned model,
  ``E[p(tau(u)) + b(tau(u))]``: the intended trajectory plus the demos' mean bias (a new
  demo's bias is exchangeable with theirs, and the velocities leave their mean drift free),
  read through each training demo's learned time map (the samples of a new map), averaged.
  It differs from the sample mean by the demos' residuals about the model (the noise, each
  demo's bias beyond the mean), which it averages out.
- **Held-out log-likelihood** per sample: EM maximises the likelihood of its model (time
  warps, noise, offsets). The held-out demo is scored under the learned intended trajectory and
  noise at its best time indices (steps 0-4 with the learned step probabilities) and offset,
  its drift about the offset marginalised per sample;
  the sample mean under an i.i.d. Gaussian of its training residual variance. DBA has none.

The roughness (RMS second difference per sample of a reference, tablet units) shows that DBA
gives a jagged average.

    python demos/letters_alignment.py [--quick] [--plot] [--seed S] [--letter C]
"""

from __future__ import annotations

import argparse

import numpy as np

from ioc.align import align_demonstrations, dtw, dtw_barycenter, timing
from ioc.data.importers import load_pbdlib_letter, shared_data_dir

LETTERS = "ABCDEFGHIJKLM"


def main(argv: list[str] | None = None) -> dict:
    """Runs the demo; returns its summary numbers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one letter, 3 held-out demos")
    parser.add_argument("--plot", action="store_true", help="plot the references of one fold")
    parser.add_argument("--seed", type=int, default=0, help="chooses the held-out demos")
    parser.add_argument("--letter", default=None, help="one letter A-M (default: all; C quick)")
    args = parser.parse_args(argv)

    root = shared_data_dir()
    folder = None if root is None else root / "pbdlib_2Dletters"
    if folder is None or not folder.is_dir():
        print("letters_alignment: no pbdlib_2Dletters folder (set IOC_SHARED_DATA); skipped")
        return {"skipped": True}
    letters = args.letter.upper() if args.letter else ("C" if args.quick else LETTERS)
    rng = np.random.default_rng(args.seed)
    results = {}
    for letter in letters:
        demos = load_pbdlib_letter(folder / f"{letter}.mat")
        folds = np.arange(len(demos))
        if args.quick:
            folds = np.sort(rng.choice(folds, size=3, replace=False))
        scores = {key: [] for key in KEYS}
        for k in folds:
            held = demos[int(k)].q
            others = [d for i, d in enumerate(demos) if i != k]
            for key, value in _fold(held, others).items():
                scores[key].append(value)
        results[letter] = {key: float(np.mean(v)) for key, v in scores.items()}
        results[letter].update(
            demos=len(demos),
            folds=len(folds),
            em_wins=int(np.sum(np.array(scores["dtw_em"]) < np.array(scores["dtw_dba"]))),
            em_wins_uniform=int(
                np.sum(np.array(scores["uniform_em"]) < np.array(scores["uniform_mean"]))
            ),
            roughness_demos=float(np.mean([_roughness(d.q) for d in demos])),
        )

    print("leave-one-out, tablet units: held-out demo vs the reference of the others")
    print("        DTW RMSE (DBA's criterion)     uniform RMSE (the mean's)      log-lik/sample")
    print("letter  EM      DBA     mean  wins   EM      DBA     mean  wins    EM      mean")
    for letter, r in results.items():
        print(
            f"  {letter}   {r['dtw_em']:.4f}  {r['dtw_dba']:.4f}  {r['dtw_mean']:.4f} "
            f"{r['em_wins']:>2}/{r['folds']:<2} {r['uniform_em']:.4f}  {r['uniform_dba']:.4f}  "
            f"{r['uniform_mean']:.4f} {r['em_wins_uniform']:>2}/{r['folds']:<2} "
            f"{r['loglik_em']:7.3f} {r['loglik_mean']:7.3f}"
        )
    summary = {key: float(np.mean([r[key] for r in results.values()])) for key in KEYS}
    print("mean over letters: " + ", ".join(f"{key} {value:.4f}" for key, value in summary.items()))
    if args.plot:
        _plot(load_pbdlib_letter(folder / f"{letters[0]}.mat"))
    return {"letters": results, **summary, "skipped": False}


KEYS = (
    "dtw_em", "dtw_dba", "dtw_mean", "uniform_em", "uniform_dba", "uniform_mean",
    "loglik_em", "loglik_mean", "roughness_em", "roughness_dba",
)  # fmt: skip


def _fold(held, others):
    """The criteria of one held-out demo against the references of the others."""
    result = align_demonstrations(list(others))
    N = held.shape[0]
    intended = _resample(_centre(result), N)
    predicted = _uniform_prediction(result, N)
    barycenter = dtw_barycenter([d.q for d in others])
    mean = np.mean([_resample(d.q, N) for d in others], axis=0)
    residual = np.concatenate([_resample(d.q, N) - mean for d in others])
    return {
        "dtw_em": _dtw_rmse(held, intended),
        "dtw_dba": _dtw_rmse(held, barycenter),
        "dtw_mean": _dtw_rmse(held, mean),
        "uniform_em": _rmse(held, predicted),
        "uniform_dba": _rmse(held, _resample(barycenter, N)),
        "uniform_mean": _rmse(held, mean),
        "loglik_em": _held_out_loglik(result, held),
        "loglik_mean": _gaussian_loglik(held - mean, residual.var(axis=0)),
        "roughness_em": _roughness(predicted),
        "roughness_dba": _roughness(barycenter),
    }


def _centre(result):
    """The intended trajectory plus the demos' mean bias, (H, n): what a new demo follows."""
    steps = np.arange(result.intended.shape[0])
    mean_bias = np.mean(
        [
            np.column_stack([np.interp(steps, tau, b) for b in drift.T])
            for tau, drift in zip(result.alignments, result.drift, strict=True)
        ],
        axis=0,
    )
    return result.intended + mean_bias


def _uniform_prediction(result, N):
    """The predictive mean of a new demo on the uniform clock (N, n) (module docstring).

    Under the model, a new demo is ``p(tau(u)) + b(tau(u)) + e``: its time map is drawn like
    the training ones (their learned maps are the samples), its bias is exchangeable with
    theirs (the demos' mean bias is its expectation: the mean of the drifts, which the
    velocities leave free, is not zero) and the noise has zero mean.
    """
    u = np.linspace(0.0, 1.0, N)
    steps = np.arange(result.intended.shape[0])
    centre = _centre(result)
    reads = []
    for tau in result.alignments:
        # the time indices are whole hidden steps: smoothed over a few samples (a positive
        # kernel keeps them monotone), the map reads the trajectory without stair steps
        smooth = np.convolve(np.pad(tau.astype(float), 3, mode="edge"), np.ones(7) / 7, "valid")
        position = np.interp(u, np.linspace(0.0, 1.0, tau.size), smooth)
        reads.append(np.column_stack([np.interp(position, steps, c) for c in centre.T]))
    return np.mean(reads, axis=0)


def _held_out_loglik(result, held):
    """Log p(held | learned model) per sample at its best time indices and offset.

    The held-out demo's drift about its offset is marginalised per sample (its correlation
    ignored): its variance is that of the training demos' drifts about their offsets, added
    to the observation noise.
    """
    drift_var = np.mean([np.var(b, axis=0) for b in result.drift], axis=0)
    H, var = result.intended.shape[0], result.noise.observation**2 + drift_var
    logd = np.log(result.noise.step_probabilities.mean(axis=0))
    segment = timing.segments(H, logd.shape[0])
    N, offset = held.shape[0], np.zeros(held.shape[1])
    tau = np.rint(np.linspace(0, H - 1, N)).astype(np.int64)
    for _ in range(3):  # alternate the offset and the time indices
        lo = np.zeros(N, dtype=np.int64)
        ll = timing.band_log_likelihoods(held - offset, result.intended, var, lo, H)
        tau = timing.time_index_dp(ll, lo, logd, segment)
        offset = (held - result.intended[tau]).mean(axis=0)
    ll = timing.band_log_likelihoods(held - offset, result.intended, var, tau, 1)[:, 0]
    steps = logd[segment[tau[1:]], np.diff(tau)]
    return float((ll.sum() + steps.sum()) / N - 0.5 * np.sum(np.log(2 * np.pi * var)))


def _gaussian_loglik(residual, var):
    """Mean log-density per sample of residuals (N, n) under N(0, diag(var))."""
    return float(
        np.mean(-0.5 * (residual**2 / var).sum(axis=1) - 0.5 * np.log(2 * np.pi * var).sum())
    )


def _resample(x, N):
    s = np.linspace(0.0, x.shape[0] - 1, N)
    return np.column_stack([np.interp(s, np.arange(x.shape[0]), c) for c in x.T])


def _rmse(a, b):
    """Root mean square distance per sample of two sequences of the same length."""
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def _dtw_rmse(a, b):
    """Root mean square distance per warping-path sample of the DTW match of a and b."""
    path = dtw(a, b, metric="sqeuclidean")
    return float(np.sqrt(path.distance / path.index_a.shape[0]))


def _roughness(x):
    """RMS second difference per sample of a sequence (N, n)."""
    return float(np.sqrt(np.mean(np.sum(np.diff(x, n=2, axis=0) ** 2, axis=1))))


def _plot(demos):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    result = align_demonstrations(list(demos[1:]))
    intended = result.intended
    barycenter = dtw_barycenter([d.q for d in demos[1:]])
    fig, ax = plt.subplots(figsize=(5, 5))
    for demo in demos[1:]:
        ax.plot(*demo.q.T, color="0.8", lw=0.8)
    ax.plot(*demos[0].q.T, "k--", lw=1.2, label=f"held out ({demos[0].name})")
    ax.plot(*intended.T, "C0", lw=2, label="EM intended")
    ax.plot(*barycenter.T, "C1", lw=2, label="DBA barycenter")
    ax.set_aspect("equal")
    ax.legend()
    fig.savefig("letters_alignment.png", dpi=120)
    print("saved letters_alignment.png")


if __name__ == "__main__":
    main()
