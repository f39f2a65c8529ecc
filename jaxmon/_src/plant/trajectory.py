"""Reference spreading (Sec. III-A, Fig. 3): ante/post-impact quintics with overlap, task -> joints.

Task space is the planar pose (x, z, phi) of the plate centre (``jm.planar_pose``).

- Ante-impact reference: a fifth-order polynomial from rest at the start pose P0 (t = 0) to the
  desired impact pose P_imp with velocity V_imp and zero acceleration at t_d; extended past t_d
  at the constant velocity V_imp (it keeps pushing into the surface until the detector fires).
- Post-impact reference: a fifth-order polynomial from (P_imp, V_plus, 0) at t_d to rest at P_f
  (t_f); extended before t_d at the constant velocity V_plus (and held at P_f after t_f).
- V_plus = J(q_imp) qd_plus with qd_plus the impact map eq. (4) of qd_minus = J^-1 V_imp, both
  corners in contact with the planned (beta = 0) surface, M_r = M + B / (1 + k_T) (the motor
  inertia as the joint torque controller makes it appear).
- Joint references q_d(t), qd_d(t) (for e_vel, eq. 14) by exact (closed-form) inverse kinematics
  of the planar model and qd_d = J(q_d)^-1 V_d.

The planar model is ``jaxmon._src.model.planar``'s (the one implementation): ``planar_fk`` is its
pose of the plate centre, ``planar_jacobian`` that pose's derivative. With psi_1 = s_1 q_1,
psi_2 = psi_1 + s_2 q_2, psi_3 = psi_2 + s_3 q_3 and the in-plane link vectors a, b, c,

    P(q) = p_0 + Rot(psi_1) a + Rot(psi_2) b + Rot(psi_3) c,     phi = phi_0 + psi_3;

the inverse is a law of cosines for psi_2 - psi_1 (elbow branch fixed by the Panda's joint-4
limits) and atan2.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmon._src.model import planar
from jaxmon._src.model.impact_map import contact_normal_jacobian, impact_map
from jaxmon._src.model.params import resolve
from jaxmon._src.model.robot import Robot, load_robot
from jaxmon._src.model.scenario import DEG, Scenario, SimConfig


class PlanarChain(NamedTuple):
    """What the planner needs of the planar model (NumPy, static).

    Attributes:
        pp: the chain's ``planar.PlanarParams`` as float64 NumPy arrays (the robot's nominal
            ones: links[0], links[1], links[2] are a, b, c above; o0 is p_0).
        phi0: plate angle at psi = 0.
        elbow: sign of the law-of-cosines branch.
        face: [2] contact-face centre minus plate centre, plate flat (phi = 0).
    """

    pp: planar.PlanarParams
    phi0: float
    elbow: float
    face: np.ndarray


def _xz(v: np.ndarray) -> np.ndarray:
    return np.array([v[0], v[2]])


@functools.lru_cache(maxsize=None)
def _planar_chain_cached(name: str, ee: str | None) -> PlanarChain:
    robot = load_robot(name, ee)
    if not robot.planar or robot.n != 3:
        raise ValueError(f"robot {robot.name!r} is not the 3-joint planar model")
    pp = planar.PlanarParams(*(np.asarray(x) for x in robot.pp))
    links = pp.links
    # plate rotation at q = 0, in NumPy (no tracing: this may run inside a jit trace)
    R = np.eye(3)
    for i in range(robot.n):
        R = R @ np.asarray(robot.T_fixed)[i][:3, :3]
    T_ee = np.asarray(robot.T_ee)
    R_plate = R @ T_ee[:3, :3]
    phi0 = float(np.arctan2(R_plate[2, 0], R_plate[0, 0]))
    s = pp.s
    a, b = links[0], links[1]
    # Elbow branch: the one that puts joint 4 in the middle of its limits for a typical pose.
    ang = lambda v: np.arctan2(v[1], v[0])  # noqa: E731
    gamma = s[1] * -2.4
    elbow = float(np.sign(gamma + ang(b) - ang(a)))
    # contact-face centre minus plate centre, with the plate flat (phi = 0)
    face_local = np.asarray(robot.corners).mean(axis=0) - T_ee[:3, 3]
    fx = _xz(R @ face_local)  # at q = 0, where phi = phi0
    cph, sph = np.cos(-phi0), np.sin(-phi0)
    face = np.array([cph * fx[0] - sph * fx[1], sph * fx[0] + cph * fx[1]])
    return PlanarChain(pp, phi0, elbow, face)


def planar_chain(robot: Robot) -> PlanarChain:
    """The closed-form planar kinematics constants of a planar robot (static NumPy)."""
    return _planar_chain_cached(robot.name, robot.end_effector)


def _rot2(psi: jax.Array, v: np.ndarray) -> jax.Array:
    return jnp.stack(planar.rotate(jnp.cos(psi), jnp.sin(psi), v))


def planar_fk(chain: PlanarChain, q: jax.Array) -> jax.Array:
    """(x, z, phi) of the plate centre (``planar.pose``); equals ``planar_pose``."""
    return planar.pose(chain.pp, q, chain.phi0)


def planar_ik(chain: PlanarChain, pose: jax.Array) -> jax.Array:
    """Exact inverse kinematics (x, z, phi) -> q of the planar model (NaN if unreachable)."""
    pp = chain.pp
    a, b, c = pp.links[0], pp.links[1], pp.links[2]
    psi3 = pose[2] - chain.phi0
    w = pose[:2] - pp.o0 - _rot2(psi3, c)
    la, lb = np.linalg.norm(a), np.linalg.norm(b)
    ang_a, ang_b = np.arctan2(a[1], a[0]), np.arctan2(b[1], b[0])
    cos_arg = (w @ w - la**2 - lb**2) / (2 * la * lb)
    # acos of an argument outside [-1, 1] is NaN: an unreachable pose stays visible
    gamma = chain.elbow * jnp.arccos(cos_arg) - (ang_b - ang_a)
    v = a + _rot2(gamma, b)
    psi1 = jnp.arctan2(w[1], w[0]) - jnp.arctan2(v[1], v[0])
    psi1 = jnp.mod(psi1 + jnp.pi, 2 * jnp.pi) - jnp.pi
    psi2 = psi1 + gamma
    return jnp.stack([pp.s[0] * psi1, pp.s[1] * (psi2 - psi1), pp.s[2] * (psi3 - psi2)])


def planar_jacobian(chain: PlanarChain, q: jax.Array) -> jax.Array:
    """d(x, z, phi)/dq [3, 3]."""
    return jax.jacfwd(lambda x: planar_fk(chain, x))(q)


# --------------------------------------------------------------------------------------------
# Quintic polynomials
# --------------------------------------------------------------------------------------------


def quintic_coeffs(p0, v0, a0, p1, v1, a1, T):
    """Coefficients c[0..5] (each shaped like p0) of p(s) = sum c_i s^i on [0, T]."""
    T2, T3, T4, T5 = T**2, T**3, T**4, T**5
    c0, c1, c2 = p0, v0, a0 / 2
    dp = p1 - (c0 + c1 * T + c2 * T2)
    dv = v1 - (c1 + 2 * c2 * T)
    da = a1 - 2 * c2
    c3 = (10 * dp - 4 * dv * T + 0.5 * da * T2) / T3
    c4 = (-15 * dp + 7 * dv * T - da * T2) / T4
    c5 = (6 * dp - 3 * dv * T + 0.5 * da * T2) / T5
    return jnp.stack([c0, c1, c2, c3, c4, c5])


def quintic_eval(c, s):
    """(p, v, a) of the quintic with coefficients ``c`` at ``s`` (broadcast over c's trailing
    axes)."""
    p = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))))
    v = c[1] + s * (2 * c[2] + s * (3 * c[3] + s * (4 * c[4] + s * 5 * c[5])))
    a = 2 * c[2] + s * (6 * c[3] + s * (12 * c[4] + s * 20 * c[5]))
    return p, v, a


class Plan(NamedTuple):
    """The reference-spreading plan of one scenario.

    Attributes:
        P0, P_imp, V_imp, V_plus, P_f: [3] task-space boundary values.
        q_imp: [n] q_d(t_d); qd_minus, qd_plus: [n] joint velocities before / after eq. (4).
        impulses: [n_c] planned impact impulses.
        ante_c, post_c: [6, 3] quintic coefficients.
    """

    P0: jax.Array
    P_imp: jax.Array
    V_imp: jax.Array
    V_plus: jax.Array
    P_f: jax.Array
    q_imp: jax.Array
    qd_minus: jax.Array
    qd_plus: jax.Array
    impulses: jax.Array
    ante_c: jax.Array
    post_c: jax.Array


def plan(robot: Robot, scenario: Scenario, config: SimConfig, params: Any = None) -> Plan:
    """Desired impact pose and velocities, the impact map, and both quintics (Sec. III-A).

    Args:
        robot: the robot the planner BELIEVES in (``jm.Params.believed`` applied; see
            ``jaxmon._src.plant.simulate.believed_robot``).
        scenario: alpha_deg and x_imp are used.
        config: dtype.
        params: ``jm.Params`` (its task and control.k_T); None: the defaults.
    """
    params = resolve(params, config)
    task = params.task
    chain = planar_chain(robot)
    dtype = config.jdtype
    alpha = jnp.asarray(scenario.alpha_deg, dtype) * DEG
    x_imp = jnp.asarray(scenario.x_imp, dtype)
    face = jnp.asarray(chain.face, dtype)
    zero = jnp.zeros_like(x_imp)
    P_imp = jnp.stack([task.x_origin + x_imp - face[0], task.z_imp - face[1] + zero, zero])
    V_imp = task.speed * jnp.stack([jnp.cos(alpha), -jnp.sin(alpha), jnp.zeros_like(alpha)])
    P0 = P_imp - task.approach * V_imp / task.speed
    q_imp = planar_ik(chain, P_imp)
    J = planar_jacobian(chain, q_imp)
    qd_minus = jnp.linalg.solve(J, V_imp)
    J_N = contact_normal_jacobian(robot, q_imp, jnp.zeros((), dtype))
    B_theta = robot.B / (1.0 + params.control.k_T)  # apparent motor inertia under torque control
    qd_plus, impulses = impact_map(robot, q_imp, qd_minus, J_N, B_theta)
    V_plus = J @ qd_plus
    T_post = task.t_f - task.t_d
    P_f = P_imp + task.post_slide * T_post * V_plus
    z3 = jnp.zeros(3, dtype)
    ante_c = quintic_coeffs(P0, z3, z3, P_imp, V_imp, z3, task.t_d)
    post_c = quintic_coeffs(P_imp, V_plus, z3, P_f, z3, z3, T_post)
    return Plan(P0, P_imp, V_imp, V_plus, P_f, q_imp, qd_minus, qd_plus, impulses, ante_c, post_c)


def ante_reference(p: Plan, t: jax.Array, task: Any):
    """Ante-impact (x, v, a) at time t (scalar), extended past t_d at constant velocity.

    ``task``: ``jm.Params.task`` (its t_d).
    """
    s = jnp.clip(t, 0.0, task.t_d)
    x, v, a = quintic_eval(p.ante_c, s)
    late = t > task.t_d
    x = jnp.where(late, p.P_imp + p.V_imp * (t - task.t_d), x)
    v = jnp.where(late, p.V_imp, v)
    a = jnp.where(late, 0.0, a)
    return x, v, a


def post_reference(p: Plan, t: jax.Array, task: Any):
    """Post-impact (x, v, a) at time t (scalar), extended before t_d at constant velocity.

    ``task``: ``jm.Params.task`` (its t_d, t_f).
    """
    T = task.t_f - task.t_d
    s = jnp.clip(t - task.t_d, 0.0, T)
    x, v, a = quintic_eval(p.post_c, s)
    early = t < task.t_d
    x = jnp.where(early, p.P_imp + p.V_plus * (t - task.t_d), x)
    v = jnp.where(early, p.V_plus, v)
    a = jnp.where(early, 0.0, a)
    return x, v, a


class References(NamedTuple):
    """References sampled at the 1 kHz grid t [T].

    Attributes:
        ante_x, ante_v, ante_a, post_x, post_v, post_a: [T, 3] task-space references.
        q_d, qd_d: [T, n] joint-space post-impact reference (eq. 14's qd_d).
    """

    ante_x: jax.Array
    ante_v: jax.Array
    ante_a: jax.Array
    post_x: jax.Array
    post_v: jax.Array
    post_a: jax.Array
    q_d: jax.Array
    qd_d: jax.Array


def references(robot: Robot, p: Plan, t: jax.Array, task: Any) -> References:
    """Sample both task references and the joint-space post reference on the grid ``t``.

    ``task``: ``jm.Params.task`` (t_d, t_f).
    """
    chain = planar_chain(robot)
    ax, av, aa = jax.vmap(lambda tk: ante_reference(p, tk, task))(t)
    px, pv, pa = jax.vmap(lambda tk: post_reference(p, tk, task))(t)
    q_d = jax.vmap(lambda x: planar_ik(chain, x))(px)
    qd_d = jax.vmap(lambda q, v: planar.solve3(planar_jacobian(chain, q), v))(q_d, pv)
    return References(ax, av, aa, px, pv, pa, q_d, qd_d)
