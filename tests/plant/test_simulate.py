"""The closed loop: integrator order and energy, physics of the nominal scenario, bad
scenario values, and the verdict API under jit / vmap.

Everything runs in float64 (``conftest.py``). ``closed_loop`` compiles once per ``SimConfig``, so
the scenarios are simulated ONCE per module: the nominal one concretely (``jm.simulate``) and every
other one in one ``jax.vmap`` batch (``batch`` fixture), the invalid ones included.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.model import planar
from jaxmon._src.plant import rfj
from jaxmon._src.plant.simulate import (
    STATUS_INVALID,
    STATUS_OK,
    config_robot,
    initial_state,
    plant_params,
)
from jaxmon._src.plant.trajectory import plan, planar_chain, planar_ik

CFG = jm.SimConfig()
PAR = jm.default_params(CFG)
T_D = float(PAR.task.t_d)
R_B = float(PAR.monitor.r_b)
TUNING = "fig7b"
MAX_WINDOW = 15

# (alpha_deg, x_imp, beta_deg) simulated in one vmap batch
NOMINAL = (90.0, 0.3, 0.0)
CORNERS = [(a, x, b) for a in (60.0, 120.0) for x in (0.2, 0.4) for b in (-10.0, 10.0)]
VALID = [NOMINAL, (90.0, 0.3, 10.0), (90.0, 0.3, -10.0), *CORNERS]
NAN = float("nan")
INVALID = [
    (0.0, 0.3, 0.0),
    (180.0, 0.3, 0.0),
    (-5.0, 0.3, 0.0),
    (90.0, 2.0, 0.0),
    (NAN, 0.3, 0.0),
    (90.0, NAN, 0.0),
]
NAN_BETA = (90.0, 0.3, NAN)
ROWS = VALID + INVALID + [NAN_BETA]


def _index(row) -> int:
    return ROWS.index(row)


@pytest.fixture(scope="module")
def nominal():
    """The nominal scenario's log (concrete ``jm.simulate``) and its classification."""
    log = jm.simulate(jm.Scenario(*NOMINAL))
    return log, jm.classify(jm.tuning(TUNING), log)


@pytest.fixture(scope="module")
def batch():
    """Every scenario of ``ROWS`` through ``jit(vmap(simulate))`` and ``vmap(classify)``, as
    NumPy."""
    a, x, b = (jnp.asarray(c) for c in np.array(ROWS, float).T)
    sim = jax.jit(
        jax.vmap(lambda a, x, b: jm.simulate(jm.Scenario(alpha_deg=a, x_imp=x, beta_deg=b)))
    )
    logs = sim(a, x, b)
    tun = jm.tuning(TUNING)
    out = jax.jit(jax.vmap(lambda log: jm.classify(tun, log, max_window=MAX_WINDOW)))(logs)
    return jax.tree_util.tree_map(np.asarray, logs), jax.tree_util.tree_map(np.asarray, out)


def _take(tree, i):
    return jax.tree_util.tree_map(lambda v: v[i], tree)


def _first_contact(log, f_min: float = 1e-3) -> float:
    F = np.asarray(log.contact_force).max(axis=1)
    return float(np.asarray(log.t)[np.argmax(F > f_min)])


def _detections(log) -> np.ndarray:
    return np.asarray(log.t)[np.asarray(log.detected)]


# --------------------------------------------------------------------------------------------
# Integrator: semi-implicit Euler on a no-contact stretch, control (constant tau_act) off
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def free_plant():
    """Plant with the surface 1 m below (no contact), damping off, and a moving start state."""
    robot = config_robot(CFG)
    sc = jm.Scenario(z_offset=-1.0)
    p = plant_params(robot, sc, CFG)
    p = p._replace(D=jnp.zeros_like(p.D), k_c=jnp.zeros_like(p.k_c))
    q0 = planar_ik(planar_chain(robot), plan(robot, sc, CFG).P0)
    s0 = initial_state(robot, p, q0)._replace(
        qd=jnp.array([0.5, -0.5, 1.0]), theta_d=jnp.array([0.2, 0.3, -0.4])
    )
    tau = planar.gravity(p.pp, q0)  # constant motor torque: holds the arm near q0
    return p, s0, tau


@functools.partial(jax.jit, static_argnames=("n_out",))
def _integrate(p, s0, tau, h, n_inner, n_out):
    """``n_out`` samples, each after ``n_inner`` (traced: no recompiles) steps of length h, of
    the state and the conserved H = energy - tau . theta (the constant torque's potential)."""

    def outer(s, _):
        s = jax.lax.fori_loop(0, n_inner, lambda _, x: rfj.step(p, x, tau, h), s)
        return s, rfj.energy(p, s) - tau @ s.theta

    return jax.lax.scan(outer, s0, None, length=n_out)


def _flat(s: rfj.PlantState) -> np.ndarray:
    return np.concatenate([np.asarray(x) for x in s])


def test_integrator_first_order(free_plant):
    """Max state error at T = 0.05 s vs a 64x finer step: slope of log err vs log h ~ 1."""
    p, s0, tau = free_plant
    T, n_ref = 0.05, 2**15
    ref, _ = _integrate(p, s0, tau, T / n_ref, n_ref, 1)
    hs, errs = [], []
    for k in (9, 10, 11, 12):  # h = 9.8e-5 .. 1.2e-5 s, around the plant step 1e-4 s
        n = 2**k
        s, _ = _integrate(p, s0, tau, T / n, n, 1)
        hs.append(T / n)
        errs.append(np.max(np.abs(_flat(s) - _flat(ref))))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    # measured: slope 0.96-0.98 (the reference's own error bends it slightly below 1)
    assert 0.85 < slope < 1.15, (slope, errs)


def test_energy_conserved_without_control_damping_contact(free_plant):
    """Relative drift of H is O(h) (halves with h), small, and bounded (no secular growth)."""
    p, s0, tau = free_plant
    T, n_out = 0.5, 100
    H0 = float(rfj.energy(p, s0) - tau @ s0.theta)
    M0 = planar.mass_matrix(p.pp, s0.q)
    scale = float(0.5 * s0.qd @ M0 @ s0.qd + 0.5 * jnp.sum(p.B * s0.theta_d**2))  # ~0.5 J
    drift = {}
    for h in (2e-4, 1e-4):
        n_inner = round(T / h / n_out)
        _, H = _integrate(p, s0, tau, h, n_inner, n_out)
        d = np.abs(np.asarray(H) - H0) / scale
        drift[h] = d
        assert np.all(np.isfinite(d))
        # bounded: the last fifth is no worse than twice the first fifth (no linear growth)
        assert d[-n_out // 5 :].max() <= 2.0 * d[: n_out // 5].max() + 1e-12, h
        # the secular trend over the run is below the oscillating error itself
        trend = abs(np.polyfit(np.arange(n_out), np.asarray(H) - H0, 1)[0]) * n_out / scale
        assert trend < d.max(), (h, trend, d.max())
    # measured at the plant step 1e-4 s: max |dH| / E_kin(0) = 4.0e-3; 8.0e-3 at 2e-4 s
    assert drift[1e-4].max() < 1e-2
    ratio = drift[2e-4].max() / drift[1e-4].max()
    assert 1.6 < ratio < 2.5, ratio


# --------------------------------------------------------------------------------------------
# Physics of the nominal scenario (alpha 90, x_imp 0.3, beta 0) and of tilted surfaces
# --------------------------------------------------------------------------------------------


def test_nominal_status_and_shapes(nominal):
    log, _ = nominal
    T, n = CFG.n_steps, 3
    assert int(log.status) == STATUS_OK
    assert log.t.shape == (T,)
    for name in ("q", "qd", "theta", "tau_J", "dtau_J", "r", "q_d", "qd_d"):
        assert getattr(log, name).shape == (T, n), name
    assert log.contact_force.shape == (T, 2)
    assert float(log.t_d) == T_D


def test_no_contact_before_t_d_minus_50ms(nominal):
    log, _ = nominal
    t, F = np.asarray(log.t), np.asarray(log.contact_force)
    assert F[t < T_D - 0.05].max() < 1e-6
    # the plate touches within a few ms of t_d (measured: 0.252 s)
    assert abs(_first_contact(log) - T_D) < 0.01


def test_residual_jumps_at_impact(nominal):
    log, _ = nominal
    t, r = np.asarray(log.t), np.asarray(log.r)
    before = np.abs(r[t < T_D - 0.01]).max()
    after = np.abs(r[(t >= T_D) & (t < T_D + 0.05)]).max()
    dr = np.abs(np.diff(r, axis=0) / CFG.dt).max()
    # measured: |r| before 1e-3 Nm scale, after ~100 Nm; max |dr/dt| well above r_b = 3000 Nm/s
    assert after > 20.0 and after > 1e3 * max(before, 1e-6), (before, after)
    assert dr > R_B


def test_detections_at_beta_0_within_iota(nominal):
    log, out = nominal
    det = _detections(log)
    iota = float(jm.tuning(TUNING).iota)
    assert det.size >= 1
    assert det.max() - det.min() <= iota
    assert abs(det[0] - T_D) <= 0.01
    # the in-loop detector (controller switch) and the classifier's detector agree
    np.testing.assert_array_equal(np.asarray(out.detected), np.asarray(log.detected))


def test_tilted_surface_contacts_earlier_and_detections_spread(nominal, batch):
    log0, _ = nominal
    logs, _ = batch
    det0 = _detections(log0)
    for beta in (10.0, -10.0):
        lb = _take(logs, _index((90.0, 0.3, beta)))
        det = _detections(lb)
        # one corner reaches the tilted plane ~50 ms early (measured: 0.198 s vs 0.252 s)
        assert _first_contact(lb) < _first_contact(log0) - 0.02, beta
        assert det[0] < det0[0] - 0.02, beta
        # the nominal impact is one detection (both corners land together, no rebound); on a
        # tilted plane the plate turns onto the surface and the far corner's landing is
        # detected later (measured at +-10 deg: 80-100 ms after the first)
        assert det0.max() - det0.min() <= 0.002, det0
        assert det.size >= 2 and det[-1] - det[0] > 0.05, (beta, det)


def test_post_impact_velocity_vs_impact_map(nominal):
    """After the ~100 ms oscillations the link velocity follows the impact map's prediction.

    The prediction is qd_d: qd_plus of eq. (4) at t_d, carried on by the post-impact reference.
    The velocity still oscillates a little, so it is compared in its mean over the 200 ms after
    the oscillations, t_d + 0.1 .. t_d + 0.3 s. The measured velocity points where eq. (4) says
    and has its magnitude (measured: ratio 0.996 over t_d + 0.1 .. 0.2 s, 1.001 over 0.15 ..
    0.25 s; docs/fidelity.md "Measured fidelity").
    """
    log, _ = nominal
    t, qd, qd_d = np.asarray(log.t), np.asarray(log.qd), np.asarray(log.qd_d)
    np.testing.assert_allclose(qd_d[round(T_D / CFG.dt)], np.asarray(log.plan.qd_plus))
    w = (t >= T_D + 0.1 - 1e-9) & (t < T_D + 0.3 - 1e-9)
    mean_qd, mean_ref = qd[w].mean(0), qd_d[w].mean(0)
    rel = np.linalg.norm(mean_qd - mean_ref) / np.linalg.norm(mean_ref)
    cos = mean_qd @ mean_ref / np.linalg.norm(mean_qd) / np.linalg.norm(mean_ref)
    # measured: rel 0.0004 (the fidelity requirement is 5 %)
    assert rel <= 0.05, (rel, mean_qd, mean_ref)
    assert cos >= 0.999, cos


def test_no_nan_on_grid_corners(batch):
    logs, out = batch
    for row in CORNERS:
        i = _index(row)
        lg = _take(logs, i)
        assert int(lg.status) == STATUS_OK, row
        for name in ("q", "qd", "theta", "tau_J", "dtau_J", "r", "q_d", "qd_d", "contact_force"):
            assert np.all(np.isfinite(getattr(lg, name))), (row, name)
        assert not bool(out.nan_seen[i]) and not bool(out.invalid[i]), row
        assert int(out.verdict[i]) in (int(jm.Mode.Expected), int(jm.Mode.Unexpected)), row


# --------------------------------------------------------------------------------------------
# Bad scenario values
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"alpha_deg": 0.0}, "alpha_deg"),
        ({"alpha_deg": 180.0}, "alpha_deg"),
        ({"alpha_deg": -30.0}, "alpha_deg"),
        ({"alpha_deg": math.nan}, "not finite"),
        ({"x_imp": math.nan}, "not finite"),
        ({"beta_deg": math.nan}, "not finite"),
        ({"x_imp": 2.0}, "not feasible"),
    ],
)
def test_bad_scenario_raises_outside_jit(kw, match):
    with pytest.raises(ValueError, match=match):
        jm.simulate(jm.Scenario(**kw))


def test_bad_scenario_invalid_under_vmap(batch):
    logs, _ = batch
    for row in INVALID:
        assert int(logs.status[_index(row)]) == STATUS_INVALID, row
    for row in VALID:
        assert int(logs.status[_index(row)]) == STATUS_OK, row


def test_nan_beta_invalid_under_vmap(batch):
    logs, _ = batch
    assert int(logs.status[_index(NAN_BETA)]) == STATUS_INVALID


# --------------------------------------------------------------------------------------------
# The verdict API
# --------------------------------------------------------------------------------------------


def test_classify_nominal_gives_valid_mode(nominal):
    _, out = nominal
    verdict = jm.Mode(int(out.verdict))
    assert verdict in (jm.Mode.Expected, jm.Mode.Unexpected, jm.Mode.YetUnknown)
    # the paper's Fig. 7(b) tuning classifies beta = 0 as expected (measured margin 0.030 rad/s)
    assert verdict == jm.Mode.Expected
    assert int(out.n_impacts) >= 1 and np.isfinite(float(out.margin))


def test_classify_vmapped_equals_single(nominal, batch):
    log, out = nominal
    logs, outs = batch
    i = _index(NOMINAL)
    np.testing.assert_allclose(logs.q[i], np.asarray(log.q), rtol=1e-12, atol=1e-12)
    assert int(outs.verdict[i]) == int(out.verdict)
    np.testing.assert_array_equal(outs.impact[i], np.asarray(out.impact))
    # tilted surfaces at +-10 deg are unexpected under every paper tuning (Fig. 7)
    for beta in (10.0, -10.0):
        assert int(outs.verdict[_index((90.0, 0.3, beta))]) == int(jm.Mode.Unexpected)
