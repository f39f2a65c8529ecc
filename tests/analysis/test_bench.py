"""`jaxmon bench`'s measurements: a smoke test of --quick (no timing is asserted) and the HLO flop
counter (the command's arguments and its table: tests/cli/test_bench.py)."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest

from jaxmon._src.analysis.hlo import hlo_flops


def _f(x):
    def body(c, t):
        c = jax.lax.cond(t >= 0, lambda c: c, lambda c: c * 0.0, c)
        return jnp.sin(c) * 2.0 + c @ jnp.ones((4, 4)), None

    c, _ = jax.lax.scan(body, x, jnp.arange(7.0))
    return jax.lax.fori_loop(0, 5, lambda i, c: c * 1.5 + 1.0, c).sum()


def test_hlo_flops_matches_xla_once_and_scales_with_trip_counts():
    compiled = jax.jit(_f).lower(jnp.ones((3, 4))).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    text = compiled.as_text()
    once = hlo_flops(text, trip_counts=False)
    assert once["flops"] == cost["flops"]
    assert once["transcendentals"] == cost["transcendentals"]
    full = hlo_flops(text)
    # scan body: dot 3x4x4 x 2, sin-chain mul + add 24, cond branch 12, counter/compare;
    # fori body: mul + add 24, counter/compare
    assert full["transcendentals"] == 7 * 12
    assert full["flops"] > 6 * once["flops"]
    assert full["unknown_trips"] == 0
    assert sorted(v[0] for v in full["loops"].values()) == [5, 7]


#: bench --quick took 97 s wall (64 s CPU) on 2 cores at load average 6, well under a minute idle
#: (README: < 1 min); 3x that is the most a default (not slow-marked) test may take
QUICK_TIMEOUT_S = 300


@pytest.mark.slow  # a whole bench run (~50 s); .ci/run
def test_bench_quick_smoke(tmp_path):
    """Everything --quick measures runs and is reported (no timing is asserted); bounded by
    QUICK_TIMEOUT_S, so a hang or a slowdown of the quick mode fails here instead of
    holding the default test run for 10 minutes."""
    out = tmp_path / "bench.json"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    r = subprocess.run([sys.executable, "-m", "jaxmon.cli", "bench", "--quick", "--out", str(out)],
                       capture_output=True, text=True, env=env, timeout=QUICK_TIMEOUT_S,
                       check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    for what in ("jaxmon float64", "MuJoCo C", "NumPy reference", "MJX", "ratios", "FLOPs"):
        assert what in r.stdout
    res = json.loads(out.read_text())
    cold, warm = res["jaxmon"]["float64_cold"], res["jaxmon"]["float64_warm"]
    assert cold["grid"] == "small" and cold["devices"] == os.cpu_count()
    assert cold["counts"]["ok"] == cold["scenarios"]
    for x in (cold["rate"], warm["rate"], res["mujoco"]["rate"], res["reference"]["rate"],
              res["mjx"]["rate"], cold["flops_total"], cold["maxrss_mb"]):
        assert x > 0
    # the walk reproduces XLA's once-per-loop count up to the ops it does not model
    assert abs(cold["flops_once"] / cold["flops_xla"] - 1) < 0.05
    assert cold["flops_total"] > cold["flops_xla"]
    # the analysed program is the one the sweep ran: one seed, so no sensor-noise draws
    assert not any("_normal" in k for k in cold["loops"]), list(cold["loops"])
    assert res["mujoco"]["final_state_finite"] and res["mjx"]["finite"]
    assert set(res["ratios"]) == {"mujoco", "reference_1core", "reference_all_cores", "mjx"}


@pytest.mark.slow  # a 7-joint plant compiled, MuJoCo rollouts (~20 s); .ci/run
def test_bench_panda_quick_smoke(tmp_path):
    """``bench --robot panda --quick``: both plants step the same scenarios, the rates and their
    ratio are reported (no timing is asserted)."""
    out = tmp_path / "panda.json"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    r = subprocess.run([sys.executable, "-m", "jaxmon.cli", "bench", "--robot", "panda",
                        "--quick", "--out", str(out)], capture_output=True, text=True, env=env,
                       timeout=QUICK_TIMEOUT_S, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "ratio jaxmon / MuJoCo C" in r.stdout
    res = json.loads(out.read_text())
    assert res["n_scenarios"] == 16 and res["n_steps"] == 50 and res["final_finite"]
    assert res["jaxmon"] > 0 and res["mujoco"] > 0
    assert res["ratio"] == pytest.approx(res["jaxmon"] / res["mujoco"])
