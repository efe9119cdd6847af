"""Compiled per-knot loops for Pinocchio models: one native call per sweep.

The shooting solvers cross from Python into Pinocchio once per knot in three places: the
closed-loop rollout of the line search (one ``aba`` per knot), the linearization (one
``computeABADerivatives``) and the joint kinematics of the frame features (one
``computeJointJacobians``). :file:`shooting.cpp` runs each of these loops over the whole horizon in
one call, calling the Pinocchio library that the ``pin`` wheel ships (the same compiled code as
its Python bindings, so the results are those of the Python path) through ``boost::python``'s
converters for ``pinocchio.Model`` and ``pinocchio.Data``.

**Build and ABI.** A module compiled against one Pinocchio must never be loaded with another, and
pip's isolated build environment may hold another ``pin`` than the one the user runs. So nothing
is compiled at install: the module is built after it, against the *installed* ``pin``, into a
per-version cache, ``$IOC_NATIVE_CACHE`` or ``~/.cache/ioc/native/<key>/``, where the key hashes
the source, the Pinocchio, eigenpy and Python versions and the library paths; a module is loaded
only from its own key's folder and only if the Pinocchio version it was compiled against (which it
reports) is the running one. ``python -m ioc.native build`` builds it (the README's set-up runs
it, so CI compiles before the tests, never inside them); until then the Python path runs and a
one-time log note says how to build. (Nothing compiles behind the user's back: on a shared
machine a build in every virtual environment's test run costs minutes of CPU each.) Without a
compiler, headers or libraries, or after a failed build, the Python/numba path runs with the same
results (to rounding in the torque of under-actuated models) and one logged warning;
``IOC_NATIVE=0`` turns the compiled path off. The flags (:data:`ioc.native.build.FLAGS`) are part
of the key. One build takes about 90 s of CPU.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

from ioc.native.build import BuildError, build_module, cache_dir, command

__all__ = ["BuildError", "build_module", "cache_dir", "kernels", "path"]

logger = logging.getLogger(__name__)

_UNSET = object()
_loaded: Any = _UNSET


def kernels() -> ModuleType | None:
    """The compiled module of this process, or None (then the Python path runs).

    Decided once per process, so a solve never switches paths half-way.
    """
    global _loaded
    if _loaded is _UNSET:
        _loaded = _load()
    return _loaded


def path() -> str:
    """Which path this process runs, in words, for benchmarks to print beside their times."""
    return "compiled kernels (ioc.native)" if kernels() is not None else "Python (no native build)"


def _load() -> ModuleType | None:
    if os.environ.get("IOC_NATIVE", "1") == "0":
        return None
    import pinocchio

    folder = cache_dir()
    path = folder / "_ioc_native.so"
    if not path.exists():
        return _not_built(folder, pinocchio.__version__)
    module = _import(path)
    if module is None or module.pinocchio_version != pinocchio.__version__:
        logger.info("ioc: compiled solver kernels at %s do not load; using the Python path", path)
        return None
    return module


def _not_built(folder: Path, version: str) -> None:
    """Logs the one note of a process without the module."""
    try:
        command(folder / "probe.so")  # raises BuildError without a compiler or headers
    except BuildError as error:
        logger.warning(
            "ioc: compiled solver kernels unavailable (%s); using the Python path", error
        )
        return None
    if (folder / "build.log").exists():
        logger.warning(
            "ioc: compiled solver kernels failed to build (see %s); using the Python path",
            folder / "build.log",
        )
        return None
    logger.info(
        "ioc: compiled solver kernels not built for pin %s; using the Python path "
        "(build them with: python -m ioc.native build)",
        version,
    )
    return None


def _import(path: Path) -> ModuleType | None:
    import importlib.util

    try:
        spec = importlib.util.spec_from_file_location("_ioc_native", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except (ImportError, OSError) as error:
        logger.info("ioc: cannot load %s: %s", path, error)
        return None
    sys.modules.setdefault("_ioc_native", module)
    return module
