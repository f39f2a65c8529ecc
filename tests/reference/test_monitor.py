"""The NumPy reference monitor: one hand-built case per rule of Algorithm 1 as the paper states it,
the online Monitor against run_monitor, the observer, tunings and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

import jaxmon.reference as ref
from jaxmon.reference import Mode

DT = 1.0 / 1024  # exact in binary: times and differences below are exact
Y, E, U, O = Mode.YET_UNKNOWN, Mode.EXPECTED, Mode.UNEXPECTED, Mode.OFF
assert (Mode.YetUnknown, Mode.Expected, Mode.Unexpected, Mode.Off) == (Y, E, U, O) == (0, 1, 2, 3)


def tuning(**kw):
    base = {"m_max": 4, "m_c": 3, "a": 30.0, "epsilon": 0.1, "zeta": 0.05, "xi": 10.5 * DT}
    return {**base, "e_m": 0.1, "iota": 0.05, **kw}


def log(T=60, n=2, jumps=(), e=None):
    """t, r, q, qd, qd_d with residual steps {k: (joint, size)}: dr = size / DT at k."""
    t = np.arange(T) * DT
    r = np.zeros((T, n))
    for k, (i, size) in jumps:
        r[k:, i] += size
    qd = np.zeros((T, n)) if e is None else np.asarray(e, float).reshape(T, n)
    return t, r, np.zeros((T, n)), qd, np.zeros((T, n))


def run(tun, t, r, q, qd, qd_d, t_d=None, q_d=None, r_b=1024.0):
    n = r.shape[1]
    t_d = t[len(t) // 2] if t_d is None else t_d
    return ref.run_monitor(tun, t, r, q, qd, qd_d, t_d, np.zeros(n) if q_d is None else q_d, r_b)


# ------------------------------------------------------------------------------------------
# Detector, eq. (8)-(9)
# ------------------------------------------------------------------------------------------


def test_detection_edge():
    # joint 0: dr = 1024 = r_b exactly at k = 5 (>= counts), stays above at 6, below at 7,
    # above again at 8; joint 1 crosses at 6 while joint 0 is still above: also an impact time.
    T, n = 12, 2
    t = np.arange(T) * DT
    r = np.zeros((T, n))
    r[5:, 0] += 1.0
    r[6:, 0] += 2.0
    r[8:, 0] -= 3.0
    r[6:, 1] += 1.5
    hit = ref.detect_impacts(t, r, 1024.0)
    assert np.flatnonzero(hit).tolist() == [5, 6, 8]
    # just below the bound: nothing
    assert not ref.detect_impacts(t, r * (1 - 1e-12), 2048.0)[5]
    # per-joint bounds
    assert np.flatnonzero(ref.detect_impacts(t, r, [1024.0, 1e9])).tolist() == [5, 8]
    res = run(tuning(), t, r, *log(T, n)[2:])
    np.testing.assert_array_equal(res.detected, hit)


def test_detection_at_k1_and_never_at_k0():
    T = 6
    t = np.arange(T) * DT
    r = np.zeros((T, 1))
    r[0] = 100.0  # a huge r_0 is no impact (k = 0 never is); dr_1 = -100/DT
    assert np.flatnonzero(ref.detect_impacts(t, r, 1.0)).tolist() == [1]
    r = np.zeros((T, 1))
    r[1:] = 1.0  # dr_1 >= r_b with dr_0 = 0 < r_b: k = 1 is an impact time
    assert np.flatnonzero(ref.detect_impacts(t, r, 1024.0)).tolist() == [1]


# ------------------------------------------------------------------------------------------
# Envelope, eq. (15)-(16)
# ------------------------------------------------------------------------------------------


def test_envelope_decay_by_hand():
    T, k0, X, m, a = 30, 5, 2.0, 3, 40.0
    x = np.zeros(T)
    x[k0] = X
    lb, ub = ref.envelope(x, window=m, decay=a, dt=DT)
    np.testing.assert_array_equal(lb, 0.0)
    expect = np.zeros(T)
    expect[k0 : k0 + m + 1] = X  # x_max = X while the spike is in the window
    for k in range(k0 + m + 1, T):  # then ub_k = (1 - a dt) ub_{k-1}, as x_max = 0
        expect[k] = (1 - a * DT) * expect[k - 1]
    np.testing.assert_allclose(ub, expect, rtol=1e-15, atol=0)
    assert ub[k0 + m + 4] == pytest.approx(X * (1 - a * DT) ** 4, rel=1e-14)
    # a negative spike: the lower envelope mirrors it
    lb2, ub2 = ref.envelope(-x, window=m, decay=a, dt=DT)
    np.testing.assert_array_equal(lb2, -ub)
    np.testing.assert_array_equal(ub2, 0.0)


def test_envelope_new_extremum_and_first_sample():
    x = np.array([[1.0], [3.0], [2.0], [2.5]])
    lb, ub = ref.envelope(x, window=1, decay=100.0, dt=DT)
    assert lb[0, 0] == ub[0, 0] == 1.0
    assert ub[1, 0] == 3.0  # a new maximum is taken at once
    assert lb[1, 0] == 1.0  # window {x0, x1}
    ad = 100.0 * DT
    assert lb[2, 0] == min(2.0, (1 - ad) * 1.0 + ad * 2.0)
    assert ub[2, 0] == 3.0  # window {x1, x2}
    assert ub[3, 0] == max(2.5, (1 - ad) * 3.0 + ad * 2.5)


def test_monitor_envelope_equals_envelope_without_impacts():
    rng = np.random.default_rng(0)
    T, n = 80, 3
    t, r, q, qd, qd_d = log(T, n, e=rng.normal(0, 0.05, (T, n)))
    tun = tuning(m_max=6)
    res = run(tun, t, r, q, qd, qd_d)
    assert not res.detected.any()
    lb, ub = ref.envelope(qd - qd_d, window=6, decay=tun["a"], dt=np.diff(t, prepend=0.0))
    np.testing.assert_array_equal(res.lb, lb)
    np.testing.assert_array_equal(res.ub, ub)
    assert (res.post == O).all() and (res.inst == Y).all() and (res.impact == Y).all()
    assert res.margin17 == math.inf and res.n_impacts == 0 and math.isnan(res.first_impact_t)


def test_reset_window_reaches_back_one_sample():
    # At the step after an impact m = 2, so (15) takes samples k_j - 1 .. k_j + 1.
    T, n, kj = 30, 1, 10
    e = np.zeros(T)
    e[kj - 1] = -5.0
    t, r, q, qd, qd_d = log(T, n, jumps=[(kj, (0, 1.0))], e=e)
    res = run(tuning(m_max=5, e_m=10.0), t, r, q, qd, qd_d, t_d=t[kj])
    assert res.detected[kj]
    assert res.lb[kj, 0] == res.ub[kj, 0] == 0.0  # reset to e_vel at the impact
    assert res.lb[kj + 1, 0] == -5.0  # e_{k_j - 1} is in the window again
    # the window start stays at k_j - 1 until m = m_max = 5, i.e. through k_j + 4
    assert res.lb[kj + 4, 0] == -5.0
    ad = 30.0 * DT
    assert res.lb[kj + 5, 0] == (1 - ad) * -5.0 + ad * 0.0


# ------------------------------------------------------------------------------------------
# Algorithm 1
# ------------------------------------------------------------------------------------------


def test_xi_timeout_expected():
    T, kj = 60, 20
    t, r, q, qd, qd_d = log(T, jumps=[(kj, (1, 1.0))])
    res = run(tuning(), t, r, q, qd, qd_d, t_d=t[kj])
    assert res.n_impacts == 1 and res.first_impact_t == t[kj]
    assert (res.post[:kj] == O).all() and (res.inst[:kj] == Y).all()
    assert res.inst[kj] == E
    # xi = 10.5 dt: Post = Expected at the first t_k - t_j > xi, k = k_j + 11
    assert (res.post[kj : kj + 11] == Y).all() and (res.post[kj + 11 :] == E).all()
    assert (res.impact[: kj + 11] == Y).all() and (res.impact[kj + 11 :] == E).all()
    assert res.verdict == E and res.margin17 == pytest.approx(0.1)


def test_m_c_delay():
    # e_vel = 2 e_m everywhere: (17) fails at every step; Post = Unexpected once (18) holds,
    # t_k >= m_c dt + t_j, i.e. at k_j + m_c; Impact follows only after xi.
    T, kj, m_c = 60, 20, 3
    t, r, q, qd, qd_d = log(T, jumps=[(kj, (0, 1.0))], e=np.full((T, 2), 0.2))
    res = run(tuning(m_c=m_c), t, r, q, qd, qd_d, t_d=t[kj])
    assert res.inst[kj] == E
    assert (res.post[kj : kj + m_c] == Y).all() and res.post[kj + m_c] == U
    assert (res.impact[: kj + 11] == Y).all() and (res.impact[kj + 11 :] == U).all()
    assert res.margin17 == pytest.approx(0.1 - 0.2)  # e_m - lb, only the step that decided
    # m_c = 0: decided at the impact step itself (lb = ub = e_vel there)
    res0 = run(tuning(m_c=0), t, r, q, qd, qd_d, t_d=t[kj])
    assert res0.post[kj] == U
    # violation only before (18) holds: no effect (e back inside e_m at k_j + 1, window resets)
    e = np.zeros((T, 2))
    e[kj] = 0.5
    t, r, q, qd, qd_d = log(T, jumps=[(kj, (0, 1.0))], e=e)
    res1 = run(tuning(m_c=3, m_max=2, a=200.0), t, r, q, qd, qd_d, t_d=t[kj])
    assert res1.post[kj + 1] == Y  # ub = 0.5 > 0 >= lb: (17) holds anyway for a spike
    assert res1.verdict == E


def test_unexpected_instantaneous_conditions():
    T, kj = 60, 20
    t, r, q, qd, qd_d = log(T, jumps=[(kj, (0, 1.0))])
    # (10): impact too late
    res = run(tuning(zeta=5 * DT), t, r, q, qd, qd_d, t_d=t[kj] - 6 * DT)
    assert res.inst[kj] == U and res.post[kj] == U
    assert (res.impact[: kj + 11] == Y).all() and res.impact[kj + 11] == U  # after xi
    assert res.margin17 == math.inf  # (17) never evaluated while Post was YetUnknown
    # (11): configuration too far (2-norm)
    q_bad = q.copy()
    q_bad[kj] = [0.06, 0.08]  # norm 0.1 = epsilon: still fine (<=)
    assert run(tuning(), t, r, q_bad, qd, qd_d, t_d=t[kj]).inst[kj] == E
    q_bad[kj] = [0.06, 0.0801]
    assert run(tuning(), t, r, q_bad, qd, qd_d, t_d=t[kj]).inst[kj] == U


def test_second_impact_resets():
    # impact 1 at 20: the post-impact e_vel violates (17) -> Post Unexpected at 23 (not yet at
    # 20 + m_c = 22: the window still holds e_19 = 0 until m = m_max = 3); a second impact at 26
    # (within iota) resets the envelope, m and Post (= YetUnknown), and the xi timer restarts from
    # t_j = t_26.
    T, k1, k2 = 80, 20, 26
    e = np.zeros((T, 2))
    e[k1:k2, 0] = 0.3
    t, r, q, qd, qd_d = log(T, jumps=[(k1, (0, 1.0)), (k2, (1, 1.0))], e=e)
    res = run(tuning(m_c=2, m_max=3, a=400.0), t, r, q, qd, qd_d, t_d=t[k1])
    assert np.flatnonzero(res.detected).tolist() == [k1, k2] and res.n_impacts == 2
    assert res.post[k1 + 2] == Y and res.post[k1 + 3] == U
    assert res.post[k2] == Y and res.inst[k2] == E
    assert res.lb[k2, 0] == res.ub[k2, 0] == 0.0
    assert (res.impact[k1 : k2 + 11] == Y).all()  # xi had not passed since impact 1
    assert (res.post[k2 : k2 + 11] == Y).all() and res.post[k2 + 11] == E
    assert res.impact[k2 + 11] == E and res.verdict == E
    assert res.first_impact_t == t[k1]


def test_impact_keeps_verdict_until_next_decision():
    T, k1, k2 = 100, 20, 60
    t, r, q, qd, qd_d = log(T, jumps=[(k1, (0, 1.0)), (k2, (1, 1.0))])
    res = run(tuning(iota=1.0), t, r, q, qd, qd_d, t_d=t[k1])
    assert res.impact[k1 + 11] == E
    assert (res.impact[k2 : k2 + 11] == E).all()  # a new impact does not reset Impact
    assert res.impact[k2 + 11] == E


def test_earlier_violation_makes_later_impacts_unexpected():
    T, k1, k2 = 100, 10, 20
    t, r, q, qd, qd_d = log(T, jumps=[(k1, (0, 1.0)), (k2, (1, 1.0))])
    # impact 1 misses (10) (|t_1 - t_d| = 10 dt > zeta = 8 dt); impact 2 alone would pass
    res = run(tuning(zeta=8 * DT), t, r, q, qd, qd_d, t_d=t[k2])
    assert res.inst[k1] == U and res.inst[k2] == U and res.post[k2] == U
    assert res.verdict == U
    # (12): two impacts further apart than iota -> the second is Unexpected
    res = run(tuning(iota=9 * DT, zeta=1.0), t, r, q, qd, qd_d, t_d=t[k1])
    assert res.inst[k1] == E and res.inst[k2] == U and res.verdict == U
    res = run(tuning(iota=10 * DT, zeta=1.0), t, r, q, qd, qd_d, t_d=t[k1])
    assert res.inst[k2] == E and res.verdict == E


def test_margin_hand_computed():
    # one joint, e_vel after the impact = 0.04 constant, e_m = 0.1: with window samples that all
    # equal 0.04 the margin is e_m - lb = 0.06 (ub + e_m = 0.14); pre-impact e = 0 keeps lb = 0
    # (margin 0.1) while k_j - 1 is in the window
    T, kj = 60, 20
    e = np.zeros((T, 1))
    e[kj:] = 0.04
    t, r, q, qd, qd_d = log(T, n=1, jumps=[(kj, (0, 1.0))], e=e)
    tun = tuning(m_max=2, m_c=2, a=1.0, xi=30 * DT)
    res = run(tun, t, r, q, qd, qd_d, t_d=t[kj])
    steps = [k for k in range(kj, kj + 32) if t[k] >= 2 * DT + t[kj]]
    mg = min(min(res.ub[k, 0] + 0.1, 0.1 - res.lb[k, 0]) for k in steps)
    assert res.margin17 == mg
    assert res.margin17 < 0.1 and res.verdict == E and res.margin >= 0


# ------------------------------------------------------------------------------------------
# Online Monitor == run_monitor; random planted cases
# ------------------------------------------------------------------------------------------


def _random_case(rng, n):
    T = int(rng.integers(150, 300))
    t = np.cumsum(rng.uniform(0.9e-3, 1.1e-3, T))
    r = rng.normal(0, 0.01, (T, n))
    ks = sorted(rng.choice(np.arange(30, T - 30), size=int(rng.integers(0, 4)), replace=False))
    for k in ks:
        r[k:, rng.integers(n)] += rng.choice([-1, 1]) * rng.uniform(5, 30)
    e = rng.normal(0, 0.02, (T, n))
    if ks and rng.random() < 0.5:
        e[ks[0] :] += rng.normal(0, 0.3, n)  # an offset post-impact error
    q = rng.normal(0, 0.03, (T, n))
    qd_d = rng.normal(0, 0.1, (T, n))
    t_d = t[ks[0]] if ks else t[T // 2]
    return t, r, q, e + qd_d, qd_d, t_d + rng.normal(0, 0.01), rng.normal(0, 0.02, n)


@pytest.mark.parametrize("n", [3, 7])
def test_run_monitor_equals_online_updates(n):
    rng = np.random.default_rng(n)
    names = ("fig7a", "fig7b", "fig7c", "fig8a", "fig8b")
    for c in range(12):
        t, r, q, qd, qd_d, t_d, q_d = _random_case(rng, n)
        tun = ref.load_tuning(names[c % 5])
        rb = 2000.0 if c % 2 else rng.uniform(1000, 3000, n)
        res = ref.run_monitor(tun, t, r, q, qd, qd_d, t_d, q_d, rb)
        mon = ref.Monitor(tun, t_d, q_d, rb)
        for k in range(len(t)):
            v = mon.update(t[k], r[k], q[k], qd[k], qd_d[k])
            assert v == res.impact[k] == mon.impact and isinstance(v, Mode)
            assert (mon.inst, mon.post, mon.detected) == (res.inst[k], res.post[k], res.detected[k])
            np.testing.assert_array_equal(mon.lb, res.lb[k])
            np.testing.assert_array_equal(mon.ub, res.ub[k])
        assert mon.margin17 == res.margin17 and mon.n_impacts == res.n_impacts
        assert mon.margin == res.margin or (math.isnan(mon.margin) and math.isnan(res.margin))
        assert (res.margin >= 0) == (res.verdict == Mode.Expected)
        assert res.verdict == res.impact[-1]
        np.testing.assert_array_equal(res.detected, ref.detect_impacts(t, r, rb))


# ------------------------------------------------------------------------------------------
# Bad input
# ------------------------------------------------------------------------------------------


def test_bad_input_run_monitor():
    tun = tuning()
    t, r, q, qd, qd_d = log(30, 2)
    qz = np.zeros(2)
    with pytest.raises(ValueError, match=r"q has shape \(30, 3\); allowed: \(30, 2\)"):
        ref.run_monitor(tun, t, r, np.zeros((30, 3)), qd, qd_d, 0.0, qz, 1.0)
    with pytest.raises(ValueError, match=r"r has shape \(29, 2\).*len\(t\) = 30"):
        ref.run_monitor(tun, t, r[1:], q, qd, qd_d, 0.0, qz, 1.0)
    t2 = t.copy()
    t2[7] = t2[6]
    with pytest.raises(ValueError, match=r"t must be strictly increasing: t\[7\]"):
        ref.run_monitor(tun, t2, r, q, qd, qd_d, 0.0, qz, 1.0)
    bad = qd.copy()
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"qd\[4, 1\] = nan; allowed: finite"):
        ref.run_monitor(tun, t, r, q, bad, qd_d, 0.0, qz, 1.0)
    bad = r.copy()
    bad[9, 0] = np.inf
    with pytest.raises(ValueError, match=r"r\[9, 0\] = inf"):
        ref.run_monitor(tun, t, bad, q, qd, qd_d, 0.0, qz, 1.0)
    with pytest.raises(ValueError, match=r"q_d has shape \(3,\)"):
        ref.run_monitor(tun, t, r, q, qd, qd_d, 0.0, np.zeros(3), 1.0)
    with pytest.raises(ValueError, match=r"r_b\[1\] = -1.0; allowed: > 0"):
        ref.run_monitor(tun, t, r, q, qd, qd_d, 0.0, qz, [1.0, -1.0])
    with pytest.raises(ValueError, match=r"r_b has shape \(3,\)"):
        ref.run_monitor(tun, t, r, q, qd, qd_d, 0.0, qz, [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"a \* dt >= 1"):
        ref.run_monitor(tuning(a=2000.0), t, r, q, qd, qd_d, 0.0, qz, 1.0)
    with pytest.raises(ValueError, match=r"m_max = 0.0; allowed: an integer >= 1"):
        ref.run_monitor(tuning(m_max=0), t, r, q, qd, qd_d, 0.0, qz, 1.0)
    with pytest.raises(ValueError, match=r"m_c = 1.5; allowed: an integer >= 0"):
        ref.run_monitor(tuning(m_c=1.5), t, r, q, qd, qd_d, 0.0, qz, 1.0)
    with pytest.raises(ValueError, match=r"tuning.xi = 0.0; allowed: a finite value > 0"):
        ref.run_monitor(tuning(xi=0.0), t, r, q, qd, qd_d, 0.0, qz, 1.0)
    d = tuning()
    del d["iota"]
    with pytest.raises(ValueError, match="tuning lacks field 'iota'"):
        ref.run_monitor(d, t, r, q, qd, qd_d, 0.0, qz, 1.0)
    with pytest.raises(ValueError, match=r"window = 1.5"):
        ref.envelope(qd, window=1.5, decay=1.0, dt=DT)


def test_bad_input_online():
    mon = ref.Monitor(tuning(), 0.0, np.zeros(2), 1.0)
    z = np.zeros(2)
    mon.update(0.0, z, z, z, z)
    with pytest.raises(ValueError, match=r"t = 0.0; allowed: finite and > the previous t"):
        mon.update(0.0, z, z, z, z)
    with pytest.raises(ValueError, match=r"qd\[1\] = nan"):
        mon.update(DT, z, z, [0.0, np.nan], z)
    with pytest.raises(ValueError, match=r"r has shape \(3,\); allowed: \(2,\)"):
        mon.update(DT, np.zeros(3), z, z, z)
    with pytest.raises(ValueError, match="update_raw needs"):
        mon.update_raw(DT, z, z, z, z, z)
    assert mon.k == 1  # failed updates leave the state alone
    mon.update(DT, z, z, z, z)
    assert mon.k == 2
    with pytest.raises(ValueError, match="give both robot and K_O"):
        ref.Monitor(tuning(), 0.0, np.zeros(3), 1.0, robot="panda_planar")
    with pytest.raises(ValueError, match="robot has n = 3"):
        ref.Monitor(tuning(), 0.0, np.zeros(2), 1.0, robot="panda_planar", K_O=50.0)


