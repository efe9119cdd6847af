from __future__ import annotations

import numpy as np
import pytest

from ioc.align import dtw, dtw_barycenter
from ioc.errors import ShapeError


def test_dtw_repeated_samples_cost_nothing():
    alignment = dtw([0.0, 1.0, 2.0], [0.0, 0.0, 1.0, 2.0, 2.0])
    assert alignment.distance == 0.0
    np.testing.assert_array_equal(alignment.index_a, [0, 0, 1, 2, 2])
    np.testing.assert_array_equal(alignment.index_b, [0, 1, 2, 3, 4])


def test_dtw_known_nonzero_path_and_distance():
    # local costs |a_i - b_j| = [[0, 1, 3], [3, 2, 0]]: the cheapest path is (0,0) (0,1) (1,2)
    alignment = dtw([0.0, 3.0], [0.0, 1.0, 3.0])
    assert alignment.distance == pytest.approx(1.0)
    np.testing.assert_array_equal(alignment.index_a, [0, 0, 1])
    np.testing.assert_array_equal(alignment.index_b, [0, 1, 2])
    squared = dtw([0.0, 3.0], [0.0, 1.0, 3.0], metric="sqeuclidean")
    assert squared.distance == pytest.approx(1.0)


def test_dtw_multivariate_matches_brute_force(rng):
    a, b = rng.standard_normal((6, 2)), rng.standard_normal((5, 2))
    cost = np.linalg.norm(a[:, None] - b[None], axis=2)
    D = np.full((7, 6), np.inf)
    D[0, 0] = 0.0
    for i in range(1, 7):
        for j in range(1, 6):
            D[i, j] = cost[i - 1, j - 1] + min(D[i - 1, j], D[i, j - 1], D[i - 1, j - 1])
    alignment = dtw(a, b)
    assert alignment.distance == pytest.approx(D[-1, -1])
    path_cost = cost[alignment.index_a, alignment.index_b].sum()
    assert path_cost == pytest.approx(alignment.distance)
    assert np.all(np.diff(alignment.index_a) >= 0) and np.all(np.diff(alignment.index_b) >= 0)


def test_dtw_window_is_respected():
    a = np.r_[np.zeros(6), np.arange(1.0, 9.0)]
    b = np.r_[np.arange(0.0, 9.0), np.full(5, 8.0)]
    free = dtw(a, b)
    banded = dtw(a, b, window=2)
    assert free.distance == pytest.approx(0.0)
    assert np.all(np.abs(banded.index_a - banded.index_b) <= 2)
    assert banded.distance > free.distance + 1.0


def test_dtw_window_on_unequal_lengths_measures_the_longer_sequence():
    a, b = np.linspace(0, 1, 5), np.linspace(0, 1, 13)
    alignment = dtw(a, b, window=2)
    assert np.all(np.abs(alignment.index_b - 3 * alignment.index_a) <= 2)
    with pytest.raises(ValueError, match="window"):
        dtw(a, b, window=0)


def test_dtw_rejects_bad_inputs():
    with pytest.raises(ShapeError, match="expected"):
        dtw(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        dtw([0.0, np.nan], [0.0, 1.0])
    with pytest.raises(ValueError, match="metric"):
        dtw([0.0], [1.0], metric="cosine")


def test_dba_of_warped_copies_recovers_the_shape():
    s = np.linspace(0, 1, 40)
    base = np.sin(2 * np.pi * s)
    warped = [np.sin(2 * np.pi * s**p) for p in (0.8, 1.0, 1.25)]
    average = dtw_barycenter(warped)
    assert average.shape == (40,)
    assert dtw(average, base).distance < dtw(np.mean(warped, axis=0), base).distance
    np.testing.assert_allclose(dtw_barycenter([base, base]), base)
