"""Shared fixtures. float64 and strict checks are enabled here, not on import (STYLE.md)."""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session")
def planar():
    import jaxmon as jm

    return jm.load_robot("panda_planar")


@pytest.fixture(scope="session")
def panda():
    import jaxmon as jm

    return jm.load_robot("panda")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
