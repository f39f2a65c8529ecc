"""The 6-D controller (``jaxmon._src.plant.control3d``).

Independent references: the planar controller (``control.impedance`` on the planar model: in the
approach plane the 6-D controller's joint 2 / 4 / 6 torques must be the planar ones, in every
mode, to 1e-8 Nm), the robot's own C^T qd and g (``jm.coriolis_transpose_qd``, ``jm.gravity``)
and a central difference of J for dJ/dt qd, and wrenches put into r by J^T.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.model import planar, so3
from jaxmon._src.model.robot import ee_jacobian, load_robot
from jaxmon._src.plant import control3d
from jaxmon._src.plant.control import Phase, contact_wrench, impedance
from jaxmon._src.plant.plan3d import IN_PLANE, embed
from jaxmon._src.plant.trajectory import planar_chain

Q3 = jnp.array([0.35, -2.05, 2.4])
QD3 = jnp.array([0.3, -0.4, 0.2])


@pytest.fixture(scope="module")
def setup():
    r7, r3 = load_robot("panda"), load_robot("panda_planar")
    params = jm.default_params(jm.SimConfig(robot="panda"))
    return r7, r3, params


@pytest.mark.slow  # eager 7-joint Christoffel / Jacobian derivatives (~4 s); .ci/run
def test_model_terms_against_the_robot(setup):
    r7, _, _ = setup
    q = embed(Q3) + jnp.array([0.1, 0.0, -0.2, 0.0, 0.15, 0.0, 0.05])
    qd = jnp.array([0.2, -0.1, 0.3, 0.25, -0.4, 0.1, 0.3])
    t = control3d.model_terms_3d(r7, q, qd)
    want = jm.coriolis_transpose_qd(r7, q, qd) - jm.gravity(r7, q)
    np.testing.assert_allclose(np.asarray(t.CTqd_minus_g), np.asarray(want), atol=1e-10)
    h = 1e-6
    Jp, Jm = ee_jacobian(r7, q + h * qd), ee_jacobian(r7, q - h * qd)
    np.testing.assert_allclose(np.asarray(t.Jdot_qd), np.asarray((Jp - Jm) / (2 * h) @ qd),
                               atol=1e-7)


def test_contact_wrench_and_lies_flat(setup):
    r7, _, _ = setup
    q = embed(Q3)
    t = control3d.model_terms_3d(r7, q, jnp.zeros(7))
    _, _, n_p = control3d.plate_axes(t.R)
    f = 40.0 * n_p + jnp.array([3.0, -2.0, 0.0])
    m = jnp.array([0.4, -1.1, 0.2])
    r = t.J.T @ jnp.concatenate([f, m])
    f_n, m_ext = control3d.contact_wrench_3d(t, r)
    np.testing.assert_allclose(float(f_n), float(n_p @ f), atol=1e-9)
    np.testing.assert_allclose(np.asarray(m_ext), np.asarray(m), atol=1e-9)
    half = (0.1, 0.05)
    flat = lambda fn, mm: bool(control3d.lies_flat_3d(fn, mm, t.R, half, 0.5, 5.0))  # noqa: E731
    t1, t2, _ = control3d.plate_axes(t.R)
    assert flat(40.0, 0.0 * t1)
    assert not flat(4.0, 0.0 * t1)  # too light
    assert not flat(40.0, 0.6 * 0.1 * 40.0 * t2)  # centre of pressure 0.6 L/2 along the length
    assert flat(40.0, 0.4 * 0.1 * 40.0 * t2)
    assert not flat(40.0, 0.6 * 0.05 * 40.0 * t1)  # 0.6 W/2 across the width


@pytest.mark.parametrize("phase", [Phase.ANTE, Phase.INTERIM, Phase.POST])
def test_in_plane_torques_are_the_planar_controllers(setup, phase):
    """In the planar posture with an in-plane state, references and wrench, the 6-D controller's
    joint 2 / 4 / 6 torques equal the planar controller's to 1e-8 Nm (the null-space posture is
    out of plane there), and its command on joints 1 / 3 / 5 / 7 holds the out-of-plane
    coupling of M only."""
    r7, r3, params = setup
    ctl = params.control
    ctl = ctl.replace(k_m=jnp.asarray(0.7), D_phi_free=jnp.asarray(2.0),
                      interim_tangential=jnp.asarray(0.5))  # every interim term on
    idx = list(IN_PLANE)
    q, qd = embed(Q3), embed(QD3, 0.0)
    t3 = control3d.model_terms_3d(r7, q, qd)
    cc = planar.with_last_body(planar.chain_consts(r3.pp), r3.pp)
    t2 = planar.model_terms(cc, Q3, QD3, planar_chain(r3).phi0)
    x0 = t2.x
    xa = (x0 + jnp.array([0.004, -0.003, 0.02]), jnp.array([0.1, -0.3, 0.05]),
          jnp.array([0.5, 0.2, -0.4]))
    xp = (x0 + jnp.array([-0.002, 0.001, -0.01]), jnp.array([0.05, 0.0, 0.0]),
          jnp.array([-0.2, 0.1, 0.3]))
    # the planar pose (x, z, phi) -> X = (p, theta) relative to the plate's pose at q
    p0, R0 = t3.p, t3.R

    def emb(x, v, a):
        def six(u, with_y):
            y = p0[1] if with_y else 0.0
            return jnp.array([u[0], y, u[1], 0.0, -u[2], 0.0])
        X = six(x - jnp.array([0.0, 0.0, x0[2]]), True)  # theta relative to R0
        X = X.at[0].set(x[0]).at[2].set(x[1])
        return X, six(v, False), six(a, False)

    A, P = emb(*xa), emb(*xp)
    R_of = lambda X: so3.exp(X[3:]) @ R0  # noqa: E731
    w = jnp.array([2.0, 0.0, 35.0, 0.0, -0.8, 0.0])  # an in-plane wrench (f_x, f_z, m_y)
    r7v = t3.J.T @ w
    r3v = r7v[jnp.asarray(idx)]
    wr3 = control3d.contact_wrench_3d(t3, r7v)
    wr2 = contact_wrench(t2, r3v)
    B = params.believed.B / (1.0 + ctl.k_T)
    tau3 = control3d.impedance_3d(ctl, t3, jnp.asarray(phase), A, P, R_of(A[0]), R_of(P[0]),
                                  wr3, B, (0.1, 0.05), (q, qd), q, qd)
    tau2 = impedance(ctl, t2, jnp.asarray(phase), xa, xp, wr2, B[jnp.asarray(idx)], 0.1)
    np.testing.assert_allclose(np.asarray(tau3)[idx], np.asarray(tau2), atol=1e-8)
