"""The NumPy verdict margin (``jaxmon.reference.margin``) against the JAX one.

Independent reference: ``jm.margin_parts`` (temperature 0) on the same synthetic log, whose
definition the NumPy one was written from; the NumPy margin reads the NumPy monitor's own
detections and envelope (``jaxmon.reference.run_monitor``). Its sign must be that monitor's
verdict exactly, its value the JAX margin's to 1e-12 (the envelopes agree to 1e-12, the norm of
(11) is summed differently).
"""

import jax
import numpy as np
import pytest

import jaxmon as jm
from jaxmon import reference
from jaxmon.reference.margin import YET_UNKNOWN_CAP, verdict_margin

N = 3
T = 300


def _log(rng, ks, e_vel_amp, t_d_shift=0.0):
    """Residual steps at the impacts ks (one rising edge each), e_vel of amplitude e_vel_amp
    after the first impact; t on a 1 ms grid from 0.37 s (non-dyadic: (18)'s ties in floats)."""
    t = 0.37 + np.arange(T) * 1e-3
    r = 1e-5 * rng.standard_normal((T, N)).cumsum(axis=0)
    for k in ks:
        r[k:, rng.integers(N)] += 0.2
    qd_d = 0.2 * np.sin(np.linspace(0.0, 3.0, T))[:, None] * rng.standard_normal(N)
    e_vel = 0.004 * rng.standard_normal((T, N))
    if ks:
        e_vel[ks[0]:] += e_vel_amp * rng.standard_normal(N)
    q_d = rng.uniform(-1, 1, N)
    q = q_d + 0.01 * rng.standard_normal((T, N))
    t_d = float(t[ks[0]] if ks else t[100]) + t_d_shift
    return (t, r, q, qd_d + e_vel, qd_d, t_d, q_d, np.full(N, 5.0))


def _tuning(rng):
    base = jm.tuning(str(rng.choice(jm.TUNING_NAMES)))
    return base.replace(m_max=int(rng.integers(1, 12)), m_c=int(rng.integers(0, 20)),
                        xi=float(rng.choice([base.xi, 0.05])), iota=0.03,
                        e_m=float(rng.choice([base.e_m, 0.02])))


def _both(tu, log):
    res = reference.run_monitor(tu, *log)
    t, r, q, _, _, t_d, q_d, r_b = log
    mu = verdict_margin(tu, t, q, res.detected, res.lb, res.ub, t_d, q_d, r_b, r=r)
    jax_mu = float(jm.margin_parts(tu, jm.MonitorInput(*log), max_window=16).mu)
    # the step-by-step margin of the NumPy monitor (a robot's loop) is the whole-log one
    assert res.margin == pytest.approx(mu, rel=0, abs=1e-13), (tu, res.margin, mu)
    return res, mu, jax_mu


def test_equals_the_jax_margin_and_its_sign_is_the_verdict(rng):
    verdicts = set()
    for _ in range(40):
        ks = [[], [60], [60, 60 + int(rng.integers(3, 40))], [60, 200]][rng.integers(4)]
        log = _log(rng, ks, float(rng.choice([0.0, 0.05, 0.5])), float(rng.uniform(-0.1, 0.1)))
        tu = _tuning(rng)
        res, mu, jax_mu = _both(tu, log)
        assert (mu >= 0) == (res.verdict == reference.Mode.Expected), (ks, tu, mu)
        assert mu == pytest.approx(jax_mu, rel=0, abs=1e-12), (ks, tu)
        verdicts.add(int(res.verdict))
    assert verdicts == {0, 1, 2}  # YetUnknown, Expected and Unexpected all occur


def test_yet_unknown_cases(rng):
    tu = jm.tuning("fig7b")
    quiet = _log(rng, [], 0.0)
    res, mu, jax_mu = _both(tu, quiet)
    assert res.verdict == reference.Mode.YetUnknown and -1.0 <= mu < 0
    assert mu == pytest.approx(jax_mu, abs=1e-12)
    with pytest.raises(ValueError, match="needs the residual r"):
        verdict_margin(tu, quiet[0], quiet[2], res.detected, res.lb, res.ub, quiet[5], quiet[6],
                       quiet[7])
    late = _log(rng, [T - 20], 0.0)  # the log ends 20 ms after the impact, xi = 100 ms
    res, mu, jax_mu = _both(tu, late)
    assert res.verdict == reference.Mode.YetUnknown and mu <= YET_UNKNOWN_CAP
    assert mu == pytest.approx(jax_mu, abs=1e-12)


def test_a_superseded_window_does_not_count(rng):
    """A first impact whose window fails (17) and a second, within iota, that restarts it: the
    verdict is Expected and so the margin >= 0, while the monitor's running (17) minimum (its
    ``margin``, every window's) is negative."""
    tu = jm.tuning("fig7b").replace(m_c=2, iota=0.03)
    log = list(_log(rng, [60, 80], 0.0))
    qd = log[3].copy()
    qd[40:80, 0] += 1.0  # e_vel = 1 rad/s > e_m from before the first impact to the second
    log[3] = qd
    res, mu, jax_mu = _both(tu, tuple(log))
    assert res.verdict == reference.Mode.Expected and res.margin17 < 0
    assert mu >= 0 and mu == pytest.approx(jax_mu, abs=1e-12)
    out = jax.tree_util.tree_map(np.asarray, jm.run_monitor(tu, jm.MonitorInput(*log)))
    assert float(out.margin) == pytest.approx(mu, abs=1e-12)
    assert float(out.margin17) == pytest.approx(res.margin17, abs=1e-12)
