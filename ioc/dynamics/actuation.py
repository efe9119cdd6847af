"""Actuation maps from controls to generalized forces.

``LinearActuation`` is ``tau(x, u) = B u - diag(damping) v``: fully actuated arms (``B = I``),
under-actuated joint subsets (``B`` selects joints) and floating bases driven by thrusters or rotor
controls (``B`` maps controls to the body wrench, linear then angular, in the local frame as
Pinocchio's free-flyer expects), with optional viscous damping on the velocities.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ioc.errors import ShapeError


class LinearActuation:
    """``tau = B u - damping * v`` with a constant actuation matrix.

    Args:
        matrix: Actuation matrix ``B``, shape (nv, nu).
        damping: Viscous damping coefficients, shape (nv,); zeros when omitted.

    Raises:
        ShapeError: If the shapes disagree.
    """

    def __init__(self, matrix: npt.ArrayLike, damping: npt.ArrayLike | None = None) -> None:
        B = np.array(matrix, dtype=float)
        if B.ndim != 2:
            raise ShapeError(f"matrix has shape {B.shape}; expected (nv, nu)")
        nv = B.shape[0]
        d = np.zeros(nv) if damping is None else np.array(damping, dtype=float)
        if d.shape != (nv,):
            raise ShapeError(f"damping has shape {d.shape}; expected (nv,) = ({nv},)")
        if not (np.all(np.isfinite(B)) and np.all(np.isfinite(d))):
            raise ValueError("matrix and damping must be finite")
        B.setflags(write=False)
        d.setflags(write=False)
        self.matrix = B
        self.damping = d

    @classmethod
    def full(cls, nv: int) -> LinearActuation:
        """Every joint actuated directly: ``B = I`` (nv, nv)."""
        return cls(np.eye(nv))

    @classmethod
    def joints(cls, nv: int, indices: npt.ArrayLike) -> LinearActuation:
        """Only the velocity indices ``indices`` actuated, one control each, in that order."""
        idx = np.asarray(indices, dtype=int)
        if idx.ndim != 1 or idx.size == 0 or idx.min() < 0 or idx.max() >= nv:
            raise ValueError(f"indices must be a non-empty list within [0, {nv}); got {idx}")
        B = np.zeros((nv, idx.size))
        B[idx, np.arange(idx.size)] = 1.0
        return cls(B)

    @property
    def nv(self) -> int:
        """Number of generalized velocities."""
        return self.matrix.shape[0]

    @property
    def nu(self) -> int:
        """Number of controls."""
        return self.matrix.shape[1]

    @property
    def damped(self) -> bool:
        """Whether any damping coefficient is non-zero."""
        return bool(np.any(self.damping))

    def __repr__(self) -> str:
        return f"LinearActuation(nv={self.nv}, nu={self.nu}, damped={self.damped})"
