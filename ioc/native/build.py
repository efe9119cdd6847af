"""Builds the compiled kernels of :mod:`ioc.native` against the installed Pinocchio.

The compiler is the system's C++ compiler (``$CXX`` or ``c++``); headers and libraries come from
the ``cmeel.prefix`` of the installed wheels (``pin``, ``eigenpy``, ``cmeel-boost``,
``cmeel-eigen``) and Python's own include folder. One translation unit, about 90 s of CPU on a
2-core machine (most of it parsing boost.python and Pinocchio headers).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

SOURCE = Path(__file__).with_name("shooting.cpp")


class BuildError(RuntimeError):
    """The compiled kernels could not be built (no compiler, headers or libraries)."""


def _prefix() -> Path:
    import pinocchio

    # .../site-packages/cmeel.prefix/lib/python3.X/site-packages/pinocchio/__init__.py
    return Path(pinocchio.__file__).resolve().parents[4]


FLAGS = (
    "-O2", "-std=c++17", "-shared", "-fPIC", "-ffp-contract=off",
    # Pinocchio's internal asserts (on in headers without NDEBUG) abort the process on a
    # diverged trial state; the pin wheel's own library is built with NDEBUG, as is this.
    "-DNDEBUG",
    "-DBOOST_PYTHON_MAX_ARITY=24", "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
)  # fmt: skip
"""Compiler flags; part of the cache key, so a change of flags builds a new module."""


def cache_dir() -> Path:
    """The folder of the module for this source, Pinocchio, eigenpy and Python."""
    import eigenpy
    import pinocchio

    root = os.environ.get("IOC_NATIVE_CACHE") or Path.home() / ".cache" / "ioc" / "native"
    key = "|".join(
        (
            SOURCE.read_text(),
            " ".join(FLAGS),
            pinocchio.__version__,
            getattr(eigenpy, "__version__", "?"),
            sys.version,
            str(_prefix()),
        )
    )
    name = f"pin{pinocchio.__version__}-py{sys.version_info[0]}{sys.version_info[1]}"
    return Path(root) / f"{name}-{hashlib.sha256(key.encode()).hexdigest()[:16]}"


def command(output: Path) -> list[str]:
    """The compiler command line that builds ``output``."""
    prefix = _prefix()
    include, lib = prefix / "include", prefix / "lib"
    python = f"boost_python{sys.version_info[0]}{sys.version_info[1]}"
    chosen = os.environ.get("CXX")
    compiler = shutil.which(chosen) if chosen else shutil.which("c++") or shutil.which("g++")
    if compiler is None:
        raise BuildError(f"no C++ compiler {chosen or 'c++'} found (set CXX)")
    for needed in (include / "pinocchio", include / "eigen3", include / "boost" / "python.hpp"):
        if not needed.exists():
            raise BuildError(f"missing {needed} (install cmeel-eigen and pin)")
    return [
        compiler, *FLAGS,
        f"-I{include}", f"-I{include / 'eigen3'}", f"-I{sysconfig.get_paths()['include']}",
        str(SOURCE), "-o", str(output), f"-L{lib}", "-lpinocchio_default", f"-l{python}",
        f"-Wl,-rpath,{lib}",
    ]  # fmt: skip


def build_module() -> Path:
    """Compiles the module into its cache folder (atomically) and returns its path.

    Raises:
        BuildError: If a compiler, header or library is missing or the compiler fails.
    """
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / "_ioc_native.so"
    partial = folder / f"_ioc_native.{os.getpid()}.so"
    start = time.monotonic()
    done = subprocess.run(command(partial), capture_output=True, text=True)
    if done.returncode != 0:
        (folder / "build.log").write_text(done.stdout + done.stderr)
        raise BuildError(f"the compiler failed; see {folder / 'build.log'}")
    os.replace(partial, target)
    (folder / "build.log").write_text(f"built in {time.monotonic() - start:.1f} s\n")
    return target
