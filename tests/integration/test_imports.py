"""The package's lazy exports: the NumPy reference imports no JAX; functions keep their names."""

import subprocess
import sys


def _run(code: str) -> str:
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return p.stdout.strip()


def test_reference_and_online_monitor_import_no_jax():
    out = _run(
        "import sys, jaxmon.reference, jaxmon.reference.online, jaxmon._src.io.logs\n"
        "print('jax' in sys.modules)"
    )
    assert out == "False"


def test_exported_functions_survive_their_submodule_import():
    out = _run(
        "import types, jaxmon as jm\n"
        "from jaxmon._src.plant.simulate import closed_loop\n"
        "from jaxmon._src.monitor.tuning import TUNING_NAMES\n"
        "import jaxmon._src.analysis.margin, jaxmon._src.analysis.sweep, jaxmon._src.monitor.envelope\n"
        "fs = [jm.simulate, jm.tuning, jm.margin, jm.sweep, jm.envelope, jm.tune, jm.sensitivity]\n"
        "print(all(callable(f) and not isinstance(f, types.ModuleType) for f in fs))"
    )
    assert out == "True"
