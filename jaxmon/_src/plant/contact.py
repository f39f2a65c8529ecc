"""Hunt-Crossley contact of the plate's corners with an inclined plane, with Coulomb friction.

Normal force of corner i with penetration delta_i = -(p_i - P_s) . n and its rate ddelta_i:

    F_i = k_c * s_i^(3/2) * max(0, 1 + c_hc * ddelta_i),
    s_i = delta0 * log(1 + exp(delta_i / delta0)).

For delta >> delta0 this is the Hunt-Crossley law k_c delta^(3/2) (1 + c_hc ddelta); the softplus
s extends it smoothly and exponentially into the no-contact side (delta < 0), so that the force and
its gradients exist everywhere (the paper's "exponentially extended" Hunt-Crossley model [35],
[36] was not available to us: this is our own smooth extension). s^(3/2) is written with a safe
square root (double ``where``) so that reverse-mode gradients are finite when s underflows to 0.
The clamp max(0, .) removes the sticky (pulling) force of the damping term during fast separation.

Friction, tangential force of corner i with tangential speed v_t,i (regularised Coulomb):

    F_t,i = -mu F_i v_t,i / sqrt(v_t,i^2 + v_s^2).

|F_t| <= mu F_i always, -> mu F_i against the slip for |v_t| >> v_s, and a viscous
-(mu F_i / v_s) v_t near v_t = 0: the law is smooth (every derivative exists, needed for the
margin's gradients), has no stick state to switch, and a sticking corner creeps at a speed of
order v_s instead of staying put. Its stiffest part is the viscous slope mu F / v_s, which the
explicit plant step must resolve: ``models/closed_loop.toml [contact]`` says where v_s comes from
and which step it needs. With mu = 0 the force is exactly 0 and the plant the frictionless one.

Contact torques: tau_ext = sum_i J_N,i^T F_i + J_T,i^T F_t,i (eq. 1), J_N,i = n^T J_i,
J_T,i = t^T J_i with the in-plane tangent t.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def softplus_gap(delta: jax.Array, delta0: float) -> jax.Array:
    """s = delta0 log(1 + exp(delta / delta0)) (numerically stable)."""
    return delta0 * jnp.logaddexp(0.0, delta / delta0)


def pow15(s: jax.Array) -> jax.Array:
    """s^(3/2) for s >= 0 with finite gradients at s = 0 (safe sqrt)."""
    pos = s > 0
    s_safe = jnp.where(pos, s, 1.0)
    return jnp.where(pos, s_safe * jnp.sqrt(s_safe), 0.0)


def hunt_crossley(delta: jax.Array, ddelta: jax.Array, k_c, c_hc, delta0: float) -> jax.Array:
    """Normal force (>= 0) for penetration ``delta`` and penetration rate ``ddelta``."""
    return k_c * pow15(softplus_gap(delta, delta0)) * jnp.maximum(0.0, 1.0 + c_hc * ddelta)


def surface_normal_xz(beta: jax.Array) -> jax.Array:
    """Unit normal (x, z) of the plane of inclination ``beta`` (rad), pointing up."""
    return jnp.stack([-jnp.sin(beta), jnp.cos(beta)])


def friction(v_t: jax.Array, f_n: jax.Array, mu, v_stick) -> jax.Array:
    """Regularised Coulomb friction F_t = -mu f_n v_t / sqrt(v_t^2 + v_stick^2) [N].

    Args:
        v_t: tangential speed of the contact point [m/s].
        f_n: its normal force (>= 0) [N].
        mu: friction coefficient; v_stick: regularisation speed (> 0) [m/s].
    """
    return -mu * f_n * v_t * jax.lax.rsqrt(v_t * v_t + v_stick * v_stick)
