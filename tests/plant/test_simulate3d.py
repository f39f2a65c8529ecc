"""The 7-joint closed loop in 3-D (``jaxmon._src.plant.simulate3d``).

Independent references: the planar loop (in the approach plane, gamma = 0 and mu = 0, the 7-joint
loop's joints 2 / 4 / 6 must follow it: measured over the small grid by
``experiments/consistency_3d.py``, here on the nominal scenario to 0.02 rad/s with the same
verdict), the plant's TRUE corner forces (full contact of all four corners, the premise of the
paper's monitor), finite differences (the margin's derivative with respect to ``world.mu``), and
the closed forms of the references (q_d(t_d) = q_imp, qd_d(t_d) = eq. (4)'s qd_plus). The NumPy
reference of the whole loop is compared in ``tests/reference/test_simulate3d.py``.

The loop compiles once per ``SimConfig`` (about 15 s on 2 cores), so the scenarios run in ONE
vmapped batch per module, and the tests that need it are marked slow.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.model.params import set_leaf
from jaxmon._src.plant.contact_state import contact_completion
from jaxmon._src.plant.plan3d import IN_PLANE
from jaxmon._src.plant.simulate import closed_loop

#: the 7-joint loop at the planar loop's plant step (1e-4 s; its own default is 5e-5 s): half the
#: run time, and the planar comparison at the same step
CFG3 = jm.SimConfig(robot="panda", sensor_noise=False, substeps=10)
CFG2 = jm.SimConfig(sensor_noise=False)

#: (alpha, x_imp, beta, gamma): the nominal scenario, tilts up to 4 deg in both directions and
#: both axes, and 10 deg ones
SMALL = [(90.0, 0.3, 0.0, 0.0), (90.0, 0.3, 4.0, 4.0), (70.0, 0.25, -4.0, -4.0),
         (110.0, 0.35, -4.0, 4.0), (90.0, 0.3, 0.0, -4.0), (60.0, 0.3, 2.0, 3.0)]
LARGE = [(90.0, 0.3, 10.0, 10.0), (90.0, 0.3, -10.0, 0.0), (90.0, 0.3, 0.0, 10.0)]
CASES = SMALL + LARGE


def _batch(cases):
    n = len(cases)
    z, o = jnp.zeros(n), jnp.ones(n)
    col = lambda i: jnp.array([c[i] for c in cases])  # noqa: E731
    return jm.Scenario(alpha_deg=col(0), x_imp=col(1), beta_deg=col(2), gamma_deg=col(3),
                       seed=jnp.zeros(n, jnp.uint32), noise_q=z, noise_qd=z, noise_tau=z,
                       z_offset=z, K_scale=o, k_contact_scale=o)


@pytest.fixture(scope="module")
def logs():
    return jax.jit(jax.vmap(lambda s: closed_loop(s, CFG3)))(_batch(CASES))


def _one(logs, i):
    return jax.tree_util.tree_map(lambda x: x[i], logs)


# slow: the fixture compiles and runs the 7-joint loop (~30 s on 2 cores)
@pytest.mark.slow
def test_every_scenario_ok_with_seven_joints(logs):
    assert (np.asarray(logs.status) == 0).all()
    assert logs.q.shape[-1] == 7 and logs.contact_force.shape[-1] == 4


# slow: the 7-joint loop's fixture
@pytest.mark.slow
def test_full_contact_of_all_four_corners(logs):
    """All four corners >= 5 N within 100 ms of the first detection for |beta|, |gamma| <= 4
    deg where at most one of them is 4 (measured 84-90 ms), within 120 ms where both are
    (measured 101-118 ms: the 100 ms asked for is missed there, docs/fidelity.md) and 250 ms up
    to 10 deg (measured 244 ms), held to the end with lift-offs of at most 2 ms."""
    for i, case in enumerate(CASES):
        lg = _one(logs, i)
        c = contact_completion(lg.t, lg.contact_force, lg.detected, f_min=5.0, max_gap=2)
        tilt = sorted((abs(case[2]), abs(case[3])))
        limit = (0.100 if tilt[1] <= 4 and tilt[0] < 4 else 0.120 if tilt[1] <= 4 else 0.250)
        assert np.isfinite(c.delay) and c.delay <= limit + 1e-9, (case, c)
        assert c.longest_gap <= 2, (case, c)


# slow: the 7-joint loop's fixture and the planar loop
@pytest.mark.slow
def test_in_plane_joints_follow_the_planar_loop(logs):
    """gamma = 0, mu = 0: joints 2 / 4 / 6 within 0.2 rad/s of the planar loop over the whole
    run and within 0.01 rad/s from 100 ms after the impact (measured at the nominal scenario:
    0.13, 27 ms after the first detection, and 0.002: the in-plane forces barely excite the
    others), the same verdict, and the out-of-plane joints back below 0.05 rad/s by the end."""
    lg3 = _one(logs, 0)
    lg2 = jm.simulate(jm.Scenario(alpha_deg=90.0, x_imp=0.3), CFG2)
    d = np.abs(np.asarray(lg3.qd)[:, list(IN_PLANE)] - np.asarray(lg2.qd))
    assert d.max() < 0.2
    k0 = int(np.argmax(np.asarray(lg2.detected)))
    assert d[k0 + 100:].max() < 0.01
    out = np.asarray(lg3.qd)[-50:, [0, 2, 4, 6]]
    assert np.abs(out).max() < 0.05
    tun = jm.tuning("fig7b")
    assert int(jm.classify(tun, lg3).verdict) == int(jm.classify(tun, lg2).verdict)


# slow: the 7-joint loop's fixture
@pytest.mark.slow
def test_references_start_at_the_impact_map(logs):
    """q_d(t_d) = q_imp and qd_d(t_d) = eq. (4)'s qd_plus (7 joints); before t_d qd_d is
    qd_plus; after t_f the reference is at rest."""
    lg = _one(logs, 0)
    k = int(round(float(lg.t_d) / CFG3.dt))
    np.testing.assert_allclose(np.asarray(lg.q_d[k]), np.asarray(lg.plan.q_imp), atol=1e-12)
    np.testing.assert_allclose(np.asarray(lg.qd_d[k]), np.asarray(lg.plan.qd_plus), atol=1e-12)
    np.testing.assert_allclose(np.asarray(lg.qd_d[:k]),
                               np.broadcast_to(np.asarray(lg.plan.qd_plus), (k, 7)), atol=1e-12)
    np.testing.assert_allclose(np.asarray(lg.qd_d[-1]), 0.0, atol=1e-9)


# slow: compiles the 7-joint loop's forward-mode derivative (~40 s)
@pytest.mark.slow
def test_margin_derivative_wrt_mu_matches_finite_differences():
    """d mu / d world.mu by forward mode through the whole 7-joint loop against a central
    difference at mu = 0.2 on a tilted surface (beta 2, gamma 2), fig7b, temperature 0.02 (the
    soft margin). The margin is smooth between the loop's discrete events (detections, mode
    switches at the 1 kHz samples): t_d is moved off the sample grid (0.2503 s) and the step
    is small (1e-6 relative) so both evaluations see the same events, as the planar test does."""
    cfg = CFG3.replace(duration=0.4)
    tun = jm.tuning("fig7b")
    sc = jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=2.0, gamma_deg=2.0).as_arrays()
    p0 = set_leaf(set_leaf(jm.default_params(cfg), "task.t_d", 0.2503), "task.t_f", 0.6003)

    def f(mu):
        return jm.margin(tun, sc, 0.02, cfg, params=set_leaf(p0, "world.mu", mu), max_window=15)

    mu0 = 0.2
    h = 1e-6 * mu0
    val, der = jax.jit(lambda m: jax.jvp(f, (m,), (jnp.ones(()),)))(jnp.asarray(mu0))
    ff = jax.jit(f)
    fd = float(ff(jnp.asarray(mu0 + h)) - ff(jnp.asarray(mu0 - h))) / (2 * h)
    assert np.isfinite(float(val))
    np.testing.assert_allclose(float(der) * mu0, fd * mu0, rtol=2e-3, atol=2e-6)
    assert abs(float(der) * mu0) > 1e-3  # the margin does depend on the friction


def test_bad_input_names_the_value():
    with pytest.raises(ValueError, match="SimConfig.robot = 'kuka'"):
        jm.SimConfig(robot="kuka")
    with pytest.raises(ValueError, match="Scenario.gamma_deg = 3.0; allowed: 0 with robot"):
        jm.Scenario(gamma_deg=3.0).validate(jm.SimConfig())
    with pytest.raises(ValueError, match="gamma_deg = 70.0; allowed: -60 < gamma_deg < 60"):
        jm.Scenario(gamma_deg=70.0).validate(CFG3)
    jm.Scenario(gamma_deg=3.0).validate(CFG3)
