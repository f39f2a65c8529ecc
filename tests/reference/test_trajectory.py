"""jaxmon.reference.trajectory, the NumPy reference's reference spreading (Sec. III-A), on its own
(the JAX planner is compared with it in tests/plant/test_trajectory.py): the quintic against
polynomials it must reproduce exactly, the impact map eq. (4) against the closed-form
M_r-orthogonal projection and its KKT conditions, the plan's boundary conditions, and the
sampled references against the kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

import jaxmon.reference as ref
from jaxmon.reference import plant
from jaxmon.reference import trajectory as rt


@pytest.fixture(scope="module")
def setup():
    robot = ref.load_robot("panda_planar")
    return robot, ref.planar_chain(robot), ref.SimConfig()


def test_quintic_reproduces_a_quintic(rng):
    """Boundary values of a known degree-5 polynomial give back its coefficients."""
    c = rng.normal(size=(6, 2))
    T = 0.7

    def pva(s):
        k = np.arange(6)
        p = (c * s ** k[:, None]).sum(0)
        v = (c[1:] * (k[1:] * s ** (k[1:] - 1))[:, None]).sum(0)
        a = (c[2:] * (k[2:] * (k[2:] - 1) * s ** (k[2:] - 2))[:, None]).sum(0)
        return p, v, a

    got = rt.quintic(*pva(0.0), *pva(T), T)
    np.testing.assert_allclose(got, c, rtol=1e-10, atol=1e-12)
    for s in (0.0, 0.21, 0.5, T):
        for x, y in zip(rt.quintic_eval(got, s), pva(s), strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-12)


def test_quintic_rest_to_rest_is_the_minimum_jerk_profile():
    # from rest to rest over T: p = p0 + (p1 - p0) (10 u^3 - 15 u^4 + 6 u^5), u = s / T
    T, p0, p1 = 0.25, np.array([1.0]), np.array([3.0])
    c = rt.quintic(p0, [0.0], [0.0], p1, [0.0], [0.0], T)
    for u in (0.1, 0.5, 0.9):
        p, v, a = rt.quintic_eval(c, u * T)
        assert p[0] == pytest.approx(1.0 + 2.0 * (10 * u**3 - 15 * u**4 + 6 * u**5), rel=1e-12)
        assert v[0] == pytest.approx(2.0 * (30 * u**2 - 60 * u**3 + 30 * u**4) / T, rel=1e-12)


def test_impact_map_is_the_projection(setup, rng):
    """eq. (4): qd+ = (I - M_r^-1 J^T (J M_r^-1 J^T)^-1 J) qd-, J qd+ = 0, M_r (qd+ - qd-) =
    J^T Lambda, kinetic energy lost, and a second impact changes nothing."""
    robot, ch, cfg = setup
    B = robot.B / (1.0 + cfg.k_T)
    for _ in range(3):
        q = np.array([0.3, -2.0, 2.2]) + rng.uniform(-0.2, 0.2, 3)
        qd = rng.normal(size=3)
        b = rng.uniform(-0.2, 0.2)
        nrm = np.array([-math.sin(b), 0.0, math.cos(b)])
        J = np.einsum("d,cdn->cn", nrm, ref.corner_jacobians(robot, q))
        qp, lam = rt.impact_map(robot, q, qd, J, B)
        Mr = ref.mass_matrix(robot, q) + np.diag(B)
        Mi = np.linalg.inv(Mr)
        proj = np.eye(3) - Mi @ J.T @ np.linalg.solve(J @ Mi @ J.T, J)
        np.testing.assert_allclose(qp, proj @ qd, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(J @ qp, 0.0, atol=1e-12)
        np.testing.assert_allclose(Mr @ (qp - qd), J.T @ lam, rtol=1e-10, atol=1e-12)
        assert qp @ Mr @ qp <= qd @ Mr @ qd
        again, lam2 = rt.impact_map(robot, q, qp, J, B)
        np.testing.assert_allclose(again, qp, atol=1e-12)
        np.testing.assert_allclose(lam2, 0.0, atol=1e-10)


@pytest.mark.parametrize(("alpha", "x_imp"), [(90.0, 0.3), (62.0, 0.2), (118.0, 0.4)])
def test_plan_boundary_conditions(setup, alpha, x_imp):
    robot, ch, cfg = setup
    p = rt.plan(robot, ch, alpha, x_imp, cfg)
    a = math.radians(alpha)
    np.testing.assert_allclose(p.V_imp, cfg.speed * np.array([math.cos(a), -math.sin(a), 0.0]),
                               atol=1e-15)  # fmt: skip
    # the contact face's centre at (x_origin + x_imp, z_imp), the plate flat
    np.testing.assert_allclose(p.P_imp[:2] + ch.face, [cfg.x_origin + x_imp, cfg.z_imp], atol=1e-15)
    assert p.P_imp[2] == 0.0
    np.testing.assert_allclose(plant.planar_fk(ch, p.q_imp), p.P_imp, atol=1e-12)
    J = np.array(plant.task_jacobian(ch, p.q_imp))
    np.testing.assert_allclose(J @ p.qd_minus, p.V_imp, atol=1e-12)
    np.testing.assert_allclose(J @ p.qd_plus, p.V_plus, atol=1e-15)
    assert np.linalg.norm(p.P_imp - p.P0) == pytest.approx(cfg.approach, rel=1e-12)
    assert (p.impulses > 0).all()  # both corners pushed, none pulled
    T_post = cfg.t_f - cfg.t_d
    np.testing.assert_allclose(p.P_f, p.P_imp + cfg.post_slide * T_post * p.V_plus, atol=1e-15)
    for c, s, want in ((p.ante_c, 0.0, (p.P0, 0, 0)), (p.ante_c, cfg.t_d, (p.P_imp, p.V_imp, 0)),
                       (p.post_c, 0.0, (p.P_imp, p.V_plus, 0)), (p.post_c, T_post, (p.P_f, 0, 0))):
        for got, w in zip(rt.quintic_eval(c, s), want, strict=True):
            np.testing.assert_allclose(got, w + np.zeros(3), atol=1e-12)


def test_references_follow_the_plan(setup):
    robot, ch, cfg = setup
    p = rt.plan(robot, ch, 75.0, 0.25, cfg)
    t = np.arange(0.0, cfg.t_f + 0.05, 0.005)
    R = rt.references(ch, p, t, cfg)
    after, before = t > cfg.t_d, t < cfg.t_d
    # continued at constant velocity: ante past t_d, post before it; post held after t_f
    np.testing.assert_allclose(R.ante_v[after], np.tile(p.V_imp, (after.sum(), 1)), atol=1e-15)
    np.testing.assert_allclose(R.post_x[before], p.P_imp + np.outer(t[before] - cfg.t_d, p.V_plus),
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(R.post_x[t > cfg.t_f], np.tile(p.P_f, ((t > cfg.t_f).sum(), 1)),
                               atol=1e-12)  # fmt: skip
    # the joint reference: FK(q_d) = post_x, J(q_d) qd_d = post_v (eq. 14's qd_d)
    for k in range(0, len(t), 7):
        np.testing.assert_allclose(plant.planar_fk(ch, R.q_d[k]), R.post_x[k], atol=1e-11)
        J = np.array(plant.task_jacobian(ch, R.q_d[k]))
        np.testing.assert_allclose(J @ R.qd_d[k], R.post_v[k], atol=1e-11)


def test_out_of_reach_gives_nan(setup):
    robot, ch, cfg = setup
    p = rt.plan(robot, ch, 90.0, 2.0, cfg)  # 2 m in front of the platform: no IK
    assert np.isnan(p.q_imp).all() and np.isnan(p.qd_plus).all() and np.isnan(p.impulses).all()
