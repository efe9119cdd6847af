"""Cost-free imitation baselines: retargeting, DMPs (Ijspeert 2013) and ProMPs (Paraschos 2013)."""

from __future__ import annotations

import numpy as np
import pytest

from ioc.errors import ShapeError, ValidationError
from ioc.learn import DMP, ProMP, anchor, shift, similarity
from ioc.learn.primitives import minimum_jerk

T = 40
PHASE = np.linspace(0.0, 1.0, T + 1)
SIGMA = minimum_jerk(T)[:, None]
BUMP = np.sin(np.pi * PHASE)[:, None] ** 2  # starts and ends at rest


def reach(start, goal, lateral=0.0):
    """A minimum-jerk reach from rest to rest with a lateral bump of the given height (y)."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    return start + SIGMA * (goal - start) + lateral * BUMP * np.array([0.0, 1.0, 0.0])


def test_retargeted_paths_start_and_end_where_asked(rng):
    path = reach([0.0, 0.0, 0.0], [1.0, 0.0, 0.5], lateral=0.3)
    start, goal = rng.standard_normal(3), rng.standard_normal(3)
    np.testing.assert_allclose(shift(path, start)[0], start)
    for moved in (anchor(path, start, goal), similarity(path, start, goal)):
        np.testing.assert_allclose(moved[[0, -1]], [start, goal], atol=1e-12)
    np.testing.assert_allclose(anchor(path, path[0], path[-1]), path)


def test_similarity_keeps_the_shape_up_to_scale(rng):
    path = reach([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], lateral=0.3)
    start, goal = rng.standard_normal(3), rng.standard_normal(3)
    moved = similarity(path, start, goal)
    scale = np.linalg.norm(goal - start)
    distances = np.linalg.norm(path[:, None] - path[None], axis=2)
    np.testing.assert_allclose(np.linalg.norm(moved[:, None] - moved[None], axis=2),
                               scale * distances, atol=1e-12)  # fmt: skip
    flipped = similarity(path, np.zeros(3), np.array([-1.0, 0.0, 0.0]))  # half a turn
    np.testing.assert_allclose(flipped[[0, -1]], [[0, 0, 0], [-1, 0, 0]], atol=1e-12)
    planar = similarity(path[:, :2], np.zeros(2), np.array([0.0, 2.0]))  # a quarter turn
    np.testing.assert_allclose(planar[T // 2], [-0.6, 1.0], atol=1e-12)


def test_dmp_reproduces_its_demonstration_and_scales_to_new_goals():
    dt = 0.1
    demos = [reach([0.0, 0.0, 0.0], [1.0, 0.5, -0.5], lateral=0.2)]
    model = DMP(n_basis=50).fit(demos, dt)
    assert model.weights.shape == (3, 50) and model.tau == pytest.approx(T * dt)
    # Locally weighted regression is a local fit: the error shrinks with more basis functions.
    np.testing.assert_allclose(model.rollout(demos[0][0], demos[0][-1]), demos[0], atol=0.015)
    # eq. 2.3 scales the forcing term with g - y0: a reach twice as long keeps its shape.
    far = model.rollout(np.zeros(3), [2.0, 1.0, -1.0])
    np.testing.assert_allclose(far, 2.0 * demos[0], atol=0.03)


def test_dmp_fitted_to_several_demos_averages_their_forcing_terms():
    demos = [reach([0.0, 0.0, 0.0], [1.0, 1.0, 0.0], lateral=h) for h in (0.1, 0.3)]
    rollout = DMP(n_basis=50).fit(demos, 0.1).rollout(np.zeros(3), [1.0, 1.0, 0.0])
    np.testing.assert_allclose(rollout, reach(np.zeros(3), [1.0, 1.0, 0.0], 0.2), atol=0.02)


def test_promp_conditioning_passes_through_the_points_and_uses_the_correlations(rng):
    # Demonstrations whose bump grows with their start: conditioning on a new start must
    # predict the matching bump, which the mean demonstration lacks.
    starts = rng.uniform(-0.5, 0.5, size=8)
    demos = [reach([0.0, s, 0.0], [1.0, 0.0, 0.0], lateral=0.5 * s) for s in starts]
    model = ProMP(n_basis=15, prior=1e-6).fit(demos)
    new = reach([0.0, 0.8, 0.0], [1.0, 0.0, 0.0], lateral=0.4)
    conditioned = model.condition([0, T], new[[0, -1]])
    path = conditioned.path()
    # Every demonstration ends at y = 0: its weight variance there is the floor, 1e-6 of the
    # mean, and the observation noise (1e-10) leaves an error of that ratio times the offset.
    np.testing.assert_allclose(path[[0, -1]], new[[0, -1]], atol=1e-5)
    assert np.abs(path - new).max() < 0.01
    assert np.abs(anchor(np.mean(demos, axis=0), new[0], new[-1]) - new).max() > 0.1
    assert np.trace(conditioned.cov) < np.trace(model.cov)


def test_promp_of_one_demonstration_is_regularised(rng):
    demo = reach([0.0, 0.0, 0.0], [1.0, 0.5, 0.0], lateral=0.2)
    model = ProMP().fit([demo])
    assert np.all(np.linalg.eigvalsh(model.cov) > 0)
    np.testing.assert_allclose(model.path(), demo, atol=0.01)
    moved = model.condition([0, T], [[0.1, 0.0, 0.0], [1.0, 0.6, 0.0]]).path()
    np.testing.assert_allclose(moved[[0, -1]], [[0.1, 0, 0], [1.0, 0.6, 0]], atol=1e-6)


def test_primitives_validate_their_inputs():
    demo = reach([0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="one shape"):
        ProMP().fit([demo, demo[:-1]])
    with pytest.raises(ShapeError, match="empty"):
        DMP().fit([], 0.1)
    with pytest.raises(ValidationError, match="positive"):
        DMP().fit([demo], 0.0)
    with pytest.raises(ShapeError, match=r"start has shape \(2,\)"):
        anchor(demo, np.zeros(2), np.zeros(3))
    with pytest.raises(ShapeError, match="points has shape"):
        ProMP().fit([demo]).condition([0, T], np.zeros((2, 2)))
