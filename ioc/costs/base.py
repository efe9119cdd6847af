"""Cost features over a whole horizon, feature sets and the linear cost ``w @ phi``.

Notation: a horizon of ``T`` control steps has states ``xs`` (T + 1, nx) and controls ``us``
(T, nu); derivatives are taken in the tangent space of the states (size ``ndx``, see
:mod:`ioc.spaces`). A feature ``phi_k`` assigns a value to every knot ``t = 0..T``:

- a *running* feature is ``phi_k(x_t, u_t)`` at ``t = 0..T-1`` and 0 at the final knot ``T``;
- a *terminal* feature is ``phi_k(x_T)`` at ``t = T`` and 0 at the running knots.

The linear cost of weights ``w`` (K,) is ``J(xs, us) = sum_t sum_k w_k phi_k(x_t, u_t) =
w @ counts(xs, us)``, where ``counts`` sums every feature over the horizon, so
``dJ / dw = counts``. Features carry no time-step factor: the weights absorb it. Crocoddyl's running
cost is ``dt * w * 0.5 ||r||^2``, so a Crocoddyl running weight ``w`` is our weight ``w * dt`` on a
running feature (terminal weights are the same in both).

The features of :mod:`ioc.costs.basic`, :mod:`ioc.costs.state` and :mod:`ioc.costs.frames` are in
residual form, ``phi = 0.5 ||r||^2_W`` with a diagonal weight vector ``W``, exact gradients and
Gauss-Newton Hessians (:mod:`ioc.costs.residual`).

Evaluation is shared: one :class:`FeatureSet` call builds one :class:`EvaluationCache` for the
trajectory, and features that need the same per-knot work (a Pinocchio kinematics pass, the forward
dynamics) declare a :class:`Requirement`; requirements with equal keys are merged when the set is
built, and the merged work runs once per call, lazily, at the knots some feature needs. A
values-only call (``values``, ``counts``, ``LinearCost.value``) asks for no derivatives, so no
feature Jacobian is formed.

Models and data are separate (Crocoddyl's model / ``createData()``): features, requirements,
feature sets and costs are immutable and picklable; the evaluators of the requirements (each with
its own ``pinocchio.Data`` and buffers) are the *data* that :meth:`FeatureSet.create_data`
returns. Every evaluating method takes it as ``data=``; without it, the set's default data of
the calling thread is used, so one set serves any number of threads.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from ioc.costs.fused import FusedPlan
from ioc.errors import NonFiniteError, ShapeError
from ioc.types import Array, Trajectory, as_matrix
from ioc.workspace import ThreadDefaultData

FeatureSetData = dict
"""The data of a :class:`FeatureSet`: its merged evaluators by requirement key."""


@dataclass(frozen=True)
class CostDerivatives:
    """Derivatives of a cost (or of one feature) at every knot, in the tangent space.

    Running terms fill knots ``0..T-1`` of ``lx`` and ``lxx``; terminal terms fill knot ``T``.
    """

    lx: Array
    """Gradient with respect to the states, (T + 1, ndx)."""
    lu: Array
    """Gradient with respect to the controls, (T, nu)."""
    lxx: Array
    """Hessian w.r.t. the states (Gauss-Newton for residual features), (T + 1, ndx, ndx)."""
    lux: Array
    """Mixed Hessian, d^2 l / du dx, (T, nu, ndx)."""
    luu: Array
    """Hessian with respect to the controls, (T, nu, nu)."""

    @classmethod
    def zeros(cls, horizon: int, ndx: int, nu: int) -> CostDerivatives:
        """Returns zero derivatives for a horizon of ``horizon`` steps."""
        T = horizon
        return cls(
            lx=np.zeros((T + 1, ndx)),
            lu=np.zeros((T, nu)),
            lxx=np.zeros((T + 1, ndx, ndx)),
            lux=np.zeros((T, nu, ndx)),
            luu=np.zeros((T, nu, nu)),
        )

    def add_scaled(self, other: CostDerivatives, weight: float) -> None:
        """Adds ``weight * other`` to these arrays in place (used while accumulating a cost)."""
        for mine, theirs in zip(self._arrays(), other._arrays(), strict=True):
            mine += weight * theirs

    def _arrays(self) -> tuple[Array, ...]:
        return (self.lx, self.lu, self.lxx, self.lux, self.luu)


class Evaluator(Protocol):
    """Per-knot work shared by several features, for one trajectory at a time."""

    def evaluate(self, xs: Array, us: Array, *, derivatives: bool) -> Any:
        """Computes the shared quantities; with ``derivatives`` also their Jacobians."""
        ...


class Requirement(Protocol):
    """What a feature needs precomputed over the horizon; merged with equal-key requirements."""

    key: Hashable
    """Requirements with equal keys are merged into one evaluator."""

    def merge(self, other: Requirement) -> Requirement:
        """Returns a requirement covering both ``self`` and ``other`` (same key)."""
        ...

    def build(self) -> Evaluator:
        """Returns an evaluator (with its own buffers and Pinocchio data, if any)."""
        ...


class EvaluationCache:
    """The shared quantities of one trajectory, computed on first use and kept for the call.

    Args:
        xs: States, shape (T + 1, nx).
        us: Controls, shape (T, nu).
        evaluators: Evaluators by requirement key.
        derivatives: Whether the evaluators also compute Jacobians.
    """

    __slots__ = ("derivatives", "us", "xs", "_evaluators", "_results")

    def __init__(
        self,
        xs: Array,
        us: Array,
        evaluators: Mapping[Hashable, Evaluator],
        *,
        derivatives: bool,
    ) -> None:
        self.xs, self.us, self.derivatives = xs, us, derivatives
        self._evaluators = evaluators
        self._results: dict[Hashable, Any] = {}

    @classmethod
    def for_features(
        cls, features: Iterable[Feature], xs: Array, us: Array, *, derivatives: bool
    ) -> EvaluationCache:
        """Builds a cache with fresh evaluators for ``features`` (for calls outside a set)."""
        return cls(xs, us, _build_evaluators(features), derivatives=derivatives)

    def get(self, key: Hashable) -> Any:
        """Returns the result of the evaluator ``key``, computing it on first use."""
        try:
            return self._results[key]
        except KeyError:
            result = self._evaluators[key].evaluate(self.xs, self.us, derivatives=self.derivatives)
            self._results[key] = result
            return result


@runtime_checkable
class Feature(Protocol):
    """A feature ``phi(x, u)`` evaluated over a whole horizon.

    Implementations may also define ``requirements`` (a tuple of :class:`Requirement`), the sizes
    ``nx``, ``ndx``, ``nu`` they assume (or None), and ``add_derivatives(xs, us, cache, weight,
    out)`` adding ``weight`` times their derivatives to ``out`` in place; :class:`FeatureSet` uses
    them when present.
    """

    name: str

    def values(self, xs: Array, us: Array, cache: EvaluationCache | None = None) -> Array:
        """Returns the per-knot values, shape (T + 1,)."""
        ...

    def derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache | None = None
    ) -> CostDerivatives:
        """Returns the derivatives at every knot."""
        ...


class FeatureSet(ThreadDefaultData):
    """An ordered set of features evaluated together, sharing one evaluation per call.

    When every feature has a fused form (``fused_term``), the weighted values and derivatives
    run in one compiled pass over the knots (:mod:`ioc.costs.fused`).

    Args:
        features: The features; their names must be distinct.

    Raises:
        ValueError: If there are no features or two share a name.
        ShapeError: If features disagree on ``nx``, ``ndx`` or ``nu``.
    """

    def __init__(self, features: Iterable[Feature]) -> None:
        features = tuple(features)
        if not features:
            raise ValueError("features must hold at least one feature")
        names = tuple(feature.name for feature in features)
        duplicates = sorted({name for name in names if names.count(name) > 1})
        if duplicates:
            raise ValueError(
                f"duplicate feature names {duplicates}; give each feature a distinct name="
            )
        self.features = features
        self.names = names
        self.nx, self.ndx, self.nu = (_common_size(features, size) for size in ("nx", "ndx", "nu"))
        self._fused = FusedPlan.of(features)

    def __len__(self) -> int:
        return len(self.features)

    def create_data(self) -> FeatureSetData:
        """Returns fresh evaluators of the merged requirements (their own Pinocchio data)."""
        return _build_evaluators(self.features)

    def _cache(
        self, xs: Array, us: Array, data: FeatureSetData | None, derivatives: bool
    ) -> EvaluationCache:
        evaluators = self.thread_data() if data is None else data
        return EvaluationCache(xs, us, evaluators, derivatives=derivatives)

    def values(
        self, xs: Array, us: Array, *, check: bool = True, data: FeatureSetData | None = None
    ) -> Array:
        """Evaluates every feature at every knot.

        Args:
            xs: States, shape (T + 1, nx).
            us: Controls, shape (T, nu).
            check: Validate shapes and finiteness (solvers pass False after validating once).
            data: Evaluators from :meth:`create_data`; this thread's default when omitted.

        Returns:
            Feature values, shape (T + 1, n_features).

        Raises:
            ShapeError: If ``xs`` or ``us`` has the wrong shape.
            NonFiniteError: If they hold NaN or infinite values.
        """
        if check:
            xs, us = self.check(xs, us)
        cache = self._cache(xs, us, data, False)
        phi = np.empty((us.shape[0] + 1, len(self.features)))
        for k, feature in enumerate(self.features):
            phi[:, k] = feature.values(xs, us, cache)
        return phi

    def counts(
        self,
        trajectory: Trajectory | Array,
        us: Array | None = None,
        *,
        check: bool = True,
        data: FeatureSetData | None = None,
    ) -> Array:
        """Sums every feature along a trajectory.

        Args:
            trajectory: A :class:`~ioc.types.Trajectory`, or the states (T + 1, nx) with ``us``.
            us: Controls (T, nu) when ``trajectory`` is an array of states.
            check: As in :meth:`values`.
            data: As in :meth:`values`.

        Returns:
            Feature counts, shape (n_features,).
        """
        xs, us = _unpack(trajectory, us)
        return self.values(xs, us, check=check, data=data).sum(axis=0)

    def derivatives(
        self, xs: Array, us: Array, *, check: bool = True, data: FeatureSetData | None = None
    ) -> list[CostDerivatives]:
        """Derivatives of every feature, sharing one evaluation; arguments as :meth:`values`.

        Returns:
            One :class:`CostDerivatives` per feature, in order.
        """
        if check:
            xs, us = self.check(xs, us)
        cache = self._cache(xs, us, data, True)
        return [feature.derivatives(xs, us, cache) for feature in self.features]

    def weighted_values(
        self,
        xs: Array,
        us: Array,
        weights: Array,
        *,
        check: bool = True,
        data: FeatureSetData | None = None,
    ) -> Array:
        """Per-knot values of ``weights @ phi``, skipping features of zero weight.

        Args:
            xs: States, shape (T + 1, nx).
            us: Controls, shape (T, nu).
            weights: Feature weights, shape (n_features,) (not validated).
            check: As in :meth:`values`.
            data: As in :meth:`values`.

        Returns:
            The weighted sum at every knot, shape (T + 1,).
        """
        if check:
            xs, us = self.check(xs, us)
        cache = self._cache(xs, us, data, False)
        if self._fused is not None:
            return self._fused.values(xs, us, weights, cache)
        total = np.zeros(us.shape[0] + 1)
        for feature, weight in zip(self.features, weights, strict=True):
            if weight != 0.0:
                total += weight * feature.values(xs, us, cache)
        return total

    def weighted_derivatives(
        self,
        xs: Array,
        us: Array,
        weights: Array,
        *,
        check: bool = True,
        data: FeatureSetData | None = None,
    ) -> CostDerivatives:
        """Derivatives of ``weights @ phi`` from one shared evaluation; arguments as above.

        Features of zero weight are skipped.

        Returns:
            The weighted sum of the features' derivatives.
        """
        if check:
            xs, us = self.check(xs, us)
        T = us.shape[0]
        ndx = self.ndx if self.ndx is not None else xs.shape[1]
        out = CostDerivatives.zeros(T, ndx, us.shape[1])
        cache = self._cache(xs, us, data, True)
        if self._fused is not None:
            self._fused.add_derivatives(xs, us, weights, cache, out)
            return out
        for feature, weight in zip(self.features, weights, strict=True):
            if weight == 0.0:
                continue
            add = getattr(feature, "add_derivatives", None)
            if add is not None:
                add(xs, us, cache, float(weight), out)
            else:
                out.add_scaled(feature.derivatives(xs, us, cache), float(weight))
        return out

    def check(self, xs: npt.ArrayLike, us: npt.ArrayLike) -> tuple[Array, Array]:
        """Validates a trajectory against the sizes the features fix.

        Returns:
            Fresh float64 copies of ``xs`` (T + 1, nx) and ``us`` (T, nu).

        Raises:
            ShapeError: If a shape is wrong.
            NonFiniteError: If a value is NaN or infinite.
        """
        us = np.asarray(us, dtype=float)
        nu = self.nu if self.nu is not None else (us.shape[1] if us.ndim == 2 else -1)
        if us.ndim != 2 or us.shape[1] != nu:
            expected = f"(T, {self.nu})" if self.nu is not None else "(T, nu)"
            raise ShapeError(f"us has shape {us.shape}; expected (horizon, nu) = {expected}")
        T = us.shape[0]
        us = as_matrix(us, (T, nu), "us")
        xs = np.asarray(xs, dtype=float)
        nx = self.nx if self.nx is not None else (xs.shape[1] if xs.ndim == 2 else -1)
        xs = as_matrix(xs, (T + 1, nx), "xs", "(horizon + 1, nx)")
        return xs, us

    def __repr__(self) -> str:
        return f"FeatureSet({list(self.names)})"


class LinearCost:
    """The cost ``J(xs, us) = weights @ counts(xs, us)``, linear in the weights.

    Args:
        features: A :class:`FeatureSet`, or a sequence of features to build one from.
        weights: One weight per feature, shape (n_features,); stored as a read-only copy.

    Raises:
        ShapeError: If ``weights`` does not have one entry per feature.
        NonFiniteError: If a weight is NaN or infinite.
    """

    def __init__(self, features: FeatureSet | Sequence[Feature], weights: npt.ArrayLike) -> None:
        self.features = features if isinstance(features, FeatureSet) else FeatureSet(features)
        K = len(self.features)
        w = np.array(weights, dtype=float)
        if w.shape != (K,):
            raise ShapeError(f"weights has shape {w.shape}; expected (n_features,) = ({K},)")
        if not np.all(np.isfinite(w)):
            raise NonFiniteError(
                f"weights has non-finite entries at {np.flatnonzero(~np.isfinite(w))}"
            )
        w.setflags(write=False)
        self.weights = w

    @property
    def names(self) -> tuple[str, ...]:
        """Feature names, in the order of the weights."""
        return self.features.names

    def with_weights(self, weights: npt.ArrayLike) -> LinearCost:
        """Returns the cost of the same features with other weights (this one is unchanged)."""
        return LinearCost(self.features, weights)

    def create_data(self) -> FeatureSetData:
        """Returns fresh evaluators of the features (see :meth:`FeatureSet.create_data`)."""
        return self.features.create_data()

    def value(
        self, xs: Array, us: Array, *, check: bool = True, data: FeatureSetData | None = None
    ) -> float:
        """Total cost over the horizon.

        Args:
            xs: States, shape (T + 1, nx).
            us: Controls, shape (T, nu).
            check: Validate shapes and finiteness (solvers pass False after validating once).
            data: Evaluators from :meth:`create_data`; this thread's default when omitted.

        Returns:
            ``weights @ counts(xs, us)``.
        """
        return float(self.knot_values(xs, us, check=check, data=data).sum())

    def knot_values(
        self, xs: Array, us: Array, *, check: bool = True, data: FeatureSetData | None = None
    ) -> Array:
        """Cost at every knot, shape (T + 1,); arguments as :meth:`value`."""
        return self.features.weighted_values(xs, us, self.weights, check=check, data=data)

    def counts(
        self,
        trajectory: Trajectory | Array,
        us: Array | None = None,
        *,
        check: bool = True,
        data: FeatureSetData | None = None,
    ) -> Array:
        """Feature counts, the gradient of the cost with respect to the weights, (n_features,)."""
        return self.features.counts(trajectory, us, check=check, data=data)

    def derivatives(
        self, xs: Array, us: Array, *, check: bool = True, data: FeatureSetData | None = None
    ) -> CostDerivatives:
        """Cost derivatives at every knot from one shared evaluation; arguments as :meth:`value`.

        Returns:
            ``lx`` (T + 1, ndx), ``lu`` (T, nu), ``lxx`` (T + 1, ndx, ndx), ``lux`` (T, nu, ndx),
            ``luu`` (T, nu, nu): the weighted sums of the features' derivatives.
        """
        return self.features.weighted_derivatives(xs, us, self.weights, check=check, data=data)

    def __repr__(self) -> str:
        terms = ", ".join(
            f"{name}={w:.3g}" for name, w in zip(self.names, self.weights, strict=True)
        )
        return f"LinearCost({terms})"


def _unpack(trajectory: Trajectory | Array, us: Array | None) -> tuple[Array, Array]:
    if isinstance(trajectory, Trajectory):
        if us is not None:
            raise TypeError("pass either a Trajectory or xs and us, not both")
        return trajectory.xs, trajectory.us
    if us is None:
        raise TypeError("us is required when the first argument is an array of states")
    return trajectory, us


def _common_size(features: Sequence[Feature], size: str) -> int | None:
    declared = {f.name: getattr(f, size, None) for f in features}
    values = {v for v in declared.values() if v is not None}
    if len(values) > 1:
        listing = ", ".join(f"{name}: {v}" for name, v in declared.items() if v is not None)
        raise ShapeError(f"features disagree on {size}; expected one value, got {listing}")
    return values.pop() if values else None


def _build_evaluators(features: Iterable[Feature]) -> dict[Hashable, Evaluator]:
    merged: dict[Hashable, Requirement] = {}
    for feature in features:
        for requirement in getattr(feature, "requirements", ()):
            key = requirement.key
            merged[key] = merged[key].merge(requirement) if key in merged else requirement
    return {key: requirement.build() for key, requirement in merged.items()}


class FeatureSum:
    """A feature that is the sum of other features, e.g. the same term at running and final knots.

    ``FeatureSum("posture", [Posture(...), Posture(..., terminal=True)])`` carries one weight for
    both parts.

    Args:
        name: Feature name.
        parts: The summed features (their own names only need to be distinct among themselves).
    """

    def __init__(self, name: str, parts: Sequence[Feature]) -> None:
        parts = tuple(parts)
        if not parts:
            raise ValueError("parts must hold at least one feature")
        self.name = name
        self.parts = parts
        self.requirements = tuple(r for p in parts for r in getattr(p, "requirements", ()))
        for size in ("nx", "ndx", "nu"):
            setattr(self, size, _common_size(parts, size))

    def values(self, xs: Array, us: Array, cache: EvaluationCache | None = None) -> Array:
        """Per-knot sum of the parts' values (T + 1,)."""
        if cache is None:
            cache = EvaluationCache.for_features(self.parts, xs, us, derivatives=False)
        return sum(p.values(xs, us, cache) for p in self.parts)

    def derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache | None = None
    ) -> CostDerivatives:
        """Sum of the parts' derivatives."""
        if cache is None:
            cache = EvaluationCache.for_features(self.parts, xs, us, derivatives=True)
        ndx = self.ndx if self.ndx is not None else xs.shape[1]
        out = CostDerivatives.zeros(us.shape[0], ndx, us.shape[1])
        self.add_derivatives(xs, us, cache, 1.0, out)
        return out

    def add_derivatives(
        self, xs: Array, us: Array, cache: EvaluationCache, weight: float, out: CostDerivatives
    ) -> None:
        """Adds ``weight`` times the parts' derivatives to ``out``."""
        for p in self.parts:
            add = getattr(p, "add_derivatives", None)
            if add is not None:
                add(xs, us, cache, weight, out)
            else:
                out.add_scaled(p.derivatives(xs, us, cache), weight)

    def __repr__(self) -> str:
        return f"FeatureSum(name={self.name!r}, parts={len(self.parts)})"
