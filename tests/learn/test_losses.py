"""Losses as features: a task-space loss inside a cost evaluates without Jacobians."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ioc.costs import FeatureSet, LinearCost
from ioc.learn import TaskSpaceLoss
from tests.learn.arm import clean_demos, template


def _tip_positions(model, xs):
    data = model.createData()
    frame = model.getFrameId("tip")
    out = []
    for x in xs:
        pin.framesForwardKinematics(model, data, x[:2])
        out.append(data.oMf[frame].translation.copy())
    return np.array(out)


def test_task_space_loss_inside_a_cost_values_and_derivatives():
    problem = template()
    model = problem.dynamics.model
    demo = clean_demos()[0]
    offset = np.array([0.01, -0.02, 0.0])
    loss = TaskSpaceLoss(model, "tip", _tip_positions(model, demo.xs) + offset)
    features = FeatureSet((*problem.cost.features.features, loss))
    cost = LinearCost(features, np.r_[problem.cost.weights, 2.0])
    expected = 0.5 * (demo.xs.shape[0]) * offset @ offset
    assert np.isclose(loss.value(demo.xs, demo.us), expected)
    assert np.isclose(
        cost.value(demo.xs, demo.us), problem.cost.value(demo.xs, demo.us) + 2.0 * expected
    )
    counts = features.counts(demo.xs, demo.us)
    assert np.isclose(counts[-1], expected)
    total = cost.derivatives(demo.xs, demo.us)  # the derivative route still has Jacobians
    assert np.allclose(
        total.lx - problem.cost.derivatives(demo.xs, demo.us).lx,
        2.0 * loss.derivatives(demo.xs, demo.us).lx,
    )
