"""Synthetic demonstrations: optimal trajectories of a problem under known weights, plus noise.

For each start ``x0_i`` the problem ``problem.with_x0(x0_i)`` is solved with the cost
``problem.cost.with_weights(w)`` (``w`` the true weights, or the demo's alternative weights for
deliberately suboptimal demonstrations), and the solution is recorded as a
:class:`~ioc.data.base.Demonstration` sampled at ``t = dt * arange(T + 1)``. Measurement noise,
when requested, is Gaussian with standard deviation ``noise`` on every sample, the first
included: on the states it is drawn in the tangent space (``x (+) dx``, so configurations on a
manifold stay on it and the std is that of ``difference(x_clean, x_noisy)``), on the controls it
is added. Times are exact.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from ioc.data.base import Demonstration
from ioc.data.demoset import DemoSet
from ioc.errors import NotConvergedError, ShapeError
from ioc.solvers.problem import Problem
from ioc.types import Array, as_matrix

UNITS = "SI"
"""``units`` of generated sets: seconds, radians, metres, N and N m, as everywhere in ``ioc``."""


def generate(
    problem: Problem,
    starts: npt.ArrayLike,
    weights: npt.ArrayLike,
    *,
    solver: Any,
    robot: str,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
    suboptimal: Mapping[int, npt.ArrayLike] | None = None,
    names: Sequence[str] | None = None,
) -> DemoSet:
    """Solves a problem from several starts and records the solutions as demonstrations.

    The state ``x = (q, v)`` is split with ``problem.dynamics.space.nq`` and ``.nv`` (a
    ``MultibodySpace``), else in halves (``nq = nv = nx // 2``, e.g. an ``EuclideanSpace``).
    Noise draws, in order for each demo: states (T + 1, ndx), then controls (T, nu), all from
    ``rng`` and none when ``noise`` is 0.

    Args:
        problem: Template problem; its ``x0`` is replaced by each start and its cost (anything
            with ``with_weights``, e.g. a ``LinearCost``) gets ``weights``.
        starts: Initial states (M, nx), one demonstration each.
        weights: True cost weights (n_features,).
        solver: A solver with ``solve(problem)`` returning a ``SolveResult``, e.g.
            ``ILQR(max_iter=200)``.
        robot: Registry name of the robot, stored as the set's ``robot``.
        noise: Standard deviation of the Gaussian noise on states and controls (>= 0).
        rng: Source of the noise; required when ``noise > 0``.
        suboptimal: Optional map from demo index to alternative weights used for that demo
            (for tests of learners with slack).
        names: Demo names (M,); ``"demo_0"``, ``"demo_1"``, ... when omitted.

    Returns:
        A :class:`DemoSet` with keys ``t``, ``q``, ``v``, ``u`` per demo and metadata
        ``robot``, ``dt = problem.dynamics.dt``, ``units = "SI"`` and a ``source`` naming the
        solver and noise level.

    Raises:
        ShapeError: If ``starts`` is not (M, nx).
        ValueError: If ``noise`` is negative, a ``suboptimal`` index is out of range, or
            ``names`` has the wrong length.
        TypeError: If ``noise > 0`` and ``rng`` is not a ``numpy.random.Generator``.
        NotConvergedError: If a solve does not converge (the message gives the start index and
            the solver's message).
    """
    dynamics = problem.dynamics
    space = dynamics.space
    nx, T, dt = space.nx, problem.horizon, float(dynamics.dt)
    nq, nv = _split(space)
    starts_array = np.asarray(starts, dtype=float)
    if starts_array.ndim != 2 or starts_array.shape[0] < 1:
        raise ShapeError(f"starts has shape {starts_array.shape}; expected (M, nx) = (M, {nx})")
    M = starts_array.shape[0]
    starts_array = as_matrix(starts_array, (M, nx), "starts", "(M, nx)")
    noise = _checked_noise(noise, rng)  # before any solve
    suboptimal = dict(suboptimal or {})
    for index in suboptimal:
        if not (isinstance(index, int | np.integer) and 0 <= index < M):
            raise ValueError(f"suboptimal has demo index {index!r}; expected 0 <= index < {M}")
    if names is None:
        names = [f"demo_{i}" for i in range(M)]
    names = list(names)
    if len(names) != M:
        raise ValueError(f"names has {len(names)} entries; expected one per start ({M})")

    cost = problem.cost.with_weights(weights)
    t = dt * np.arange(T + 1)
    demos = []
    for i, x0 in enumerate(starts_array):
        demo_cost = problem.cost.with_weights(suboptimal[i]) if i in suboptimal else cost
        result = solver.solve(problem.with_x0(x0).with_cost(demo_cost))
        if not result.success:
            raise NotConvergedError(
                f"generate: the solve from start {i} ({names[i]!r}) did not converge: "
                f"{result.message}"
            )
        xs, us = np.array(result.xs), np.array(result.us)
        demos.append(Demonstration(names[i], t, xs[:, :nq], xs[:, nq:], us, robot=robot))
    detail = f", suboptimal demos {sorted(suboptimal)}" if suboptimal else ""
    source = f"ioc.app.generate: {solver!r}, noise {noise:g}{detail}"
    clean = DemoSet(demos, robot=robot, dt=dt, units=UNITS, source=source)
    return replace(add_noise(clean, space, noise, rng), source=source) if noise > 0 else clean


def add_noise(demos: DemoSet, space: Any, noise: float, rng: np.random.Generator) -> DemoSet:
    """The demonstrations with the measurement noise :func:`generate` adds (module docstring).

    Applied to clean demonstrations with a fresh ``rng``, it gives another draw of the noise
    with the same starts and motions: a Monte Carlo of an estimator over the noise alone.

    Args:
        demos: Demonstrations with ``q``, ``v`` and ``u`` on ``space``.
        space: Their state space (``problem.dynamics.space``), split as in :func:`generate`.
        noise: Standard deviation of the noise (>= 0; 0 returns ``demos``).
        rng: Source of the noise. Draws, in order for each demo: states (K, ndx), then controls
            (K - 1, nu).

    Returns:
        A :class:`DemoSet` with the same names, times and metadata, its ``source`` ending in
        ``"noise <noise> added"``.

    Raises:
        ValueError: If ``noise`` is negative or not finite, or a demo has no ``q``, ``v`` or
            ``u``.
        TypeError: If ``noise > 0`` and ``rng`` is not a ``numpy.random.Generator``.
        ShapeError: If a demo's states do not have the space's size.
    """
    noise = _checked_noise(noise, rng)
    if noise == 0:
        return demos
    nq, _ = _split(space)
    euclidean = getattr(space, "euclidean", False)
    noisy = []
    for demo in demos:
        if demo.q is None or demo.v is None or demo.u is None:
            raise ValueError(f"demo {demo.name!r} needs q, v and u to add noise to")
        xs = np.hstack([demo.q, demo.v])
        if xs.shape[1] != space.nx:
            raise ShapeError(
                f"demo {demo.name!r} has states of size {xs.shape[1]}; the space has nx = "
                f"{space.nx}"
            )
        xs = _perturb(space, euclidean, xs, noise * rng.standard_normal((len(xs), space.ndx)))
        us = demo.u + noise * rng.standard_normal(demo.u.shape)
        noisy.append(replace(demo, q=xs[:, :nq], v=xs[:, nq:], u=us))
    source = (f"{demos.source}; " if demos.source else "") + f"noise {noise:g} added"
    return replace(demos, demos=tuple(noisy), source=source)


def _checked_noise(noise: float, rng: Any) -> float:
    """``noise`` as a float; raises ValueError (negative, not finite) or TypeError (no rng)."""
    noise = float(noise)
    if not (math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a non-negative standard deviation; got {noise!r}")
    if noise > 0 and not isinstance(rng, np.random.Generator):
        raise TypeError(f"noise > 0 needs rng, a numpy.random.Generator; got {type(rng).__name__}")
    return noise


def random_starts(problem: Problem, n: int, spread: float, rng: np.random.Generator) -> Array:
    """``n`` starts around ``problem.x0``: its configuration moved by N(0, spread^2) per joint.

    Args:
        problem: The problem whose start and state space are used.
        n: Number of starts.
        spread: Standard deviation of the configuration offsets (rad or m), in the tangent
            space; the velocities stay those of ``x0``.
        rng: The random generator (``n`` draws of ``nv`` normal numbers, in order).

    Returns:
        The starts, shape (n, nx).
    """
    space = problem.dynamics.space
    out = []
    for _ in range(n):
        dx = np.zeros(space.ndx)
        dx[: space.nv] = spread * rng.standard_normal(space.nv)
        out.append(space.integrate(problem.x0, dx))
    return np.array(out).reshape(n, -1)


def _split(space: Any) -> tuple[int, int]:
    """``(nq, nv)`` of a state space: its own, else halves of ``nx``."""
    nq = getattr(space, "nq", None)
    if nq is not None:
        return int(nq), int(space.nv)
    if space.nx % 2:
        raise ValueError(
            f"cannot split states of size nx = {space.nx} into (q, v): the space has no nq "
            "and nx is odd"
        )
    return space.nx // 2, space.nx // 2


def _perturb(space: Any, euclidean: bool, xs: Array, dxs: Array) -> Array:
    if euclidean:
        return xs + dxs
    return np.array([space.integrate(x, dx) for x, dx in zip(xs, dxs, strict=True)])
