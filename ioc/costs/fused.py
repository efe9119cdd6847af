"""One compiled pass for the weighted values and derivatives of the common residual features.

A solver evaluates ``w @ phi`` and its derivatives at every iteration; feature by feature, the
numpy calls of a handful of small residuals cost more than their arithmetic at these sizes. The
features whose residual is a selection of the trajectory minus a reference, with an identity
Jacobian (:class:`~ioc.costs.state.StateRegularization` on a Euclidean space,
:class:`~ioc.costs.basic.ControlEffort`, :class:`~ioc.costs.basic.JointVelocity`), or a frame
position (:class:`~ioc.costs.frames.FramePosition`, whose Jacobian is the linear rows of the
shared frame Jacobian) describe themselves by a :class:`FusedTerm`; when every feature of a
:class:`~ioc.costs.base.FeatureSet` does, the set evaluates them all in one numba kernel over the
knots (:class:`FusedPlan`) with the same formulas as the features' own methods (values
``0.5 ||r||^2_W``, gradients ``J^T W r``, Gauss-Newton Hessians ``J^T W J``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from ioc.types import Array

STATE, CONTROL, FRAME_POSITION = 0, 1, 2
"""Kinds of :class:`FusedTerm`."""


@dataclass(frozen=True, eq=False)
class FusedTerm:
    """A feature ``0.5 ||r||^2_W`` in one of the fused forms.

    - ``STATE``: ``r = xs[t, offset : offset + m] - reference``, identity Jacobian on the tangent
      columns ``column .. column + m``;
    - ``CONTROL``: ``r = us[t] - reference``, identity Jacobian on the controls;
    - ``FRAME_POSITION``: ``r = p_frame(q_t) - reference`` (m = 3), Jacobian the linear rows of
      the frame's LOCAL_WORLD_ALIGNED Jacobian on the configuration columns, from the shared
      kinematics of ``requirement`` (a ``KinematicsRequirement``).
    """

    kind: int
    terminal: bool
    weights: Array
    reference: Array
    offset: int = 0
    column: int = 0
    frame: int = -1
    requirement: Any = None


class FusedPlan:
    """The fused evaluation of a feature set whose features all have a :class:`FusedTerm`."""

    def __init__(self, terms: Sequence[FusedTerm]) -> None:
        K, M = len(terms), max(t.weights.size for t in terms)
        self._frames = tuple(t.frame for t in terms)
        # The kinematics' key is the model's id, so it is looked up at each call (a plan may
        # come through pickle).
        self._requirement = next((t.requirement for t in terms if t.kind == FRAME_POSITION), None)
        self._slots = ({}, _slots(self._frames, {}))  # the frames' slots in the last kinematics
        self._kind = np.array([t.kind for t in terms], dtype=np.int64)
        self._terminal = np.array([t.terminal for t in terms], dtype=np.bool_)
        self._size = np.array([t.weights.size for t in terms], dtype=np.int64)
        self._offset = np.array([t.offset for t in terms], dtype=np.int64)
        self._column = np.array([t.column for t in terms], dtype=np.int64)
        self._W, self._reference = np.zeros((K, M)), np.zeros((K, M))
        for k, t in enumerate(terms):
            self._W[k, : t.weights.size] = t.weights
            self._reference[k, : t.reference.size] = t.reference

    @classmethod
    def of(cls, features: Sequence[Any]) -> FusedPlan | None:
        """The plan of these features, or None unless each has a term (one kinematics at most)."""
        terms = [getattr(f, "fused_term", lambda: None)() for f in features]
        if not terms or any(t is None for t in terms):
            return None
        if len({t.requirement.key for t in terms if t.kind == FRAME_POSITION}) > 1:
            return None
        return cls(terms)

    def _kinematics(self, cache: Any) -> tuple[Array, Array, Array]:
        """Frame positions (T + 1, F, 3), Jacobians (T + 1, F, 6, nv) (or none) and slots."""
        if self._requirement is None:
            return _NO_POSITIONS, _NO_JACOBIANS, self._slots[1]
        kin = cache.get(self._requirement.key)
        jacobians = _NO_JACOBIANS if kin.jacobians is None else kin.jacobians
        cached = self._slots  # read once: another thread may replace it
        if cached[0] is not kin.frame_slot:  # an evaluator keeps its dict
            cached = self._slots = (kin.frame_slot, _slots(self._frames, kin.frame_slot))
        return kin.positions, jacobians, cached[1]

    def values(self, xs: Array, us: Array, weights: Array, cache: Any) -> Array:
        """Per-knot values of ``weights @ phi``, (T + 1,)."""
        positions, jacobians, slots = self._kinematics(cache)
        out = np.zeros(us.shape[0] + 1)
        self._run(xs, us, weights, slots, positions, jacobians, False, out, *_NO_DERIVATIVES)
        return out

    def add_derivatives(self, xs: Array, us: Array, weights: Array, cache: Any, out: Any) -> None:
        """Adds the derivatives of ``weights @ phi`` to ``out`` (a ``CostDerivatives``)."""
        positions, jacobians, slots = self._kinematics(cache)
        self._run(
            xs, us, weights, slots, positions, jacobians, True, _NO_VALUES, out.lx, out.lu,
            out.lxx, out.luu,
        )  # fmt: skip

    def _run(self, xs, us, weights, slots, positions, jacobians, derivatives, *outputs) -> None:
        _evaluate(
            xs, us, np.asarray(weights, dtype=float), self._kind, self._terminal, self._size,
            self._offset, self._column, self._W, self._reference, slots, positions, jacobians,
            derivatives, *outputs,
        )  # fmt: skip


_NO_POSITIONS = np.zeros((0, 1, 3))
_NO_JACOBIANS = np.zeros((0, 1, 6, 1))
_NO_VALUES = np.zeros(0)
_NO_DERIVATIVES = (np.zeros((0, 1)), np.zeros((0, 1)), np.zeros((0, 1, 1)), np.zeros((0, 1, 1)))


def _slots(frames: Sequence[int], frame_slot: dict[int, int]) -> Array:
    return np.array([frame_slot.get(f, -1) for f in frames], dtype=np.int64)


@numba.njit(cache=True)
def _residuals(
    xs, us, kind, terminal, size, offset, reference, slots, positions, k, r
):  # pragma: no cover
    """The residuals of term ``k`` at its knots into ``r`` (T + 1, M); returns its knots."""
    T = us.shape[0]
    start, stop = (T, T + 1) if terminal[k] else (0, T)
    m, ref, c = size[k], reference[k], offset[k]
    for t in range(start, stop):
        if kind[k] == STATE:
            for i in range(m):
                r[t, i] = xs[t, c + i] - ref[i]
        elif kind[k] == CONTROL:
            for i in range(m):
                r[t, i] = us[t, i] - ref[i]
        else:
            for i in range(m):
                r[t, i] = positions[t, slots[k], i] - ref[i]
    return start, stop


@numba.njit(cache=True)
def _evaluate(
    xs, us, weights, kind, terminal, size, offset, column, W, reference, slots, positions,
    jacobians, derivatives, values, lx, lu, lxx, luu,
):  # pragma: no cover  # fmt: skip
    """Adds ``weights[k] 0.5 ||r_k||^2_W`` of every term ``k`` at its knots to ``values``.

    With ``derivatives``, adds ``weights[k] J^T W r`` and ``weights[k] J^T W J`` to ``lx .. luu``
    instead. A numba kernel over three residual kinds, above the complexity bound of 15 for one
    compiled pass.
    """
    nv = jacobians.shape[3]
    r = np.empty((us.shape[0] + 1, W.shape[1]))
    for k in range(kind.shape[0]):
        w = weights[k]
        if w == 0.0:
            continue
        start, stop = _residuals(
            xs, us, kind, terminal, size, offset, reference, slots, positions, k, r
        )
        for t in range(start, stop):
            if not derivatives:
                s = 0.0
                for i in range(size[k]):
                    s += r[t, i] * r[t, i] * W[k, i]
                values[t] += w * (0.5 * s)
                continue
            for i in range(size[k]):
                wW = w * W[k, i]
                if kind[k] == STATE:
                    c = column[k] + i
                    lx[t, c] += wW * r[t, i]
                    lxx[t, c, c] += wW
                elif kind[k] == CONTROL:
                    lu[t, i] += wW * r[t, i]
                    luu[t, i, i] += wW
                else:
                    for a in range(nv):
                        Ja = jacobians[t, slots[k], i, a]
                        if Ja != 0.0:
                            lx[t, a] += Ja * (wW * r[t, i])
                            wJ = wW * Ja
                            for b in range(nv):
                                lxx[t, a, b] += wJ * jacobians[t, slots[k], i, b]
