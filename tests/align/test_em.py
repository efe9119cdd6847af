from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ioc import Status
from ioc.align import AlignPriors, align_demonstrations, dtw, dtw_barycenter, timing
from ioc.errors import NonFiniteError, NotConvergedError, ShapeError


def loop(s):
    """A smooth closed-ish 2-D loop, s in [0, 1]."""
    a = 2 * np.pi * s
    return np.column_stack([np.sin(a) + 0.3 * np.sin(2 * a), np.cos(a) - 1.0 + 0.2 * s])


def warp(rng, N):
    """A monotone time map u -> s on [0, 1] sampled at N points, local speed within 0.7-1.4x."""
    u = np.linspace(0.0, 1.0, N)
    speed = 1.05 + 0.33 * np.sin(2 * np.pi * (rng.uniform(0.7, 1.6) * u + rng.uniform()))
    s = np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))]
    return s / s[-1]


def make_demos(rng, K=4, noise=0.0, biases=None):
    demos, maps = [], []
    for k in range(K):
        s = warp(rng, int(rng.integers(80, 115)))
        y = loop(s) + noise * rng.standard_normal((s.size, 2))
        if biases is not None:
            y = y + biases[k]
        demos.append(y)
        maps.append(s)
    return demos, maps


def pairwise_time_errors(alignments, maps):
    """|estimated - true| fractional sample index of demo l matched to each sample of demo k."""
    errors = []
    for k, (tau_k, s_k) in enumerate(zip(alignments, maps, strict=True)):
        for l_, (tau_l, s_l) in enumerate(zip(alignments, maps, strict=True)):
            if k != l_:
                index = np.arange(s_l.size)
                errors.append(np.abs(np.interp(tau_k, tau_l, index) - np.interp(s_k, s_l, index)))
    return np.concatenate(errors)


def retimed_rmse(estimate, truth):
    path = dtw(estimate, truth)
    return float(np.sqrt(np.mean(np.sum((estimate[path.index_a] - truth[path.index_b]) ** 2, 1))))


def naive_average(demos, H):
    grid = np.linspace(0, 1, H)
    return np.mean(
        [
            np.column_stack([np.interp(grid, np.linspace(0, 1, len(d)), c) for c in d.T])
            for d in demos
        ],
        axis=0,
    )


def test_time_indices_recovered_within_one_sample_on_noise_free_warps():
    rng = np.random.default_rng(3)
    demos, maps = make_demos(rng, K=4)
    result = align_demonstrations(demos, max_iter=30)
    errors = pairwise_time_errors(result.alignments, maps)
    assert errors.max() <= 1.0, f"worst pairwise time error {errors.max():.3f} samples"
    for tau, demo in zip(result.alignments, demos, strict=True):
        assert tau.shape == (len(demo),) and tau[0] == 0 and tau[-1] == result.intended.shape[0] - 1
        assert set(np.diff(tau)) <= {0, 1, 2, 3, 4}
    assert retimed_rmse(result.intended, loop(np.linspace(0, 1, 2000))) < 0.02


def test_objective_history_is_non_decreasing():
    rng = np.random.default_rng(4)
    demos, _ = make_demos(rng, K=5, noise=0.02)
    result = align_demonstrations(demos, max_iter=25)
    objectives = np.array([info.objective for info in result.history])
    assert len(objectives) >= 3
    assert np.all(np.diff(objectives) >= 0.0), objectives
    assert [info.iteration for info in result.history] == sorted(
        {info.iteration for info in result.history}
    )
    assert result.status in (Status.CONVERGED, Status.MAX_ITER)
    assert "AlignResult(status=" in repr(result)


def test_constant_biases_recovered_relative_to_their_mean():
    # the biases are identifiable only up to a common offset: the estimate has zero mean over
    # the demos, so it is compared with the true biases minus their mean
    rng = np.random.default_rng(5)
    biases = np.array([[0.2, -0.1], [-0.15, 0.05], [0.05, 0.2], [0.1, -0.25]])
    demos, _ = make_demos(rng, K=4, biases=biases)
    result = align_demonstrations(demos, max_iter=30)
    expected = biases - biases.mean(axis=0)
    for k, drift in enumerate(result.drift):
        assert drift.shape == demos[k].shape
        np.testing.assert_allclose(drift, np.broadcast_to(expected[k], drift.shape), atol=0.02)
    truth = loop(np.linspace(0, 1, 2000)) + biases.mean(axis=0)
    assert retimed_rmse(result.intended, truth) < 0.02


def test_intended_trajectory_beats_naive_average_and_dba_on_noisy_warps():
    rng = np.random.default_rng(6)
    demos, _ = make_demos(rng, K=5, noise=0.03)
    result = align_demonstrations(demos, max_iter=30)
    truth = loop(np.linspace(0, 1, 2000))
    H = result.intended.shape[0]
    ours = retimed_rmse(result.intended, truth)
    naive = retimed_rmse(naive_average(demos, H), truth)
    dba = retimed_rmse(dtw_barycenter(demos), truth)
    assert ours < naive and ours < dba, (ours, naive, dba)
    assert result.noise.observation == pytest.approx([0.03, 0.03], rel=0.3)


def test_demonstration_objects_with_velocities_and_priors():
    rng = np.random.default_rng(7)
    demos, _ = make_demos(rng, K=3)
    objects = []
    for k, q in enumerate(demos):
        t = 0.01 * np.arange(len(q))
        objects.append(SimpleNamespace(name=f"d{k}", t=t, q=q, v=np.gradient(q, t, axis=0)))
    priors = AlignPriors(start=loop(np.zeros(1))[0], end=loop(np.ones(1))[0], std=1e-4)
    result = align_demonstrations(objects, priors=priors, max_iter=15)
    assert result.noise.velocity_observation is not None
    np.testing.assert_allclose(result.intended[0], priors.start, atol=1e-3)
    np.testing.assert_allclose(result.intended[-1], priors.end, atol=1e-3)
    assert result.times[-1] == pytest.approx(np.mean([o.t[-1] for o in objects]))


def test_bad_inputs_are_rejected_with_the_demo_named():
    rng = np.random.default_rng(8)
    demos, _ = make_demos(rng, K=3)
    with pytest.raises(ValueError, match="at least two"):
        align_demonstrations(demos[:1])
    with pytest.raises(ShapeError, match="demo 2 has shape .* expected"):
        align_demonstrations([demos[0], demos[1], np.zeros((90, 3))])
    bad = demos[1].copy()
    bad[10, 1] = np.nan
    with pytest.raises(NonFiniteError, match="demo 1"):
        align_demonstrations([demos[0], bad])
    t = np.arange(len(demos[1])) * 0.01
    t[5] = t[4]
    objects = [
        SimpleNamespace(name="a", t=0.01 * np.arange(len(demos[0])), q=demos[0], v=None),
        SimpleNamespace(name="b", t=t, q=demos[1], v=None),
    ]
    with pytest.raises(ValueError, match="demo 1 \\('b'\\).*not strictly increasing"):
        align_demonstrations(objects)
    with pytest.raises(ValueError, match="no horizon fits"):
        align_demonstrations([demos[0], demos[0][::12]])
    with pytest.raises(TypeError, match="must be an ioc Dynamics"):
        align_demonstrations(demos, dynamics=object())


def test_callback_sees_every_accepted_iteration():
    demos, _ = make_demos(np.random.default_rng(7), K=3, noise=0.01)
    seen = []
    result = align_demonstrations(demos, max_iter=4, callback=seen.append)
    assert seen == list(result.history[1:])
    assert [info.iteration for info in seen] == list(range(1, len(seen) + 1))


def test_callback_raising_stop_iteration_stops_the_run():
    demos, _ = make_demos(np.random.default_rng(7), K=3, noise=0.01)
    seen = []

    def stop_after_two(info):
        seen.append(info)
        if len(seen) == 2:
            raise StopIteration

    result = align_demonstrations(demos, max_iter=10, callback=stop_after_two)
    assert result.status is Status.STOPPED_BY_CALLBACK and not result.success
    assert result.iterations == 2 and seen == list(result.history[1:])
    with pytest.raises(NotConvergedError, match="stopped by callback"):
        result.raise_for_status()


def test_known_start_and_end_pin_the_mean_bias():
    # every demo is offset by the same amount: without priors the offset stays in the intended
    # trajectory (it cannot be told apart); with the true start and end it goes to the biases
    rng = np.random.default_rng(11)
    common = np.array([0.15, -0.1])
    own = 0.05 * rng.standard_normal((4, 2))
    demos, _ = make_demos(rng, K=4, noise=0.005, biases=common + own)
    truth = loop(np.linspace(0, 1, 2000))
    free = align_demonstrations(demos)
    pinned = align_demonstrations(demos, priors=AlignPriors(start=truth[0], end=truth[-1]))
    assert retimed_rmse(free.intended, truth + common + own.mean(axis=0)) < 0.02
    assert retimed_rmse(pinned.intended, truth) < 0.02
    assert retimed_rmse(free.intended, truth) > 0.1
    for drift, b in zip(pinned.drift, common + own, strict=True):
        np.testing.assert_allclose(drift.mean(axis=0), b, atol=0.02)


def test_a_pause_is_aligned_with_steps_of_zero():
    rng = np.random.default_rng(12)
    demos, maps = make_demos(rng, K=4, noise=0.002)
    s, at = maps[0], 40
    maps[0] = np.concatenate([s[:at], np.full(12, s[at]), s[at:]])
    demos[0] = loop(maps[0]) + 0.002 * rng.standard_normal((maps[0].size, 2))
    result = align_demonstrations(demos)
    assert result.success
    tau = result.alignments[0]
    still = np.flatnonzero(np.diff(tau) == 0)
    assert np.sum((still >= at - 2) & (still < at + 13)) >= 9  # the pause, at its place
    errors = pairwise_time_errors(result.alignments, maps)
    assert np.median(errors) < 1.0


def test_long_demos_are_aligned_coarse_to_fine():
    rng = np.random.default_rng(13)
    demos, maps = [], []
    for _ in range(3):
        s = warp(rng, int(rng.integers(900, 1100)))
        demos.append(loop(s) + 0.005 * rng.standard_normal((s.size, 2)))
        maps.append(s)
    result = align_demonstrations(demos)
    assert result.intended.shape[0] == round(2 * np.mean([len(d) for d in demos]))
    errors = pairwise_time_errors(result.alignments, maps)
    assert np.median(errors) < 2.0, np.median(errors)
    assert retimed_rmse(result.intended, loop(np.linspace(0, 1, 4000))) < 0.01


def loop_rate(s):
    """d loop / ds."""
    a = 2 * np.pi * s
    return np.column_stack(
        [2 * np.pi * (np.cos(a) + 0.6 * np.cos(2 * a)), -2 * np.pi * np.sin(a) + 0.2]
    )


def test_velocities_in_demo_time_remove_a_common_drift():
    # every demo drifts by the same ramp, which its positions alone cannot tell from the intended
    # motion; its velocities (in its own time: the warp rate scales them) see no drift
    rng = np.random.default_rng(14)
    demos, maps = make_demos(rng, K=4, noise=0.005)
    ramp = np.array([0.12, -0.08])
    objects = []
    for k, (q, s) in enumerate(zip(demos, maps, strict=True)):
        t = 0.01 * np.arange(len(q))
        v = loop_rate(s) * np.gradient(s, t)[:, None] + 0.1 * rng.standard_normal(q.shape)
        objects.append(SimpleNamespace(name=f"d{k}", t=t, q=q + s[:, None] * ramp, v=v))
    truth = loop(np.linspace(0, 1, 2000))
    positions = align_demonstrations([o.q for o in objects])
    both = align_demonstrations(objects)
    assert retimed_rmse(positions.intended, truth) > 0.04  # the ramp, 0.07 on average
    assert retimed_rmse(both.intended, truth) < 0.8 * retimed_rmse(positions.intended, truth)
    # the pace is modelled: the learned velocity noise (the true 0.1 plus the error of rates
    # read off whole time steps) is a few % of the speed (about 8), not the 30 % of a pace
    # that changes 0.7-1.4x
    assert np.all(both.noise.velocity_observation < 0.4), both.noise.velocity_observation


def test_local_rates_of_a_linear_map_are_its_slope():
    tau = np.rint(np.arange(50) * 2.5).astype(np.int64)
    rates = timing.local_rates(tau)  # of whole steps: within 1/7 inside, 2/7 at the ends
    np.testing.assert_allclose(rates[5:-5], 2.5, atol=0.08)
    np.testing.assert_allclose(rates, 2.5, atol=0.3)
    pause = np.r_[np.arange(20), np.full(15, 20), np.arange(21, 40)]
    assert np.all(timing.local_rates(pause)[24:31] == 0.0)  # inside the pause
