from __future__ import annotations

import os

# One BLAS thread per test process, set before numpy loads (the subprocesses of the CLI tests
# inherit it). The suite runs on two xdist workers; OpenBLAS's own threads on top of them
# oversubscribe the two cores: under load the MaxEnt resume test took 2.7x as long with them.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import robots  # noqa: E402


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def double_pendulum():
    return robots.load("double_pendulum")


@pytest.fixture(scope="session")
def arm():
    """A 6-dof arm."""
    return robots.load("ur5")


@pytest.fixture(scope="session")
def floating():
    """A floating-base robot, for manifold code."""
    return robots.load("helicopter")
