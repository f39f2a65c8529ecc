"""The NumPy reference closed loop against ``jm.simulate``, and on its own.

Agreement metric, per log field: max_k,i |ref - jax| / max(max_k,i |jax|, 1) <= 1e-8 (float64);
the boolean fields, the status and the classifier's per-step modes are compared exactly. The JAX
scenarios run as ONE ``jit(vmap(simulate))`` batch (one compile); the reference takes ~0.3-0.7 s
per scenario.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
import jaxmon.reference as ref
from jaxmon.reference.simulate import STATUS_OK

ROOT = pathlib.Path(__file__).resolve().parents[2]
CFG = jm.SimConfig()
RTOL = 1e-8
#: where the post mode drives the rate limit back and forth (alpha 90 / x_imp 0.3 / beta +2,
#: 70..100 ms after the impact, every joint's command limited at most steps) the loop amplifies
#: the two implementations' round-off by ~1.3 per ms while it lasts: measured 1.1e-7 in dtau_J
#: (1e-11 without the limits), decaying again afterwards, the same limited steps in both
RTOL_RATE_LIMITED = 1e-6
FIELDS = ("q", "qd", "theta", "tau_J", "dtau_J", "r", "q_d", "qd_d", "contact_force", "tau_cmd")
PLAN_FIELDS = ("P0", "P_imp", "V_imp", "V_plus", "P_f", "q_imp", "qd_minus", "qd_plus", "impulses",
               "ante_c", "post_c")  # fmt: skip
TUNINGS = ("fig7a", "fig7b", "fig7c")
# (alpha_deg, x_imp, beta_deg, seed, noisy) across the paper's grid; the last one with sensor noise
CASES = [
    (60.0, 0.2, 0.0, 0, False),
    (60.0, 0.4, -5.0, 0, False),
    (90.0, 0.2, 5.0, 0, False),
    (90.0, 0.4, 10.0, 0, False),
    (120.0, 0.2, -5.0, 0, False),
    (120.0, 0.4, 0.0, 0, False),
    (100.0, 0.3, 3.0, 7, True),
]


def _scenario(a, x, b, seed, noisy) -> jm.Scenario:
    """A jm.Scenario, with the config's default sensor noise levels when ``noisy``."""
    on = float(noisy)
    nz = jm.default_params(CFG).noise
    return jm.Scenario(alpha_deg=a, x_imp=x, beta_deg=b, seed=seed, noise_q=on * float(nz.q),
                       noise_qd=on * float(nz.qd), noise_tau=on * float(nz.tau_J))  # fmt: skip


def rel_err(a, b) -> float:
    """max |a - b| / max(max |b|, 1) (the module's metric)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1.0))


@pytest.fixture(scope="module")
def jax_batch():
    """Every case through one ``jit(vmap(simulate))``, as NumPy, plus the verdicts per tuning."""
    scs = [_scenario(*c) for c in CASES]
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *scs)
    logs = jax.jit(jax.vmap(jm.simulate))(batch)
    outs = {}
    for name in TUNINGS:
        tun = jm.tuning(name)
        outs[name] = jax.tree_util.tree_map(
            np.asarray, jax.jit(jax.vmap(lambda lg, tun=tun: jm.classify(tun, lg)))(logs)
        )
    return jax.tree_util.tree_map(np.asarray, logs), outs


@pytest.fixture(scope="module")
def ref_logs():
    """The reference's logs of every case, and the time each took."""
    logs, times = [], []
    for i, (a, x, b, seed, noisy) in enumerate(CASES):
        sc = _scenario(a, x, b, seed, noisy)
        # duck typing: a jm.Scenario, a mapping, the reference's own Scenario, in turn
        arg = (
            sc
            if noisy
            else [sc, {"alpha_deg": a, "x_imp": x, "beta_deg": b}, ref.Scenario(a, x, b)][i % 3]
        )
        noise = None
        if noisy:  # the JAX draws, so that both add the same noise
            key = jax.random.PRNGKey(seed)
            noise = np.asarray(jax.random.normal(key, (CFG.n_steps, 4, 3), jnp.float64))
        t0 = time.perf_counter()
        logs.append(ref.simulate(arg, CFG if i == 0 else None, noise=noise))
        times.append(time.perf_counter() - t0)
    return logs, times


def _jax_row(batch, i):
    return jax.tree_util.tree_map(lambda v: v[i], batch)


# slow: the NumPy reference runs every case's closed loop in Python (~15 s with the JAX
# batch); .ci/run
@pytest.mark.slow
@pytest.mark.parametrize("i", range(len(CASES)))
def test_logs_agree_with_jax(jax_batch, ref_logs, i):
    J = _jax_row(jax_batch[0], i)
    R = ref_logs[0][i]
    assert R.status == int(J.status) == STATUS_OK
    errs = {f: rel_err(getattr(R, f), getattr(J, f)) for f in FIELDS}
    errs.update({"plan." + f: rel_err(getattr(R.plan, f), getattr(J.plan, f)) for f in PLAN_FIELDS})
    bad = {f: e for f, e in errs.items() if not e <= RTOL}
    assert not bad, bad
    np.testing.assert_array_equal(R.t, J.t)
    np.testing.assert_array_equal(R.detected, J.detected)
    np.testing.assert_array_equal(R.post, J.post)
    np.testing.assert_array_equal(R.phase, J.phase)
    np.testing.assert_array_equal(R.saturated, J.saturated)
    assert (R.phase == ref.Phase.POST).any()  # every case reaches the post mode
    assert R.detected.any()  # every case has an impact
    np.testing.assert_allclose(R.q_d_impact, J.q_d_impact, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(R.r_b, J.r_b)
    assert R.t_d == float(J.t_d)


@pytest.mark.slow  # a closed loop compiled with the arm's limits (~15 s); .ci/run
def test_arm_limits_agree_with_jax():
    """With ``arm_limits`` the limited command (libfranka's rate limit, the joint torque limits)
    drives the loop in both implementations: the same logs to RTOL_RATE_LIMITED, the same
    saturated steps, and the limits do bind (the mode switches command faster than 1000 Nm/s)."""
    cfg = jm.SimConfig(arm_limits=True)
    cases = [(90.0, 0.3, 2.0), (60.0, 0.2, -5.0)]
    for a, x, b in cases:
        J = jax.tree_util.tree_map(np.asarray, jm.simulate(
            jm.Scenario(alpha_deg=a, x_imp=x, beta_deg=b), cfg))
        R = ref.simulate({"alpha_deg": a, "x_imp": x, "beta_deg": b}, cfg)
        assert R.status == int(J.status) == STATUS_OK
        errs = {f: rel_err(getattr(R, f), getattr(J, f)) for f in FIELDS}
        bad = {f: e for f, e in errs.items() if not e <= RTOL_RATE_LIMITED}
        assert not bad, ((a, x, b), bad)
        np.testing.assert_array_equal(R.saturated, J.saturated)
        np.testing.assert_array_equal(R.detected, J.detected)
        assert R.saturated.any()
        rate = np.abs(np.diff(R.tau_cmd, axis=0)) / cfg.dt
        assert rate.max() <= 1000.0 * (1 + 1e-9)
        assert np.all(np.abs(R.tau_cmd) <= np.array([87.0, 87.0, 12.0]) * (1 + 1e-12))


def test_friction_agrees_with_jax():
    """With friction (``world.mu`` 0.4) both closed loops agree to RTOL_RATE_LIMITED, with the same
    detected steps and verdicts; and friction does act: the post-impact slide is slower than
    without."""
    params = jm.set_leaf(jm.default_params(CFG), "world.mu", 0.4)
    for a, x, b in [(90.0, 0.3, 2.0), (60.0, 0.3, -4.0)]:
        sc = jm.Scenario(alpha_deg=a, x_imp=x, beta_deg=b)
        J = jax.tree_util.tree_map(np.asarray, jm.simulate(sc, CFG, params))
        R = ref.simulate({"alpha_deg": a, "x_imp": x, "beta_deg": b}, CFG, params)
        assert R.status == int(J.status) == STATUS_OK
        errs = {f: rel_err(getattr(R, f), getattr(J, f)) for f in FIELDS}
        bad = {f: e for f, e in errs.items() if not e <= RTOL_RATE_LIMITED}
        assert not bad, ((a, x, b), bad)
        np.testing.assert_array_equal(R.detected, J.detected)
        assert R.detected.any()
        for name in TUNINGS:
            jv = jm.classify(jm.tuning(name), J).verdict
            assert int(ref.classify(name, R).verdict) == int(jv), ((a, x, b), name)
        J0 = jax.tree_util.tree_map(np.asarray, jm.simulate(sc, CFG))
        # the slide, once the landing's transient is over (t >= 0.4 s): friction holds it back
        # against the frictionless reference (measured 0.12-0.14 rad/s against 0.007-0.013)
        late = (J.phase == int(ref.Phase.POST)) & (J.t >= 0.4)
        lag = np.abs(J.qd - J.qd_d)[late].max(), np.abs(J0.qd - J0.qd_d)[late].max()
        assert lag[0] > 2 * lag[1], ((a, x, b), lag)


# slow: the NumPy reference runs every case's closed loop in Python (~15 s with the JAX
# batch); .ci/run
@pytest.mark.slow
@pytest.mark.parametrize("name", TUNINGS)
def test_verdicts_agree_with_jax(jax_batch, ref_logs, name):
    out = jax_batch[1][name]
    for i, R in enumerate(ref_logs[0]):
        res = ref.classify(name, R)
        assert int(res.verdict) == int(out.verdict[i]), (CASES[i], name)
        np.testing.assert_array_equal(res.impact, out.impact[i])
        np.testing.assert_array_equal(res.inst, out.inst[i])
        np.testing.assert_array_equal(res.post, out.post[i])
        assert res.n_impacts == int(out.n_impacts[i])
    # the reference classify takes a jm.Tuning and a jm.Log too (duck typing)
    J0 = _jax_row(jax_batch[0], 0)
    assert int(ref.classify(jm.tuning(name), J0).verdict) == int(out.verdict[0])


# slow: the NumPy reference runs every case's closed loop in Python (~15 s with the JAX
# batch); .ci/run
@pytest.mark.slow
def test_reference_speed(ref_logs):
    times = ref_logs[1]
    print(f"reference closed loop: {np.mean(times):.2f} s per scenario (max {max(times):.2f} s)")
    assert max(times) < 10.0  # a few tenths of a second on a laptop core; generous for CI


def test_own_rng_noise_is_seeded():
    cfg = ref.SimConfig(duration=0.05)
    sc = ref.Scenario(seed=3, noise_q=1e-4, noise_qd=2e-3, noise_tau=0.05)
    a, b = ref.simulate(sc, cfg), ref.simulate(sc, cfg)
    np.testing.assert_array_equal(a.q, b.q)
    clean = ref.simulate(dataclasses.replace(sc, noise_q=0.0, noise_qd=0.0, noise_tau=0.0), cfg)
    assert 0 < np.abs(a.q - clean.q).max() < 1e-3
    off = ref.simulate(sc, cfg.replace(sensor_noise=False))
    np.testing.assert_array_equal(off.q, clean.q)


# ------------------------------------------------------------------------------------------
# Bad input
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"alpha_deg": 0.0}, r"Scenario.alpha_deg = 0.0; allowed: 0 < alpha_deg < 180"),
        ({"alpha_deg": 180.0}, r"Scenario.alpha_deg = 180.0"),
        ({"alpha_deg": -5.0}, r"Scenario.alpha_deg = -5.0"),
        ({"alpha_deg": math.nan}, r"Scenario.alpha_deg = nan is not finite"),
        ({"x_imp": math.nan}, r"Scenario.x_imp = nan is not finite"),
        ({"beta_deg": math.inf}, r"Scenario.beta_deg = inf is not finite"),
        ({"x_imp": 2.0}, r"Scenario.x_imp = 2.0 \(with alpha_deg = 90.0\) is not feasible"),
        ({"beta_deg": 70.0}, r"Scenario.beta_deg = 70.0; allowed: -60 < beta_deg < 60"),
        ({"noise_qd": -1.0}, r"Scenario.noise_qd = -1.0; allowed: >= 0"),
        ({"K_scale": 0.0}, r"Scenario.K_scale = 0.0; allowed: > 0"),
        ({"seed": 1.5}, r"Scenario.seed = 1.5; allowed: an integer >= 0"),
    ],
)
def test_bad_scenario_raises_naming_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        ref.simulate({"alpha_deg": 90.0, "x_imp": 0.3, **kw})


def test_bad_scenario_flagged_when_not_strict():
    cfg = ref.SimConfig(duration=0.02)
    for kw in ({"alpha_deg": 0.0}, {"x_imp": 2.0}, {"alpha_deg": math.nan}):
        log = ref.simulate(kw, cfg, strict=False)
        assert log.status == 2 and ref.STATUS_NAMES[log.status] == "invalid"
        assert np.isnan(log.q).all() and not log.detected.any()
        with pytest.raises(ValueError, match=r"log.status = 2 \(invalid\); only an ok log"):
            ref.classify("fig7a", log)


def test_bad_arguments():
    with pytest.raises(ValueError, match=r"noise has shape \(3, 4, 3\); allowed: \(21, 4, 3\)"):
        ref.simulate({}, ref.SimConfig(duration=0.02), noise=np.zeros((3, 4, 3)))
    with pytest.raises(ValueError, match="unknown field"):
        ref.simulate({"alpha": 90.0})
    with pytest.raises(ValueError, match="unknown field"):
        ref.simulate({}, {"K_p": 1.0})
    with pytest.raises(ValueError, match="must be a scalar"):
        ref.simulate({"x_imp": [0.2, 0.3]})
    with pytest.raises(ValueError, match="SimConfig.robot = 'panda'"):
        ref.SimConfig(robot="panda")
    with pytest.raises(ValueError, match="unknown tuning 'fig9'"):
        ref.classify("fig9", ref.simulate({}, ref.SimConfig(duration=0.02)))


def test_config_duck_typed():
    # jm.SimConfig (same TOML data file) converts to the reference's defaults field by field
    assert ref.as_config(jm.SimConfig()) == ref.SimConfig()
    assert ref.as_config({"substeps": 5}).plant_dt == pytest.approx(2e-4)
    assert ref.SimConfig().n_steps == CFG.n_steps


def test_closed_loop_runs_without_jax():
    code = f"""
import sys, types
pkg = types.ModuleType("jaxmon"); pkg.__path__ = [{str(ROOT / "jaxmon")!r}]
sys.modules["jaxmon"] = pkg
import jaxmon.reference as ref
log = ref.simulate({{"alpha_deg": 80.0}}, {{"duration": 0.03}})
assert log.status == 0 and log.q.shape == (31, 3)
bad = [m for m in sys.modules if m.split(".")[0] in ("jax", "jaxlib")]
assert not bad, bad
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
