"""Finite-difference checks shared by the cost tests."""

from __future__ import annotations

from functools import cache

import numpy as np

import robots
from ioc import numdiff
from ioc.dynamics import MultibodyDynamics
from ioc.spaces import EuclideanSpace
from tests.helpers import assert_jacobian_close

# Central differences with h = 1e-6 of smooth per-knot values are exact to ~1e-9 relative; 1e-6
# leaves a wide margin while any wrong term shows up at 1e-3 and above.
RTOL = 1e-6


@cache
def robot_and_dynamics(name):
    """A registry robot and its Euler dynamics (dt = 0.01), loaded once per session."""
    robot = robots.load(name)
    return robot, MultibodyDynamics.from_robot(robot, 0.01)


def random_trajectory(space, nu, rng, horizon=3):
    """Random states from the space (never the neutral one) and Gaussian controls."""
    xs = np.array([space.random(rng) for _ in range(horizon + 1)])
    return xs, rng.standard_normal((horizon, nu))


def _replace(array, t, row):
    copy = array.copy()
    copy[t] = row
    return copy


def check_gradient(feature, space, xs, us, label=""):
    """lx and lu against central differences of the per-knot values, knot by knot."""
    T, nu = us.shape
    d = feature.derivatives(xs, us)
    controls = EuclideanSpace(nu)
    for t in range(T + 1):
        numeric = numdiff.jacobian(
            lambda x: feature.values(_replace(xs, t, x), us)[t : t + 1], xs[t], space_in=space
        )
        assert_jacobian_close(d.lx[t], numeric[0], rtol=RTOL, label=f"{label} lx[{t}]")
    for t in range(T):
        numeric = numdiff.jacobian(
            lambda u: feature.values(xs, _replace(us, t, u))[t : t + 1], us[t], space_in=controls
        )
        assert_jacobian_close(d.lu[t], numeric[0], rtol=RTOL, label=f"{label} lu[{t}]")
    return d


def check_residual(feature, space, xs, us, label=""):
    """The residual Jacobians by finite differences; gradient and Hessians are J^T W (r, J)."""
    T, nu = us.shape
    res = feature.residual(xs, us)
    controls = EuclideanSpace(nu)
    for t in range(T + 1):
        numeric = numdiff.jacobian(
            lambda x: feature.residual(_replace(xs, t, x), us).r[t], xs[t], space_in=space
        )
        assert_jacobian_close(res.rx[t], numeric, rtol=RTOL, label=f"{label} rx[{t}]")
    for t in range(T):
        numeric = numdiff.jacobian(
            lambda u: feature.residual(xs, _replace(us, t, u)).r[t], us[t], space_in=controls
        )
        assert_jacobian_close(res.ru[t], numeric, rtol=RTOL, label=f"{label} ru[{t}]")
    d = feature.derivatives(xs, us)
    W = feature.weights
    WJx, WJu = W[:, None] * res.rx, W[:, None] * res.ru
    tol = dict(rtol=1e-12, atol=1e-12 * max(1.0, np.abs(d.lxx).max()))
    np.testing.assert_allclose(d.lx, np.einsum("tmi,tm->ti", WJx, res.r), **tol)
    np.testing.assert_allclose(d.lu, np.einsum("tmi,tm->ti", WJu, res.r[:T]), **tol)
    np.testing.assert_allclose(d.lxx, np.swapaxes(WJx, 1, 2) @ res.rx, **tol)
    np.testing.assert_allclose(d.lux, np.swapaxes(WJu, 1, 2) @ res.rx[:T], **tol)
    np.testing.assert_allclose(d.luu, np.swapaxes(WJu, 1, 2) @ res.ru, **tol)
    values = feature.values(xs, us)
    np.testing.assert_allclose(values, 0.5 * (res.r**2) @ W, rtol=1e-12, atol=1e-14)


def check_hessian(feature, space, xs, us, label=""):
    """lxx, lux, luu against differences of the analytic gradient (linear residuals only)."""
    T, nu = us.shape
    d = feature.derivatives(xs, us)
    controls = EuclideanSpace(nu)
    for t in range(T + 1):
        numeric = numdiff.jacobian(
            lambda x: feature.derivatives(_replace(xs, t, x), us).lx[t], xs[t], space_in=space
        )
        assert_jacobian_close(d.lxx[t], numeric, rtol=RTOL, label=f"{label} lxx[{t}]")
    for t in range(T):
        numeric = numdiff.jacobian(
            lambda u: feature.derivatives(xs, _replace(us, t, u)).lu[t], us[t], space_in=controls
        )
        assert_jacobian_close(d.luu[t], numeric, rtol=RTOL, label=f"{label} luu[{t}]")
        numeric = numdiff.jacobian(
            lambda x: feature.derivatives(_replace(xs, t, x), us).lu[t], xs[t], space_in=space
        )
        assert_jacobian_close(d.lux[t], numeric, rtol=RTOL, label=f"{label} lux[{t}]")
