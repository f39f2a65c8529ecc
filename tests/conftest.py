"""Shared fixtures and the session's compilation settings.

float64 and strict checks are enabled here, not on import (STYLE.md). The tests compile as the
entry points do (``jaxmon.runtime``): the XLA flags of :data:`jaxmon.runtime.XLA_CPU_FLAGS`,
set before any backend starts (the same programs and cache keys as the ``jaxmon`` commands the
tests start in subprocesses), and JAX's persistent compilation cache in a folder of this
session, switched on before the first compile: a program that several tests build (the same
closed loop or sweep block, in this process or in a ``jaxmon`` subprocess) compiles once per
session, and a result never depends on what an earlier session left in a cache.
"""

import os
import shutil
import tempfile

from jaxmon import runtime

runtime.apply_xla_flags()  # XLA reads XLA_FLAGS once, when the first backend starts

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

_CACHE_ENV = "JAXMON_CACHE_DIR"
_session: dict = {}


def pytest_configure(config):
    """The session's compilation cache (before collection, whose module-level code may already
    compile): in process via ``jax_compilation_cache_dir``, in ``jaxmon`` subprocesses and the
    in-process command line through ``$JAXMON_CACHE_DIR``."""
    d = tempfile.mkdtemp(prefix="jaxmon-test-cache-")
    _session["cache"], _session["old"] = d, os.environ.get(_CACHE_ENV)
    os.environ[_CACHE_ENV] = d
    runtime.enable_compilation_cache(d)


def pytest_unconfigure(config):
    d = _session.pop("cache", None)
    if d is None:
        return
    old = _session.pop("old", None)
    if old is None:
        os.environ.pop(_CACHE_ENV, None)
    else:
        os.environ[_CACHE_ENV] = old
    shutil.rmtree(d, ignore_errors=True)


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


@pytest.fixture(scope="session")
def tune_logs_tiny():
    """The tuner's stored logs of tests/tune_cases.py's tiny grid (nominal, seed 0), simulated
    once for the tuner's tests."""
    from tune_cases import CONFIG, GRID

    from jaxmon._src.analysis.tune_logs import simulate_logs

    return simulate_logs(GRID, config=CONFIG)
