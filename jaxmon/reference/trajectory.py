"""Reference spreading (Sec. III-A, Fig. 3) in NumPy: the plan, the impact map, both references.

Task space is the planar pose (x, z, phi) of the plate centre. With alpha the approach angle,
face the contact-face centre relative to the plate centre (plate flat):

- desired impact pose P_imp = (x_origin + x_imp - face_x, z_imp - face_z, 0): the contact face's
  centre at (x_origin + x_imp, z_imp), plate flat; velocity V_imp = speed (cos alpha,
  -sin alpha, 0); start pose P0 = P_imp - approach V_imp / speed, at rest;
- q_imp = IK(P_imp), qd_minus = J(q_imp)^-1 V_imp; the impact map eq. (4) with both corners on
  the planned beta = 0 surface and M_r = M + B / (1 + k_T) (the motor inertia as the joint torque
  controller makes it appear) gives qd_plus and the impulses; V_plus = J qd_plus;
  P_f = P_imp + post_slide (t_f - t_d) V_plus;
- ante-impact quintic from (P0, 0, 0) at t = 0 to (P_imp, V_imp, 0) at t_d, continued past t_d
  at the constant velocity V_imp; post-impact quintic from (P_imp, V_plus, 0) at t_d to
  (P_f, 0, 0) at t_f, continued before t_d at the constant velocity V_plus and held after t_f;
- joint references q_d = IK(post pose), qd_d = J(q_d)^-1 (post velocity), eq. (14)'s qd_d.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxmon.reference.plant import PlanarChain, planar_ik, solve, task_jacobian
from jaxmon.reference.robot import RobotModel, mass_matrix

__all__ = ["Plan", "References", "impact_map", "plan", "quintic", "quintic_eval", "references"]


def quintic(p0, v0, a0, p1, v1, a1, T: float) -> np.ndarray:
    """Coefficients [6, d] of p(s) = sum_i c_i s^i on [0, T] with the given end values.

    c_0..c_2 follow from the start; c_3..c_5 solve the 3 x 3 system of the end conditions in
    the normalised time s / T.
    """
    p0, v0, a0, p1, v1, a1 = (np.asarray(x, float) for x in (p0, v0, a0, p1, v1, a1))
    c0, c1, c2 = p0, v0, 0.5 * a0
    # in u = s / T: p = sum b_i u^i with b_i = c_i T^i
    rhs = np.stack(
        [
            p1 - (c0 + c1 * T + c2 * T**2),
            (v1 - (c1 + 2 * c2 * T)) * T,
            (a1 - 2 * c2) * T**2,
        ]
    )
    A = np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]])
    b345 = np.linalg.solve(A, rhs)
    return np.stack([c0, c1, c2, b345[0] / T**3, b345[1] / T**4, b345[2] / T**5])


def quintic_eval(c: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p, v, a) of the quintic ``c`` [6, d] at s."""
    p = np.zeros(c.shape[1:])
    v = np.zeros(c.shape[1:])
    a = np.zeros(c.shape[1:])
    for i in range(5, -1, -1):  # Horner, for the polynomial and its two derivatives
        a = a * s + 2 * v
        v = v * s + p
        p = p * s + c[i]
    return p, v, a


def impact_map(robot: RobotModel, q, qd_minus, J_N, B_theta) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (4): qd_plus [n] and the normal impulses [n_c], M_r = M(q) + diag(B_theta).

    The KKT system of eq. (2)-(3) (frictionless, inelastic) is solved as it stands.
    """
    J_N = np.asarray(J_N, float)
    n, nc = robot.n, J_N.shape[0]
    Mr = mass_matrix(robot, q) + np.diag(np.asarray(B_theta, float))
    A = np.zeros((n + nc, n + nc))
    A[:n, :n] = Mr
    A[:n, n:] = -J_N.T
    A[n:, :n] = J_N
    b = np.concatenate([Mr @ np.asarray(qd_minus, float), np.zeros(nc)])
    x = np.linalg.solve(A, b)
    return x[:n], x[n:]


@dataclasses.dataclass(frozen=True)
class Plan:
    """The reference-spreading plan of one scenario.

    Attributes:
        P0, P_imp, V_imp, V_plus, P_f: [3] task-space boundary values.
        q_imp: [n] q_d(t_d); qd_minus, qd_plus: [n] joint velocities before / after eq. (4).
        impulses: [n_c] planned impact impulses.
        ante_c, post_c: [6, 3] quintic coefficients (in s = t and s = t - t_d).
    """

    P0: np.ndarray
    P_imp: np.ndarray
    V_imp: np.ndarray
    V_plus: np.ndarray
    P_f: np.ndarray
    q_imp: np.ndarray
    qd_minus: np.ndarray
    qd_plus: np.ndarray
    impulses: np.ndarray
    ante_c: np.ndarray
    post_c: np.ndarray


def _normal_jacobian_flat(ch: PlanarChain, q) -> np.ndarray:
    """J_N [n_c, n] of the corners on a horizontal surface (normal +z): z rows of the Jacobians."""
    psi, acc = [], 0.0
    for s, qi in zip(ch.s, q):
        acc += s * qi
        psi.append(acc)
    o = [np.array(ch.o0)]
    for (lx, lz), a in zip(ch.links, psi):
        o.append(o[-1] + [math.cos(a) * lx - math.sin(a) * lz, math.sin(a) * lx + math.cos(a) * lz])
    c, s = math.cos(psi[-1]), math.sin(psi[-1])
    rows = []
    for ex, ez in ch.corners:
        P = o[ch.n - 1] + [c * ex - s * ez, s * ex + c * ez]
        rows.append([ch.s[j] * (P[0] - o[j][0]) for j in range(ch.n)])
    return np.array(rows)


def plan(robot: RobotModel, ch: PlanarChain, alpha_deg: float, x_imp: float, cfg) -> Plan:
    """Desired impact pose and velocities, the impact map, and both quintics (Sec. III-A)."""
    alpha = alpha_deg * (math.pi / 180.0)
    P_imp = np.array([cfg.x_origin + x_imp - ch.face[0], cfg.z_imp - ch.face[1], 0.0])
    V_imp = cfg.speed * np.array([math.cos(alpha), -math.sin(alpha), 0.0])
    P0 = P_imp - cfg.approach * V_imp / cfg.speed
    q_imp = np.array(planar_ik(ch, P_imp))
    J = np.array(task_jacobian(ch, q_imp))
    qd_minus = np.array(solve(J.tolist(), V_imp.tolist()))
    if np.isfinite(q_imp).all():
        J_N = _normal_jacobian_flat(ch, q_imp)
        qd_plus, impulses = impact_map(robot, q_imp, qd_minus, J_N, robot.B / (1.0 + cfg.k_T))
    else:
        qd_plus, impulses = np.full(ch.n, np.nan), np.full(len(ch.corners), np.nan)
    V_plus = J @ qd_plus
    T_post = cfg.t_f - cfg.t_d
    P_f = P_imp + cfg.post_slide * T_post * V_plus
    z3 = np.zeros(3)
    ante_c = quintic(P0, z3, z3, P_imp, V_imp, z3, cfg.t_d)
    post_c = quintic(P_imp, V_plus, z3, P_f, z3, z3, T_post)
    return Plan(P0, P_imp, V_imp, V_plus, P_f, q_imp, qd_minus, qd_plus, impulses, ante_c, post_c)


def ante_reference(p: Plan, t: float, cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ante-impact (x, v, a) at t, continued past t_d at the constant velocity V_imp."""
    if t > cfg.t_d:
        return p.P_imp + p.V_imp * (t - cfg.t_d), p.V_imp.copy(), np.zeros(3)
    return quintic_eval(p.ante_c, max(t, 0.0))


def post_reference(p: Plan, t: float, cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Post-impact (x, v, a) at t, continued before t_d at the constant velocity V_plus."""
    if t < cfg.t_d:
        return p.P_imp + p.V_plus * (t - cfg.t_d), p.V_plus.copy(), np.zeros(3)
    return quintic_eval(p.post_c, min(t - cfg.t_d, cfg.t_f - cfg.t_d))


@dataclasses.dataclass(frozen=True)
class References:
    """Both references on the 1 kHz grid t [T].

    Attributes:
        ante_x, ante_v, ante_a, post_x, post_v, post_a: [T, 3] task-space references.
        q_d, qd_d: [T, n] joint-space post-impact reference (eq. 14's qd_d).
    """

    ante_x: np.ndarray
    ante_v: np.ndarray
    ante_a: np.ndarray
    post_x: np.ndarray
    post_v: np.ndarray
    post_a: np.ndarray
    q_d: np.ndarray
    qd_d: np.ndarray


def references(ch: PlanarChain, p: Plan, t: np.ndarray, cfg) -> References:
    """Sample both task references and the joint-space post reference on the grid ``t``."""
    ante = [ante_reference(p, float(tk), cfg) for tk in t]
    post = [post_reference(p, float(tk), cfg) for tk in t]
    ax, av, aa = (np.array([r[i] for r in ante]) for i in range(3))
    px, pv, pa = (np.array([r[i] for r in post]) for i in range(3))
    q_d = np.array([planar_ik(ch, x) for x in px])
    qd_d = np.array([solve(task_jacobian(ch, q), v.tolist()) for q, v in zip(q_d, pv)])
    return References(ax, av, aa, px, pv, pa, q_d, qd_d)
