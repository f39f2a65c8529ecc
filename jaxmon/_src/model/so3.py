"""Rotations as rotation vectors: the exponential and logarithm of SO(3), safe at zero.

The 3-D controller's orientation error and the 6-D references use these: a rotation vector
theta (axis times angle, rad) and its matrix exp(hat(theta)) (Rodrigues' formula),

    exp(theta) = I + sin(a) / a hat(theta) + (1 - cos a) / a^2 hat(theta)^2,   a = |theta|,

and the inverse, the rotation vector of R for angles below pi,

    log(R) = a / sin(a) vee(R),   a = atan2(|vee(R)|, (tr R - 1) / 2),

with vee(R) the vector of R's skew part (R - R^T) / 2.

Both are written with a second-order series near a = 0 so values and gradients stay finite
there (the reference orientation equals the plate's at rest, the common case).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

#: below this angle [rad] the series replace the ratios (their error is O(a^4) ~ 1e-16 there)
SMALL = 1e-4


def hat(v: jax.Array) -> jax.Array:
    """The skew matrix [3, 3] with hat(v) w = v x w."""
    z = jnp.zeros_like(v[0])
    return jnp.stack([
        jnp.stack([z, -v[2], v[1]]),
        jnp.stack([v[2], z, -v[0]]),
        jnp.stack([-v[1], v[0], z]),
    ])  # fmt: skip


def vee(S: jax.Array) -> jax.Array:
    """The vector [3] of the skew part of S: vee(hat(v)) = v."""
    return 0.5 * jnp.stack([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def exp(theta: jax.Array) -> jax.Array:
    """The rotation matrix [3, 3] of the rotation vector ``theta`` [3] (rad)."""
    a2 = theta @ theta
    small = a2 < SMALL * SMALL
    a = jnp.sqrt(jnp.where(small, 1.0, a2))
    s = jnp.where(small, 1.0 - a2 / 6.0, jnp.sin(a) / a)
    c = jnp.where(small, 0.5 - a2 / 24.0, (1.0 - jnp.cos(a)) / jnp.where(small, 1.0, a2))
    K = hat(theta)
    return jnp.eye(3, dtype=theta.dtype) + s * K + c * (K @ K)


def log(R: jax.Array) -> jax.Array:
    """The rotation vector [3] (rad) of the rotation matrix ``R`` (angle below pi)."""
    v = vee(R)  # sin(a) axis
    s2 = v @ v
    c = 0.5 * (jnp.trace(R) - 1.0)
    small = s2 < SMALL * SMALL
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    a = jnp.arctan2(s, c)
    ratio = jnp.where(small, 1.0 + s2 / 6.0, a / s)
    return ratio * v


__all__ = ["exp", "hat", "log", "vee"]
