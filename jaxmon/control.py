"""Impact-aware task-space impedance control and the joint torque controller (Sec. III-A).

At 1 kHz, from the measured q, qd, tau_J:

    x = (x, z, phi) = FK(q),   xd = J(q) qd,
    ante phase:  F = K_x (x_a - x) + D_x (v_a - xd)
    post phase:  F = K_x (x_p - x) + D_x (v_p - xd)  in x and phi;   F_z = -f_press - D_z zd
                 (the z direction is force controlled: a constant force presses the plate on the
                 surface, along the planned normal, i.e. beta = 0),
    tau_cmd = J^T F + M_r(q) J^-1 (a_ref - Jdot qd) + C(q, qd) qd + g(q),
    M_r = M + B / (1 + k_T)   (the links' inertia plus the motors' as the torque loop shows them,
                               the same rigid-equivalent inertia as the impact map's),

switching from the ante- to the post-impact reference at the first detected impact (reference
spreading). The joint torque controller is a proportional torque feedback on the measured
spring torque,

    tau_act = tau_cmd + k_T (tau_cmd - tau_J),

which makes the motors' reflected inertia appear (1 + k_T) times smaller to the link side.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxmon import planar
from jaxmon.rfj import ModelTerms


def impedance(
    terms: ModelTerms,
    post: jax.Array,
    x_ref: jax.Array,
    v_ref: jax.Array,
    a_ref: jax.Array,
    K_x: jax.Array,
    D_x: jax.Array,
    f_press: float,
    B_theta: jax.Array | None = None,
) -> jax.Array:
    """tau_cmd [n] of the impact-aware impedance controller; ``post`` a bool (phase).

    ``terms`` (``jaxmon.rfj.model_terms``) holds the nominal model at the measured (q, qd): the
    task pose x, its rate, J, Jdot qd, M and C qd + g, shared with the momentum observer.
    ``B_theta`` [n]: the apparent motor inertia added to M in the feedforward.
    """
    F = K_x * (x_ref - terms.x) + D_x * (v_ref - terms.xd)
    F_post_z = -f_press - D_x[1] * terms.xd[1]
    F = jnp.where(post, F.at[1].set(F_post_z), F)
    qdd_ref = planar.solve3(terms.J, a_ref - terms.Jdot_qd)
    ff = terms.M @ qdd_ref
    if B_theta is not None:
        ff = ff + B_theta * qdd_ref  # M_r = M + diag(B_theta)
    return terms.J.T @ F + ff + terms.h


def torque_control(tau_cmd: jax.Array, tau_J: jax.Array, k_T: float) -> jax.Array:
    """tau_act = tau_cmd + k_T (tau_cmd - tau_J)."""
    return tau_cmd + k_T * (tau_cmd - tau_J)


__all__ = ["impedance", "torque_control"]
