"""The controller stage on its own (``jaxmon._src.plant.control``): impedance with reference
spreading, the contact-wrench estimate, the flat-contact test and the joint torque loop.

Independent reference: closed forms written here in NumPy from the formulas of the module
docstring and the paper's reference-spreading control (the NumPy reference controller exists
only inline in ``jaxmon.reference.simulate``'s loop, not as a function to call), on a
hand-built ``ModelTerms`` (random SPD M, well-conditioned J): relative 1e-12 (a 3x3 solve and
a few products in float64). ``lies_flat`` by its truth table, exactly.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.model.planar import ModelTerms
from jaxmon._src.plant.control import (
    contact_wrench,
    impedance,
    lies_flat,
    limit_torque,
    torque_control,
)

RTOL = 1e-12
K_X = np.array([900.0, 1200.0, 60.0])
D_X = np.array([60.0, 80.0, 4.0])
GAINS = dict(f_press=15.0, D_phi_free=3.0, D_int=45.0, k_m=0.7, k_m_post=0.4, D_t_post=25.0,
             D_phi_post=7.0, interim_tangential=1.0)
B_THETA = np.array([0.3, 0.23, 0.1])


@pytest.fixture
def terms(rng):
    A = rng.normal(size=(3, 3))
    M = A @ A.T + 3 * np.eye(3)
    J = np.eye(3) + 0.3 * rng.normal(size=(3, 3))
    assert np.linalg.cond(J) < 10
    return ModelTerms(
        M=jnp.asarray(M), h=jnp.asarray(rng.normal(size=3)),
        CTqd_minus_g=jnp.asarray(rng.normal(size=3)),
        x=jnp.array([0.45, 0.28, 0.12]), xd=jnp.asarray(rng.normal(size=3) * 0.2),
        J=jnp.asarray(J), Jdot_qd=jnp.asarray(rng.normal(size=3)),
    )  # fmt: skip


def _np(terms):
    return {k: np.asarray(v) for k, v in terms._asdict().items()}


def _ctl(g=GAINS["interim_tangential"]):
    """The controller's parameters (``params.control``) with this test's gains; rho_post = 1 so
    that with half_length 1 the dead band is the normal force passed in."""
    ctl = jm.default_params().control
    return ctl.replace(K_x=jnp.asarray(K_X), D_x=jnp.asarray(D_X), rho_post=1.0,
                       **{**GAINS, "interim_tangential": g})


def _tau(terms, phase, ante, post, m_ext=0.0, m_dead=0.0, g=GAINS["interim_tangential"]):
    """tau_cmd with the dead band m_dead >= 0 (= rho_post (L/2) max(f_n, 0) at f_n = m_dead)."""
    f = jax.jit(impedance)
    return np.asarray(
        f(_ctl(g), terms, jnp.asarray(int(phase), jnp.int32), ante, post,
          (jnp.asarray(m_dead), jnp.asarray(m_ext)), jnp.asarray(B_THETA), 1.0)
    )  # fmt: skip


def _feedforward(t, a_ref):
    """(M + diag B_theta) J^-1 (a_ref - Jdot qd) + C qd + g."""
    qdd = np.linalg.solve(t["J"], a_ref - t["Jdot_qd"])
    return (t["M"] + np.diag(B_THETA)) @ qdd + t["h"]


def _refs(rng, t):
    """Ante and post references (x, v, a), distinct from the state and from each other."""
    ante = (t["x"] + rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.3, rng.normal(size=3))
    post = (t["x"] + rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.3, rng.normal(size=3))
    return ante, post


def test_ante_at_the_reference_is_feedforward_plus_gravity(terms, rng):
    """x = x_a and xd = v_a: the impedance force is 0, tau_cmd = M_r J^-1 (a_a - Jdot qd) + h."""
    t = _np(terms)
    aa = rng.normal(size=3)
    ante = (t["x"], t["xd"], aa)
    post = (t["x"] + 0.05, -t["xd"], -aa)  # must not enter ANTE
    tau = _tau(terms, jm.Phase.ANTE, ante, post, m_ext=5.0)
    np.testing.assert_allclose(tau, _feedforward(t, aa), rtol=RTOL)
    # at rest on a reference at rest (a_a = 0, Jdot qd = 0): the bias term C qd + g alone
    still = terms._replace(xd=jnp.zeros(3), Jdot_qd=jnp.zeros(3))
    tau0 = _tau(still, jm.Phase.ANTE, (t["x"], np.zeros(3), np.zeros(3)), post)
    np.testing.assert_allclose(tau0, t["h"], rtol=RTOL)


def test_ante_impedance(terms, rng):
    t = _np(terms)
    ante, post = _refs(rng, t)
    F = K_X * (ante[0] - t["x"]) + D_X * (ante[1] - t["xd"])
    tau = _tau(terms, jm.Phase.ANTE, ante, post, m_ext=2.0)
    np.testing.assert_allclose(tau, t["J"].T @ F + _feedforward(t, ante[2]), rtol=RTOL)


def _frame(phi):
    return np.array([math.cos(phi), math.sin(phi)]), np.array([-math.sin(phi), math.cos(phi)])


def test_interim_splits_tangent_and_normal(terms, rng):
    """Tangentially the post reference (gain D_x), along the plate normal the ante reference
    (gain D_int), the orientation compliant with moment feedback; feedforward a_p."""
    t = _np(terms)
    ante, post = _refs(rng, t)
    m_ext = 1.7
    th, nh = _frame(t["x"][2])
    e_p = K_X[:2] * (post[0][:2] - t["x"][:2]) + D_X[:2] * (post[1][:2] - t["xd"][:2])
    e_a = K_X[:2] * (ante[0][:2] - t["x"][:2]) + GAINS["D_int"] * (ante[1][:2] - t["xd"][:2])
    F_xz = th * (th @ e_p) + nh * (nh @ e_a)
    F_phi = GAINS["k_m"] * m_ext - GAINS["D_phi_free"] * t["xd"][2]
    F = np.array([*F_xz, F_phi])
    tau = _tau(terms, jm.Phase.INTERIM, ante, post, m_ext)
    np.testing.assert_allclose(tau, t["J"].T @ F + _feedforward(t, post[2]), rtol=RTOL)


@pytest.mark.parametrize("g", [0.0, 0.4])
def test_interim_tangential_scale(terms, rng, g):
    """interim_tangential = g scales the interim's tangential impedance (0: the tangential
    motion free); the normal, the orientation and the feedforward a_p as with g = 1, and ANTE
    and POST do not see g."""
    t = _np(terms)
    ante, post = _refs(rng, t)
    m_ext = -0.6
    th, nh = _frame(t["x"][2])
    e_p = K_X[:2] * (post[0][:2] - t["x"][:2]) + D_X[:2] * (post[1][:2] - t["xd"][:2])
    e_a = K_X[:2] * (ante[0][:2] - t["x"][:2]) + GAINS["D_int"] * (ante[1][:2] - t["xd"][:2])
    F_phi = GAINS["k_m"] * m_ext - GAINS["D_phi_free"] * t["xd"][2]
    F = np.array([*(g * th * (th @ e_p) + nh * (nh @ e_a)), F_phi])
    tau = _tau(terms, jm.Phase.INTERIM, ante, post, m_ext, g=g)
    np.testing.assert_allclose(tau, t["J"].T @ F + _feedforward(t, post[2]), rtol=RTOL)
    for phase in (jm.Phase.ANTE, jm.Phase.POST):
        np.testing.assert_array_equal(_tau(terms, phase, ante, post, m_ext, g=g),
                                      _tau(terms, phase, ante, post, m_ext))


def test_post_presses_with_constant_force(terms, rng):
    """At the post reference, moving with it: only the press force -f_press along the normal,
    its normal-velocity damping and the moment feedback remain; feedforward a_p."""
    t = _np(terms)
    ante, _ = _refs(rng, t)
    ap = rng.normal(size=3)
    post = (t["x"], t["xd"], ap)
    m_ext = -0.8
    th, nh = _frame(t["x"][2])
    F_xz = nh * (-GAINS["f_press"] - D_X[1] * (nh @ t["xd"][:2]))
    F_phi = GAINS["k_m_post"] * m_ext - GAINS["D_phi_post"] * t["xd"][2]
    F = np.array([*F_xz, F_phi])
    tau = _tau(terms, jm.Phase.POST, ante, post, m_ext)
    np.testing.assert_allclose(tau, t["J"].T @ F + _feedforward(t, ap), rtol=RTOL)
    # off the reference: the tangential impedance uses the post mode's own gain D_t_post
    post2 = (t["x"] + np.array([0.01, -0.02, 0.3]), t["xd"] + 0.1, ap)
    e = K_X[:2] * (post2[0][:2] - t["x"][:2]) + GAINS["D_t_post"] * (post2[1][:2] - t["xd"][:2])
    F2 = np.array([*(th * (th @ e) + F_xz), F_phi])
    tau2 = _tau(terms, jm.Phase.POST, ante, post2, m_ext)
    np.testing.assert_allclose(tau2, t["J"].T @ F2 + _feedforward(t, ap), rtol=RTOL)


@pytest.mark.parametrize("m_ext, m_dead, fed_back", [
    (-0.8, 0.5, -0.3), (0.8, 0.5, 0.3), (0.4, 0.5, 0.0), (-0.5, 0.5, 0.0), (0.8, 0.0, 0.8),
])  # fmt: skip
def test_post_moment_dead_band(terms, rng, m_ext, m_dead, fed_back):
    """The post mode feeds back only the moment beyond its dead band (closed form), and the
    interim mode ignores the band."""
    t = _np(terms)
    ante, _ = _refs(rng, t)
    post = (t["x"], t["xd"], rng.normal(size=3))
    nh = _frame(t["x"][2])[1]
    F_xz = nh * (-GAINS["f_press"] - D_X[1] * (nh @ t["xd"][:2]))
    F = np.array([*F_xz, GAINS["k_m_post"] * fed_back - GAINS["D_phi_post"] * t["xd"][2]])
    tau = _tau(terms, jm.Phase.POST, ante, post, m_ext, m_dead)
    np.testing.assert_allclose(tau, t["J"].T @ F + _feedforward(t, post[2]), rtol=RTOL, atol=1e-12)
    np.testing.assert_array_equal(_tau(terms, jm.Phase.INTERIM, ante, post, m_ext, m_dead),
                                  _tau(terms, jm.Phase.INTERIM, ante, post, m_ext, 0.0))


@pytest.mark.parametrize("phi", [0.0, 0.12, -0.3])
def test_contact_wrench_inverts_jacobian_transpose(terms, rng, phi):
    """A wrench built from (f_n, f_t, m) in the plate frame, r = J^T F: back to (f_n, m)."""
    terms = terms._replace(x=terms.x.at[2].set(phi))
    J = np.asarray(terms.J)
    f_n, f_t, m = 23.0, -4.0, 0.6
    th, nh = _frame(phi)
    F = np.array([*(f_n * nh + f_t * th), m])
    got_n, got_m = contact_wrench(terms, jnp.asarray(J.T @ F))
    assert float(got_n) == pytest.approx(f_n, rel=RTOL)
    assert float(got_m) == pytest.approx(m, rel=RTOL)


def test_lies_flat_truth_table():
    h, rho, f_min = 0.1, 0.5, 2.0  # |m| must stay below rho h f_n = 0.05 f_n
    cases = [  # (f_n, m, expected)
        (10.0, 0.0, True),  # both corners equally loaded
        (10.0, 0.49, True),
        (10.0, -0.49, True),
        (10.0, 0.5, False),  # centre of pressure exactly at rho h: strict
        (10.0, 1.0, False),  # a single loaded corner (ratio 1)
        (10.0, -0.51, False),
        (2.0, 0.0, False),  # f_n exactly f_min: strict
        (2.5, 0.0, True),
        (-10.0, 0.0, False),  # pulling: no contact
        (0.0, 0.0, False),
    ]
    f_n, m, want = (np.array(c) for c in zip(*cases))
    got = np.asarray(lies_flat(jnp.asarray(f_n), jnp.asarray(m), h, rho, f_min))
    np.testing.assert_array_equal(got, want)


def test_torque_control_formula(rng):
    tau_cmd, tau_J, dtau_J = (rng.normal(size=3) * s for s in (10.0, 10.0, 300.0))
    k_T, k_S = 1.5, 2e-3
    ctl = jm.default_params().control.replace(k_T=k_T, k_S=k_S)
    got = np.asarray(torque_control(ctl, *(jnp.asarray(v) for v in (tau_cmd, tau_J, dtau_J))))
    np.testing.assert_allclose(got, tau_cmd + k_T * (tau_cmd - tau_J) - k_S * dtau_J, rtol=1e-14)
    # no torque error and no torque rate: the command passes through unchanged
    same = np.asarray(torque_control(ctl, jnp.asarray(tau_cmd), jnp.asarray(tau_cmd),
                                     jnp.zeros(3)))
    np.testing.assert_array_equal(same, tau_cmd)


def test_limit_torque_is_libfranka_rate_limit_then_saturation():
    """Closed form: a command within dtau_max dt of the last one and within +-tau_max passes
    bit for bit; beyond, it is the last one +- dtau_max dt (libfranka's limitRate), then clipped
    at +-tau_max; ``limited`` marks exactly the changed joints."""
    tau_max = jnp.array([87.0, 87.0, 12.0, 12.0])
    dtau_max = jnp.full(4, 1000.0)
    last = jnp.array([10.0, -5.0, 11.5, 0.3])
    cmd = jnp.array([10.0 + 0.7, -5.0 - 3.0, 11.5 + 0.9, 0.3 + 1e-3 / 3])
    tau, limited = limit_torque(cmd, last, tau_max, dtau_max, 1e-3)
    want = np.array([10.7, -5.0 - 1.0, 12.0, float(cmd[3])])  # within / rate / clip / within
    np.testing.assert_array_equal(np.asarray(tau), want)
    assert np.asarray(limited).tolist() == [False, True, True, False]
    assert float(tau[0]) == float(cmd[0])  # unchanged, not recomputed
    # a slower command period allows a proportionally larger step
    tau2, _ = limit_torque(cmd, last, tau_max, dtau_max, 4e-3)
    assert float(tau2[1]) == -8.0 and float(tau2[2]) == 12.0
    # saturation alone, the rate limit not binding
    tau3, lim3 = limit_torque(jnp.array([-90.0]), jnp.array([-89.5]), jnp.array([87.0]),
                              jnp.array([1000.0]), 1e-3)
    assert float(tau3[0]) == -87.0 and bool(lim3[0])


def test_limit_torque_gradient():
    """Differentiable almost everywhere: 1 where the command passes, 0 where a limit binds
    (then the limit's own derivative is 1)."""
    f = lambda c, m: limit_torque(c, jnp.zeros(2), m, jnp.full(2, 1000.0), 1e-3)[0].sum()
    g_c, g_m = jax.grad(f, argnums=(0, 1))(jnp.array([0.5, 3.0]), jnp.array([87.0, 0.8]))
    np.testing.assert_array_equal(np.asarray(g_c), [1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(g_m), [0.0, 1.0])


def test_switch_mode_sequence():
    """ANTE -> INTERIM at the first impact, POST once flat after t_interim_min (or after
    t_interim), re-anchoring during POST's first t_anchor."""
    import jax.numpy as jnp

    import jaxmon as jm
    from jaxmon._src.plant.control import Phase, switch_mode

    ctl = jm.default_params().control
    inf = jnp.asarray(jnp.inf)
    m = switch_mode(ctl, jnp.asarray(Phase.ANTE), inf, inf, jnp.asarray(0.2), False, True)
    assert int(m.phase) == Phase.ANTE and not bool(m.post) and not bool(m.anchoring)
    m = switch_mode(ctl, m.phase, m.t_first, m.t_post, jnp.asarray(0.25), True, True)
    assert int(m.phase) == Phase.INTERIM and float(m.t_first) == 0.25  # flat, but too early
    t_min = 0.25 + float(ctl.t_interim_min)
    m = switch_mode(ctl, m.phase, m.t_first, m.t_post, jnp.asarray(t_min + 1e-3), False, True)
    assert int(m.phase) == Phase.POST and bool(m.anchoring) and float(m.t_post) == t_min + 1e-3
    t_end = float(m.t_post) + float(ctl.t_anchor) + 1e-3
    m2 = switch_mode(ctl, m.phase, m.t_first, m.t_post, jnp.asarray(t_end), True, True)
    assert int(m2.phase) == Phase.POST and not bool(m2.anchoring)  # re-anchoring over
    m3 = switch_mode(ctl, jnp.asarray(Phase.INTERIM), jnp.asarray(0.25), inf,
                     jnp.asarray(0.25 + float(ctl.t_interim)), False, False)
    assert int(m3.phase) == Phase.POST  # never flat: POST after t_interim
