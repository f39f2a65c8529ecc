"""Algorithm 1 on its own (``jm.classifier_init`` / ``jm.classifier_step``), fed by the detector.

Independent references:

- ``jaxmon.reference.run_monitor`` (NumPy / plain Python, the online :class:`Monitor`'s step,
  no code shared with the JAX side): Impact / Inst / Post modes at every sample EXACTLY equal,
  the envelope lb / ub and the (17) minimum margin17 bitwise equal (the JAX side rounds a * dt and
  m_c dt as NumPy does: ``jaxmon._src.numerics.rounded``, in ``jaxmon/_src/monitor/algorithm1.py``'s
  ``decay_weights`` and ``holds18``), on hand-built logs that exercise each
  condition (10), (11), (12), (17)-(18) and the final verdict at t_j + xi;
- closed forms of the same logs: which verdict each must give, the step where Post turns
  Unexpected by (17) for a step in e_vel (the envelope's lag, 1 - (1 - a dt)^j, as in
  ``tests/monitor/test_envelope.py``), and the step of the final verdict (the first t_k - t_j > xi);
- beyond the paper (module docstring): a non-finite sample and a tuning the shift register cannot
  hold force Unexpected.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon import reference as ref

DT = 1e-3
T = 260
T_D = 0.1
Q_D = np.array([0.3, -1.8, 1.9])
R_B = 100.0  # |dr| bound; a residual jump of 1 in one sample gives |dr| = 1000
TUNING = dict(m_max=20, m_c=5, a=20.0, epsilon=0.05, zeta=0.02, xi=0.1, e_m=0.05, iota=0.01)
YET, EXP, UNEXP, OFF = (int(m) for m in (jm.Mode.YetUnknown, jm.Mode.Expected,
                                         jm.Mode.Unexpected, jm.Mode.Off))  # fmt: skip


def _log(impacts, q_off=0.0, e_vel=None):
    """t, r, q, qd, qd_d: residual jumps at the steps ``impacts``, q = q_d + q_off, qd = e_vel."""
    t = DT * np.arange(T)
    jumps = np.zeros(T)
    jumps[list(impacts)] = 1.0
    r = np.cumsum(jumps)[:, None] * np.ones(3)
    q = np.tile(Q_D + q_off, (T, 1))
    qd = np.zeros((T, 3)) if e_vel is None else e_vel
    return t, r, q, qd, np.zeros((T, 3))


@jax.jit
def _jax(tuning, t, r, q, qd, qd_d):
    def step(s, x):
        ds, cs = s
        tk, rk, qk, qdk, qddk = x
        ds, det = jm.detector_step(ds, tk, rk, R_B)
        cs, out = jm.classifier_step(tuning, T_D, jnp.asarray(Q_D), cs, tk, det.dt, det.impact,
                                     qk, qdk - qddk)  # fmt: skip
        return (ds, cs), (out.impact, out.inst, out.post, out.lb, out.ub, det.impact)

    init = (jm.detector_init(3), jm.classifier_init(3, 20))
    (_, cs), outs = jax.lax.scan(step, init, (t, r, q, qd, qd_d))
    return cs, outs


def _run(log, **changes):
    kw = dict(TUNING, **changes)
    tuning = jm.Tuning(**kw)
    cs, (impact, inst, post, lb, ub, det) = _jax(tuning, *(jnp.asarray(a) for a in log))
    res = ref.run_monitor(kw, *log, T_D, Q_D, R_B)
    got = dict(impact=np.asarray(impact), inst=np.asarray(inst), post=np.asarray(post),
               lb=np.asarray(lb), ub=np.asarray(ub), detected=np.asarray(det))  # fmt: skip
    for f in ("impact", "inst", "post", "detected"):
        np.testing.assert_array_equal(got[f], np.asarray(getattr(res, f)), err_msg=f)
    np.testing.assert_array_equal(got["lb"], res.lb)
    np.testing.assert_array_equal(got["ub"], res.ub)
    assert float(cs.margin17) == res.margin17
    assert int(cs.n_impacts) == res.n_impacts
    return got, cs


def _final_step(t_j_step):
    """The first step k with t_k - t_j > xi (where the verdict is given)."""
    t = DT * np.arange(T)
    return int(np.argmax(t - t[t_j_step] > TUNING["xi"]))


def test_expected_impact(rng):
    """Impact at t_d at q_d, small e_vel: Expected, given at the first t_k - t_j > xi."""
    e_vel = rng.uniform(-0.02, 0.02, size=(T, 3))
    got, cs = _run(_log([100], e_vel=e_vel))
    k_f = _final_step(100)
    np.testing.assert_array_equal(got["detected"].nonzero()[0], [100])
    assert np.all(got["post"][:100] == OFF) and np.all(got["inst"][:100] == YET)
    assert got["inst"][100] == EXP and got["post"][100] == YET
    assert np.all(got["impact"][:k_f] == YET)
    assert np.all(got["impact"][k_f:] == EXP) and np.all(got["post"][k_f:] == EXP)
    assert 0 < float(cs.margin17) < TUNING["e_m"] + 0.02


@pytest.mark.parametrize(
    "impacts, q_off, why",
    [([150], 0.0, "eq. 10: |t_j - t_d| = 0.05 > zeta"),
     ([100], 0.04, "eq. 11: ||q - q_d|| = 0.069 > epsilon"),
     ([100, 115], 0.0, "eq. 12: 15 ms between impacts > iota")],
)  # fmt: skip
def test_instantaneous_conditions(impacts, q_off, why):
    got, _ = _run(_log(impacts, q_off=q_off))
    k = impacts[-1]
    assert got["inst"][k] == UNEXP, why
    assert got["post"][k] == UNEXP, why
    assert np.all(got["impact"][:_final_step(k)] == YET)
    assert np.all(got["impact"][_final_step(k):] == UNEXP), why


def test_consecutive_impacts_within_iota_stay_expected():
    got, _ = _run(_log([100, 108]))  # 8 ms < iota; both within zeta of t_d
    assert got["inst"][108] == EXP and got["post"][108] == YET
    assert got["impact"][_final_step(108)] == EXP
    assert got["impact"][_final_step(100)] == YET  # t_j moved on to the second impact


def test_post_impact_motion_breaks_17_at_the_closed_form_step():
    """e_vel = 0, then 0.3 on joint 1 from k0 = 120. The window (m = m_max = 20 by then)
    holds a 0 until k0 + m; from there lb = 0.3 (1 - (1 - a dt)^(j + 1)) and (17) fails at the
    first j with lb - e_m > 0."""
    k0, m = 120, TUNING["m_max"]
    e_vel = np.zeros((T, 3))
    e_vel[k0:, 1] = 0.3
    got, cs = _run(_log([100], e_vel=e_vel))
    b = TUNING["a"] * DT
    j = np.arange(60)
    lb = 0.3 * (1 - (1 - b) ** (j + 1))
    k_flip = k0 + m + int(np.argmax(lb - TUNING["e_m"] > 0))
    assert got["inst"][100] == EXP
    post = got["post"]
    assert np.all(post[100:k_flip] == YET) and np.all(post[k_flip:] == UNEXP)
    np.testing.assert_allclose(got["lb"][k_flip, 1], lb[k_flip - k0 - m], rtol=1e-13)
    assert float(cs.margin17) < 0  # the margin records the breach
    assert float(cs.margin17) == pytest.approx(TUNING["e_m"] - lb[k_flip - k0 - m], rel=1e-12)
    assert got["impact"][_final_step(100)] == UNEXP


def test_m_c_delays_the_post_impact_check():
    """e_vel = -0.4 on joint 0 from before the impact on: (17) fails from the impact on (the
    window, reaching one sample before the reset, holds -0.4 only), but (18) holds only from
    t_k >= m_c dt + t_j, so Post turns Unexpected at the first such step (m_c samples later
    up to the rounding of t and dt = t_k - t_{k-1}, which (18) uses as written), not before."""
    e_vel = np.zeros((T, 3))
    e_vel[90:, 0] = -0.4
    got, _ = _run(_log([100], e_vel=e_vel))
    t = DT * np.arange(T)
    dt = np.diff(t, prepend=np.nan)  # (18)'s dt is t_k - t_{k-1}
    k18 = 100 + int(np.argmax(t[100:] >= TUNING["m_c"] * dt[100:] + t[100]))
    assert abs(k18 - (100 + TUNING["m_c"])) <= 1
    post = got["post"]
    assert np.all(post[100:k18] == YET)
    assert np.all(post[k18:] == UNEXP)
    np.testing.assert_array_equal(got["ub"][100:k18 + 1, 0], -0.4)


def test_per_joint_e_m():
    """e_m per joint: the same 0.1 excursion on joint 2 passes with e_m_2 = 0.2, not with 0.05."""
    e_vel = np.zeros((T, 3))
    e_vel[110:, 2] = 0.1
    ok, _ = _run(_log([100], e_vel=e_vel), e_m=[0.05, 0.05, 0.2])
    bad, _ = _run(_log([100], e_vel=e_vel), e_m=[0.2, 0.2, 0.05])
    assert ok["impact"][-1] == EXP
    assert bad["impact"][-1] == UNEXP


def test_nan_sample_and_unholdable_tuning_force_unexpected():
    t, r, q, qd, qd_d = (jnp.asarray(a) for a in _log([100]))
    clean, (impact, *_rest) = _jax(jm.Tuning(**TUNING), t, r, q, qd, qd_d)
    assert int(impact[-1]) == EXP and not bool(clean.nan_seen)
    qd_nan = qd.at[150, 0].set(jnp.nan)
    cs, (impact, inst, post, *_rest) = _jax(jm.Tuning(**TUNING), t, r, q, qd_nan, qd_d)
    impact, inst, post = map(np.asarray, (impact, inst, post))
    assert bool(cs.nan_seen)
    assert np.all(impact[150:] == UNEXP) and np.all(post[150:] == UNEXP)
    assert np.all(impact[:150] == YET)  # nothing forced before the NaN
    # m_max = 30 does not fit the shift register of classifier_init(3, 20): invalid from step 0
    cs, (impact, *_rest) = _jax(jm.Tuning(**dict(TUNING, m_max=30)), t, r, q, qd, qd_d)
    assert bool(cs.invalid) and np.all(np.asarray(impact) == UNEXP)
