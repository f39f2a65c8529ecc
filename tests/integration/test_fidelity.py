"""Fidelity of the simulated task: the simultaneous impact completes and stays complete.

Independent reference: the plant's TRUE corner forces (not what the controller estimates).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.plant.contact_state import contact_completions
from jaxmon._src.plant.simulate import closed_loop

CFG = jm.SimConfig(sensor_noise=False)
ALPHAS = (60.0, 90.0, 120.0)
BETAS = (-10.0, -6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0, 10.0)


def _batch(cases):
    n = len(cases)
    z, o = jnp.zeros(n), jnp.ones(n)
    return jm.Scenario(
        alpha_deg=jnp.array([a for a, _, _ in cases]), x_imp=jnp.array([x for _, x, _ in cases]),
        beta_deg=jnp.array([b for _, _, b in cases]), seed=jnp.zeros(n, jnp.uint32), noise_q=z,
        noise_qd=z, noise_tau=z, z_offset=z, K_scale=o, k_contact_scale=o, gamma_deg=z,
    )


#: (alpha, x_imp, beta): alpha 60 / 90 / 120 x beta -10 .. 10 at x_imp 0.3, the near and far
#: ends of the paper's x_imp range at the extreme alphas, and odd tilts
CASES = (
    [(a, 0.3, b) for a in ALPHAS for b in BETAS]
    + [(a, x, b) for a in (60.0, 120.0) for x in (0.2, 0.4) for b in (-10.0, -4.0, 4.0, 10.0)]
    + [(70.0, 0.3, 3.0), (110.0, 0.3, -3.0), (90.0, 0.2, 0.0)]
)


@pytest.fixture(scope="module")
def spread():
    logs = jax.vmap(lambda s: closed_loop(s, CFG))(_batch(CASES))
    return logs, contact_completions(logs)


def test_every_scenario_ok(spread):
    logs, _ = spread
    assert (np.asarray(logs.status) == 0).all()


def test_full_contact_within_100_ms_for_small_tilts(spread):
    """|beta| <= 4 deg: both corners >= 5 N from <= 100 ms after the first detection to the end
    (lift-offs <= 2 ms): inside iota = 0.1 s of Tab. 1, as the paper's premise needs."""
    _, comps = spread
    for (a, x, b), c in zip(CASES, comps):
        if abs(b) <= 4:
            assert c.delay <= 0.100 + 1e-9, (a, x, b, c)


def test_full_contact_for_all_tilts(spread):
    """|beta| <= 10 deg: full contact within 250 ms of the first detection and held to the end
    (fidelity item 1 of experiments/calibrate_fig7b.py; experiments/full_contact.py reports the
    times against beta)."""
    _, comps = spread
    for (a, x, b), c in zip(CASES, comps):
        assert np.isfinite(c.delay), (a, x, b, c)
        assert c.delay <= 0.250 + 1e-9, (a, x, b, c)
        assert c.longest_gap <= 2


def test_no_rebound_detection_at_beta_0(spread):
    """Flat surface: both corners land together, the contact does not bounce and the detector
    fires for this one impact only (at most on two consecutive samples of its rising edge)."""
    logs, _ = spread
    for i, (a, x, b) in enumerate(CASES):
        if b == 0.0:
            _assert_one_detection_plate_stays(logs, i, a, x)


def _assert_one_detection_plate_stays(logs, i, a, x):
    """Scenario i of ``logs`` (beta 0): its detections lie within two consecutive samples (the
    impact's rising edge) and the plate keeps touching (a corner > 0.5 N) after its first
    contact."""
    t = np.asarray(logs.t)[i]
    det_t = t[np.asarray(logs.detected[i])]
    assert det_t.size and det_t.max() - det_t.min() <= 2e-3 + 1e-9, (a, x, det_t)
    F = np.asarray(logs.contact_force[i])
    k1 = int(np.argmax(F.max(axis=1) > 1.0))
    assert (F[k1 + 1 :].max(axis=1) > 0.5).all(), f"alpha {a} x_imp {x}: the plate left"


#: beta 0 over the paper's alpha x x_imp range, with its far-reaching edge (x_imp 0.36 / 0.4 at
#: alpha 70-90, where a calibration candidate once detected the force unloading after the impact
#: as a second impact, 10 ms after the first)
FLAT_CASES = [(a, x, 0.0) for a in (60.0, 70.0, 76.0, 80.0, 86.0, 90.0, 100.0, 110.0, 120.0)
              for x in (0.2, 0.3, 0.36, 0.4)]


@pytest.fixture(scope="module")
def flat():
    return jax.vmap(lambda s: closed_loop(s, CFG))(_batch(FLAT_CASES))


def test_one_detection_at_beta_0_over_the_paper_range(flat):
    """Flat surface, anywhere in the paper's alpha x x_imp range: ONE detected impact (at most
    two consecutive samples of its rising edge), and the plate never leaves the surface."""
    for i, (a, x, _) in enumerate(FLAT_CASES):
        assert int(flat.status[i]) == 0, (a, x)
        _assert_one_detection_plate_stays(flat, i, a, x)


def test_post_impact_velocity_within_5_percent_over_the_paper_range(flat):
    """Fidelity item 3 (experiments/calibrate_fig7b.py) on the whole alpha x x_imp range at
    beta 0: the mean link velocity over t_d + 0.1 .. 0.3 s within 5 % of eq. (4)'s prediction
    (qd_plus at t_d, carried on by the post-impact reference qd_d), also at alpha 100-120 where
    that prediction is small.

    Where eq. (4) predicts nearly no motion (its window mean crosses zero near alpha 104-108:
    down to 0.5 % of the approach velocity |qd^-|), the error is taken against 10 % of |qd^-|
    instead (5 % of the prediction itself is below the 2 mrad/s sensor noise there); the same
    criterion as experiments/calibrate_fig7b.py's. Measured on these cases: at most 1.07 %
    (alpha 100 / x_imp 0.2)."""
    t = np.asarray(flat.t)[0]
    t_d = float(jm.default_params(CFG).task.t_d)
    w = (t >= t_d + 0.1 - 1e-9) & (t < t_d + 0.3 - 1e-9)
    for i, (a, x, _) in enumerate(FLAT_CASES):
        m, r = np.asarray(flat.qd[i])[w].mean(0), np.asarray(flat.qd_d[i])[w].mean(0)
        floor = 0.1 * np.linalg.norm(np.asarray(flat.plan.qd_minus[i]))
        rel = np.linalg.norm(m - r) / max(np.linalg.norm(r), floor)
        assert rel <= 0.05, (a, x, rel, m, r)


def test_controller_modes_in_order(spread):
    logs, _ = spread
    ph = np.asarray(logs.phase)
    assert (np.diff(ph, axis=1) >= 0).all()  # ante -> interim -> post, never back
    assert (ph[:, -1] == int(jm.Phase.POST)).all()


def test_impact_sequence_ends_with_eq4_on_the_actual_surface(spread):
    """On a tilted surface the corners land one after the other; once both are down, the plate's
    sliding velocity along the ACTUAL surface is eq. (4)'s (``jm.impact_map``, both corners on
    the beta surface, M_r = M + B / (1 + k_T)) from the joint velocity just before the first
    contact: a rigid frictionless sequence of impacts with nothing acting in between ends with
    the simultaneous impact's velocity (nested M_r-orthogonal projections), and the interim mode
    leaves the tangential motion and the orientation free so as not to act in between (models/
    closed_loop.toml, interim_tangential). ``jm.impact_sequence_error`` measures it: the mean
    over 10..20 ms after full contact against the approach speed |v^-|. On these cases (1 <=
    |beta| <= 4): at most 0.133 for beta < 0 (rear corner first; alpha 120 / x_imp 0.3 / beta -4)
    and 0.196 for beta > 0 (alpha 60 / x_imp 0.2 / beta +4); without the arm's limits the same
    constants give 0.136 / 0.093 (docs/fidelity.md, "The impact sequence")."""
    from jaxmon._src.model.robot import load_robot
    from jaxmon._src.plant.contact_state import impact_sequence_error
    from jaxmon._src.plant.simulate import believed_robot

    logs, comps = spread
    p = jm.default_params(CFG)
    rob = believed_robot(load_robot(CFG.robot), p, CFG)  # = the plant: no model error here
    errs = []
    for i, ((a, x, b), c) in enumerate(zip(CASES, comps)):
        if 1.0 <= abs(b) <= 4.0:
            log = jax.tree_util.tree_map(lambda v, i=i: v[i], logs)
            errs.append((impact_sequence_error(rob, p, log, b, c.t_full), a, x, b))
    assert len(errs) >= 12
    assert max(errs)[0] <= 0.21, sorted(errs)[-3:]
    assert max(e for e in errs if e[3] < 0)[0] <= 0.15, sorted(e for e in errs if e[3] < 0)[-3:]
