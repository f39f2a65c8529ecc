"""jaxmon as a real package: build a wheel from a copy of the source tree, install it (no
dependencies: they are this environment's) into a fresh folder, and run ``jaxmon sweep --grid
small`` through the wheel's own entry point from another folder, where nothing of the source
tree can be found. It needs the model files as package data (importlib.resources).

Cost: the wheel build (pip, build isolation: setuptools from the package index) ~5 s, the
install ~1 s, the sweep ~5 s with a warm compilation cache (the test session's own, see
tests/conftest.py), ~40-55 s with a cold one (2 cores).
"""

import csv
import json
import os
import pathlib
import shutil
import subprocess
import sys
import zipfile

import pytest

from jaxmon._src.io.results import RESULT_COLUMNS
from jaxmon.cli import COMMANDS

ROOT = pathlib.Path(__file__).resolve().parents[2]
#: what a wheel must not be built from (the .gitignore'd build outputs, the VCS, a venv)
IGNORE = shutil.ignore_patterns(".git", ".venv", "out", "runs", "build", "dist", "*.egg-info",
                                "__pycache__", "*.pyc", ".pytest_cache", ".ruff_cache",
                                ".jax_cache")  # fmt: skip
MODEL_FILES = ("closed_loop.toml", "flat_end_effector.toml", "panda_flexible.toml",
               "tunings.toml", "uncertainty.toml", "panda_planar_scene.xml",
               "panda_planar_flexible_scene.xml")  # fmt: skip


def _run(args, **kw):
    p = subprocess.run(args, capture_output=True, text=True, check=False, **kw)
    assert p.returncode == 0, f"{args}: {p.stderr[-3000:]}"
    return p


@pytest.mark.slow  # a wheel built and installed apart, then a sweep (~1 min); .ci/run
def test_wheel_installs_and_sweeps_from_another_folder(tmp_path):
    src, dist, site, work = (tmp_path / d for d in ("src", "dist", "site", "work"))
    shutil.copytree(ROOT, src, ignore=IGNORE)  # the build writes build/ and *.egg-info there
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(src)],
         timeout=600)
    (wheel,) = dist.glob("jaxmon-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for f in MODEL_FILES:
        assert f"jaxmon/models/{f}" in names, f
    # the command line is a subpackage: every command's module ships (find's include "jaxmon*")
    for mod in ("jaxmon.cli", "jaxmon.cli.__main__", *(m for m, _ in COMMANDS.values())):
        f = mod.replace(".", "/") + ("/__init__.py" if mod == "jaxmon.cli" else ".py")
        assert f in names, f
    assert not any(n.startswith(("tests/", "experiments/", "benchmarks/", "models/"))
                   for n in names)

    _run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-compile", "-q", "--target",
          str(site), str(wheel)], timeout=300)
    work.mkdir()
    # the installed copy only: PYTHONPATH replaced, cwd elsewhere, no user site
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "PYTHONPATH")}
    env.update(PYTHONPATH=str(site), PYTHONNOUSERSITE="1")
    where = _run([sys.executable, "-c", "import jaxmon, jaxmon.models as m; "
                  "print(jaxmon.__file__); print(m.path('closed_loop.toml'))"],
                 cwd=work, env=env, timeout=120).stdout.split()
    assert all(pathlib.Path(w).is_relative_to(site) for w in where), where

    jaxmon = site / "bin" / "jaxmon"  # the wheel's console script (its interpreter: this one)
    p = _run([str(jaxmon), "sweep", "--grid", "small", "--out", "out", "--no-progress"],
             cwd=work, env=env, timeout=600)
    assert "wrote" in p.stdout and "Traceback" not in p.stderr
    with open(work / "out" / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == RESULT_COLUMNS
    assert len(rows) == 99 and {r["tuning"] for r in rows} == {"fig7b"}  # 3 x 3 x 11 scenarios
    assert {r["status"] for r in rows} == {"ok"}
    assert {r["verdict"] for r in rows} == {"Expected", "Unexpected"}
    run = json.loads((work / "out" / "run.json").read_text())
    assert run  # written next to results.csv
    for f in ("expected_vs_beta.csv", "fig7.png"):
        assert (work / "out" / f).stat().st_size > 0, f
