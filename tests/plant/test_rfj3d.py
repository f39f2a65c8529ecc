"""The 7-joint flexible plant in 3-D (``jaxmon._src.plant.rfj3d``).

Independent references:

- MuJoCo C on the generated 7-joint flexible scene (``mjcf.scene_xml("flexible",
  robot="panda")``: a rotor body per joint, the link on a spring hinge; the same ODE and the same
  semi-implicit Euler step): free motion under the same motor torques, to 1e-9 rad over 0.05 s;
- the same scene with MuJoCo's contacts off and jaxmon's contact laws (Hunt-Crossley and
  regularised Coulomb friction) written in NumPy on MuJoCo's kinematics (``mj_jacSite``;
  ``crosscheck.contact_qfrc_3d``), applied through ``qfrc_applied``: the plate landing on a
  plane tilted in and out of the approach plane (beta 4 deg, gamma 6 deg) and sliding with
  friction, to 1e-8 rad/s;
- the planar plant (``rfj.contact``) in the planar configuration: the four corners are the
  planar plant's two, each doubled across the plate's width, so the in-plane joints' contact
  torques are exactly twice the planar ones and the out-of-plane joints' cancel;
- energy: without control, damping and contact the step keeps the energy bounded, its error
  falling with h (first order).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.analysis import crosscheck as cc
from jaxmon._src.model import mjcf
from jaxmon._src.model import planar as planar_mod
from jaxmon._src.plant import rfj, rfj3d
from jaxmon._src.plant.rfj import PlantState

H = 1e-4
_W = jm.default_params().world
# the contact law's constants, fixed here (not the calibrated defaults, which move with each
# calibration): a padded plate's stiffness, and a damping that lets the plate land on several
# corners in the slide test
K_C, C_HC, DELTA0 = 4.113e6, 13.33, float(_W.delta0)
Q0 = np.array([0.1, -0.5, 0.2, -2.2, 0.1, 1.8, 0.8])


@pytest.fixture(scope="module")
def panda():
    return jm.load_robot("panda")


def _params(robot, point, normal, mu=0.0, v_stick=0.01):
    return rfj3d.PlantParams(robot.B, robot.K, robot.D, jnp.asarray(point), jnp.asarray(normal),
                             jnp.asarray(K_C), jnp.asarray(C_HC), DELTA0, jnp.asarray(mu),
                             jnp.asarray(v_stick))  # fmt: skip


def _run(robot, p, s0, tau):
    """jaxmon's states after each step under the motor torques ``tau`` [N, n]."""

    @jax.jit
    def run(p, s0, tau):
        def body(s, u):
            s = rfj3d.step(robot, p, s, u, H)
            return s, s

        return jax.lax.scan(body, s0, tau)[1]

    return jax.tree_util.tree_map(np.asarray, run(p, s0, tau))


def _mujoco(s0, tau, hc=None):
    """The MuJoCo flexible 7-joint scene from ``s0`` under ``tau``: (q, qd) after each step.

    ``hc``: (point, normal, mu, v_stick) to apply jaxmon's contact laws on MuJoCo's kinematics
    (MuJoCo's own contacts off); otherwise the platform is far below and nothing touches."""
    m, info = mjcf.scene_mjmodel("flexible", robot="panda")
    d = mujoco.MjData(m)
    info.set(d, *(np.asarray(x) for x in s0))
    if hc is not None:
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        point, n, mu, vs = (np.asarray(x, float) for x in hc)
    mujoco.mj_forward(m, d)
    out_q, out_qd = [], []
    for u in tau:
        d.ctrl[info.actuators] = u
        if hc is not None:  # the laws in NumPy on MuJoCo's kinematics (mj_jacSite)
            d.qfrc_applied[:] = cc.contact_qfrc_3d(m, d, info, point, n, K_C, C_HC, DELTA0,
                                                   float(mu), float(vs))
        mujoco.mj_step(m, d)
        q, qd, _, _ = info.get(d)
        out_q.append(q)
        out_qd.append(qd)
    return np.array(out_q), np.array(out_qd)


@pytest.mark.slow  # MuJoCo steps in Python and a 7-joint scan (~5 s); .ci/run
def test_free_motion_matches_mujoco(panda):
    p = _params(panda, [0.0, 0.0, -2.0], [0.0, 0.0, 1.0])
    s0 = rfj3d.rest_state(panda, p, jnp.asarray(Q0))
    n = 500
    t = np.arange(n) * H
    g0 = np.asarray(rfj3d.gravity_3d(panda, jnp.asarray(Q0)))
    tau = g0 + np.outer(np.sin(2 * np.pi * t / 0.05), [3.0, 4.0, 2.0, 3.0, 1.0, 1.0, 0.5])
    sj = _run(panda, p, s0, jnp.asarray(tau))
    qm, qdm = _mujoco(s0, tau)
    assert np.abs(sj.q[-1] - Q0).max() > 1e-3  # it moves
    np.testing.assert_allclose(sj.q, qm, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sj.qd, qdm, rtol=0, atol=1e-7)


@pytest.mark.slow  # MuJoCo steps with a Python contact law and a 7-joint scan (~6 s); .ci/run
def test_contact_and_friction_match_the_laws_on_mujoco_kinematics(panda):
    """The plate lands on a plane tilted by beta 4 / gamma 6 deg, sliding, with friction."""
    q0 = jnp.asarray(Q0)
    n_vec = rfj3d.surface_normal(4.0 * math.pi / 180, 6.0 * math.pi / 180)
    P = np.asarray(jm.corner_positions(panda, q0))
    lowest = int(np.argmin(P @ np.asarray(n_vec)))
    point = P[lowest] - 1e-3 * np.asarray(n_vec)  # 1 mm below the lowest corner
    J = np.asarray(jm.ee_jacobian(panda, q0))[:3]
    qd0 = np.linalg.lstsq(J, np.array([0.08, 0.05, -0.3]), rcond=None)[0]  # down and sliding
    mu, vs = 0.4, 0.01
    p = _params(panda, point, n_vec, mu, vs)
    s0 = rfj3d.rest_state(panda, p, q0)._replace(qd=jnp.asarray(qd0), theta_d=jnp.asarray(qd0))
    n = 300
    tau = np.tile(np.asarray(rfj3d.gravity_3d(panda, q0)), (n, 1))
    sj = _run(panda, p, s0, jnp.asarray(tau))
    qm, qdm = _mujoco(s0, tau, hc=(point, n_vec, mu, vs))
    F, F_t = [], []
    for k in range(0, n, 10):
        f, ft, _ = rfj3d.contact(panda, p, jnp.asarray(sj.q[k]), jnp.asarray(sj.qd[k]))
        F.append(np.asarray(f))
        F_t.append(np.linalg.norm(np.asarray(ft), axis=-1))
    F, F_t = np.array(F), np.array(F_t)
    assert F.max() > 20.0 and (F.max(axis=0) > 1.0).sum() >= 2  # it lands, on several corners
    assert F_t.max() > 5.0 and np.all(F_t <= mu * F + 1e-9)  # friction acts, inside its cone
    np.testing.assert_allclose(sj.qd, qdm, rtol=0, atol=1e-8)
    np.testing.assert_allclose(sj.q, qm, rtol=0, atol=1e-10)


def test_planar_configuration_is_the_planar_contact_doubled(panda, planar):
    """Joints 1, 3, 5 at 0 and 7 at the planar task's value, gamma 0: every planar corner is a
    pair of the four; in-plane torques twice the planar plant's, out-of-plane ones 0."""
    q3 = np.array([0.3, -1.8, 1.9])
    qd3 = np.array([0.2, -0.4, 0.3])
    q7 = np.array([0.0, q3[0], 0.0, q3[1], 0.0, q3[2], mjcf.PLANAR_Q7])
    qd7 = np.array([0.0, qd3[0], 0.0, qd3[1], 0.0, qd3[2], 0.0])
    beta = 0.06
    n_xz = np.array([-math.sin(beta), math.cos(beta)])
    Pp = np.asarray(planar_mod.corners(planar.pp, jnp.asarray(q3)))
    surf = Pp[0] + 1e-3 * n_xz  # corner 0 (the rear pair) 1 mm in
    pp = rfj.PlantParams(planar.pp, *(jnp.zeros(3),) * 3, jnp.asarray(surf), jnp.asarray(n_xz),
                         jnp.asarray(K_C), jnp.asarray(C_HC), DELTA0, jnp.asarray(0.3),
                         jnp.asarray(0.01))  # fmt: skip
    F2, tau2 = rfj.contact(pp, jnp.asarray(q3), jnp.asarray(qd3))
    p3 = _params(panda, [surf[0], 0.0, surf[1]], rfj3d.surface_normal(beta), 0.3, 0.01)
    F4, _, tau7 = rfj3d.contact(panda, p3, jnp.asarray(q7), jnp.asarray(qd7))
    F2, F4, tau2, tau7 = (np.asarray(x) for x in (F2, F4, tau2, tau7))
    assert F2[0] > 10.0
    # corners_full: rear pair 0 and 3, front pair 1 and 2
    np.testing.assert_allclose(F4[[0, 3]], F2[0], rtol=1e-9)
    np.testing.assert_allclose(F4[[1, 2]], F2[1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tau7[[1, 3, 5]], 2.0 * tau2, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(tau7[[0, 2, 4, 6]], 0.0, atol=1e-9)


def test_surface_normal():
    for beta, gamma in ((0.0, 0.0), (0.1, 0.0), (0.05, -0.2)):
        n = np.asarray(rfj3d.surface_normal(beta, gamma))
        assert abs(np.linalg.norm(n) - 1.0) < 1e-15 and n[2] > 0
        if gamma == 0.0:
            np.testing.assert_allclose(n[[0, 2]], [-math.sin(beta), math.cos(beta)], atol=1e-16)
    # gamma rolls the plane about its line in the approach plane: that line keeps the slope beta
    n = np.asarray(rfj3d.surface_normal(0.05, -0.2))
    assert abs(n @ [math.cos(0.05), 0.0, math.sin(0.05)]) < 1e-16
    assert n[1] == pytest.approx(math.sin(0.2), rel=1e-15)  # gamma < 0: lower on the -y side


@pytest.mark.slow  # a 7-joint scan compiled (~5 s); .ci/run
def test_energy_bounded_first_order(panda):
    """h = 2e-4 and 1e-4 s in one compiled scan (h traced), compared over the same 0.05 s."""
    p = _params(panda, [0.0, 0.0, -2.0], [0.0, 0.0, 1.0])._replace(D=jnp.zeros(7))
    s0 = PlantState(jnp.asarray(Q0), jnp.zeros(7), jnp.asarray(Q0) + 0.01, jnp.zeros(7))
    e0 = float(rfj3d.energy(panda, p, s0))

    @jax.jit
    def run(h):
        def body(x, _):
            x = rfj3d.step(panda, p, x, jnp.zeros(7), h)
            return x, rfj3d.energy(panda, p, x)

        return jax.lax.scan(body, s0, None, length=500)[1]

    coarse = np.asarray(run(2e-4))[:250]  # 0.05 s
    fine = np.asarray(run(1e-4))
    errs = [float(np.abs(e - e0).max()) for e in (coarse, fine)]
    assert errs[1] < 0.6 * errs[0]  # first order: halves with h
    assert errs[1] < 1e-3 * max(abs(e0), 1.0)
