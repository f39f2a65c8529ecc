"""Reference-spreading trajectories on their own (``jaxmon._src.plant.trajectory``, Sec. III-A,
eq. 4).

Independent references:

- ``jaxmon.reference.trajectory`` (NumPy: its own quintic solve, planar IK / Jacobian and KKT
  impact map): the plan and the sampled references to 1e-10 absolute (m, m/s, rad, rad/s; two
  different factorisations of the same well-conditioned systems);
- closed forms: the quintics' six boundary values (1e-12), the planned ante-impact velocity at
  t_d equal to speed (cos alpha, -sin alpha, 0) (1e-12), the post-impact velocity satisfying the
  impact map's contact constraint J_N qd_plus = 0 for both corners on the planned surface
  (``jm.corner_jacobians``; 1e-12), FK of the joint reference equal to the task reference;
- finite differences: v = dx/dt and a = dv/dt of both references, qd_d = dq_d/dt (central
  differences, h = 1e-5 s: O(h^2) error, below 1e-6).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon import reference as ref
from jaxmon._src.plant.trajectory import (
    ante_reference,
    plan,
    planar_chain,
    planar_fk,
    planar_ik,
    planar_jacobian,
    post_reference,
    quintic_coeffs,
    quintic_eval,
    references,
)
from jaxmon.reference import trajectory as rtraj

SCENARIOS = [(90.0, 0.3), (62.0, 0.2), (118.0, 0.4)]


class _Setup:
    """The planar Panda, the default parameters and jitted plan / references (compiled once)."""

    def __init__(self, robot):
        self.robot = robot
        self.params = params = jm.default_params()
        self.task = params.task
        config = jm.SimConfig()
        self.plan = jax.jit(
            lambda a, x: plan(robot, jm.Scenario(alpha_deg=a, x_imp=x), config, params)
        )
        self.references = jax.jit(lambda p, t: references(robot, p, t, params.task))


@pytest.fixture(scope="module")
def setup(planar):
    return _Setup(planar)


def _plan(setup, alpha, x_imp):
    return setup.plan(alpha, x_imp)


@pytest.mark.parametrize("alpha, x_imp", SCENARIOS)
def test_plan_and_references_match_numpy_reference(setup, alpha, x_imp):
    p = _plan(setup, alpha, x_imp)
    rrobot = ref.load_robot("panda_planar", "flat")
    ch = ref.planar_chain(rrobot)
    cfg = ref.SimConfig()
    pr = rtraj.plan(rrobot, ch, alpha, x_imp, cfg)
    for f in ("P0", "P_imp", "V_imp", "V_plus", "P_f", "q_imp", "qd_minus", "qd_plus",
              "impulses", "ante_c", "post_c"):  # fmt: skip
        np.testing.assert_allclose(np.asarray(getattr(p, f)), getattr(pr, f), rtol=0, atol=1e-10,
                                   err_msg=f)  # fmt: skip
    t = np.arange(0.0, 0.7, 0.01)
    R = setup.references(p, jnp.asarray(t))
    Rr = rtraj.references(ch, pr, t, cfg)
    for f in ("ante_x", "ante_v", "ante_a", "post_x", "post_v", "post_a", "q_d", "qd_d"):
        np.testing.assert_allclose(np.asarray(getattr(R, f)), getattr(Rr, f), rtol=0, atol=1e-10,
                                   err_msg=f)  # fmt: skip


def test_quintic_boundary_values_and_derivatives(rng):
    T = 0.37
    p0, v0, a0, p1, v1, a1 = (jnp.asarray(rng.normal(size=2)) for _ in range(6))
    c = quintic_coeffs(p0, v0, a0, p1, v1, a1, T)
    for s, want in ((0.0, (p0, v0, a0)), (T, (p1, v1, a1))):
        for got, w in zip(quintic_eval(c, s), want):
            np.testing.assert_allclose(np.asarray(got), np.asarray(w), rtol=0, atol=1e-12)
    h = 1e-5
    for s in (0.05, 0.2, 0.33):
        p_m, v_m, _ = quintic_eval(c, s - h)
        p_p, v_p, _ = quintic_eval(c, s + h)
        _, v, a = quintic_eval(c, s)
        np.testing.assert_allclose(np.asarray(v), (np.asarray(p_p) - p_m) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(np.asarray(a), (np.asarray(v_p) - v_m) / (2 * h), atol=1e-6)


@pytest.mark.parametrize("alpha, x_imp", SCENARIOS)
def test_ante_reference_arrives_at_planned_speed_and_direction(setup, alpha, x_imp):
    params = setup.params
    task = params.task
    p = _plan(setup, alpha, x_imp)
    t_d, speed = float(task.t_d), float(task.speed)
    x, v, a = (np.asarray(u) for u in ante_reference(p, jnp.asarray(t_d), task))
    al = np.deg2rad(alpha)
    np.testing.assert_allclose(v, speed * np.array([np.cos(al), -np.sin(al), 0.0]), atol=1e-12)
    np.testing.assert_allclose(x, np.asarray(p.P_imp), atol=1e-12)
    np.testing.assert_allclose(a, 0.0, atol=1e-10)
    # the contact face's centre is at the planned impact point, the plate flat
    x0, v0, a0 = (np.asarray(u) for u in ante_reference(p, jnp.asarray(0.0), task))
    np.testing.assert_allclose(x0, np.asarray(p.P0), atol=1e-12)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(a0, 0.0, atol=1e-10)
    assert np.linalg.norm(np.asarray(p.P_imp - p.P0)) == pytest.approx(float(task.approach))
    # past t_d: straight on at V_imp
    x1, v1, a1 = (np.asarray(u) for u in ante_reference(p, jnp.asarray(t_d + 0.03), task))
    np.testing.assert_allclose(x1, x + 0.03 * v, atol=1e-12)
    np.testing.assert_allclose(v1, v, atol=1e-15)
    np.testing.assert_array_equal(a1, 0.0)


@pytest.mark.parametrize("alpha, x_imp", SCENARIOS)
def test_post_reference_and_impact_map(setup, alpha, x_imp):
    robot, params = setup.robot, setup.params
    task = params.task
    p = _plan(setup, alpha, x_imp)
    t_d, t_f = float(task.t_d), float(task.t_f)
    x, v, a = (np.asarray(u) for u in post_reference(p, jnp.asarray(t_d), task))
    np.testing.assert_allclose(x, np.asarray(p.P_imp), atol=1e-12)
    np.testing.assert_allclose(v, np.asarray(p.V_plus), atol=1e-12)
    xf, vf, af = (np.asarray(u) for u in post_reference(p, jnp.asarray(t_f + 0.05), task))
    np.testing.assert_allclose(xf, np.asarray(p.P_f), atol=1e-12)
    np.testing.assert_allclose(vf, 0.0, atol=1e-10)
    np.testing.assert_allclose(af, 0.0, atol=1e-9)
    # before t_d: the post reference is extended back at V_plus
    xe, ve, _ = (np.asarray(u) for u in post_reference(p, jnp.asarray(t_d - 0.02), task))
    np.testing.assert_allclose(xe, x - 0.02 * v, atol=1e-12)
    # eq. (4): both corners come to rest normal to the planned (flat) surface; the ante-impact
    # joint velocity is the planned task velocity
    Jc = jax.jit(lambda q: jm.corner_jacobians(robot, q))(p.q_imp)
    Jc = np.asarray(Jc)[:, 2, :]  # z rows (normal +z)
    np.testing.assert_allclose(Jc @ np.asarray(p.qd_plus), 0.0, atol=1e-12)
    assert np.all(np.abs(Jc @ np.asarray(p.qd_minus)) > 0.1)  # they did move into it
    assert np.all(np.asarray(p.impulses) > 0)  # compressive impulses
    J = np.asarray(planar_jacobian(planar_chain(robot), p.q_imp))
    np.testing.assert_allclose(J @ np.asarray(p.qd_minus), np.asarray(p.V_imp), atol=1e-12)
    np.testing.assert_allclose(J @ np.asarray(p.qd_plus), np.asarray(p.V_plus), atol=1e-12)


def test_references_consistent_by_finite_differences(setup):
    robot = setup.robot
    p = _plan(setup, 75.0, 0.26)
    h = 1e-5
    t = np.array([0.05, 0.17, 0.24, 0.31, 0.45, 0.58])  # away from t_d, t_f (jerk jumps)
    R = {s: setup.references(p, jnp.asarray(t + s)) for s in (-h, 0.0, h)}
    for x, v, a in (("ante_x", "ante_v", "ante_a"), ("post_x", "post_v", "post_a")):
        fd_v = (np.asarray(getattr(R[h], x)) - np.asarray(getattr(R[-h], x))) / (2 * h)
        fd_a = (np.asarray(getattr(R[h], v)) - np.asarray(getattr(R[-h], v))) / (2 * h)
        np.testing.assert_allclose(np.asarray(getattr(R[0.0], v)), fd_v, rtol=0, atol=1e-6)
        np.testing.assert_allclose(np.asarray(getattr(R[0.0], a)), fd_a, rtol=0, atol=1e-6)
    fd_qd = (np.asarray(R[h].q_d) - np.asarray(R[-h].q_d)) / (2 * h)
    np.testing.assert_allclose(np.asarray(R[0.0].qd_d), fd_qd, rtol=0, atol=1e-6)
    # the joint reference maps back onto the task reference
    fk = np.asarray(jax.jit(jax.vmap(lambda q: jm.planar_pose(robot, q)))(R[0.0].q_d))
    np.testing.assert_allclose(fk, np.asarray(R[0.0].post_x), rtol=0, atol=1e-12)


def test_planar_fk_ik_against_the_3d_model(setup, rng):
    robot = setup.robot
    ch = planar_chain(robot)
    for _ in range(5):
        q = jnp.asarray(np.array([0.3, -1.8, 1.9]) + rng.normal(size=3) * 0.2)
        pose = planar_fk(ch, q)
        np.testing.assert_allclose(np.asarray(pose), np.asarray(jm.planar_pose(robot, q)),
                                   rtol=0, atol=1e-12)  # fmt: skip
        np.testing.assert_allclose(np.asarray(planar_ik(ch, pose)), np.asarray(q), atol=1e-10)
