"""Frictionless Hunt-Crossley contact of the plate's corners with an inclined plane.

Normal force of corner i with penetration delta_i = -(p_i - P_s) . n and its rate ddelta_i:

    F_i = k_c * s_i^(3/2) * max(0, 1 + c_hc * ddelta_i),
    s_i = delta0 * log(1 + exp(delta_i / delta0)).

For delta >> delta0 this is the Hunt-Crossley law k_c delta^(3/2) (1 + c_hc ddelta); the softplus
s extends it smoothly and exponentially into the no-contact side (delta < 0), so that the force and
its gradients exist everywhere (the paper's "exponentially extended" Hunt-Crossley model [35],
[36] was not available to us: this is our own smooth extension). s^(3/2) is written with a safe
square root (double ``where``) so that reverse-mode gradients are finite when s underflows to 0.
The clamp max(0, .) removes the sticky (pulling) force of the damping term during fast separation.
Contact torques: tau_ext = sum_i J_i^T n F_i (eq. 1).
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
