"""The 7-joint impact plan (``jaxmon._src.plant.plan3d``).

Independent references: the 3-D forward kinematics (``jm.planar_pose``, ``jm.corner_positions``
of the 7-joint robot) for the pose: the plate centre at the planar plan's pose and all four
corners on the planned surface, to 1e-12; the closed form of eq. (4) with dependent rows: J_N
qd_plus = 0 on all four corners, the jump M_r-orthogonal to every velocity that keeps the
contacts (M_r (qd_plus - qd_minus) in the range of J_N^T), kinetic energy lost, not gained; and
the planar plan: the in-plane joints' qd_plus against the planar plan's (measured: within 0.85
mrad/s; the largest out-of-plane joint gets 0.023-0.042 rad/s).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.plant import plan3d
from jaxmon._src.plant.trajectory import plan


@pytest.fixture(scope="module")
def robots():
    return jm.load_robot("panda"), jm.load_robot("panda_planar")


@pytest.mark.parametrize("alpha, x_imp", [(90.0, 0.3), (60.0, 0.2), (120.0, 0.4)])
def test_plan_panda(robots, alpha, x_imp):
    robot, planar = robots
    cfg = jm.SimConfig()
    sc = jm.Scenario(alpha_deg=alpha, x_imp=x_imp, beta_deg=3.0)  # beta: unknown to the planner
    p = plan3d.plan_panda(robot, planar, sc, cfg)
    pl = plan(planar, sc, cfg)
    q = np.asarray(p.q_imp)
    # the pose: the planar plan's, the four corners on the planned (flat) surface
    np.testing.assert_allclose(np.asarray(jm.planar_pose(robot, jnp.asarray(q))),
                               np.asarray(pl.P_imp), atol=1e-12)
    z = np.asarray(jm.corner_positions(robot, jnp.asarray(q)))[:, 2]
    np.testing.assert_allclose(z, z[0], atol=1e-12)
    P2 = np.asarray(jm.corner_positions(planar, pl.q_imp))[:, 2]
    np.testing.assert_allclose(z, P2[0], atol=1e-12)
    # eq. (4), dependent rows
    J = np.asarray(jm.corner_jacobians(robot, jnp.asarray(q)))[:, 2, :]
    qm, qp = np.asarray(p.qd_minus), np.asarray(p.qd_plus)
    assert np.all(J @ qm < -0.1)  # every corner approaches
    np.testing.assert_allclose(J @ qp, 0.0, atol=1e-12)
    cfgp = jm.default_params(cfg)
    Mr = np.asarray(jm.mass_matrix(robot, jnp.asarray(q))) + np.diag(
        np.asarray(robot.B) / (1.0 + float(cfgp.control.k_T)))
    jump = Mr @ (qp - qm)
    coef = np.linalg.lstsq(J.T, jump, rcond=None)[0]
    np.testing.assert_allclose(J.T @ coef, jump, atol=1e-10)
    assert qp @ Mr @ qp < qm @ Mr @ qm
    # against the planar plan (measured over alpha 60..120 step 5, x_imp 0.2..0.4 step 0.05:
    # in-plane within 0.85 mrad/s of it; the largest out-of-plane joint 0.023-0.042 rad/s, driven
    # by the normal impulse through M_r's coupling: it depends on the approach speed and on the
    # motors' apparent inertia B / (1 + k_T))
    inplane = qp[list(plan3d.IN_PLANE)]
    ref = np.asarray(p.planar_qd_plus)
    assert np.max(np.abs(inplane - ref)) < 2e-3
    out = np.abs(qp[[0, 2, 4, 6]])
    assert 1e-3 < np.max(out) < 0.05


def test_embed():
    x = plan3d.embed(jnp.array([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(np.asarray(x), [0, 1, 0, 2, 0, 3, np.pi / 4])
    np.testing.assert_array_equal(np.asarray(plan3d.embed(jnp.ones(3), 0.0))[[0, 2, 4, 6]], 0.0)
