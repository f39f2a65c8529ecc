"""Shared fixtures. float64 and strict checks are enabled here, not on import (STYLE.md)."""

import os

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session", autouse=True)
def _private_compilation_cache(tmp_path_factory):
    """The command-line runs of the tests (in process and in subprocesses) keep their compiled
    and traced programs in a cache of this session, not in the user's ~/.cache/jaxmon: a
    result then never depends on what an earlier run left there."""
    old = os.environ.get("JAXMON_CACHE_DIR")
    os.environ["JAXMON_CACHE_DIR"] = str(tmp_path_factory.mktemp("jaxmon-cache"))
    yield
    if old is None:
        os.environ.pop("JAXMON_CACHE_DIR", None)
    else:
        os.environ["JAXMON_CACHE_DIR"] = old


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
