"""The reference-spreading controller of the whole arm: the planar controller in 6-D.

The modes, their switching and the joint torque loop are those of
:mod:`jaxmon._src.plant.control` (its docstring gives the reasons); here every vector is 3-D and
the plate's pose is (p, R), its twist (v, omega) = J qd with the plate centre's geometric
Jacobian J (6 x 7, world frame). The plate's frame: t1 = R e_x along its length L, t2 = R e_y
along its width W, and n_p = -R e_z the normal of its contact face pointing away from the
surface (the surface's upward normal once the plate lies flat). Orientation errors are rotation
vectors, e_R(R_ref) = log(R_ref R^T) (world frame); the plate's moment about its centre is m.

- ANTE: the 6-D impedance on the ante-impact reference (p_a, R_a, v_a, omega_a),

      f = K_p (p_a - p) + D_p (v_a - v),
      m = K_R e_R(R_a) + D_R (omega_a - omega) + (D_yaw - D_R) n_p n_p . (omega_a - omega),

  K_p = diag(K_x[0], K_x[0], K_x[1]) and D_p alike (the planar x gain along y), K_R = K_x[2]
  about every axis and D_R = D_x[2] about the plate's two in-plane axes (isotropic: the
  calibrated in-plane gains are equal in x and z, and libfranka's cartesian_impedance_control
  example is isotropic too); about the plate's normal the damping is ``D_yaw``, since joint 7's
  light link alone carries the yaw and a 1 kHz velocity feedback is stable on it only below
  I / dt (models/closed_loop.toml).
- INTERIM: along the plate's normal the ante-impact reference with the velocity gain D_int;
  in the plate's plane (P = I - n_p n_p^T) g = ``interim_tangential`` times the post-impact
  impedance; about the plate's two in-plane axes (t1, t2: the tilts that turn it onto the
  surface) the moment feedback k_m and the damping D_phi_free (both 0: free); about its normal
  (the yaw, which no frictionless contact force turns) the rotational impedance on the
  post-impact reference:

      f = g P (K_p (p_p - p) + D_p (v_p - v)) + n_p n_p . (K_p (p_a - p) + D_int (v_a - v)),
      m = sum_{e = t1, t2} e (k_m e . m_ext - D_phi_free e . omega) + n_p n_p . m_R,p,
      m_R,p = K_R e_R(R_p) + D_yaw (omega_p - omega).

- POST: in the plate's plane the post-impact reference (re-anchored, as in the plane) with the
  velocity gain D_t_post, the force f_press into the surface along the plate's normal with the
  damping D_x[1] of the normal velocity; about each tilt axis the moment feedback k_m_post
  beyond the dead band rho_post of that axis' half-size times the normal force (the moment
  about t2 comes from a centre of pressure along the length, L/2; about t1 along the width,
  W/2), and the damping D_phi_post; about the normal the rotational impedance:

      f = P (K_p (p_p + s - p) + D_t_post (v_p - v)) + n_p (-f_press - D_x[1] n_p . v),
      m = sum_e e (k_m_post dz(e . m_ext, rho_post h_e max(f_n, 0)) - D_phi_post e . omega)
          + n_p n_p . m_R,p,   h_t1 = W / 2, h_t2 = L / 2.

In the approach plane (gamma = 0, the planar posture) the in-plane components (x, z and the
rotation about y) of these are the planar controller's exactly: the plate's normal, its length
axis and the planar tangent coincide, a rotation about y by -phi is the planar angle phi, and the
dead band and the feedback are odd in the moment so the axes' signs do not matter.

Every mode then commands

      tau_cmd = J^T (f; m) + M_r J^+ (a_ref - Jdot qd) + C(q, qd) qd + g(q)
                + (I - J^+ J) (K_null (q_n - q) + D_null (qd_n - qd)),

with J^+ = J^T (J J^T)^-1, M_r = M + B / (1 + k_T), a_ref the ante-impact reference's
acceleration in ANTE and the post-impact one after, and the last term the posture impedance in
the null space of J (as franka_ros's cartesian_impedance_example_controller): the arm's one
redundant degree of freedom follows the joint reference (q_n, qd_n), the ante-impact joint
reference (the planar posture) in ANTE and the post-impact one (eq. (4)'s self-motion coming to
rest) after. The external wrench is estimated from the observer residual r as the least-squares
(f_ext; m_ext) with J^T (f_ext; m_ext) = r (:func:`contact_wrench_3d`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src.model import so3
from jaxmon._src.model.params import Control
from jaxmon._src.model.robot import Robot, ee_jacobian, ee_pose, inverse_dynamics_3d, mass_matrix_3d
from jaxmon._src.plant.control import Phase, dead_zone
from jaxmon._src.plant.plan3d import null_project, pinv_solve
from jaxmon._src.plant.rfj import spd_solve


class ModelTerms3D(NamedTuple):
    """The nominal model at a measured (q, qd), shared by the controller and the observer.

    Attributes:
        M: [n, n] link inertia; h: [n] C(q, qd) qd + g(q); CTqd_minus_g: [n] C^T qd - g (eq. 6,
            from dM/dt = C + C^T: dM/dt qd - C qd - g).
        J: [6, n] the plate centre's geometric Jacobian (linear; angular), world frame;
        Jdot_qd: [6] dJ/dt qd.
        p: [3] plate centre; R: [3, 3] plate orientation; v, w: [3] its linear / angular
            velocity.
    """

    M: jax.Array
    h: jax.Array
    CTqd_minus_g: jax.Array
    J: jax.Array
    Jdot_qd: jax.Array
    p: jax.Array
    R: jax.Array
    v: jax.Array
    w: jax.Array


def model_terms_3d(robot: Robot, q: jax.Array, qd: jax.Array) -> ModelTerms3D:
    """:class:`ModelTerms3D` at (q, qd): M and dM/dt qd, J and dJ/dt qd by forward-mode
    derivatives along qd, C qd + g by Newton-Euler."""
    M, Mdot = jax.jvp(lambda x: mass_matrix_3d(robot, x), (q,), (qd,))
    h = inverse_dynamics_3d(robot, q, qd, jnp.zeros_like(q))
    J, Jdot = jax.jvp(lambda x: ee_jacobian(robot, x), (q,), (qd,))
    p, R = ee_pose(robot, q)
    V = J @ qd
    return ModelTerms3D(M, h, Mdot @ qd - h, J, Jdot @ qd, p, R, V[:3], V[3:])


def plate_axes(R: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(t1, t2, n_p) [3] each: the plate's length and width axes and its face's outer normal
    reversed (the surface's upward normal when the plate lies flat on it)."""
    return R[:, 0], R[:, 1], -R[:, 2]


def contact_wrench_3d(terms: ModelTerms3D, r: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(f_n, m_ext [3]): the normal force on the plate (positive: the surface pushes it away) and
    the moment about its centre of the least-squares wrench with J^T (f; m) = r."""
    F = spd_solve(terms.J @ terms.J.T, terms.J @ r)
    _, _, n_p = plate_axes(terms.R)
    return n_p @ F[:3], F[3:]


def lies_flat_3d(f_n: jax.Array, m: jax.Array, R: jax.Array, half_size: tuple, rho,
                 f_min) -> jax.Array:
    """The plate lies flat (every corner loaded): the normal force exceeds ``f_min`` and the
    centre of pressure lies within ``rho`` of the half-size along both of the plate's axes
    (``half_size`` = (L/2, W/2)); the planar ``control.lies_flat`` along each axis."""
    t1, t2, _ = plate_axes(R)
    L2, W2 = half_size
    return (f_n > f_min) & (jnp.abs(t2 @ m) < rho * L2 * f_n) & (jnp.abs(t1 @ m) < rho * W2 * f_n)


def impedance_3d(
    ctl: Control,
    terms: ModelTerms3D,
    phase: jax.Array,
    ante: tuple,
    post: tuple,
    R_ante: jax.Array,
    R_post: jax.Array,
    wrench: tuple[jax.Array, jax.Array],
    B_theta: jax.Array,
    half_size: tuple,
    posture: tuple[jax.Array, jax.Array],
    q: jax.Array,
    qd: jax.Array,
) -> jax.Array:
    """tau_cmd [n] of the 6-D reference-spreading controller in mode ``phase`` (module docstring).

    Args:
        ctl: ``params.control`` (the planar controller's constants, plus K_null, D_null).
        terms: the nominal model at the measured (q, qd) (:func:`model_terms_3d`).
        phase: the controller mode (``control.Phase``).
        ante, post: (x, v, a) [6] each in X = (p, theta), the references at t_k (``post``
            re-anchored); only their rates and accelerations' angular parts are used for the
            orientation, whose poses come as ``R_ante``, ``R_post`` [3, 3].
        wrench: (f_n, m_ext [3]) from :func:`contact_wrench_3d`.
        B_theta: [n] the apparent motor inertia added to M in the feedforward.
        half_size: (L/2, W/2) of the plate [m].
        posture: (q_n, qd_n) [n] each, the null-space posture reference.
        q, qd: [n] the measured joint state.
    """
    f_n, m_ext = wrench
    K_x, D_x = ctl.K_x, ctl.D_x
    Kp = jnp.stack([K_x[0], K_x[0], K_x[1]])
    Dp = jnp.stack([D_x[0], D_x[0], D_x[1]])
    K_R, D_R = K_x[2], D_x[2]
    xa, va, aa = ante
    xp, vp, ap = post
    p, v, w = terms.p, terms.v, terms.w
    t1, t2, n_p = plate_axes(terms.R)
    P = jnp.eye(3, dtype=p.dtype) - jnp.outer(n_p, n_p)
    e_Ra = so3.log(R_ante @ terms.R.T)
    e_Rp = so3.log(R_post @ terms.R.T)
    # ANTE: the full 6-D impedance
    f_ante = Kp * (xa[:3] - p) + Dp * (va[:3] - v)
    # D_R about the plate's two in-plane axes, D_yaw about its normal (the light yaw: its own
    # sampled-damping bound, models/closed_loop.toml)
    w_a = va[3:] - w
    m_ante = K_R * e_Ra + D_R * w_a + (ctl.D_yaw - D_R) * n_p * (n_p @ w_a)
    # the yaw about the plate's normal follows the post-impact reference in both contact modes
    m_yaw = n_p * (n_p @ (K_R * e_Rp + ctl.D_yaw * (vp[3:] - w)))
    # INTERIM
    e_t = Kp * (xp[:3] - p) + Dp * (vp[:3] - v)
    e_int = Kp * (xa[:3] - p) + ctl.D_int * (va[:3] - v)
    f_int = ctl.interim_tangential * (P @ e_t) + n_p * (n_p @ e_int)
    m_int = m_yaw + sum(e * (ctl.k_m * (e @ m_ext) - ctl.D_phi_free * (e @ w)) for e in (t1, t2))
    # POST
    e_post = Kp * (xp[:3] - p) + ctl.D_t_post * (vp[:3] - v)
    f_post = P @ e_post + n_p * (-ctl.f_press - D_x[1] * (n_p @ v))
    fn_pos = jnp.maximum(f_n, 0.0)
    m_post = m_yaw
    for e, half in ((t1, half_size[1]), (t2, half_size[0])):
        m_post = m_post + e * (
            ctl.k_m_post * dead_zone(e @ m_ext, ctl.rho_post * half * fn_pos)
            - ctl.D_phi_post * (e @ w))
    is_post = phase == Phase.POST
    is_int = phase == Phase.INTERIM
    F = jnp.where(is_post, jnp.concatenate([f_post, m_post]),
                  jnp.where(is_int, jnp.concatenate([f_int, m_int]),
                            jnp.concatenate([f_ante, m_ante])))
    a_ref = jnp.where(phase == Phase.ANTE, aa, ap)
    J = terms.J
    qdd_ref = pinv_solve(J, a_ref - terms.Jdot_qd)
    ff = terms.M @ qdd_ref + B_theta * qdd_ref  # M_r = M + diag(B_theta)
    q_n, qd_n = posture
    tau_n = ctl.K_null * (q_n - q) + ctl.D_null * (qd_n - qd)
    tau_null = null_project(J, tau_n)  # (I - J^+ J) tau_n
    return J.T @ F + ff + terms.h + tau_null


__all__ = [
    "ModelTerms3D", "contact_wrench_3d", "impedance_3d", "lies_flat_3d", "model_terms_3d",
    "plate_axes",
]
