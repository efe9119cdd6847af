from __future__ import annotations

import numpy as np

from ioc.app.tasks import two_link_arm_problem
from ioc.learn.identifiability import identifiability
from tests.learn.arm import W_TRUE, clean_demos, template


def test_optimal_demos_give_a_consistent_identifiable_direction():
    report = identifiability(clean_demos(), template())
    assert report.identifiable, report
    assert report.consistency < 1e-8  # the demos are optimal for one direction
    cosine = report.direction @ W_TRUE / np.linalg.norm(W_TRUE)
    assert cosine > 1 - 1e-9


def test_duplicated_feature_is_not_identifiable():
    """Two copies of the same feature can trade weight freely: separation ~ 0."""
    from ioc.costs import LinearCost

    problem = template()
    features = list(problem.cost.features.features)
    twin = type(features[0])(features[0].name + "_twin", features[0].parts)
    cost = LinearCost([*features, twin], np.append(W_TRUE, 1.0))
    report = identifiability(clean_demos(), problem.with_cost(cost))
    assert not report.identifiable and report.separation < 1e-8


def test_feature_without_effect_is_reported_inactive():
    import robots
    from ioc.costs import FeatureSum, LinearCost, SphereObstacle

    robot = robots.load("planar_arm", n_links=2)
    problem = two_link_arm_problem(robot, [0.2, -0.5, 0, 0])
    far = FeatureSum("obstacle", [SphereObstacle(robot.model, ["tip"], [50.0, 50.0, 0.0], 0.1)])
    cost = LinearCost([*problem.cost.features.features, far], np.append(W_TRUE, 1.0))
    report = identifiability(clean_demos(), problem.with_cost(cost))
    assert report.inactive == ("obstacle",)
