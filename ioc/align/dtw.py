"""Dynamic time warping and DTW barycenter averaging (the baselines of the alignment).

Notation: two sequences ``a`` (n, m) and ``b`` (p, m) (a 1-D input is one feature per sample). A
warping path is a sequence of index pairs ``(i_l, j_l)`` from ``(0, 0)`` to ``(n - 1, p - 1)``
whose steps are ``(1, 0)``, ``(0, 1)`` or ``(1, 1)``. :func:`dtw` returns the path minimising the
sum of the local distances ``d(a[i_l], b[j_l])`` along it (Sakoe & Chiba 1978), optionally inside a
Sakoe-Chiba band, and :func:`dtw_barycenter` the DTW barycenter average of several sequences
(Petitjean, Ketterlin & Gancarski 2011, "DBA").

The band: cell ``(i, j)`` is allowed when its distance to the diagonal from ``(0, 0)`` to
``(n - 1, p - 1)``, measured in samples of the longer sequence, is at most ``window``: for
``p >= n``, ``|j - i (p - 1) / (n - 1)| <= window`` (for ``n == p``, the usual
``|i - j| <= window``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from ioc.errors import NonFiniteError, ShapeError
from ioc.types import Array

_METRICS = ("euclidean", "sqeuclidean", "cityblock")


@dataclass(frozen=True)
class Alignment:
    """A DTW warping path and its cost."""

    index_a: npt.NDArray[np.int64]
    """Indices into ``a`` along the path, shape (L,), non-decreasing from 0 to n - 1."""
    index_b: npt.NDArray[np.int64]
    """Indices into ``b`` along the path, shape (L,), non-decreasing from 0 to p - 1."""
    distance: float
    """Sum of the local distances along the path."""

    def __repr__(self) -> str:
        return f"Alignment(length={self.index_a.shape[0]}, distance={self.distance:.6g})"


def dtw(
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    *,
    metric: str = "euclidean",
    window: int | None = None,
) -> Alignment:
    """Aligns two sequences by dynamic time warping.

    Args:
        a: First sequence, shape (n,) or (n, m).
        b: Second sequence, shape (p,) or (p, m).
        metric: Local distance: ``"euclidean"`` (``|a_i - b_j|``), ``"sqeuclidean"``
            (``|a_i - b_j|^2``) or ``"cityblock"`` (sum of absolute differences).
        window: Sakoe-Chiba half-width in samples of the longer sequence (see the module
            docstring), or None for no band.

    Returns:
        The optimal warping path and its total distance.

    Raises:
        ShapeError: If the sequences are not 1-D/2-D, are empty or have different widths.
        NonFiniteError: If they hold NaN or infinite values.
        ValueError: If the metric is unknown or the band leaves no path between the corners.
    """
    a = _as_sequence(a, "a")
    b = _as_sequence(b, "b")
    if a.shape[1] != b.shape[1]:
        raise ShapeError(
            f"b has shape {b.shape}; expected (p, m) with m = {a.shape[1]} columns as a"
        )
    cost = _local_costs(a, b, metric)
    band = _band_mask(a.shape[0], b.shape[0], window)
    total, index_a, index_b = _dtw_path(cost, band)
    if not np.isfinite(total):
        raise ValueError(
            f"window = {window} leaves no warping path between sequences of lengths "
            f"{a.shape[0]} and {b.shape[0]}; widen it"
        )
    return Alignment(index_a, index_b, float(total))


def dtw_barycenter(
    sequences: Sequence[npt.ArrayLike],
    *,
    max_iter: int = 30,
    init: npt.ArrayLike | None = None,
    tol: float = 1e-10,
) -> Array:
    """Averages sequences by DTW barycenter averaging (Petitjean et al. 2011, Algorithm DBA).

    Each iteration aligns every sequence to the current average by :func:`dtw` (squared
    Euclidean local cost) and replaces each sample of the average by the mean of the samples
    matched to it; this never increases the sum of squared DTW costs.

    Args:
        sequences: Sequences of shapes (n_k, m) (or (n_k,)), with the same m.
        max_iter: Maximum number of refinement iterations.
        init: Initial average (L, m); None uses the medoid, the sequence with the smallest sum of
            squared DTW costs to the others (its length sets L).
        tol: Stop when the relative decrease of the total cost is below this.

    Returns:
        The average sequence, shape (L, m) (or (L,) for 1-D inputs).

    Raises:
        ShapeError: If there are no sequences or their widths differ.
    """
    if len(sequences) == 0:
        raise ShapeError("sequences is empty; expected at least one sequence")
    one_d = np.ndim(sequences[0]) == 1
    seqs = [_as_sequence(s, f"sequences[{k}]") for k, s in enumerate(sequences)]
    m = seqs[0].shape[1]
    for k, s in enumerate(seqs):
        if s.shape[1] != m:
            raise ShapeError(
                f"sequences[{k}] has shape {s.shape}; expected (n_k, m) with m = {m} as "
                "sequences[0]"
            )
    if init is None:
        costs = np.zeros((len(seqs), len(seqs)))
        for k in range(len(seqs)):
            for l_ in range(k + 1, len(seqs)):
                costs[k, l_] = costs[l_, k] = dtw(seqs[k], seqs[l_], metric="sqeuclidean").distance
        average = seqs[int(costs.sum(axis=1).argmin())].copy()
    else:
        average = _as_sequence(init, "init").copy()
        if average.shape[1] != m:
            raise ShapeError(f"init has shape {average.shape}; expected (L, m) with m = {m}")
    previous = np.inf
    for _ in range(max_iter):
        sums = np.zeros_like(average)
        counts = np.zeros(average.shape[0])
        total = 0.0
        for s in seqs:
            path = dtw(average, s, metric="sqeuclidean")
            np.add.at(sums, path.index_a, s[path.index_b])
            np.add.at(counts, path.index_a, 1.0)
            total += path.distance
        average = sums / counts[:, None]
        if previous - total <= tol * max(total, 1e-300):
            break
        previous = total
    return average[:, 0] if one_d else average


def _as_sequence(value: npt.ArrayLike, name: str) -> Array:
    array = np.array(value, dtype=float)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2 or array.shape[0] == 0:
        raise ShapeError(f"{name} has shape {np.shape(value)}; expected (n,) or (n, m) with n >= 1")
    if not np.all(np.isfinite(array)):
        rows = np.unique(np.nonzero(~np.isfinite(array))[0])
        raise NonFiniteError(f"{name} has non-finite entries in rows {rows}")
    return array


def _local_costs(a: Array, b: Array, metric: str) -> Array:
    diff = a[:, None, :] - b[None, :, :]
    if metric == "euclidean":
        return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    if metric == "sqeuclidean":
        return np.einsum("ijk,ijk->ij", diff, diff)
    if metric == "cityblock":
        return np.abs(diff).sum(axis=2)
    raise ValueError(f"metric must be one of {_METRICS}; got {metric!r}")


def _band_mask(n: int, p: int, window: int | None) -> npt.NDArray[np.bool_]:
    if window is None:
        return np.ones((n, p), dtype=bool)
    if int(window) != window or window < 0:
        raise ValueError(f"window must be a non-negative integer or None; got {window!r}")
    i = np.arange(n)[:, None]
    j = np.arange(p)[None, :]
    scale = max(n - 1, p - 1, 1)
    # distance to the diagonal, in samples of the longer sequence
    mask = np.abs(i * (p - 1) - j * (n - 1)) <= window * scale + 1e-9
    mask[0, 0] = mask[-1, -1] = True
    return mask


@numba.njit(cache=True)
def _dtw_path(cost, band):
    """Accumulated cost D[i, j] = cost[i, j] + min(D[i-1, j], D[i, j-1], D[i-1, j-1]); backtrack."""
    n, p = cost.shape
    D = np.full((n, p), np.inf)
    for i in range(n):
        for j in range(p):
            if not band[i, j]:
                continue
            if i == 0 and j == 0:
                D[i, j] = cost[i, j]
                continue
            best = np.inf
            if i > 0 and D[i - 1, j] < best:
                best = D[i - 1, j]
            if j > 0 and D[i, j - 1] < best:
                best = D[i, j - 1]
            if i > 0 and j > 0 and D[i - 1, j - 1] < best:
                best = D[i - 1, j - 1]
            D[i, j] = cost[i, j] + best
    if not D[n - 1, p - 1] < np.inf:
        return np.inf, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    ia = np.empty(n + p, dtype=np.int64)
    ib = np.empty(n + p, dtype=np.int64)
    i, j = n - 1, p - 1
    ia[0], ib[0] = i, j
    L = 1
    while i > 0 or j > 0:
        # prefer the diagonal on ties: the shortest optimal path
        if i > 0 and j > 0:
            di, dj, best = 1, 1, D[i - 1, j - 1]
        elif i > 0:
            di, dj, best = 1, 0, D[i - 1, j]
        else:
            di, dj, best = 0, 1, D[i, j - 1]
        if i > 0 and D[i - 1, j] < best:
            di, dj, best = 1, 0, D[i - 1, j]
        if j > 0 and D[i, j - 1] < best:
            di, dj, best = 0, 1, D[i, j - 1]
        i -= di
        j -= dj
        ia[L], ib[L] = i, j
        L += 1
    return D[n - 1, p - 1], ia[:L][::-1].copy(), ib[:L][::-1].copy()
