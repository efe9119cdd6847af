"""The memory a problem will need, estimated before it is built, against what the machine has.

A size typed by mistake must be refused with a figure, not end in a ``MemoryError`` (or the
kernel's out-of-memory killer) minutes later. Two things grow with the size of a problem:

- Pinocchio's ``Data`` of a model holds, besides ``nv x nv`` matrices, four ``nv x nv x nv``
  tensors of second derivatives of the inverse dynamics: about ``32 nv^3`` bytes per ``Data``
  (measured on ``planar_arm``: 37.5 MB at nv = 100, 267 MB at nv = 200), and a problem keeps a
  few of them (the dynamics', the cost's kinematics, the start's equilibrium);
- a solve stores per knot the state, control, gains and the derivative blocks of the dynamics,
  cost and value function: a few ``ndx x ndx`` and ``ndx x nu`` matrices.
"""

from __future__ import annotations

import os

from ioc.errors import ValidationError

DATA_COPIES = 3
"""Pinocchio ``Data`` objects alive at once for one problem (dynamics, kinematics, start)."""


def pinocchio_data_bytes(nv: int) -> int:
    """Bytes of one Pinocchio ``Data`` of a model with ``nv`` velocities (module docstring)."""
    return 32 * nv**3 + 200 * nv**2 + 10_000 * nv


def solve_bytes(horizon: int, ndx: int, nu: int) -> int:
    """Bytes a solver's arrays take over a horizon (derivative blocks, gains, trajectories)."""
    per_knot = 6 * ndx * ndx + 6 * ndx * nu + 3 * nu * nu + 4 * (ndx + nu)
    return 8 * (horizon + 1) * per_knot


def available_memory() -> int:
    """Bytes the process may still allocate: ``MemAvailable`` on Linux, else physical memory."""
    try:
        with open("/proc/meminfo", "rb") as handle:
            for line in handle:
                if line.startswith(b"MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # unknown: do not refuse on a guess
        return 2**62


def check_fits(what: str, needed: int) -> None:
    """Raises if ``needed`` bytes exceed the available memory.

    Raises:
        ValidationError: Naming ``what``, the estimate and the available memory.
    """
    available = available_memory()
    if needed > available:
        raise ValidationError(
            f"{what} needs about {_size(needed)} of memory; this machine has {_size(available)} "
            "available"
        )


def _size(n: int) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n / 1e3:.3g} kB"
