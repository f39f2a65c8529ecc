"""jaxmon._src.analysis.tune_logs: the tuner's stored logs (simulated once, seeds and fresh
draws), the batched per-scenario thresholds against ``jm.margin_parts``' ``need_*``, the verdict
flipping exactly at them, and the memory estimate of the held-out logs."""

import importlib

import numpy as np
import pytest
from tune_cases import CONFIG, GRID, SyntheticLog

import jaxmon as jm
from jaxmon._src.analysis.margin import margin_parts
from jaxmon._src.monitor.monitor import MonitorInput, run_monitor

tune_mod = importlib.import_module("jaxmon._src.analysis.tune")
tune_logs = importlib.import_module("jaxmon._src.analysis.tune_logs")


@pytest.fixture
def logs(tune_logs_tiny):
    return tune_logs_tiny


def _log(logs, s):
    e = logs.e_vel[s]
    return SyntheticLog(logs.t, logs.r[s], logs.q[s], e, np.zeros_like(e), logs.t_d, logs.q_d[s],
                logs.r_b, logs.status[s])


def _verdict(logs, s, tu):
    e = logs.e_vel[s]
    return int(run_monitor(tu, MonitorInput(logs.t, logs.r[s], logs.q[s], e, np.zeros_like(e),
                                            logs.t_d, logs.q_d[s], logs.r_b)).verdict)


def test_thresholds_equal_margin_parts(logs):
    """The batched thresholds are jaxmon._src.analysis.margin's need_* (e_m bit-exact, the norm of
    (11) to the last bit or two: XLA sums its 3 squares in an order of its own)."""
    A, M, MC, XI = [30.0, 18.0], [5, 15], [0, 15], [0.1]
    nd = tune_mod.compute_needs(logs, A, M, MC, XI)
    for s in range(0, len(logs.status), 3):
        for ia, a in enumerate(A):
            for im, m in enumerate(M):
                for ic, mc in enumerate(MC):
                    tu = jm.Tuning(m_max=m, m_c=mc, a=a, epsilon=0.1, zeta=0.1, xi=0.1, e_m=0.1,
                                   iota=0.1)
                    p = margin_parts(tu, _log(logs, s), max_window=15)
                    assert float(p.need_e_m) == nd.need_e_m[s, 0, ia, im, ic]
                    assert bool(p.decided) == nd.decided[s, 0]
        np.testing.assert_allclose(nd.need_epsilon[s, 0], float(p.need_epsilon), rtol=1e-15)
        assert nd.need_zeta[s, 0] == float(p.need_zeta)
        assert nd.need_iota[s, 0] == float(p.need_iota)


def test_verdict_flips_at_thresholds(logs):
    """Just above a scenario's threshold -> Expected, just below -> Unexpected (the others
    loose)."""
    nd = tune_mod.compute_needs(logs, [18.0], [15], [15], [0.1])
    loose = {"m_max": 15, "m_c": 15, "a": 18.0, "xi": 0.1, "epsilon": 10.0, "zeta": 10.0,
             "e_m": 100.0, "iota": 10.0}
    checked = {"e_m": 0, "epsilon": 0, "zeta": 0, "iota": 0}
    for s in range(len(logs.status)):
        assert nd.decided[s, 0] and not nd.bad[s]
        needs = {"e_m": nd.need_e_m[s, 0, 0, 0, 0], "epsilon": nd.need_epsilon[s, 0],
                 "zeta": nd.need_zeta[s, 0], "iota": nd.need_iota[s, 0]}
        for f, v in needs.items():
            if not v > 1e-6:  # e.g. a single impact: (12) cannot fail
                continue
            above = jm.Tuning(**{**loose, f: float(v) * (1 + 1e-12)})
            below = jm.Tuning(**{**loose, f: float(v) * (1 - 1e-12)})
            assert _verdict(logs, s, above) == int(jm.Mode.Expected), (s, f)
            assert _verdict(logs, s, below) == int(jm.Mode.Unexpected), (s, f)
            checked[f] += 1
        # e_m is bit-exact: at the threshold Expected, one ulp below Unexpected
        v = float(needs["e_m"])
        if v > 0:
            assert _verdict(logs, s, jm.Tuning(**{**loose, "e_m": v})) == int(jm.Mode.Expected)
            assert _verdict(logs, s, jm.Tuning(**{**loose, "e_m": float(np.nextafter(v, 0))})) \
                == int(jm.Mode.Unexpected)
    # with the calibrated physics the envelope holds 0 strictly (need_e_m <= 0, nothing to flip)
    # in most of the tiny grid; 4 of 14 scenarios need e_m > 0 (measured)
    assert checked["e_m"] >= 3 and checked["epsilon"] >= 10 and checked["zeta"] >= 10


def test_first_seed_and_held_out_seeds(logs):
    later = tune_mod.simulate_logs(GRID, 2, config=CONFIG, first_seed=3)
    assert later.first_seed == 3 and later.seed.tolist() == [3] * 14 + [4] * 14
    assert not np.array_equal(later.r[:14], logs.r)  # seed 3's sensor noise
    fresh = tune_mod.simulate_heldout(logs)  # the next seeds: 1 here
    assert fresh.first_seed == 1 and set(fresh.seed.tolist()) == {1}
    with pytest.raises(tune_mod.TuneError, match="first_seed = -1"):
        tune_mod.simulate_logs(GRID, 1, config=CONFIG, first_seed=-1)


def test_held_out_logs_count_in_the_memory_estimate(monkeypatch):
    import jax

    from jaxmon import runtime

    seen = []
    monkeypatch.setattr(tune_logs, "check_memory", lambda need, *a: seen.append(need))
    cfg = jm.SimConfig()
    for held in (0, 3):
        tune_mod.check_tune_memory(99, 3, cfg, search=(2, 2, 2, 2), window=16, held_out=held)
    n_dev = len(jax.local_devices())
    logs3 = runtime.tune_memory(297, cfg.n_steps, 3, 128, n_dev)
    empty = runtime.tune_memory(0, cfg.n_steps, 3, 128, n_dev)
    assert seen[1] - seen[0] == pytest.approx(logs3 - empty)
    assert seen[1] - seen[0] > 0.9 * 297 * cfg.n_steps * 10 * 8  # r, q, e_vel, t twice
