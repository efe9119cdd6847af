from __future__ import annotations

import numpy as np
import pytest

from ioc.align.synthetic import paced_demonstrations
from ioc.spaces import EuclideanSpace


class PointSpace(EuclideanSpace):
    """A 2-D position-velocity space with the nq / nv split of the multibody spaces."""

    nq = nv = 2

    def __init__(self):
        super().__init__(4)


def intended(M=401, dt=0.01):
    s = np.linspace(0, 1, M)
    q = np.column_stack([np.sin(2 * np.pi * s), np.cos(2 * np.pi * s)])
    v = np.gradient(q, dt, axis=0)
    return np.hstack([q, v])


def test_paced_demos_have_varied_durations_and_biases_not_zero_mean():
    xs = intended()
    demos = paced_demonstrations(PointSpace(), xs, 0.01, np.random.default_rng(0), n_demos=8)
    lengths = np.array([d.K for d in demos])
    nominal = (xs.shape[0] - 1) * 0.01 / 0.02 + 1
    assert np.all((lengths > 0.74 * nominal) & (lengths < 1.26 * nominal))
    assert lengths.std() > 0.05 * nominal  # durations differ
    for d in demos:
        assert d.q.shape == (d.K, 2) and d.v.shape == (d.K, 2)
        assert d.phase[0] == 0.0 and d.phase[-1] == 1.0 and np.all(np.diff(d.phase) >= 0)
    # the biases are offsets plus drift, their mean over the demos is not zero
    mean_offset = np.mean([d.bias[0] for d in demos], axis=0)
    assert np.abs(mean_offset).max() > 1e-3
    # velocities are scaled by the local rate: the ratio of observed to intended speed varies
    rates = [
        np.median(np.linalg.norm(d.v, axis=1)) / np.median(np.linalg.norm(xs[:, 2:], axis=1))
        for d in demos
    ]
    assert np.ptp(rates) > 0.1


def test_pause_and_outlier_variants_change_demo_zero_only():
    xs = intended()
    space = PointSpace()
    paused = paced_demonstrations(space, xs, 0.01, np.random.default_rng(1), pause=0.1)
    plain = paced_demonstrations(space, xs, 0.01, np.random.default_rng(1))
    held = np.flatnonzero(np.diff(paused[0].phase) == 0)
    assert held.size == pytest.approx(0.1 * plain[0].K, abs=2)
    assert np.all(np.diff(held) == 1)  # one contiguous run
    assert not any(np.any(np.diff(d.phase) == 0) for d in paused[1:])
    burst = paced_demonstrations(
        space, xs, 0.01, np.random.default_rng(1), noise=0.0, drift=0.0, offset=0.0, outliers=0.05
    )
    clean = paced_demonstrations(
        space, xs, 0.01, np.random.default_rng(1), noise=0.0, drift=0.0, offset=0.0
    )
    far = np.linalg.norm(burst[0].q - clean[0].q, axis=1) > 1e-9
    assert far.sum() == pytest.approx(0.05 * burst[0].K, abs=1)
    with pytest.raises(ValueError, match="fractions"):
        paced_demonstrations(space, xs, 0.01, np.random.default_rng(1), pause=0.7)
