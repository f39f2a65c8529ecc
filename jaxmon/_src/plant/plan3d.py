"""The 7-joint arm's impact plan and its 6-D references: the planar task's desired impact, on the
whole Panda.

The planner plans for the nominal task, a flat surface (beta = gamma = 0): the scenario's beta
and gamma are the true surface's, unknown to it. So the desired impact pose of the plate is the
planar task's (``trajectory.plan``: the plate flat, its contact face on the planned surface at
x_origin + x_imp, z_imp), and so is its approach velocity. The 7-joint arm reaches that pose in
the planar posture: joints 1, 3, 5 at 0 and 7 at the planar task's value, joints 2, 4, 6 from
the planar inverse kinematics. This is the redundancy resolution: of the arm's one-parameter
family of configurations at that pose, the one with the out-of-plane joints at the planar
task's values, at rest out of the plane (qd_1 = qd_3 = qd_5 = qd_7 = 0).

The post-impact velocity is eq. (4) on the 7-joint model with all four corners in contact with
the planned surface: four coplanar normal constraints of rank 3, whose unique M_r-orthogonal
projection ``impact_map`` gives (M_r = M + B / (1 + k_T)). The 7-joint M_r couples the in-plane
joints with the out-of-plane ones (the links' inertias are not symmetric about the plane), so
qd_plus has small out-of-plane components and its in-plane part differs slightly from the planar
plan's: :func:`plan_panda` returns both for comparison. Most of the out-of-plane part is a
self-motion of the arm: its component in the null space of the plate's Jacobian J (6 x 7),
``null_plus`` = (I - J^+ J) qd_plus.

The 6-D task references (:func:`references_3d`) are in X = (p, theta): the plate centre's
position p and the rotation vector theta of its orientation R = exp(theta) R_imp relative to
the desired impact orientation R_imp; their rates are (v, omega), omega = d theta / dt (exact
for a fixed axis, as in the plane).

- Ante-impact: the planar plan's quintic embedded, p = (x, y_imp, z) and theta = (0, -phi, 0)
  (the plate's angle phi in x-z is a rotation by -phi about y).
- Post-impact: a quintic in X from (X_imp, V_plus, 0) at t_d to rest at X_f = X_imp +
  post_slide (t_f - t_d) V_plus, V_plus = J(q_imp) qd_plus (eq. (4) of the whole arm), extended
  before t_d at the constant V_plus; at beta = gamma = 0 its in-plane part is the planar post
  reference up to the 7-joint eq. (4)'s in-plane difference.
- Joint references: ante q_a(t), qd_a(t), the planar ones embedded in the planar posture (the
  null-space posture target before the impact); post q_d(t), qd_d(t) with q_d(t_d) = q_imp and
  qd_d(t_d) = qd_plus, qd_d = qd_plus before t_d and after it

      qd_d = J^+(q_d) V_post(t) + w(s) (I - J^+ J)(q_d) null_plus,
      w(s) = 1 - 10 s^3 + 15 s^4 - 6 s^5,   s = (t - t_d) / (t_f - t_d) in [0, 1],

  integrated for q_d by Heun's rule at the 1 kHz grid: the task part follows the post quintic,
  and the self-motion eq. (4) starts comes to rest with it (the smooth step w: the value 1 and
  slope 0 at t_d, 0 at t_f). This qd_d is eq. (14)'s reference, all seven joints.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src.model import so3
from jaxmon._src.model.impact_map import impact_map
from jaxmon._src.model.params import resolve
from jaxmon._src.model.robot import PLANAR_Q7, Robot, corner_jacobians, ee_jacobian, ee_pose
from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.plant.rfj import spd_solve
from jaxmon._src.plant.trajectory import (
    Plan,
    ante_reference,
    plan,
    planar_chain,
    planar_ik,
    planar_jacobian,
    quintic_coeffs,
    quintic_eval,
)

#: indices of the planar task's joints (2, 4, 6) among the 7
IN_PLANE = (1, 3, 5)


class Plan3D(NamedTuple):
    """The 7-joint impact plan of one scenario.

    Attributes:
        q_imp: [7] the desired impact configuration; qd_minus, qd_plus: [7] the joint velocities
            before and after eq. (4) with the four corners on the planned surface.
        impulses: [4] the minimum-norm normal impulses (not unique: rank 3).
        planar_qd_plus: [3] the planar plan's qd_plus (joints 2, 4, 6) for comparison.
        planar: the planar plan (``trajectory.Plan``: the ante-impact reference, P0, P_imp).
        p_imp: [3] the plate centre at q_imp; R_imp: [3, 3] its orientation.
        V_plus: [6] J(q_imp) qd_plus, the plate's post-impact twist (v; omega).
        null_plus: [7] (I - J^+ J) qd_plus, eq. (4)'s self-motion of the arm.
        post_c: [6, 6] the post-impact quintic's coefficients in X = (p, theta).
    """

    q_imp: jax.Array
    qd_minus: jax.Array
    qd_plus: jax.Array
    impulses: jax.Array
    planar_qd_plus: jax.Array
    planar: Plan
    p_imp: jax.Array
    R_imp: jax.Array
    V_plus: jax.Array
    null_plus: jax.Array
    post_c: jax.Array


def embed(x3: jax.Array, q7: float = PLANAR_Q7) -> jax.Array:
    """The 7-joint vector of the planar posture: joints 2, 4, 6 from ``x3``, 1, 3, 5 at 0 and 7
    at ``q7`` (pass 0 for velocities)."""
    x3 = jnp.asarray(x3)
    z = jnp.zeros((), x3.dtype)
    return jnp.stack([z, x3[0], z, x3[1], z, x3[2], jnp.asarray(q7, x3.dtype)])


def pinv_solve(J: jax.Array, v: jax.Array) -> jax.Array:
    """J^+ v = J^T (J J^T)^-1 v [n] for a full-row-rank J [m, n] (the least-norm solution)."""
    return J.T @ spd_solve(J @ J.T, v)


def null_project(J: jax.Array, x: jax.Array) -> jax.Array:
    """(I - J^+ J) x [n]: x's component in the null space of J (Euclidean)."""
    return x - pinv_solve(J, J @ x)


def plan_panda(robot: Robot, planar_robot: Robot, scenario: Scenario, config: SimConfig,
               params: Any = None) -> Plan3D:
    """The 7-joint plan (module docstring).

    Args:
        robot: the 7-joint robot as the planner believes it (``load_robot("panda")`` with the
            believed B, K, D): M_r = M + B / (1 + k_T) of eq. (4).
        planar_robot: the planar robot of the same arm as the planner believes it (B, K, D of
            joints 2, 4, 6), whose planar plan gives the pose and the approach.
        scenario, config, params: as ``trajectory.plan`` (params: ``jm.Params``, default the
            defaults; its task and ``control.k_T``).
    """
    params = resolve(params, config)
    pl = plan(planar_robot, scenario, config, params)
    q = embed(pl.q_imp)
    qd_minus = embed(pl.qd_minus, 0.0)
    n = jnp.array([0.0, 0.0, 1.0], q.dtype)  # the planned surface
    J_N = jnp.einsum("d,cdn->cn", n, corner_jacobians(robot, q))
    B_theta = robot.B / (1.0 + params.control.k_T)
    qd_plus, impulses = impact_map(robot, q, qd_minus, J_N, B_theta)
    p_imp, R_imp = ee_pose(robot, q)
    J = ee_jacobian(robot, q)
    V_plus = J @ qd_plus
    null_plus = null_project(J, qd_plus)
    task = params.task
    T_post = task.t_f - task.t_d
    X_imp = jnp.concatenate([p_imp, jnp.zeros(3, q.dtype)])
    X_f = X_imp + task.post_slide * T_post * V_plus
    z6 = jnp.zeros(6, q.dtype)
    post_c = quintic_coeffs(X_imp, V_plus, z6, X_f, z6, z6, T_post)
    return Plan3D(q, qd_minus, qd_plus, impulses, pl.qd_plus, pl, p_imp, R_imp, V_plus,
                  null_plus, post_c)


class References3D(NamedTuple):
    """The 7-joint loop's references sampled at the 1 kHz grid t [T].

    Attributes:
        ante_x, ante_v, ante_a: [T, 6] the ante-impact reference in X = (p, theta), its rate
            (v, omega) and acceleration.
        post_x, post_v, post_a: [T, 6] the post-impact reference, the same way.
        q_a, qd_a: [T, 7] the joint-space ante-impact reference (the planar posture).
        q_d, qd_d: [T, 7] the joint-space post-impact reference (eq. 14's qd_d).
    """

    ante_x: jax.Array
    ante_v: jax.Array
    ante_a: jax.Array
    post_x: jax.Array
    post_v: jax.Array
    post_a: jax.Array
    q_a: jax.Array
    qd_a: jax.Array
    q_d: jax.Array
    qd_d: jax.Array


def _embed_pose(x3: jax.Array, y: jax.Array) -> jax.Array:
    """(x, z, phi) [3] -> X = (x, y, z, 0, -phi, 0) [6] (also for rates, with y = 0)."""
    z = jnp.zeros_like(x3[0])
    return jnp.stack([x3[0], y, x3[1], z, -x3[2], z])


def post_reference_3d(p: Plan3D, t: jax.Array, task: Any):
    """Post-impact (X, V, A) [6] each at time t (scalar), extended before t_d at V_plus."""
    T = task.t_f - task.t_d
    s = jnp.clip(t - task.t_d, 0.0, T)
    x, v, a = quintic_eval(p.post_c, s)
    early = t < task.t_d
    X_imp = jnp.concatenate([p.p_imp, jnp.zeros(3, p.p_imp.dtype)])
    x = jnp.where(early, X_imp + p.V_plus * (t - task.t_d), x)
    v = jnp.where(early, p.V_plus, v)
    a = jnp.where(early, 0.0, a)
    return x, v, a


def reference_rotation(p: Plan3D, x: jax.Array) -> jax.Array:
    """The orientation [3, 3] of a reference X = (p, theta): exp(theta) R_imp."""
    return so3.exp(x[3:]) @ p.R_imp


def references_3d(robot: Robot, planar_robot: Robot, p: Plan3D, t: jax.Array,
                  task: Any) -> References3D:
    """Sample the 6-D task references and the joint references on the grid ``t`` (module
    docstring). ``robot``: the 7-joint robot (kinematics); ``planar_robot``: its planar arm;
    ``task``: ``jm.Params.task``."""
    chain = planar_chain(planar_robot)
    y = p.p_imp[1]
    ax, av, aa = jax.vmap(lambda tk: ante_reference(p.planar, tk, task))(t)
    zero = jnp.zeros((), t.dtype)
    ante_x = jax.vmap(lambda x: _embed_pose(x, y))(ax)
    ante_v = jax.vmap(lambda x: _embed_pose(x, zero))(av)
    ante_a = jax.vmap(lambda x: _embed_pose(x, zero))(aa)
    q3 = jax.vmap(lambda x: planar_ik(chain, x))(ax)
    qd3 = jax.vmap(lambda q, v: jnp.linalg.solve(planar_jacobian(chain, q), v))(q3, av)
    q_a = jax.vmap(embed)(q3)
    qd_a = jax.vmap(lambda v: embed(v, 0.0))(qd3)
    px, pv, pa = jax.vmap(lambda tk: post_reference_3d(p, tk, task))(t)

    T_post = task.t_f - task.t_d

    def qd_of(q, v6, tk):
        J = ee_jacobian(robot, q)
        s = jnp.clip((tk - task.t_d) / T_post, 0.0, 1.0)
        w = 1.0 - s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
        return pinv_solve(J, v6) + w * null_project(J, p.null_plus)

    def step(c, xs):
        q_prev, qd_prev, t_prev = c
        tk, vk = xs
        before = tk <= task.t_d
        h = tk - t_prev
        q_pred = q_prev + h * qd_prev
        q_new = q_prev + 0.5 * h * (qd_prev + qd_of(q_pred, vk, tk))
        q_new = jnp.where(before, p.q_imp + p.qd_plus * (tk - task.t_d), q_new)
        qd_new = jnp.where(before, p.qd_plus, qd_of(q_new, vk, tk))
        return (q_new, qd_new, tk), (q_new, qd_new)

    t0 = t[0] - (t[1] - t[0])
    c0 = (p.q_imp + p.qd_plus * (t0 - task.t_d), p.qd_plus, t0)
    _, (q_d, qd_d) = jax.lax.scan(step, c0, (t, pv))
    return References3D(ante_x, ante_v, ante_a, px, pv, pa, q_a, qd_a, q_d, qd_d)
