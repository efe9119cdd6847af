"""The public names import, and lazily: `import ioc` and `ioc --help` load no heavy dependency.

Timing lives in scripts/bench_import.py; these tests check which modules get loaded.
"""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import ioc

HEAVY = ("numpy", "pinocchio", "numba", "scipy", "casadi", "meshcat", "robots")


def loaded_after(code: str) -> set[str]:
    script = (
        f"{code}\nimport sys\nprint(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


@pytest.mark.parametrize("name", ioc.__all__)
def test_every_public_name_imports(name):
    namespace: dict = {}
    exec(f"from ioc import {name}", namespace)  # the statement users write
    assert namespace[name] is getattr(ioc, name)
    assert name in dir(ioc)


def test_public_names_come_from_their_modules():
    for module, names in ioc._EXPORTS.items():
        for name in names:
            assert getattr(ioc, name) is getattr(importlib.import_module(module), name)
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        ioc.Nope  # noqa: B018


def test_import_ioc_loads_no_heavy_dependency():
    assert not loaded_after("import ioc") & set(HEAVY)


def test_cli_help_loads_no_heavy_dependency():
    code = (
        "from ioc.app.cli import main\n"
        "import contextlib, io\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['fit', '--help'])"
    )
    assert not loaded_after(code) & set(HEAVY)
