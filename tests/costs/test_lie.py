"""The batched log maps against Pinocchio's, including small and near-pi angles."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ioc.lie import jlog3, jlog6, log3, log6

ANGLES = [0.0, 1e-9, 1e-5, 5e-3, 0.02, 0.5, 1.5, 3.0, np.pi - 1e-3, np.pi - 1e-6, np.pi]


def _placements(rng):
    placements = []
    for angle in ANGLES:
        for _ in range(3):
            axis = rng.standard_normal(3)
            axis /= np.linalg.norm(axis)
            placements.append(pin.SE3(pin.exp3(angle * axis), rng.standard_normal(3)))
    return placements


def test_log3_and_jlog3_match_pinocchio(rng):
    R = np.array([M.rotation for M in _placements(rng)])
    w, theta = log3(R)
    J = jlog3(w, theta)
    for i in range(len(R)):
        # Near pi, w and -w describe the same rotation up to rounding; compare the rotations.
        np.testing.assert_allclose(pin.exp3(w[i]), R[i], atol=1e-12)
        if theta[i] < np.pi - 1e-5:
            np.testing.assert_allclose(w[i], pin.log3(R[i]), atol=1e-12)
            np.testing.assert_allclose(J[i], pin.Jlog3(R[i]), atol=1e-9)
        np.testing.assert_allclose(theta[i], np.linalg.norm(w[i]), atol=1e-15)


def test_log6_and_jlog6_match_pinocchio(rng):
    Ms = [M for M in _placements(rng)]
    R = np.array([M.rotation for M in Ms])
    p = np.array([M.translation for M in Ms])
    nu, theta = log6(R, p)
    J = jlog6(nu, theta, p)
    for i, M in enumerate(Ms):
        if theta[i] < np.pi - 1e-5:
            np.testing.assert_allclose(nu[i], pin.log6(M).vector, atol=1e-11)
            # Pinocchio's closed form loses ~eps/angle^2 just above its Taylor threshold.
            np.testing.assert_allclose(J[i], pin.Jlog6(M), atol=1e-9)
