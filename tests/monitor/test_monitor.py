"""The JAX monitor: one hand-built case per rule of the classifier's reading of the paper
(``jaxmon._src.monitor.classifier``), the verdict margin it reports, and a recorded robot log's
monitor input.

Times are on a grid of dt = 2^-10 s so that every time comparison is exact.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon import Mode
from jaxmon._src.monitor.monitor import TRACES

DT = 2.0**-10
N = 2
Y, E, U, OFF = int(Mode.YetUnknown), int(Mode.Expected), int(Mode.Unexpected), int(Mode.Off)


def tun(**kw):
    base = {"m_max": 4, "m_c": 3, "a": 30.0, "epsilon": 0.1, "zeta": 64 * DT, "xi": 20 * DT,
            "e_m": 0.05, "iota": 32 * DT}
    return jm.Tuning(**{**base, **kw})


def signals(T=200, impacts=(), jump=1.0):
    """t, r (steps of `jump` on joint 0 at each impact index), q, qd, qd_d as zeros."""
    t = np.arange(T) * DT
    r = np.zeros((T, N))
    for k in impacts:
        r[k:, 0] += jump
    z = np.zeros((T, N))
    return t, r, z.copy(), z.copy(), z.copy()


def run(tuning, t, r, q, qd, qd_d, t_d=100 * DT, q_d=None, r_b=1.0, **kw):
    q_d = np.zeros(N) if q_d is None else q_d
    return jm.run_monitor(tuning, jm.MonitorInput(t, r, q, qd, qd_d, t_d, q_d, r_b), **kw)


def first(x, code):
    idx = np.nonzero(np.asarray(x) == code)[0]
    return int(idx[0]) if idx.size else None


# ---------------------------------------------------------------- detection, eq. (8)-(9)


def test_detection_rising_edge_only():
    t, r, q, qd, qdd = signals()
    r[100:111, 0] = (np.arange(11) + 1) * 0.01  # |dr| = 10.24 >= r_b for 11 steps: one detection
    r[111:, 0] = 0.11
    out = run(tun(), t, r, q, qd, qdd)
    assert np.nonzero(np.asarray(out.detected))[0].tolist() == [100]
    assert int(out.n_impacts) == 1 and float(out.first_impact_t) == 100 * DT


def test_detection_at_k1_uses_dr0_zero_and_never_at_k0():
    t, r, q, qd, qdd = signals()
    r[0, :] = 1e6  # a huge r_0: dr_0 = 0 by definition, no detection at k = 0
    r[1:, :] = 1e6 + 0.01  # dr_1 = 10.24 >= r_b and |dr_0| = 0 < r_b: impact at k = 1
    out = run(tun(), t, r, q, qd, qdd)
    assert np.nonzero(np.asarray(out.detected))[0].tolist() == [1]


def test_detection_threshold_is_inclusive_and_per_joint():
    s = jm.detector_init(2)
    r_b = jnp.array([1.0, 4.0])
    s, o = jm.detector_step(s, 0.0, jnp.zeros(2), r_b)
    assert not o.impact and o.dr.tolist() == [0.0, 0.0]
    s, o = jm.detector_step(s, 0.5, jnp.array([0.5, 0.0]), r_b)  # dr = [1, 0]: |dr_0| >= 1
    assert bool(o.impact)
    s, o = jm.detector_step(s, 1.0, jnp.array([1.0, 1.0]), r_b)  # dr = [1, 2]: 0 still high
    assert not bool(o.impact)
    s, o = jm.detector_step(s, 1.5, jnp.array([1.5, 3.0]), r_b)  # dr = [1, 4]: joint 1 rises
    assert bool(o.impact)
    s, o = jm.detector_step(s, 2.0, jnp.array([1.5, 3.0]), r_b)  # dr = 0
    s, o = jm.detector_step(s, 2.5, jnp.array([1.0, 3.0]), r_b)  # dr = [-1, 0]: |.| counts
    assert bool(o.impact)


# ---------------------------------------------------------------- envelope, eq. (15)-(16)


def test_envelope_decay_by_hand():
    x = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    lb, ub = jm.envelope(x[:, None], window=1, decay=100.0, dt=1e-3)  # a dt = 0.1
    np.testing.assert_allclose(ub[:, 0], [0.0, 1.0, 1.0, 0.9, 0.81, 0.729], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(lb[:, 0], np.zeros(6))
    # negative pulse, window 2: the minimum is held for 3 samples, then decays
    lb, ub = jm.envelope(-x, window=2, decay=100.0, dt=1e-3)
    np.testing.assert_allclose(lb, [0.0, -1.0, -1.0, -1.0, -0.9, -0.81], rtol=0, atol=1e-15)


def test_envelope_window_start_is_clipped_at_zero_and_first_sample():
    x = np.array([[3.0], [1.0], [2.0], [0.0]])
    lb, ub = jm.envelope(x, window=5, decay=10.0, dt=1e-3)
    assert float(lb[0, 0]) == float(ub[0, 0]) == 3.0  # lb_0 = ub_0 = x_0
    np.testing.assert_array_equal(ub[:, 0], [3.0, 3.0, 3.0, 3.0])  # window 0..k
    np.testing.assert_array_equal(lb[:, 0], [3.0, 1.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="max_window"):
        jm.envelope(x, window=2.5, decay=10.0, dt=1e-3)


# ---------------------------------------------------------------- Algorithm 1


def test_expected_single_impact_and_xi_timeout():
    k_j = 100
    t, r, q, qd, qdd = signals(impacts=[k_j])
    qd[:, 0] = 0.01 * np.sin(np.arange(200))  # small, inside e_m
    out = run(tun(), t, r, q, qd, qdd)
    inst, post, imp = (np.asarray(x) for x in (out.inst, out.post, out.impact))
    assert np.all(post[:k_j] == OFF) and np.all(inst[:k_j] == Y) and np.all(imp[:k_j] == Y)
    assert inst[k_j] == E and post[k_j] == Y
    # xi = 20 dt: t_k - t_j > xi first at k_j + 21, where Post and Impact become Expected
    assert first(post, E) == k_j + 21 and first(imp, E) == k_j + 21
    assert np.all(imp[: k_j + 21] == Y)
    assert int(out.verdict) == E and not bool(out.nan_seen) and not bool(out.invalid)
    # margin17: the minimum over k_j + m_c .. k_j + 21 (where (18) held with Post YetUnknown)
    lb, ub = np.asarray(out.lb), np.asarray(out.ub)
    sl = slice(k_j + 3, k_j + 22)
    want = np.min(np.minimum(ub[sl] + 0.05, 0.05 - lb[sl]))
    assert float(out.margin17) == pytest.approx(want, abs=0) and want > 0
    # the verdict margin: the same window in units of e_m, against (10)-(11)'s slacks (t_j = t_d
    # and q(t_j) = q_d: both 1)
    assert float(out.margin) == min(1.0, want / 0.05) > 0


def test_m_c_delays_the_time_window_verdict():
    k_j = 100
    for m_c in (0, 3, 7):
        t, r, q, qd, qdd = signals(impacts=[k_j])
        # e_vel = 1 > e_m throughout (also before the impact: right after it the window, m = 2,
        # reaches back before t_j): (17) fails at once
        qd[:, 1] = 1.0
        out = run(tun(m_c=m_c, m_max=8), t, r, q, qd, qdd)
        post = np.asarray(out.post)
        assert first(post, U) == k_j + m_c  # (18): t_k >= m_c dt + t_j
        assert np.all(post[k_j : k_j + m_c] == Y)
        assert first(np.asarray(out.impact), U) == k_j + 21  # the verdict waits for xi
        assert float(out.margin17) == pytest.approx(0.05 - 1.0)
        assert float(out.margin) == pytest.approx((0.05 - 1.0) / 0.05)  # < 0: Unexpected


def test_lb_ub_reset_and_window_restart_on_second_impact():
    k1, k2 = 100, 110  # 10 dt apart < iota
    t, r, q, qd, qdd = signals(impacts=[k1, k2])
    rng = np.random.default_rng(0)
    qd[:, 0] = 0.02 * rng.standard_normal(200)
    qd[k2 - 2, 0] = 0.04  # a spike two samples before the second impact
    m_max = 6
    out = run(tun(m_max=m_max, e_m=0.2), t, r, q, qd, qdd)
    lb, ub = np.asarray(out.lb)[:, 0], np.asarray(out.ub)[:, 0]
    e = qd[:, 0]
    assert lb[k2] == ub[k2] == e[k2]
    # hand recursion from the reset with m = 2, 3, ... (window max(0, k - m) .. k)
    a_dt = 30.0 * DT
    hl = hu = e[k2]
    for j in range(1, 12):
        k, m = k2 + j, min(j + 1, m_max)
        w = e[k - m : k + 1]
        hl = min(w.min(), (1 - a_dt) * hl + a_dt * w.min())
        hu = max(w.max(), (1 - a_dt) * hu + a_dt * w.max())
        assert lb[k] == pytest.approx(hl, abs=1e-15) and ub[k] == pytest.approx(hu, abs=1e-15)
    assert ub[k2 + 1] < 0.04  # m = 2 right after the reset: the window misses the spike at k2-2
    # the xi clock restarts at the second impact
    post = np.asarray(out.post)
    assert np.all(post[k1:k2] == Y) and first(post, E) == k2 + 21
    assert int(out.verdict) == E and int(out.n_impacts) == 2


@pytest.mark.parametrize("violate", ["zeta", "epsilon", "iota"])
def test_violated_condition_at_an_earlier_impact_makes_later_ones_unexpected(violate):
    T = 400
    t_d = 100 * DT
    if violate == "zeta":
        ks = [20, 100]  # |t_1 - t_d| = 80 dt > zeta = 64 dt; the gap 80 dt > iota too,
        tu = tun(iota=100 * DT)  # so widen iota to isolate (10)
    elif violate == "iota":
        ks = [100, 140]  # 40 dt apart > iota = 32 dt: (12) fails at the second impact
        tu = tun()
    else:
        ks = [100, 110]
        tu = tun()
    t, r, q, qd, qdd = signals(T, impacts=ks)
    if violate == "epsilon":
        q[ks[0], :] = [0.2, 0.0]  # ||q(t_1) - q_d|| = 0.2 > epsilon = 0.1 at the first only
    out = run(tu, t, r, q, qd, qdd, t_d=t_d)
    inst, post = np.asarray(out.inst), np.asarray(out.post)
    k1, k2 = ks
    if violate == "iota":
        assert inst[k1] == E and post[k1] == Y  # the first impact alone was fine
    else:
        assert inst[k1] == U and post[k1] == U
    assert inst[k2] == U and post[k2] == U  # every later impact is Unexpected
    assert np.all(inst[k2:] == U) and int(out.verdict) == U
    imp = np.asarray(out.impact)
    if violate == "iota":  # the first was Expected after xi, until xi after the second
        assert imp[k1 + 21] == E and imp[k2 + 20] == E and np.all(imp[k2 + 21 :] == U)
    else:  # Unexpected xi after an impact (the clock restarts at each), never Expected
        assert first(imp, U) == (k1 + 21 if k2 - k1 > 21 else k2 + 21)
        assert not np.any(imp == E)


def test_second_impact_after_a_verdict_can_overturn_it():
    ks = [100, 200]  # first Expected at 121; the second is 100 dt later: (12) fails
    t, r, q, qd, qdd = signals(300, impacts=ks)
    out = run(tun(), t, r, q, qd, qdd)
    imp = np.asarray(out.impact)
    assert imp[150] == E and np.all(imp[200:221] == E) and first(imp[200:], U) == 21


def test_margin_is_the_verdict_margin_and_margin17_every_windows_minimum():
    """A first impact whose window fails (17), a second one (within iota) that restarts Post
    and passes: the verdict is Expected, so ``margin`` (the verdict margin) is >= 0, while
    ``margin17``, the smallest (17) slack over EVERY impact's window, keeps the first one's
    failure (< 0); ``margin`` is ``jm.margin_parts``' mu on the same input, bit for bit."""
    k1, k2 = 100, 110
    t, r, q, qd, qdd = signals(impacts=[k1, k2])
    qd[90:k2, 1] = 1.0  # e_vel = 1 > e_m from before the first impact up to the second
    tu = tun()
    inputs = jm.MonitorInput(t, r, q, qd, qdd, 100 * DT, np.zeros(N), 1.0)
    out = jm.run_monitor(tu, inputs)
    post = np.asarray(out.post)
    assert first(post, U) == k1 + 3 and post[k2] == Y and first(post[k2:], E) == 21
    assert int(out.verdict) == E and int(out.n_impacts) == 2
    assert float(out.margin17) == pytest.approx(0.05 - 1.0)
    assert float(out.margin) >= 0
    assert float(out.margin) == float(jm.margin_parts(tu, inputs).mu)
    # the decided impact's own slacks: (12) |t_2 - t_1| = 10 dt of iota = 32 dt is the smallest
    assert float(out.margin) == pytest.approx((32 - 10) / 32, abs=1e-15)


def test_run_monitor_takes_one_monitor_input():
    t, r, q, qd, qdd = signals()
    with pytest.raises(TypeError, match="inputs must be a jaxmon.MonitorInput"):
        jm.run_monitor(tun(), (t, r, q, qd, qdd, 100 * DT, np.zeros(N), 1.0))


def test_m_max_one_keeps_window_one():
    t, r, q, qd, qdd = signals(impacts=[50])
    qd[:, 0] = np.arange(200) % 3 * 0.01
    out = run(tun(m_max=1), t, r, q, qd, qdd)
    # from k_j + 1 on, m = 1 always: a window of 2 samples, the recursion restarted at k_j
    e = qd[:, 0]
    hl = hu = e[50]
    for k in range(51, 60):
        w = e[k - 1 : k + 1]
        hl = min(w.min(), (1 - 30 * DT) * hl + 30 * DT * w.min())
        hu = max(w.max(), (1 - 30 * DT) * hu + 30 * DT * w.max())
        assert float(out.lb[k, 0]) == pytest.approx(hl, abs=1e-15)
        assert float(out.ub[k, 0]) == pytest.approx(hu, abs=1e-15)


# ---------------------------------------------------------------- NaN, bad input, runtime checks


@pytest.mark.parametrize("where", ["qd", "r", "q", "qd_d"])
def test_nan_never_yields_expected(where):
    k_j = 100
    sig = dict(zip(["t", "r", "q", "qd", "qd_d"], signals(impacts=[k_j]), strict=True))
    sig[where][110, 1] = np.nan  # after the impact, before the xi verdict at k_j + 21
    f = jax.jit(functools.partial(jm.run_monitor, max_window=4))
    out = f(tun(), jm.MonitorInput(sig["t"], sig["r"], sig["q"], sig["qd"], sig["qd_d"], 100 * DT,
                                   np.zeros(N), 1.0))
    imp = np.asarray(out.impact)
    assert bool(out.nan_seen) and int(out.verdict) == U
    assert np.isnan(float(out.margin)) and np.isnan(float(out.margin17))
    assert np.all(imp[110:] == U) and np.all(np.asarray(out.post[110:]) == U)
    assert not np.any(imp == E)
    clean = run(tun(), *signals(impacts=[k_j]))
    assert int(clean.verdict) == E and not bool(clean.nan_seen)


def test_bad_shapes_and_values_raise():
    t, r, q, qd, qdd = signals()
    with pytest.raises(ValueError, match="q must be"):
        run(tun(), t, r, q[:-1], qd, qdd)
    with pytest.raises(ValueError, match="r must be"):
        run(tun(), t, r[:, 0], q, qd, qdd)
    with pytest.raises(ValueError, match="q_d must be"):
        run(tun(), t, r, q, qd, qdd, q_d=np.zeros(3))
    with pytest.raises(ValueError, match="r_b must be"):
        run(tun(), t, r, q, qd, qdd, r_b=np.ones(3))
    t2 = t.copy()
    t2[50] = t2[49]
    with pytest.raises(ValueError, match=r"strictly increasing; t\[50\]"):
        run(tun(), t2, r, q, qd, qdd)
    with pytest.raises(ValueError, match=r"a \* dt"):
        run(tun(a=2000.0), t, r, q, qd, qdd)
    with pytest.raises(ValueError, match="max_window = 3 < tuning.m_max = 4"):
        run(tun(), t, r, q, qd, qdd, max_window=3)


def test_traced_tuning_needs_max_window_and_is_checked_at_run_time():
    t, r, q, qd, qdd = signals(impacts=[100])
    batch = jm.stack_tunings([tun(), tun(m_max=9)])
    inputs = jm.MonitorInput(t, r, q, qd, qdd, 100 * DT, np.zeros(N), 1.0)
    with pytest.raises(ValueError, match="pass max_window"):
        jax.vmap(jm.run_monitor, in_axes=(0, None))(batch, inputs)
    f = jax.vmap(functools.partial(jm.run_monitor, max_window=5), in_axes=(0, None))
    out = f(batch, inputs)
    assert np.asarray(out.invalid).tolist() == [False, True]  # m_max = 9 > max_window = 5
    assert np.asarray(out.verdict).tolist() == [E, U]
    # a traced time grid that goes backwards, and a dt >= 1
    g = jax.jit(functools.partial(jm.run_monitor, max_window=4))
    t2 = t.copy()
    t2[50] = t2[49] - DT
    assert bool(g(tun(), inputs._replace(t=t2)).invalid)


# ---------------------------------------------------------------- composition, vmap, retrace


def _random_case(rng, T=220):
    ks = sorted(rng.choice(np.arange(20, 180), size=rng.integers(0, 3), replace=False))
    t, r, q, qd, qdd = signals(T, impacts=ks)
    qd += rng.normal(0, rng.choice([0.01, 0.2]), qd.shape)
    q += rng.normal(0, 0.03, q.shape)
    tu = tun(m_max=int(rng.integers(1, 9)), m_c=int(rng.integers(0, 9)))
    return tu, (t, r, q, qd, qdd, float(rng.integers(50, 150)) * DT, np.zeros(N), 1.0)


def test_monitor_step_loop_equals_run_monitor(rng):
    tu, args = _random_case(rng)
    t, r, q, qd, qdd, t_d, q_d, r_b = args
    out = jm.run_monitor(tu, jm.MonitorInput(*args))
    params = jm.MonitorParams(tu, jnp.asarray(t_d), jnp.asarray(q_d), jnp.asarray(r_b))
    s = jm.monitor_init(N, max_window=8)
    step = jax.jit(jm.monitor_step)
    for k in range(len(t)):
        s, o = step(params, s, jm.MonitorSample(t[k], r[k], q[k], qd[k], qdd[k]))
        assert (int(o.impact), int(o.inst), int(o.post), bool(o.detected)) == (
            int(out.impact[k]), int(out.inst[k]), int(out.post[k]), bool(out.detected[k]))
        np.testing.assert_array_equal(o.lb, out.lb[k])
        np.testing.assert_array_equal(o.ub, out.ub[k])


def test_vmapped_batch_equals_per_case(rng):
    cases = [_random_case(rng) for _ in range(12)]
    singles = [jm.run_monitor(tu, jm.MonitorInput(*args), max_window=8) for tu, args in cases]
    batch_t = jm.stack_tunings([c[0] for c in cases])
    batch = jm.MonitorInput(*(jnp.stack([jnp.asarray(c[1][i], float) for c in cases])
                              for i in range(8)))
    out = jax.vmap(functools.partial(jm.run_monitor, max_window=8))(batch_t, batch)
    for i, s in enumerate(singles):
        for name in jm.MonitorOutput._fields:
            np.testing.assert_array_equal(getattr(out, name)[i], getattr(s, name), err_msg=name)


def test_no_retrace_for_same_shaped_inputs(rng):
    tu, args = _random_case(rng)
    jm.run_monitor(tu, jm.MonitorInput(*args))
    n0 = TRACES["run_monitor"]
    for _ in range(3):
        tu2, args2 = _random_case(rng)
        tu2 = tu2.replace(m_max=4, m_c=2)  # the same max_window (static) as below
        jm.run_monitor(tu2, jm.MonitorInput(*args2), max_window=8)
    n1 = TRACES["run_monitor"]
    for _ in range(3):
        tu2, args2 = _random_case(rng)
        jm.run_monitor(tu2, jm.MonitorInput(*args2), max_window=8)
    assert TRACES["run_monitor"] - n1 == 0 and n1 - n0 <= 1


# ---------------------------------------------------------------- a recorded robot log


def test_robot_log_input_reruns_the_observer(tmp_path):
    """A simulated scenario written as a robot log and read back: the observer over the logged
    torques gives the closed loop's r (the log holds its samples to 17 digits), and the monitor
    the same verdict and margin as ``jm.classify`` on the simulated log."""
    from jaxmon._src.io.logs import read_robot_log, write_robot_log

    config = jm.SimConfig()
    scenario = jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=2.0)
    log = jm.simulate(scenario, config)
    path = tmp_path / "b2.csv"
    write_robot_log(path, jax.tree_util.tree_map(np.asarray, log), config, scenario)
    inputs = jm.robot_log_input(read_robot_log(path))
    np.testing.assert_allclose(inputs.r, log.r, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(inputs.qd_d, log.qd_d)
    tu = jm.tuning("fig7b")
    out, ref = jm.run_monitor(tu, inputs), jm.classify(tu, log)
    assert int(out.verdict) == int(ref.verdict) == E
    np.testing.assert_array_equal(out.detected, ref.detected)
    assert float(out.margin) == pytest.approx(float(ref.margin), abs=1e-9)
    assert float(out.margin17) == pytest.approx(float(ref.margin17), abs=1e-9)
