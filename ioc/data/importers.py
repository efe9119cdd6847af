"""Importers of third-party recorded demonstrations into :class:`~ioc.data.DemoSet`.

Two public data sets of real (human) demonstrations, both GPL-3.0 and therefore never shipped
inside the package: they are read at run time from the shared data folder
(:func:`shared_data_dir`, ``../shared/data`` next to the repository, or ``$IOC_SHARED_DATA``).

PbDlib "2Dletters" (:func:`load_pbdlib_letter`, files ``A.mat`` ... ``M.mat``). MATLAB v5 with
one variable ``demos``, a 1 x K cell array (K = 10..16) of structs with fields ``pos``, ``vel``
and ``acc``, each 2 x 200 (rows x, y; columns time samples). The demonstrations were resampled
to 200 samples upstream; ``vel`` equals ``numpy.gradient(pos, 0.01, axis=1)`` to rounding, so
the nominal time base is 200 samples of 0.01 s (not the original recording clock). Positions
are in arbitrary tablet units (within about [-11, 11]), velocities in units/s. They become
demos of the 2-D point mass (``robots.load("point_mass", dim=2)``): ``q`` = (x, y), ``v`` =
``vel``; ``acc`` is checked for shape but not stored (a Demonstration has no acceleration key).

ds-opt demonstrations (:func:`load_ds_opt`, N. Figueroa). MATLAB v5 with a variable ``data``, a
cell array (1 x K or K x 1) of (2 d) x N matrices: rows 0..d-1 positions, rows d..2d-1
velocities, columns time samples; N differs between demos. Some files store a scalar ``dt``.

- 3-D files (``3D_*.mat``, ``3D-*.mat``, d = 3): kinesthetic demonstrations on a KUKA LWR 4+,
  end-effector positions in the robot base frame in metres (velocities in m/s), about 100 Hz.
  They become task-space demos: ``p`` (N, 3) of frame ``"end_effector"`` of robot
  ``"kuka_lwr4"`` (a label: the arm is not in the ``robots`` registry, and the demos hold no
  joint angles). A task-space Demonstration has no velocity key, so the recorded velocities are
  dropped; ``point_mass=True`` keeps them by loading the positions as ``q`` and the velocities
  as ``v`` of the 3-D point mass instead.
- 2-D files (``2D_*.mat``, d = 2): drawn with a GUI, arbitrary units. They become demos of the
  2-D point mass: ``q`` = positions, ``v`` = velocities.

When a file stores no ``dt`` it is estimated by least squares from the recording itself,
``diff(pos) ~ dt * (v_k + v_{k+1}) / 2`` over every demo (0.0096-0.012 s for these files).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ioc.data import matfile
from ioc.data.base import Demonstration
from ioc.data.demoset import DemoSet
from ioc.data.io import DemoFileError
from ioc.errors import ValidationError

__all__ = ["load_ds_opt", "load_pbdlib_letter", "shared_data_dir"]

PBDLIB_DT = 0.01
"""Nominal sampling step (s) of the PbDlib letters: their ``vel`` is the gradient of ``pos``
at this step."""
PBDLIB_SOURCE = "PbDlib 2Dletters (Idiap Research Institute), GPL-3.0"
DS_OPT_SOURCE = "ds-opt demonstrations (N. Figueroa, EPFL LASA), GPL-3.0"
DS_OPT_ROBOT = "kuka_lwr4"
"""Robot label of the 3-D ds-opt demos (not a ``robots`` registry name)."""
DS_OPT_FRAME = "end_effector"
"""Frame label of the 3-D ds-opt positions."""


def shared_data_dir() -> Path | None:
    """The shared folder of third-party demonstration data, if there is one.

    ``$IOC_SHARED_DATA`` when set, else ``../shared/data`` relative to the repository root (the
    parent of the ``ioc`` package).

    Returns:
        The folder, or None when it does not exist.
    """
    override = os.environ.get("IOC_SHARED_DATA")
    if override:
        folder = Path(override)
    else:
        folder = Path(__file__).resolve().parents[2].parent / "shared" / "data"
    return folder if folder.is_dir() else None


def load_pbdlib_letter(path: str | os.PathLike, *, dt: float | None = None) -> DemoSet:
    """Reads one PbDlib 2Dletters file (module docstring) as 2-D point-mass demonstrations.

    Args:
        path: A letter file such as ``.../pbdlib_2Dletters/C.mat``.
        dt: Sampling step in seconds; None uses the nominal 0.01 s (:data:`PBDLIB_DT`).

    Returns:
        A set of K demos named ``"<letter>_<i>"`` with ``t`` (200,), ``q`` and ``v`` (200, 2),
        robot ``"point_mass"``, the set's ``dt``, units and source filled in.

    Raises:
        FileNotFoundError: If there is no such file.
        DemoFileError: If the file is not a MAT file or lacks the ``demos`` layout (the message
            names the file, the variable and the field), or is truncated or corrupt.
        ValidationError: If ``dt`` is not a positive number.
    """
    path = Path(path)
    dt = _positive_dt(PBDLIB_DT if dt is None else dt)
    _, cells = _cells(
        path, "demos", "a PbDlib 2Dletters file with a 1 x K cell array",
        "structs with fields pos, vel, acc",
    )  # fmt: skip
    demos = []
    for i, cell in enumerate(cells.ravel()):
        where = f"{path}: demos{{{i + 1}}}"
        fields = cell.dtype.names if isinstance(cell, np.ndarray) else None
        if fields and cell.size != 1:
            raise DemoFileError(
                f"{where} is a struct array of shape {cell.shape}; expected one struct with "
                "fields pos, vel, acc"
            )
        if not fields or not {"pos", "vel"} <= set(fields):
            raise DemoFileError(
                f"{where} has fields {fields}; expected a struct with fields pos, vel, acc"
            )
        arrays = {}
        for key in ("pos", "vel", "acc"):
            if key not in fields:
                continue
            array = _numeric(cell[key].ravel()[0], f"{where}.{key}")
            if array.ndim != 2 or array.shape[0] != 2 or array.shape[1] < 2:
                raise DemoFileError(
                    f"{where}.{key} has shape {array.shape}; expected (2, N) with N >= 2"
                )
            if arrays and array.shape != arrays["pos"].shape:
                raise DemoFileError(
                    f"{where}.{key} has shape {array.shape}; expected {arrays['pos'].shape} as pos"
                )
            arrays[key] = array
        N = arrays["pos"].shape[1]
        demos.append(
            Demonstration(
                f"{path.stem}_{i}",
                dt * np.arange(N),
                q=arrays["pos"].T,
                v=arrays["vel"].T,
                robot="point_mass",
            )
        )
    return DemoSet(
        demos,
        robot="point_mass",
        dt=dt,
        units={"t": "s", "q": "tablet units", "v": "tablet units/s"},
        source=f"{PBDLIB_SOURCE}: {path.name}",
    )


def load_ds_opt(
    path: str | os.PathLike, *, dt: float | None = None, point_mass: bool = False
) -> DemoSet:
    """Reads one ds-opt demonstration file (module docstring).

    Args:
        path: A file such as ``.../ds_opt_demos/3D_sink.mat``.
        dt: Sampling step in seconds; None uses the file's ``dt`` or, without one, the least
            squares estimate from positions and velocities.
        point_mass: For 3-D files, load positions and velocities as ``q`` and ``v`` of the 3-D
            point mass instead of task-space positions ``p`` (which drop the velocities).
            2-D files always load on the 2-D point mass.

    Returns:
        A set of K demos named ``"<file stem>_<i>"``. 3-D: ``p`` (N_k, 3), frame
        ``"end_effector"``, robot ``"kuka_lwr4"``, units SI (or ``q``, ``v`` (N_k, 3) on
        ``"point_mass"``). 2-D: ``q``, ``v`` (N_k, 2) on ``"point_mass"``, GUI units.

    Raises:
        FileNotFoundError: If there is no such file.
        DemoFileError: If the file is not a MAT file or lacks the ``data`` layout (the message
            names the file, the variable and the cell), is truncated or corrupt, or its
            stored or estimated ``dt`` is not positive.
        ValidationError: If ``dt`` is not a positive number.
    """
    path = Path(path)
    content, cells = _cells(path, "data", "a ds-opt file with a cell array", "(2 d) x N matrices")
    matrices = []
    for i, cell in enumerate(cells.ravel()):
        where = f"{path}: data{{{i + 1}}}"
        X = _numeric(cell, where)
        rows = matrices[0].shape[0] if matrices else X.shape[0] if X.ndim == 2 else -1
        if X.ndim != 2 or X.shape[0] not in (4, 6) or X.shape[0] != rows or X.shape[1] < 2:
            expected = f"({rows}, N)" if matrices else "(2 d, N) with d = 2 or 3"
            raise DemoFileError(f"{where} has shape {X.shape}; expected {expected}, N >= 2")
        matrices.append(X)
    d = matrices[0].shape[0] // 2
    if dt is not None:
        dt = _positive_dt(dt)
    elif "dt" in content:
        stored = _numeric(content["dt"], f"{path}: variable 'dt'")
        if stored.size != 1:
            raise DemoFileError(f"{path}: variable 'dt' has shape {stored.shape}; expected 1 x 1")
        dt = _positive_dt(stored.ravel()[0], f"{path}: variable 'dt'", DemoFileError)
    else:
        steps = np.concatenate([np.diff(X[:d], axis=1).ravel() for X in matrices])
        mean_v = np.concatenate([(0.5 * (X[d:, :-1] + X[d:, 1:])).ravel() for X in matrices])
        with np.errstate(all="ignore"):  # zero or huge velocities: refused just below
            estimate = float(steps @ mean_v / (mean_v @ mean_v))
        dt = _positive_dt(
            estimate, f"{path}: dt estimated from the positions and velocities", DemoFileError
        )
    task_space = d == 3 and not point_mass
    robot = DS_OPT_ROBOT if task_space else "point_mass"
    demos = []
    for i, X in enumerate(matrices):
        t = dt * np.arange(X.shape[1])
        name = f"{path.stem}_{i}"
        if task_space:
            demos.append(Demonstration(name, t, p=X[:d].T, frame=DS_OPT_FRAME, robot=robot))
        else:
            demos.append(Demonstration(name, t, q=X[:d].T, v=X[d:].T, robot=robot))
    if d == 3:
        units = {"t": "s", "p": "m"} if task_space else {"t": "s", "q": "m", "v": "m/s"}
    else:
        units = {"t": "s", "q": "GUI units", "v": "GUI units/s"}
    return DemoSet(
        demos,
        robot=robot,
        frame=DS_OPT_FRAME if task_space else None,
        dt=dt,
        units=units,
        source=f"{DS_OPT_SOURCE}: {path.name}",
    )


def _cells(path: Path, variable: str, kind: str, items: str) -> tuple[dict, np.ndarray]:
    """A MAT file's variables (:func:`ioc.data.matfile.load`) and its cell array ``variable``."""
    content = matfile.load(path)
    if variable not in content:
        raise DemoFileError(
            f"{path}: no variable {variable!r}; expected {kind} {variable!r} of {items} "
            f"(found variables: {_names(content)})"
        )
    cells = np.asarray(content[variable])
    if cells.dtype != object or cells.size == 0:
        raise DemoFileError(
            f"{path}: variable {variable!r} is a {cells.dtype} array of shape {cells.shape}; "
            f"expected a non-empty cell array of {items}"
        )
    return content, cells


def _names(content: dict) -> str:
    return ", ".join(k for k in content if not k.startswith("__")) or "none"


def _numeric(value: object, where: str) -> np.ndarray:
    array = np.asarray(value)
    if array.dtype.kind not in "fiu":  # complex, logical, char, cell or struct: not a matrix
        raise DemoFileError(f"{where} is a {array.dtype} array; expected a real numeric matrix")
    array = array.astype(float)
    if not np.all(np.isfinite(array)):
        raise DemoFileError(f"{where} holds NaN or infinite values")
    return array


def _positive_dt(dt: float, where: str = "dt", error: type[ValueError] = ValidationError) -> float:
    """``dt`` as a float, else ``error`` (DemoFileError when the value comes from the file)."""
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise error(f"{where} must be a positive number of seconds; got {dt!r}") from None
    if not (math.isfinite(dt) and dt > 0):
        raise error(f"{where} must be a positive number of seconds; got {dt!r}")
    return dt
