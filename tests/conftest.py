from __future__ import annotations

import numpy as np
import pytest

import robots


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
