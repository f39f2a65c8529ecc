"""The command line imports only the command it runs: ``jaxmon --help`` and ``jaxmon monitor``
load no JAX and no MuJoCo (checked on ``sys.modules`` of a fresh process), and registering one
command alone gives it exactly the options of the full parser (the options are contracts)."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys

import pytest

from jaxmon.cli import COMMANDS, build_parser, main

HEAVY = ("jax", "jaxlib", "mujoco", "mujoco.mjx")

#: runs ``jaxmon ARGS`` in this fresh process, then reports the heavy modules it loaded
PROBE = """\
import json, sys
from jaxmon.cli import main
try:
    rc = main(sys.argv[1:])
except SystemExit as exc:  # --help
    rc = exc.code
heavy = [m for m in {heavy!r} if m in sys.modules]
print("PROBE " + json.dumps({{"rc": rc, "heavy": heavy}}), file=sys.stderr)
""".format(heavy=HEAVY)


def _probe(*args: str) -> tuple[dict, str]:
    p = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True,
                       timeout=300, check=False)
    line = [ln for ln in p.stderr.splitlines() if ln.startswith("PROBE ")]
    assert line, p.stderr[-2000:]
    return json.loads(line[-1][6:]), p.stdout


def test_help_loads_no_jax_or_mujoco():
    rep, out = _probe("--help")
    assert rep == {"rc": 0, "heavy": []}
    for name in COMMANDS:
        assert name in out
    rep, out = _probe("monitor", "--help")
    assert rep == {"rc": 0, "heavy": []} and "--exit-code" in out


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    """A log written by ``jaxmon simulate --log`` (in this process: JAX is loaded here only)."""
    path = tmp_path_factory.mktemp("lazy") / "b0.csv"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["simulate", "--beta", "0", "--log", str(path)]) == 0
    return path


def test_monitor_loads_no_jax_or_mujoco(small_log):
    rep, out = _probe("monitor", str(small_log), "--json")
    assert rep == {"rc": 0, "heavy": []}
    assert json.loads(out)["verdict"] == "Expected"


def test_lazy_registration_keeps_every_option():
    full = build_parser()

    def options(parser, name):
        sub = next(a for a in parser._actions if a.dest == "command").choices[name]
        return sorted((tuple(a.option_strings), a.dest, str(a.default), str(a.choices), a.nargs)
                      for a in sub._actions)

    for name in COMMANDS:
        assert options(build_parser([name]), name) == options(full, name), name
    # the top level lists every command, with no command module needed
    names = next(a for a in build_parser([])._actions if a.dest == "command").choices
    assert list(names) == list(COMMANDS)
