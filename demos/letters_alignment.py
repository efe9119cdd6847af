"""Align real handwritten letters with EM and compare with the DTW-barycenter baseline.

The PbDlib 2Dletters set (GPL-3.0, read at run time from the shared data folder, never shipped
with ``ioc``) holds 10-16 human demonstrations of each capital letter A-M, as 2-D point-mass
positions and velocities (200 samples of 0.01 s). For each held-out demonstration, the others
are aligned two ways: the EM alignment of Coates, Abbeel & Ng (``align_demonstrations``, whose
intended trajectory is resampled to the demos' 200 samples so both references have the same
resolution) and the DTW barycenter average (``dtw_barycenter``); the sample-wise mean of the
others is a third, naive reference. The leave-one-out error is the RMSE per warping-path sample
of the DTW match of the held-out demo to each reference, in tablet units; lower means the
reference predicts an unseen repetition better. DBA minimises exactly this DTW criterion over
the training demos, so the comparison favours it; it also gives a jagged average, which the
roughness (RMS second difference per sample of a reference, tablet units) shows.

    python demos/letters_alignment.py [--quick] [--plot] [--seed S] [--letter C]
"""

from __future__ import annotations

import argparse

import numpy as np

from ioc.align import align_demonstrations, dtw, dtw_barycenter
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
        em, dba, mean, rough_em, rough_dba = [], [], [], [], []
        for k in folds:
            held = demos[int(k)].q
            others = [d for i, d in enumerate(demos) if i != k]
            intended, barycenter = _references(others)
            em.append(_dtw_rmse(held, intended))
            dba.append(_dtw_rmse(held, barycenter))
            mean.append(_dtw_rmse(held, np.mean([d.q for d in others], axis=0)))
            rough_em.append(_roughness(intended))
            rough_dba.append(_roughness(barycenter))
        results[letter] = {
            "demos": len(demos),
            "folds": len(folds),
            "em": float(np.mean(em)),
            "dba": float(np.mean(dba)),
            "mean": float(np.mean(mean)),
            "em_wins": int(np.sum(np.array(em) < np.array(dba))),
            "roughness_em": float(np.mean(rough_em)),
            "roughness_dba": float(np.mean(rough_dba)),
            "roughness_demos": float(np.mean([_roughness(d.q) for d in demos])),
        }

    print("leave-one-out DTW RMSE (tablet units): held-out demo vs reference of the others")
    print("letter  demos  folds  EM intended  DBA barycenter  sample mean  EM better than DBA")
    for letter, r in results.items():
        print(
            f"  {letter}     {r['demos']:>3}    {r['folds']:>3}   {r['em']:10.4f}  {r['dba']:14.4f}"
            f"  {r['mean']:11.4f}  {r['em_wins']}/{r['folds']}"
        )
    em_mean, dba_mean, naive = (
        float(np.mean([r[key] for r in results.values()])) for key in ("em", "dba", "mean")
    )
    print(f"mean over letters: EM {em_mean:.4f}, DBA {dba_mean:.4f}, sample mean {naive:.4f}")
    rough = {
        key: float(np.mean([r[f"roughness_{key}"] for r in results.values()]))
        for key in ("em", "dba", "demos")
    }
    print(f"roughness: EM {rough['em']:.4f}, DBA {rough['dba']:.4f}, demos {rough['demos']:.4f}")
    if args.plot:
        _plot(load_pbdlib_letter(folder / f"{letters[0]}.mat"))
    return {
        "letters": results,
        "em": em_mean,
        "dba": dba_mean,
        "mean": naive,
        "roughness_em": rough["em"],
        "roughness_dba": rough["dba"],
        "skipped": False,
    }


def _references(demos):
    """The EM intended trajectory (resampled to the demos' length) and the DBA barycenter."""
    aligned = align_demonstrations(list(demos), max_iter=20)
    N = demos[0].K
    s = np.linspace(0.0, aligned.intended.shape[0] - 1, N)
    index = np.arange(aligned.intended.shape[0])
    intended = np.column_stack([np.interp(s, index, c) for c in aligned.intended.T])
    return intended, dtw_barycenter([d.q for d in demos])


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

    intended, barycenter = _references(demos[1:])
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
