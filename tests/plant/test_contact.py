"""The Hunt-Crossley contact law on its own (``jaxmon._src.plant.contact``).

Independent references:

- the hand formula F = k_c s^(3/2) max(0, 1 + c_hc ddelta), s = delta0 ln(1 + e^(delta/delta0)),
  written in NumPy here, to 1e-14 relative;
- ``jaxmon.reference.plant.contact_forces`` (NumPy: its own planar kinematics and its own
  Hunt-Crossley law) at a pose of the planar Panda, against the JAX law fed with the JAX corner
  kinematics (``jm.corner_positions`` / ``jm.corner_jacobians``), to 1e-10 relative;
- the no-contact side: 0 < F <= k_c (delta0 e^(delta/delta0))^(3/2) (1 + c_hc ddelta) (as
  ln(1 + y) <= y), i.e. zero up to the softplus smoothing;
- the restitution bound stated in models/closed_loop.toml: a free impact of a point mass
  rebounds slower than 1/c_hc whatever its speed, at the speed v1 of the exact relation
  c v0 - ln(1 + c v0) = -c v1 - ln(1 - c v1); integrated here with a small NumPy RK4 on the
  JAX force, to 1e-3 relative (the softplus tail and the integrator are far below that);
- ``jax.grad`` against central finite differences and the hand derivative, to 1e-6 relative;
- friction: the regularised Coulomb law against its hand formula (1e-14), its bounds and limits
  (|F_t| <= mu F, -> mu F against the slip, slope mu F / v_stick at stick), and the friction
  torques of the planar Panda J_T^T F_t built here from ``jm.corner_jacobians`` (the 3-D robot
  functions) and against ``jaxmon.reference.plant.contact_torques`` (NumPy), to 1e-10.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon import reference as ref
from jaxmon._src.plant import rfj
from jaxmon._src.plant.contact import friction, hunt_crossley, softplus_gap, surface_normal_xz
from jaxmon.reference.plant import PlantParams, contact_forces, contact_torques

_P = jm.default_params().world
K_C, C_HC, DELTA0 = float(_P.k_c), float(_P.c_hc), float(_P.delta0)

hc = jax.jit(lambda d, dd: hunt_crossley(d, dd, K_C, C_HC, DELTA0))


def _hand(delta, ddelta):
    s = DELTA0 * np.logaddexp(0.0, np.asarray(delta) / DELTA0)
    return K_C * s**1.5 * np.maximum(0.0, 1.0 + C_HC * np.asarray(ddelta))


def test_hand_formula_in_contact():
    delta = np.array([1e-3, 3.5e-4, 5e-5, 1e-5, 0.0])
    ddelta = np.array([0.3, -0.05, 0.0, 0.02, 0.1])
    np.testing.assert_allclose(np.asarray(hc(delta, ddelta)), _hand(delta, ddelta), rtol=1e-14)
    # deep in contact the softplus is the penetration itself: the plain Hunt-Crossley law
    assert float(hc(1e-3, 0.3)) == pytest.approx(K_C * 1e-3**1.5 * (1 + C_HC * 0.3), rel=1e-14)
    # at delta = 0 the smoothed gap is delta0 ln 2
    assert float(hc(0.0, 0.0)) == pytest.approx(K_C * (DELTA0 * math.log(2)) ** 1.5, rel=1e-14)


def test_zero_out_of_contact_up_to_the_softplus():
    delta = -DELTA0 * np.array([1.0, 3.0, 10.0, 30.0, 100.0])
    ddelta = np.full_like(delta, 0.2)
    F = np.asarray(hc(delta, ddelta))
    bound = K_C * (DELTA0 * np.exp(delta / DELTA0)) ** 1.5 * (1 + C_HC * 0.2)
    assert np.all(F <= bound * (1 + 1e-12))  # equality up to rounding far out
    assert np.all(F > 0)  # a smooth extension, not a clip
    assert np.all(np.diff(F) < 0)  # falling off with the distance
    assert F[2] < 1e-6 and F[3] < 1e-15  # 0.1 mm away: below a micronewton; 0.3 mm: ~0
    assert float(hc(-1.0, 0.0)) == 0.0  # s underflows to 0


def test_damping_clamp_removes_pulling():
    """Fast separation, 1 + c_hc ddelta < 0: exactly zero, never a negative (pulling) force."""
    d = np.array([1e-3, 1e-3, 1e-3])
    dd = np.array([-1.01 / C_HC, -2.0 / C_HC, -0.5])
    F = np.asarray(hc(d, dd))
    assert np.all(F == 0.0)
    assert float(hc(1e-3, -0.99 / C_HC)) > 0


def test_surface_normal():
    for beta in (-0.2, 0.0, 0.1, 0.5):
        n = np.asarray(surface_normal_xz(jnp.asarray(beta)))
        np.testing.assert_allclose(n, [-math.sin(beta), math.cos(beta)], rtol=0, atol=1e-16)
        assert abs(n @ [math.cos(beta), math.sin(beta)]) < 1e-16  # normal to the tangent
        assert n[1] > 0  # points up


@pytest.mark.parametrize("beta", [0.0, 0.08])
def test_matches_numpy_reference_contact_forces(planar, beta):
    """Corner forces of the planar Panda at a pose, surface placed 1 mm into corner 0."""
    q = np.array([0.3, -1.8, 1.9])
    qd = np.array([0.2, -0.4, 0.3])
    n = np.asarray(surface_normal_xz(jnp.asarray(beta)))
    P = np.asarray(jm.corner_positions(planar, jnp.asarray(q)))[:, [0, 2]]
    J = np.asarray(jm.corner_jacobians(planar, jnp.asarray(q)))[:, [0, 2], :]
    surf = P[0] + 1e-3 * n
    delta = -(P - surf) @ n
    ddelta = -(np.einsum("d,cdn->cn", n, J) @ qd)
    F = np.asarray(hc(delta, ddelta))
    ch = ref.planar_chain(ref.load_robot("panda_planar", "flat"))
    z = (0.0, 0.0, 0.0)
    pp = PlantParams(z, z, z, tuple(surf), tuple(n), K_C, C_HC, DELTA0)
    F_ref = np.asarray(contact_forces(ch, pp, q.tolist(), qd.tolist()))
    assert F[0] > 10.0  # corner 0 is well in contact
    np.testing.assert_allclose(F, F_ref, rtol=1e-10, atol=1e-300)


def _rebound_speed_exact(v0: float) -> float:
    """v1 in (0, 1/c) with c v0 - ln(1 + c v0) = -c v1 - ln(1 - c v1), by bisection."""
    c = C_HC
    rhs = c * v0 - math.log1p(c * v0)
    lo, hi = 0.0, 1.0 - 1e-16
    for _ in range(200):
        u = 0.5 * (lo + hi)
        if -u - math.log1p(-u) < rhs:
            lo = u
        else:
            hi = u
    return lo / c


def test_free_impact_rebounds_below_one_over_c_hc():
    """m xdd = F(delta = -x, ddelta = -xd), from x0 above the surface at -v0, until back at x0."""
    v0 = np.array([0.05, 0.321, 1.0, 3.0])
    mass, x0, h = 1.0, 10 * DELTA0, 2e-6

    def f(x, v):
        return v, np.asarray(hc(-x, -v)) / mass

    x, v = np.full_like(v0, x0), -v0.copy()
    v1 = np.full_like(v0, np.nan)
    for _ in range(40000):
        k1 = f(x, v)
        k2 = f(x + h / 2 * k1[0], v + h / 2 * k1[1])
        k3 = f(x + h / 2 * k2[0], v + h / 2 * k2[1])
        k4 = f(x + h * k3[0], v + h * k3[1])
        x = x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        back = np.isnan(v1) & (x >= x0) & (v > 0)
        v1[back] = v[back]
        if not np.isnan(v1).any():
            break
    assert not np.isnan(v1).any(), "no rebound within the integration time"
    assert np.all(v1 < 1.0 / C_HC)
    exact = np.array([_rebound_speed_exact(float(s)) for s in v0])
    np.testing.assert_allclose(v1, exact, rtol=1e-3)
    # the TOML's statement: a free 0.32 m/s impact rebounds at < 8.5 cm/s (restitution < 0.27)
    assert v1[1] < 0.085 and v1[1] / v0[1] < 0.27


@pytest.mark.parametrize("delta", [1e-3, 2e-5, 0.0, -3e-5])
def test_gradients_match_finite_differences_and_hand_derivative(delta):
    dd = 0.1
    g_d, g_dd = jax.grad(lambda a, b: hunt_crossley(a, b, K_C, C_HC, DELTA0), (0, 1))(
        jnp.asarray(delta), jnp.asarray(dd)
    )
    hd = 1e-3 * DELTA0
    fd_d = (_hand(delta + hd, dd) - _hand(delta - hd, dd)) / (2 * hd)
    fd_dd = (_hand(delta, dd + 1e-6) - _hand(delta, dd - 1e-6)) / 2e-6
    s = float(softplus_gap(jnp.asarray(delta), DELTA0))
    sig = 1.0 / (1.0 + math.exp(-delta / DELTA0))
    hand_d = K_C * 1.5 * math.sqrt(s) * sig * (1 + C_HC * dd)
    hand_dd = K_C * s**1.5 * C_HC
    assert float(g_d) == pytest.approx(fd_d, rel=1e-6)
    assert float(g_dd) == pytest.approx(fd_dd, rel=1e-6)
    assert float(g_d) == pytest.approx(hand_d, rel=1e-12)
    assert float(g_dd) == pytest.approx(hand_dd, rel=1e-12)


def test_gradient_finite_where_the_gap_underflows():
    g = jax.grad(lambda a: hunt_crossley(a, 0.0, K_C, C_HC, DELTA0))(jnp.asarray(-1.0))
    assert np.isfinite(float(g)) and float(g) == 0.0


def test_friction_law_hand_formula_bounds_and_limits():
    mu, vs, fn = 0.4, 0.01, 50.0
    v = np.array([-1.0, -0.05, -0.01, -1e-4, 0.0, 1e-4, 0.01, 0.05, 1.0])
    F = np.asarray(jax.jit(friction)(v, fn, mu, vs))
    np.testing.assert_allclose(F, -mu * fn * v / np.sqrt(v**2 + vs**2), rtol=1e-14, atol=0)
    assert np.all(np.abs(F) <= mu * fn)  # never beyond Coulomb's cone
    assert np.all(np.sign(F) == -np.sign(v))  # always against the slip (0 at v = 0)
    assert abs(F[-1]) == pytest.approx(mu * fn, rel=1e-4)  # sliding at 1 m/s: mu F_n
    # at stick: a viscous slope mu F_n / v_stick, with finite derivatives everywhere
    slope = jax.grad(lambda x: friction(x, fn, mu, vs))(0.0)
    assert float(slope) == pytest.approx(-mu * fn / vs, rel=1e-14)
    assert float(friction(0.3, fn, 0.0, vs)) == 0.0  # mu = 0: exactly frictionless


@pytest.mark.parametrize("beta", [0.0, 0.08])
def test_friction_torques_match_jacobians_and_reference(planar, beta):
    """tau_ext with friction = sum_c J_N,c^T F_c + J_T,c^T F_t,c at a pose of the planar Panda,
    the Jacobians from the 3-D robot functions; and the NumPy reference's torques."""
    mu, vs = 0.4, 0.01
    q = np.array([0.3, -1.8, 1.9])
    qd = np.array([0.2, -0.4, 0.3])
    n = np.asarray(surface_normal_xz(jnp.asarray(beta)))
    t = np.array([n[1], -n[0]])
    P = np.asarray(jm.corner_positions(planar, jnp.asarray(q)))[:, [0, 2]]
    J = np.asarray(jm.corner_jacobians(planar, jnp.asarray(q)))[:, [0, 2], :]
    surf = P[0] + 1e-3 * n
    delta = -(P - surf) @ n
    JN, JT = np.einsum("d,cdn->cn", n, J), np.einsum("d,cdn->cn", t, J)
    F = np.asarray(hc(delta, -(JN @ qd)))
    vt = JT @ qd
    Ft = -mu * F * vt / np.sqrt(vt**2 + vs**2)
    hand = JN.T @ F + JT.T @ Ft
    assert F[0] > 10.0 and abs(Ft[0]) > 1.0  # corner 0 presses and slides

    p = rfj.PlantParams(planar.pp, *(jnp.zeros(3),) * 3, jnp.asarray(surf), jnp.asarray(n),
                        jnp.asarray(K_C), jnp.asarray(C_HC), DELTA0, jnp.asarray(mu),
                        jnp.asarray(vs))  # fmt: skip
    F_jax, tau = rfj.contact(p, jnp.asarray(q), jnp.asarray(qd))
    np.testing.assert_allclose(F_jax, F, rtol=1e-10, atol=1e-300)
    np.testing.assert_allclose(tau, hand, rtol=1e-10, atol=1e-10)
    ch = ref.planar_chain(ref.load_robot("panda_planar", "flat"))
    z = (0.0, 0.0, 0.0)
    rp = PlantParams(z, z, z, tuple(surf), tuple(n), K_C, C_HC, DELTA0, mu, vs)
    np.testing.assert_allclose(contact_torques(ch, rp, q.tolist(), qd.tolist()), hand,
                               rtol=1e-10, atol=1e-10)
    # mu = 0: the frictionless torques, exactly
    _, tau0 = rfj.contact(p._replace(mu=jnp.asarray(0.0)), jnp.asarray(q), jnp.asarray(qd))
    np.testing.assert_allclose(tau0, JN.T @ F, rtol=1e-10, atol=1e-10)
