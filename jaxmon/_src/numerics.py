"""Floating-point helpers shared by the monitor's JAX code (no physics here).

- :func:`rounded`: keeps XLA from contracting ``a * b + c`` into a fused multiply-add, so that
  the JAX monitor stays bit-identical to the NumPy reference (:mod:`jaxmon.reference`);
- :func:`safe_norm`: a 2-norm whose gradient is finite at 0 (optax's ``safe_norm``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def rounded(x: jax.Array) -> jax.Array:
    """``x`` rounded to its dtype before it is used further (the value is unchanged).

    XLA (measured on CPU) fuses ``a * b + c`` into a fused multiply-add (one rounding instead of
    two), which makes results differ from NumPy's ``a * b + c`` in the last bit; at the exact
    ties that a uniform time grid produces (t_k == m_c dt + t_j, eq. 18) that can flip a
    comparison against the NumPy reference. A data-dependent select keeps the product
    materialised (checked: bit-identical to NumPy on 1e5 random triples, inside scan and vmap).
    """
    return jnp.where(jnp.isnan(x), jnp.nan, x)


def safe_norm(x: jax.Array, axis: int = -1) -> jax.Array:
    """2-norm over ``axis`` with a finite gradient at 0."""
    sq = jnp.sum(x * x, axis=axis)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


__all__ = ["rounded", "safe_norm"]
