"""The noise the demonstrations show, from their dynamics defects (ioc.learn.noise)."""

from __future__ import annotations

from functools import cache

import numpy as np

import robots
from ioc.app.tasks import obstacle_reaching_benchmark
from ioc.learn.fit import dynamics_defects
from ioc.learn.noise import demonstration_noise
from ioc.types import Trajectory
from robots._common import static_control


@cache
def _kinova():
    """A problem on the kinova arm (light wrist links: a control moves the velocities far in
    one step) and exact closed-loop rollouts: gravity compensation, damping and a random push."""
    robot = robots.load("kinova")
    problem = obstacle_reaching_benchmark(robot)
    dynamics, rng = problem.dynamics, np.random.default_rng(0)
    rollouts = []
    for _ in range(3):
        dq = np.concatenate((0.2 * rng.standard_normal(robot.nv), np.zeros(robot.nv)))
        x = dynamics.space.integrate(np.concatenate((robot.q0, np.zeros(robot.nv))), dq)
        xs, us = [x], []
        for _ in range(40):
            q, v = x[: robot.nq], x[robot.nq :]
            us.append(static_control(robot, q) - 0.01 * v + 0.05 * rng.standard_normal(robot.nv))
            x = dynamics.step(x, us[-1])
            xs.append(x)
        rollouts.append(Trajectory(np.array(xs), np.array(us)))
    return problem, tuple(rollouts)


def _noisy(state_noise, control_noise, seed=1):
    problem, rollouts = _kinova()
    rng = np.random.default_rng(seed)
    space = problem.dynamics.space
    out = []
    for d in rollouts:
        xs = np.array([space.integrate(x, state_noise * rng.standard_normal(space.ndx))
                       for x in d.xs])  # fmt: skip
        out.append(Trajectory(xs, d.us + control_noise * rng.standard_normal(d.us.shape)))
    return problem, out


def test_equal_noise_on_states_and_controls_is_recovered_where_the_raw_defects_are_not():
    problem, demos = _noisy(0.01, 0.01)
    noise = demonstration_noise(problem, demos)
    assert abs(noise.states / 0.01 - 1) < 0.1 and abs(noise.controls / 0.01 - 1) < 0.2
    # the RMS defect mixes the control noise in, amplified by the light links
    assert dynamics_defects(problem, demos) / np.sqrt(2) > 2 * 0.01


def test_unequal_noises_are_told_apart():
    problem, demos = _noisy(0.02, 0.002)
    noise = demonstration_noise(problem, demos)
    assert abs(noise.states / 0.02 - 1) < 0.1 and abs(noise.controls / 0.002 - 1) < 0.3
    problem, demos = _noisy(0.001, 0.03)
    noise = demonstration_noise(problem, demos)
    assert abs(noise.states / 0.001 - 1) < 0.3 and abs(noise.controls / 0.03 - 1) < 0.1


def test_a_glitch_in_a_recording_is_not_noise():
    """One sample off by 0.5 in every coordinate (a pause or a glitch of the recording) raises
    the untrimmed estimate fivefold; it is trimmed as an outlier."""
    problem, demos = _noisy(0.01, 0.01)
    xs = demos[1].xs.copy()
    xs[20] = problem.dynamics.space.integrate(xs[20], np.full(problem.dynamics.space.ndx, 0.5))
    glitched = [demos[0], Trajectory(xs, demos[1].us), demos[2]]
    noise = demonstration_noise(problem, glitched)
    assert abs(noise.states / 0.01 - 1) < 0.1 and abs(noise.controls / 0.01 - 1) < 0.2


def test_exact_rollouts_show_no_noise_and_diverged_ones_infinite_noise():
    problem, rollouts = _kinova()
    noise = demonstration_noise(problem, rollouts)
    assert noise.states == 0 and noise.controls == 0
    far = Trajectory(rollouts[0].xs * 1e200, rollouts[0].us)
    assert demonstration_noise(problem, [far]).states == np.inf
