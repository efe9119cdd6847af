"""The arm story's chord profiles: weights learned on some starts and goals plan new ones.

The demonstrations come from a generator unlike the features (circular arcs, bulging to the
left of the chord by 0.3 of its length, at a timing of constant acceleration then constant
deceleration), on a planar point mass. Weights learned on three start-goal pairs plan two
others of other lengths and directions. No recorded data: runs everywhere.
"""

from __future__ import annotations

import numpy as np
import pytest

from ioc import FDDP, DirectLossMinimization, Problem
from tests.data.test_kinesthetic_arm import _load

T, SAG = 20, 0.3


def arc(start, goal):
    """The arc from ``start`` to ``goal`` (in z = 0) with sag ``SAG`` chords to the left."""
    s, g = np.append(start, 0.0), np.append(goal, 0.0)
    phase = np.linspace(0.0, 1.0, T + 1)
    progress = np.where(phase < 0.5, 2 * phase**2, 1 - 2 * (1 - phase) ** 2)
    chord = g - s
    left = np.array([-chord[1], chord[0], 0.0])  # length L, to the left of the chord
    # A circular arc through s and g of sag SAG * L: x along the chord, y its height.
    radius = (0.25 + SAG**2) / (2 * SAG)
    angle = np.arcsin(0.5 / radius)
    theta = angle * (2 * progress - 1)
    x = 0.5 + radius * np.sin(theta)
    y = radius * np.cos(theta) - (radius - SAG)
    return s + x[:, None] * chord + y[:, None] * left


@pytest.fixture(scope="module")
def story():
    return _load()


def test_learned_chord_profiles_carry_a_shape_to_new_ends(story):
    config = story.load_config(None)
    bod = story.body(2, config["dt"])
    # The chord profiles of the leave-one-demo-out, without its via regions and approach.
    geometry = story.Geometry(None, **story._profiles(2, config["geometry"]))
    train = [
        arc([0.0, 0.0], [0.4, 0.1]),
        arc([0.1, 0.3], [-0.2, 0.5]),
        arc([0.0, -0.1], [0.2, -0.5]),
    ]
    demos = [bod.trajectory(p) for p in train]
    tmpl = story.template(bod, geometry, config["features"], demos[0])
    solver = FDDP(max_iter=50, tol=1e-8)
    learner = DirectLossMinimization(
        solver, loss=bod.loss, fixed=story.FIXED, refine_starts=False, init=None, max_iter=8
    )
    fit = learner.fit(demos, tmpl)
    for start, goal in (([0.3, 0.2], [0.3, -0.4]), ([-0.5, 0.0], [0.1, 0.05])):
        test = arc(start, goal)
        s, g = test[0], test[-1]
        cost = tmpl.task_cost(s, g)
        errors = {}
        for label, weights in (("learned", fit.weights), ("initial", tmpl.cost.weights)):
            problem = Problem(bod.dynamics, cost.with_weights(weights), bod.start_state(s), T)
            plan = solver.solve(problem)
            assert plan.success
            errors[label] = story._rmse(bod.positions(plan.xs), test)
        line = s + story.minimum_jerk(T)[:, None] * (g - s)
        # Measured (8 learner evaluations): learned 0.0125 m on both, the line and the initial
        # weights 0.101 m; the learned plans follow the arc, the initial ones stay on the line.
        assert errors["learned"] < 0.3 * story._rmse(line, test), errors
        assert errors["learned"] < 0.3 * errors["initial"], errors
