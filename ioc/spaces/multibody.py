"""The state space of a Pinocchio model: ``x = (q, v)`` on the configuration manifold.

The tangent space has size ``2 nv``. ``integrate`` and ``difference`` are Pinocchio's on ``q``
and plain arithmetic on ``v``, exactly as Crocoddyl's ``StateMultibody``. It sits beside the
other state spaces (not in :mod:`ioc.dynamics`) because costs, alignment and data use it without
any dynamics.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ioc.lie import log6_quaternions
from ioc.types import Array

__all__ = ["MultibodySpace"]


class MultibodySpace:
    """State space ``(q, v)`` of a Pinocchio model.

    Args:
        model: The Pinocchio model.
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.nq, self.nv = model.nq, model.nv
        self.nx, self.ndx = model.nq + model.nv, 2 * model.nv
        self.euclidean = all(j.nq == j.nv for j in model.joints)
        # Unbounded revolute joints store (cos, sin); see difference() for why they are redone here.
        circles = [j for j in model.joints[1:] if j.nq == 2 and j.nv == 1]
        self._circle_q = np.array([j.idx_q for j in circles], dtype=int)
        self._circle_v = np.array([j.idx_v for j in circles], dtype=int)
        self._random_low, self._random_high = self._random_ranges(model)

    def integrate(self, x: Array, dx: Array) -> Array:
        """Returns ``x (+) dx``: ``(integrate(q, dq), v + dv)``."""
        nq, nv = self.nq, self.nv
        return np.concatenate((pin.integrate(self.model, x[:nq], dx[:nv]), x[nq:] + dx[nv:]))

    def difference(self, x0: Array, x1: Array) -> Array:
        """Returns ``x1 (-) x0``: ``(difference(q0, q1), v1 - v0)``.

        The angle of an unbounded revolute joint is recomputed as ``atan2`` of the relative
        rotation: Pinocchio's SO(2) log returns 0 whenever rounding pushes the trace of the
        relative rotation above 2, which collapses relative angles below about 1e-8 rad and makes
        finite differences through ``difference`` noisy. Elsewhere the two agree to rounding.
        """
        nq = self.nq
        dq = pin.difference(self.model, x0[:nq], x1[:nq])
        if self._circle_q.size:
            i = self._circle_q
            c0, s0, c1, s1 = x0[i], x0[i + 1], x1[i], x1[i + 1]
            dq[self._circle_v] = np.arctan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
        return np.concatenate((dq, x1[nq:] - x0[nq:]))

    def integrate_jacobians(self, x: Array, dx: Array) -> tuple[Array, Array]:
        """Jacobians of ``integrate`` with respect to ``x`` and ``dx``, (ndx, ndx) each."""
        nq, nv = self.nq, self.nv
        Jx, Jdx = np.eye(self.ndx), np.eye(self.ndx)
        Jx[:nv, :nv], Jdx[:nv, :nv] = pin.dIntegrate(self.model, x[:nq], dx[:nv])
        return Jx, Jdx

    def difference_jacobians(self, x0: Array, x1: Array) -> tuple[Array, Array]:
        """Jacobians of ``difference`` with respect to ``x0`` and ``x1``, (ndx, ndx) each."""
        nq, nv = self.nq, self.nv
        J0, J1 = -np.eye(self.ndx), np.eye(self.ndx)
        J0[:nv, :nv], J1[:nv, :nv] = pin.dDifference(self.model, x0[:nq], x1[:nq])
        return J0, J1

    def neutral(self) -> Array:
        """Returns ``(neutral(model), 0)``."""
        return np.concatenate((pin.neutral(self.model), np.zeros(self.nv)))

    def random(self, rng: np.random.Generator) -> Array:
        """Returns a random state.

        ``q`` is the neutral configuration moved by a tangent vector drawn uniformly within the
        joint limits (within [-pi, pi] per tangent coordinate where a joint has no finite limits,
        such as continuous joints and free-flyers); ``v`` is standard normal.
        """
        dq = rng.uniform(self._random_low, self._random_high)
        q = pin.integrate(self.model, pin.neutral(self.model), dq)
        return np.concatenate((q, rng.standard_normal(self.nv)))

    @staticmethod
    def _random_ranges(model: pin.Model) -> tuple[Array, Array]:
        low, high = np.full(model.nv, -np.pi), np.full(model.nv, np.pi)
        for joint in model.joints[1:]:
            if joint.nq != joint.nv:
                continue
            iq, iv = (
                slice(joint.idx_q, joint.idx_q + joint.nq),
                slice(joint.idx_v, joint.idx_v + joint.nv),
            )
            lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
            finite = (
                (np.abs(lo) < 1e6) & (np.abs(hi) < 1e6) & (hi > lo)
            )  # URDFs write "none" as huge
            low[iv] = np.where(finite, lo, -np.pi)
            high[iv] = np.where(finite, hi, np.pi)
        return low, high

    def __repr__(self) -> str:
        return f"MultibodySpace(nq={self.nq}, nv={self.nv}, euclidean={self.euclidean})"

    def difference_many(self, x0s: Array, x1s: Array) -> Array:
        """Row-wise :meth:`difference`: ``x1s[i] (-) x0s[i]``, vectorized over the rows.

        Vector-space joints subtract, unbounded revolute joints take the ``atan2`` of
        :meth:`difference`, and a free-flyer follows Pinocchio's SE(3) difference through the
        relative quaternion (``log6`` of ``explog-quaternion.hxx``, with its Taylor branches), so
        the result agrees with :meth:`difference` to rounding. Models with other joints
        (spherical, planar) fall back to :meth:`difference` per row.

        Args:
            x0s: States (M, nx).
            x1s: States (M, nx).

        Returns:
            Tangent vectors, shape (M, ndx).
        """
        x0s, x1s = np.asarray(x0s, dtype=float), np.asarray(x1s, dtype=float)
        joints = self.model.joints[1:]
        free_flyer = "JointModelFreeFlyer"
        if not all(j.nq == j.nv or j.nv == 1 or j.shortname() == free_flyer for j in joints):
            rows = [self.difference(a, b) for a, b in zip(x0s, x1s, strict=True)]
            return np.array(rows).reshape(x0s.shape[0], self.ndx)
        out = np.empty((x0s.shape[0], self.ndx))
        out[:, self.nv :] = x1s[:, self.nq :] - x0s[:, self.nq :]
        for joint in joints:
            q0 = x0s[:, joint.idx_q : joint.idx_q + joint.nq]
            q1 = x1s[:, joint.idx_q : joint.idx_q + joint.nq]
            dq = out[:, joint.idx_v : joint.idx_v + joint.nv]
            if joint.nq == joint.nv:
                dq[:] = q1 - q0
                continue
            if joint.nv == 1:  # (cos, sin)
                c0, s0, c1, s1 = q0[:, 0], q0[:, 1], q1[:, 0], q1[:, 1]
                dq[:, 0] = np.arctan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
                continue
            dq[:] = log6_quaternions(q0, q1)  # free-flyer (p, quaternion (x, y, z, w))
        return out
