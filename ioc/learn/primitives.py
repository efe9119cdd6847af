"""Cost-free imitation baselines: movement primitives and demonstrations retargeted to new ends.

The comparisons of a learned cost on recorded motions give every method the start and end point
of the motion to predict. The methods here need no cost and no dynamics; they move the
demonstrated paths (``(T + 1, d)`` positions on a common normalised time grid) to that start
and end:

- :func:`shift`: translate a path to the new start;
- :func:`anchor`: add the start offset and the end offset, blended along the minimum-jerk
  profile (the start-and-end-anchored affine correction in time);
- :func:`similarity`: rotate and scale the path about its start so that its chord maps onto
  the new chord (the start-and-end-anchored similarity in space);
- :class:`DMP`: discrete dynamic movement primitives (Ijspeert, Nakanishi, Hoffmann, Pastor &
  Schaal, "Dynamical movement primitives: learning attractor models for motor behaviors",
  Neural Computation 25(2), 2013), one transformation system per dimension driven by a shared
  canonical system, the forcing term fitted to all demonstrations by locally weighted
  regression and rolled out from the new start to the new goal;
- :class:`ProMP`: probabilistic movement primitives (Paraschos, Daniel, Peters & Neumann,
  "Probabilistic movement primitives", NIPS 2013), a Gaussian over basis-function weights
  fitted to the demonstrations and conditioned on the new start and end (their eq. (5)).

They live beside the learners (not in :mod:`ioc.learn.baselines`, which fits policies through
the dynamics) because they are what a learned cost must beat on held-out motions: imitation
of the demonstrated paths themselves. Pure numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ioc.errors import ShapeError, ValidationError
from ioc.types import Array

MIN_CHORD = 1e-9
"""Chord length below which :func:`similarity` has no direction to rotate (it only shifts)."""


def minimum_jerk(horizon: int) -> Array:
    """The minimum-jerk profile ``10 s^3 - 15 s^4 + 6 s^5`` at ``s = t / T``, shape (T + 1,).

    Flash & Hogan (1985): the normalised position of a minimum-jerk point-to-point motion.
    """
    s = np.linspace(0.0, 1.0, int(horizon) + 1)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def shift(path: npt.ArrayLike, start: npt.ArrayLike) -> Array:
    """The path translated to begin at ``start``.

    Args:
        path: Positions (T + 1, d).
        start: New start (d,).

    Returns:
        ``path - path[0] + start``, (T + 1, d).
    """
    path, start, _ = _path_and_ends(path, start, None)
    return path - path[0] + start


def anchor(path: npt.ArrayLike, start: npt.ArrayLike, goal: npt.ArrayLike) -> Array:
    """The path moved to begin at ``start`` and end at ``goal``, offsets blended in time.

    ``p'_t = p_t + (1 - sigma_t) (start - p_0) + sigma_t (goal - p_T)`` with the minimum-jerk
    profile ``sigma`` (:func:`minimum_jerk`): affine in the two offsets at every knot.

    Args:
        path: Positions (T + 1, d).
        start: New start (d,).
        goal: New end (d,).

    Returns:
        The anchored path (T + 1, d).
    """
    path, start, goal = _path_and_ends(path, start, goal)
    sigma = minimum_jerk(path.shape[0] - 1)[:, None]
    return path + (1.0 - sigma) * (start - path[0]) + sigma * (goal - path[-1])


def similarity(path: npt.ArrayLike, start: npt.ArrayLike, goal: npt.ArrayLike) -> Array:
    """The path rotated and scaled about its start so that its chord becomes ``start -> goal``.

    The rotation is the smallest one taking the direction of ``p_T - p_0`` to that of
    ``goal - start`` (about the axis normal to both; in 2-D the planar rotation), the scale is
    the ratio of their lengths. A path whose start and end coincide is only shifted.

    Args:
        path: Positions (T + 1, d), d = 2 or 3.
        start: New start (d,).
        goal: New end (d,).

    Returns:
        The transformed path (T + 1, d); it begins at ``start`` and ends at ``goal``.
    """
    path, start, goal = _path_and_ends(path, start, goal)
    a, b = path[-1] - path[0], goal - start
    la, lb = np.linalg.norm(a), np.linalg.norm(b)
    if la < MIN_CHORD or lb < MIN_CHORD:
        return path - path[0] + start
    R = _rotation_between(a / la, b / lb)
    return start + (lb / la) * (path - path[0]) @ R.T


def _rotation_between(a: Array, b: Array) -> Array:
    """The smallest rotation taking the unit vector ``a`` to the unit vector ``b`` (2-D or 3-D)."""
    if a.size == 2:
        angle = np.arctan2(a[0] * b[1] - a[1] * b[0], a @ b)
        c, s = np.cos(angle), np.sin(angle)
        return np.array([[c, -s], [s, c]])
    v, c = np.cross(a, b), float(a @ b)
    if c < -1.0 + 1e-12:  # opposite: half a turn about any axis normal to a
        axis = np.cross(a, np.eye(3)[np.argmin(np.abs(a))])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)  # Rodrigues' formula with sin = |v|, cos = c


@dataclass(frozen=True)
class DMP:
    """Discrete dynamic movement primitives (Ijspeert et al. 2013), fitted to several demos.

    Per dimension, with the phase ``x`` of the canonical system (eq. 2.2),

        tau dz/dt = alpha_z (beta_z (g - y) - z) + f(x),   tau dy/dt = z,    (eq. 2.1)
        tau dx/dt = -alpha_x x,                                              (eq. 2.2)
        f(x) = sum_i psi_i(x) w_i / sum_i psi_i(x) * x (g - y_0),            (eq. 2.3)

    with ``psi_i(x) = exp(-h_i (x - c_i)^2)``, ``beta_z = alpha_z / 4`` (critical damping) and
    ``tau`` the duration of the demonstrations. The forcing target of every demonstrated sample,
    ``f_target = tau^2 y'' - alpha_z (beta_z (g - y) - tau y')`` (eq. 2.9; derivatives by finite
    differences), is regressed on ``s = x (g - y_0)`` by locally weighted regression, one weight
    per basis function (eq. 2.14), over the samples of all demonstrations at once (each with
    its own start ``y_0`` and goal ``g``).

    Args:
        n_basis: Number of basis functions, centres spaced evenly in time.
        alpha_z: Gain of the transformation system.
        alpha_x: Decay of the canonical system; ``x(tau) = exp(-alpha_x)``.
        substeps: Euler steps per knot of the rollout.
    """

    n_basis: int = 20
    alpha_z: float = 25.0
    alpha_x: float = 25.0 / 3.0
    substeps: int = 10

    def fit(self, paths: Sequence[npt.ArrayLike], dt: float) -> DMPModel:
        """Fits the forcing-term weights to the demonstrated paths.

        Args:
            paths: Demonstrations, each (T + 1, d) positions at the step ``dt`` (same T, d).
            dt: Time step between knots (s).

        Returns:
            The fitted :class:`DMPModel` (duration ``tau = T dt``).

        Raises:
            ShapeError: If the paths are empty or differ in shape.
            ValidationError: If ``dt`` or an option is not positive.
        """
        if not (dt > 0 and self.n_basis > 0 and self.alpha_z > 0 and self.alpha_x > 0):
            raise ValidationError("dt, n_basis, alpha_z and alpha_x must be positive")
        ys = _paths(paths)
        T = ys.shape[1] - 1
        tau = T * dt
        x = np.exp(-self.alpha_x * np.linspace(0.0, 1.0, T + 1))
        centres, widths = self._basis()
        psi = np.exp(-widths * (x[:, None] - centres) ** 2)  # (T + 1, n)
        alpha, beta = self.alpha_z, self.alpha_z / 4.0
        numerator = np.zeros((ys.shape[2], self.n_basis))
        denominator = np.zeros((ys.shape[2], self.n_basis))
        for y in ys:
            yd = np.gradient(y, dt, axis=0)
            ydd = np.gradient(yd, dt, axis=0)
            g, y0 = y[-1], y[0]
            f_target = tau**2 * ydd - alpha * (beta * (g - y) - tau * yd)  # eq. 2.9
            s = x[:, None] * (g - y0)  # (T + 1, d)
            numerator += np.einsum("td,ti,td->di", s, psi, f_target)  # eq. 2.14
            denominator += np.einsum("td,ti->di", s * s, psi)
        weights = numerator / np.maximum(denominator, 1e-300)
        return DMPModel(self, weights, centres, widths, tau, T)

    def _basis(self) -> tuple[Array, Array]:
        """Centres evenly spaced in time and widths from the spacing (Ijspeert et al. 2013)."""
        centres = np.exp(-self.alpha_x * np.linspace(0.0, 1.0, self.n_basis))
        gaps = np.abs(np.diff(centres))
        widths = 1.0 / np.append(gaps, gaps[-1]) ** 2 if self.n_basis > 1 else np.ones(1)
        return centres, widths


@dataclass(frozen=True)
class DMPModel:
    """A fitted :class:`DMP`."""

    dmp: DMP
    """The options it was fitted with."""
    weights: Array
    """Forcing-term weights (d, n_basis)."""
    centres: Array
    """Basis centres in the phase ``x`` (n_basis,)."""
    widths: Array
    """Basis widths ``h_i`` (n_basis,)."""
    tau: float
    """Duration of the motion (s)."""
    horizon: int
    """Number of steps T of the rollout."""

    def rollout(self, start: npt.ArrayLike, goal: npt.ArrayLike) -> Array:
        """Integrates the primitive from rest at ``start`` towards ``goal`` over ``tau``.

        Args:
            start: ``y_0`` (d,).
            goal: ``g`` (d,).

        Returns:
            Positions at the T + 1 knots, (T + 1, d). The primitive converges to ``goal``; at
            ``tau`` it is close to it, not exactly on it.
        """
        d = self.weights.shape[0]
        y0, g = _end(start, d, "start"), _end(goal, d, "goal")
        alpha, beta, tau = self.dmp.alpha_z, self.dmp.alpha_z / 4.0, self.tau
        n = self.dmp.substeps
        h = tau / (self.horizon * n)
        y, z, x = y0.copy(), np.zeros(d), 1.0
        out = [y.copy()]
        for _ in range(self.horizon):
            for _ in range(n):  # explicit Euler on (z, y, x), eqs. 2.1-2.3
                psi = np.exp(-self.widths * (x - self.centres) ** 2)
                f = (self.weights @ psi) / max(psi.sum(), 1e-300) * x * (g - y0)
                dz = (alpha * (beta * (g - y) - z) + f) / tau
                y = y + h * z / tau
                z = z + h * dz
                x = x - h * self.dmp.alpha_x * x / tau
            out.append(y.copy())
        return np.array(out)


@dataclass(frozen=True)
class ProMP:
    """Probabilistic movement primitives (Paraschos et al. 2013) over positions.

    ``y_t = Psi_t^T w + eps`` with normalised Gaussian basis functions of the phase
    ``z_t = t / T`` (block-diagonal over the d dimensions), ``w ~ N(mu_w, Sigma_w)``. Each
    demonstration's weights are its ridge-regression fit; ``mu_w`` and ``Sigma_w`` are their
    mean and covariance, the covariance shrunk towards its mean variance by ``prior`` (a few
    demonstrations leave it singular, and conditioning on a start outside their span would
    otherwise be impossible).

    Args:
        n_basis: Basis functions per dimension, centres evenly spaced on [0, 1].
        width: Standard deviation of each basis function in phase; the centre spacing when None.
        ridge: Ridge of the per-demonstration fits (relative to ``Phi^T Phi``'s mean diagonal).
        prior: Shrinkage ``Sigma_w + prior * trace(Sigma_w) / n * I``; a positive floor keeps
            it invertible when all demonstrations agree.
    """

    n_basis: int = 20
    width: float | None = None
    ridge: float = 1e-6
    prior: float = 1e-2

    def fit(self, paths: Sequence[npt.ArrayLike]) -> ProMPModel:
        """Fits the weight distribution to the demonstrated paths.

        Args:
            paths: Demonstrations, each (T + 1, d) positions on the same normalised time grid.

        Returns:
            The fitted :class:`ProMPModel`.

        Raises:
            ShapeError: If the paths are empty or differ in shape.
            ValidationError: If an option is out of range.
        """
        if self.n_basis < 2 or self.ridge < 0 or self.prior < 0:
            raise ValidationError("n_basis must be >= 2 and ridge, prior non-negative")
        ys = _paths(paths)
        M, N, d = ys.shape
        Phi = self.basis(N - 1)
        G = Phi.T @ Phi
        G += self.ridge * np.trace(G) / self.n_basis * np.eye(self.n_basis)
        W = np.linalg.solve(G, Phi.T @ ys.transpose(1, 0, 2).reshape(N, M * d))
        W = W.reshape(self.n_basis, M, d).transpose(1, 2, 0).reshape(M, d * self.n_basis)
        mean = W.mean(axis=0)
        cov = np.cov(W.T, bias=True) if M > 1 else np.zeros((W.shape[1], W.shape[1]))
        floor = self.prior * np.trace(cov) / cov.shape[0] if np.trace(cov) > 0 else self.prior
        cov = cov + max(floor, 1e-12) * np.eye(cov.shape[0])
        return ProMPModel(self, mean, cov, d, N - 1)

    def basis(self, horizon: int) -> Array:
        """The normalised basis ``Phi`` (T + 1, n_basis) at the phases ``t / T``."""
        z = np.linspace(0.0, 1.0, int(horizon) + 1)
        centres = np.linspace(0.0, 1.0, self.n_basis)
        width = self.width if self.width is not None else 1.0 / (self.n_basis - 1)
        b = np.exp(-0.5 * ((z[:, None] - centres) / width) ** 2)
        return b / b.sum(axis=1, keepdims=True)


@dataclass(frozen=True)
class ProMPModel:
    """A fitted (or conditioned) :class:`ProMP`: the Gaussian ``N(mean, cov)`` over weights."""

    promp: ProMP
    """The options it was fitted with."""
    mean: Array
    """``mu_w``, (d * n_basis,), dimension-major."""
    cov: Array
    """``Sigma_w``, (d * n_basis, d * n_basis)."""
    dim: int
    """Dimension d of the positions."""
    horizon: int
    """Number of steps T of the demonstrations."""

    def condition(
        self, knots: Sequence[int], points: npt.ArrayLike, *, noise: float = 1e-10
    ) -> ProMPModel:
        """Conditions on passing through ``points`` at ``knots`` (Paraschos et al. 2013, eq. 5).

        ``mu' = mu + L (y* - Psi^T mu)``, ``Sigma' = Sigma - L Psi^T Sigma`` with
        ``L = Sigma Psi (noise I + Psi^T Sigma Psi)^-1``.

        Args:
            knots: Knot indices 0..T, e.g. ``(0, T)`` for the start and the end.
            points: The positions there, (len(knots), d).
            noise: Observation variance of the points.

        Returns:
            The conditioned model.
        """
        points = np.asarray(points, dtype=float)
        if points.shape != (len(knots), self.dim):
            expected = f"({len(knots)}, {self.dim})"
            raise ShapeError(f"points has shape {points.shape}; expected {expected}")
        Psi = self._observation(knots)  # (d n, k d)
        S = noise * np.eye(Psi.shape[1]) + Psi.T @ self.cov @ Psi
        L = np.linalg.solve(S, Psi.T @ self.cov).T
        mean = self.mean + L @ (points.ravel() - Psi.T @ self.mean)
        cov = self.cov - L @ Psi.T @ self.cov
        return ProMPModel(self.promp, mean, 0.5 * (cov + cov.T), self.dim, self.horizon)

    def path(self) -> Array:
        """The mean path ``Phi mu`` at the T + 1 knots, (T + 1, d)."""
        return self.promp.basis(self.horizon) @ self.mean.reshape(self.dim, -1).T

    def _observation(self, knots: Sequence[int]) -> Array:
        """``Psi`` (d n_basis, len(knots) d): column ``k d + j`` observes dimension j at knot k."""
        Phi = self.promp.basis(self.horizon)[list(knots)]
        n = self.promp.n_basis
        Psi = np.zeros((self.dim * n, len(knots) * self.dim))
        for k in range(len(knots)):
            for j in range(self.dim):
                Psi[j * n : (j + 1) * n, k * self.dim + j] = Phi[k]
        return Psi


def _paths(paths: Sequence[npt.ArrayLike]) -> Array:
    if len(paths) == 0:
        raise ShapeError("paths is empty; expected at least one (T + 1, d) path")
    ys = [np.asarray(p, dtype=float) for p in paths]
    if ys[0].ndim != 2 or ys[0].shape[0] < 3 or any(y.shape != ys[0].shape for y in ys):
        shapes = sorted({y.shape for y in ys})
        raise ShapeError(f"paths have shapes {shapes}; expected one shape (T + 1, d), T >= 2")
    return np.array(ys)


def _path_and_ends(path, start, goal) -> tuple[Array, Array, Array | None]:
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[0] < 2:
        raise ShapeError(f"path has shape {path.shape}; expected (T + 1, d) with T >= 1")
    d = path.shape[1]
    return path, _end(start, d, "start"), None if goal is None else _end(goal, d, "goal")


def _end(value: npt.ArrayLike, d: int, name: str) -> Array:
    value = np.asarray(value, dtype=float)
    if value.shape != (d,):
        raise ShapeError(f"{name} has shape {value.shape}; expected ({d},)")
    return value
