"""Features in residual form ``phi = 0.5 ||r||^2_W`` and their Gauss-Newton derivatives.

With a residual ``r`` (m,) of the knot, its Jacobian ``J = dr/d(x, u)`` in the tangent space and
a diagonal weight vector ``W`` (m,), the gradient is exact, ``(lx, lu) = J^T W r``, and the
Hessian is the Gauss-Newton ``J^T W J`` (exact when ``r`` is linear in ``(x, u)``). The
accumulation into the stacked derivative arrays runs in the compiled kernels of
:mod:`ioc.costs._kernels`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ioc.costs import _kernels
from ioc.costs.base import CostDerivatives, EvaluationCache, Requirement
from ioc.types import Array, as_vector

__all__ = [
    "Residual",
    "ResidualFeature",
    "add_diagonal",
    "add_gauss_newton",
    "default_name",
    "feature_weights",
    "frozen",
]


@dataclass(frozen=True)
class Residual:
    """A residual and its Jacobians at every knot (zero at the knots a feature does not use)."""

    r: Array
    """Residual, (T + 1, m)."""
    rx: Array
    """Jacobian with respect to the state in the tangent space, (T + 1, m, ndx)."""
    ru: Array
    """Jacobian with respect to the control, (T, m, nu)."""


class ResidualFeature:
    """Base of the features ``phi = 0.5 ||r||^2_W`` with a diagonal weight vector ``W``.

    Subclasses set ``name``, ``terminal``, ``weights`` (m,), ``nx``, ``ndx``, ``nu`` (None when the
    feature does not fix them), ``requirements`` and ``_x_columns`` (the tangent columns the
    residual depends on: ``slice(0, nv)`` for configuration-only residuals) and implement
    ``_residual``. They may override ``add_derivatives`` with a cheaper structured version.

    Features trust their inputs; :class:`FeatureSet` and :class:`LinearCost` validate them.
    """

    name: str
    terminal: bool = False
    weights: Array
    nx: int | None = None
    ndx: int | None = None
    nu: int | None = None
    requirements: tuple[Requirement, ...] = ()
    _x_columns: slice | None = None

    def _residual(
        self, xs: Array, us: Array, rows: slice, cache: EvaluationCache, jacobians: bool
    ) -> tuple[Array, Array | None, Array | None]:
        """Residual ``r`` (n, m) at the knots ``rows`` and, with ``jacobians``, its Jacobians.

        Returns ``(r, rx, ru)``: ``rx`` (n, m, number of ``_x_columns``) or None when ``r`` does
        not depend on ``x``; ``ru`` (n, m, nu) or None when it does not depend on ``u``.
        """
        raise NotImplementedError

    def rows(self, horizon: int) -> slice:
        """The knots this feature uses: ``0..T-1`` (running) or ``T`` (terminal)."""
        return slice(horizon, horizon + 1) if self.terminal else slice(0, horizon)

    def values(self, xs: Array, us: Array, cache: EvaluationCache | None = None) -> Array:
        """Per-knot values ``0.5 ||r||^2_W``.

        Args:
            xs: States, shape (T + 1, nx).
            us: Controls, shape (T, nu).
            cache: The shared evaluation of a :class:`FeatureSet` call; a private one when None.

        Returns:
            Values, shape (T + 1,), zero at the knots the feature does not use.
        """
        if cache is None:
            cache = EvaluationCache.for_features((self,), xs, us, derivatives=False)
        T = us.shape[0]
        rows = self.rows(T)
        out = np.zeros(T + 1)
        r = self._residual(xs, us, rows, cache, False)[0]
        out[rows] = 0.5 * ((r * r) @ self.weights)
        return out

    def derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache | None = None
    ) -> CostDerivatives:
        """Exact gradient and Gauss-Newton Hessian at every knot; arguments as :meth:`values`."""
        if cache is None:
            cache = EvaluationCache.for_features((self,), xs, us, derivatives=True)
        T = us.shape[0]
        out = CostDerivatives.zeros(T, self._ndx(xs), us.shape[1])
        self.add_derivatives(xs, us, cache, 1.0, out)
        return out

    def add_derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache, weight: float, out: CostDerivatives
    ) -> None:
        """Adds ``weight`` times the derivatives to ``out`` in place.

        Gradient ``J^T (weight W) r``, Hessian ``J^T (weight W) J`` with ``J = (rx, ru)``.
        """
        rows = self.rows(us.shape[0])
        r, rx, ru = self._residual(xs, us, rows, cache, True)
        W = weight * self.weights
        cols = self._x_columns or slice(None)
        if ru is None:
            if rx is not None:
                add_gauss_newton(out.lx[rows, cols], out.lxx[rows, cols, cols], r, rx, W)
            return
        if rx is None:
            add_gauss_newton(out.lu[rows], out.luu[rows], r, ru, W)
            return
        Wr, WJu = W * r, W[:, None] * ru
        WJut = np.swapaxes(WJu, 1, 2)
        out.lx[rows, cols] += np.einsum("nmi,nm->ni", rx, Wr)
        out.lxx[rows, cols, cols] += np.swapaxes(W[:, None] * rx, 1, 2) @ rx
        out.lu[rows] += np.einsum("nmi,nm->ni", ru, Wr)
        out.luu[rows] += WJut @ ru
        out.lux[rows, :, cols] += WJut @ rx

    def residual(self, xs: Array, us: Array, cache: EvaluationCache | None = None) -> Residual:
        """The residual and its dense Jacobians over the horizon (for checks and least squares).

        Args:
            xs: States, shape (T + 1, nx).
            us: Controls, shape (T, nu).
            cache: As in :meth:`values`.

        Returns:
            ``r`` (T + 1, m), ``rx`` (T + 1, m, ndx), ``ru`` (T, m, nu), zero at unused knots.
        """
        if cache is None:
            cache = EvaluationCache.for_features((self,), xs, us, derivatives=True)
        T, m = us.shape[0], self.weights.size
        rows = self.rows(T)
        r, rx, ru = self._residual(xs, us, rows, cache, True)
        full = Residual(
            r=np.zeros((T + 1, m)),
            rx=np.zeros((T + 1, m, self._ndx(xs))),
            ru=np.zeros((T, m, us.shape[1])),
        )
        full.r[rows] = r
        if rx is not None:
            full.rx[rows, :, self._x_columns or slice(None)] = rx
        if ru is not None:
            full.ru[rows] = ru
        return full

    def _ndx(self, xs: Array) -> int:
        return self.ndx if self.ndx is not None else xs.shape[1]

    def __repr__(self) -> str:
        kind = "terminal" if self.terminal else "running"
        return f"{type(self).__name__}(name={self.name!r}, {kind}, m={self.weights.size})"


def feature_weights(weights: npt.ArrayLike | None, size: int, name: str = "weights") -> Array:
    """The diagonal residual weights ``W`` of a feature: ones when None, else non-negative.

    Args:
        weights: Weights, shape (size,), or None.
        size: Residual size ``m``.
        name: Argument name for error messages.

    Returns:
        A read-only float64 vector (size,).

    Raises:
        ShapeError: If the size is wrong.
        ValueError: If a weight is negative or not finite.
    """
    W = np.ones(size) if weights is None else as_vector(weights, size, name)
    if np.any(W < 0):
        raise ValueError(f"{name} must be non-negative; got {W}")
    W.setflags(write=False)
    return W


def default_name(base: str, terminal: bool) -> str:
    """The default feature name: ``base``, or ``base + "_terminal"`` for terminal features."""
    return f"{base}_terminal" if terminal else base


def add_diagonal(g: Array, H: Array, r: Array, W: Array) -> None:
    """Adds ``W r`` to ``g`` (n, m) and ``diag(W)`` to ``H`` (n, m, m) in place.

    For residuals whose Jacobian is the identity on the columns ``g`` and ``H`` view.
    """
    _kernels.add_diagonal(g, H, _writable(r), _writable(W))


def add_gauss_newton(g: Array, H: Array, r: Array, J: Array, W: Array) -> None:
    """Adds ``J^T W r`` to ``g`` (n, k) and ``J^T diag(W) J`` to ``H`` (n, k, k) in place.

    Args:
        g: Gradient view, (n, k).
        H: Hessian view, (n, k, k).
        r: Residuals, (n, m).
        J: Their Jacobians, (n, m, k).
        W: Residual weights, (m,).
    """
    _kernels.add_gauss_newton(g, H, _writable(r), _writable(J), _writable(W))


def frozen(array: Array) -> Array:
    """Marks a feature's parameter array read-only and returns it."""
    array.setflags(write=False)
    return array


def _writable(array: Array) -> Array:
    """The array itself when writable (the kernels' signature), else a copy."""
    return array if array.flags.writeable else np.array(array)
