from __future__ import annotations

import numpy as np
import pytest

from ioc.align.kalman import Observations, smooth, smooth_independent


def test_smoother_matches_the_dense_gaussian_posterior(rng):
    # a chain with a moving block (k = 2 of d = 3; the last coordinate is a random walk) and
    # 0 to 3 scalar observations per step, solved as one joint Gaussian over all H d states
    H, d, k = 6, 3, 2
    A = np.eye(k) + 0.3 * rng.standard_normal((H - 1, k, k))
    c = rng.standard_normal((H - 1, d))
    L = rng.standard_normal((d, d))
    Q = 0.1 * (L @ L.T + np.eye(d))
    m0, P0 = rng.standard_normal(d), np.diag(rng.uniform(0.5, 2.0, d))
    steps = np.repeat(np.arange(H), rng.integers(0, 4, H))
    C = rng.standard_normal((steps.size, d))
    obs = Observations(steps, C, rng.standard_normal(steps.size), rng.uniform(0.1, 1.0, steps.size))
    sm = smooth(A, c, Q, m0, P0, obs)
    # prior of x = (x_0, .., x_{H-1}): x_{t+1} = diag(A_t, I) x_t + c_t + w_t
    mean, cov = np.zeros(H * d), np.zeros((H * d, H * d))
    mean[:d], cov[:d, :d] = m0, P0
    for t in range(H - 1):
        F = np.eye(d)
        F[:k, :k] = A[t]
        # x_{t+1} = F x_t + c_t + w_t as a linear map of (x_0 .. x_t, w_t)
        T = np.zeros((d, H * d))
        T[:, t * d : (t + 1) * d] = F
        now, nxt = slice(0, (t + 1) * d), slice((t + 1) * d, (t + 2) * d)
        mean[nxt] = F @ mean[t * d : (t + 1) * d] + c[t]
        cov[nxt, now] = T[:, now] @ cov[now, now]
        cov[now, nxt] = cov[nxt, now].T
        cov[nxt, nxt] = T[:, now] @ cov[now, now] @ T[:, now].T + Q
    Cy = np.zeros((steps.size, H * d))
    for i, t in enumerate(steps):
        Cy[i, t * d : (t + 1) * d] = obs.C[i]
    S = Cy @ cov @ Cy.T + np.diag(obs.r)
    gain = cov @ Cy.T @ np.linalg.inv(S)
    innovation = obs.y - Cy @ mean
    post_mean = mean + gain @ innovation
    post_cov = cov - gain @ Cy @ cov
    loglik = -0.5 * (
        innovation @ np.linalg.solve(S, innovation)
        + np.linalg.slogdet(S)[1]
        + steps.size * np.log(2 * np.pi)
    )
    np.testing.assert_allclose(sm.means, post_mean.reshape(H, d), atol=1e-10)
    np.testing.assert_allclose(sm.row_variances, np.diag(Cy @ post_cov @ Cy.T), atol=1e-10)
    # mean_t E[e e^T] of e_t = x_{t+1} - F_t x_t - c_t, from the joint posterior
    moment = np.zeros((d, d))
    for t in range(H - 1):
        E = np.zeros((d, H * d))
        E[:, (t + 1) * d : (t + 2) * d] = np.eye(d)
        E[:k, t * d : t * d + k] -= A[t]
        E[k:, t * d + k : (t + 1) * d] -= np.eye(d - k)
        e = E @ post_mean - c[t]
        moment += np.outer(e, e) + E @ post_cov @ E.T
    np.testing.assert_allclose(sm.moment, moment[:k, :k] / (H - 1), atol=1e-10)
    np.testing.assert_allclose(sm.random_walk_moment, moment[k:, k:] / (H - 1), atol=1e-10)
    assert sm.loglik == pytest.approx(loglik, rel=1e-12)


def test_independent_groups_smooth_as_the_whole_chain(rng):
    # two groups interleaved over d = 6 (moving coordinates 0-3 of k = 4, walks 4 and 5); each
    # row observes one group; the joint smoother is the reference
    H, d, k = 12, 6, 4
    groups = [np.array([0, 2, 4]), np.array([1, 3, 5])]
    same = np.zeros((d, d), dtype=bool)
    for idx in groups:
        same[np.ix_(idx, idx)] = True
    A = (np.eye(k) + 0.3 * rng.standard_normal((H - 1, k, k))) * same[:k, :k]
    L = rng.standard_normal((d, d))
    Q = 0.1 * (L @ L.T + np.eye(d)) * same
    P0 = np.diag(rng.uniform(0.5, 2.0, d))
    c, m0 = rng.standard_normal((H - 1, d)), rng.standard_normal(d)
    steps = np.repeat(np.arange(H), rng.integers(0, 4, H))
    owner = rng.integers(0, 2, steps.size)
    C = rng.standard_normal((steps.size, d)) * np.array([same[groups[g][0]] for g in owner])
    obs = Observations(steps, C, rng.standard_normal(steps.size), rng.uniform(0.1, 1.0, steps.size))
    whole = smooth(A, c, Q, m0, P0, obs)
    parts = smooth_independent(A, c, Q, m0, P0, obs, groups)
    np.testing.assert_allclose(parts.means, whole.means, atol=1e-10)
    np.testing.assert_allclose(parts.row_variances, whole.row_variances, atol=1e-10)
    np.testing.assert_allclose(parts.moment, whole.moment, atol=1e-10)
    np.testing.assert_allclose(parts.random_walk_moment, whole.random_walk_moment, atol=1e-10)
    assert parts.loglik == pytest.approx(whole.loglik, rel=1e-12)
