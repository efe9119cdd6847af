"""Damped least-squares inverse kinematics reaches reachable targets along continuous paths."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import robots
from ioc.data.kinematic import frame_positions, inverse_kinematics
from ioc.errors import ShapeError


@pytest.fixture(scope="module")
def panda():
    return robots.load("panda")


def _random_configurations(robot, rng, n):
    model = robot.model
    span = model.upperPositionLimit - model.lowerPositionLimit
    return model.lowerPositionLimit + span * (0.2 + 0.6 * rng.random((n, model.nq)))


def test_frame_positions_match_pinocchio(panda, rng):
    qs = _random_configurations(panda, rng, 4)
    data = panda.model.createData()
    frame = panda.model.getFrameId(panda.frame)
    expected = []
    for q in qs:
        pin.framesForwardKinematics(panda.model, data, q)
        expected.append(data.oMf[frame].translation.copy())
    states = np.hstack((qs, np.zeros((4, panda.nv))))  # states work too: first nq columns
    np.testing.assert_allclose(frame_positions(panda.model, panda.frame, states), expected)


def test_inverse_kinematics_reaches_random_reachable_targets(panda, rng):
    targets = frame_positions(panda.model, panda.frame, _random_configurations(panda, rng, 5))
    for target in targets:
        ik = inverse_kinematics(panda.model, panda.frame, target, panda.q0, max_iter=300)
        assert ik.q.shape == (1, panda.nq) and ik.max_error < 1e-6
        assert np.all(ik.q >= panda.model.lowerPositionLimit)
        assert np.all(ik.q <= panda.model.upperPositionLimit)
        np.testing.assert_allclose(
            frame_positions(panda.model, panda.frame, ik.q)[0], target, atol=1e-6
        )


def test_inverse_kinematics_tracks_a_path_continuously(panda):
    start = frame_positions(panda.model, panda.frame, panda.q0[None])[0]
    s = np.linspace(0.0, 1.0, 60)[:, None]
    path = start + s * np.array([0.1, -0.2, -0.15])  # 27 cm straight line from q0's position
    ik = inverse_kinematics(panda.model, panda.frame, path, panda.q0)
    assert ik.errors.shape == (60,) and ik.max_error < 1e-6
    assert np.abs(np.diff(ik.q, axis=0)).max() < 0.1  # rad per 4.6 mm step: no jumps
    assert "max_error" in repr(ik)


def test_inverse_kinematics_reports_unreachable_targets(panda):
    ik = inverse_kinematics(panda.model, panda.frame, [3.0, 0.0, 0.5], panda.q0, max_iter=50)
    assert ik.max_error > 1.0  # 3 m away: approached, reported, not raised


def test_inverse_kinematics_validates_its_input(panda):
    with pytest.raises(ShapeError, match=r"positions has shape \(4, 2\); expected \(K, 3\)"):
        inverse_kinematics(panda.model, panda.frame, np.zeros((4, 2)), panda.q0)
    with pytest.raises(ShapeError, match=r"q_init has shape \(3,\); expected \(nq,\) = \(7,\)"):
        inverse_kinematics(panda.model, panda.frame, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="no frame 'hand'"):
        inverse_kinematics(panda.model, "hand", np.zeros(3), panda.q0)
    with pytest.raises(ValueError, match="positive"):
        inverse_kinematics(panda.model, panda.frame, np.zeros(3), panda.q0, damping=0.0)
    with pytest.raises(ShapeError, match="expected"):
        frame_positions(panda.model, panda.frame, np.zeros((2, 3)))
