"""Floating-point helpers shared by the monitor's JAX code (no physics here).

- :func:`rounded`: keeps XLA from contracting ``a * b + c`` into a fused multiply-add, so that
  the JAX monitor stays bit-identical to the NumPy reference (:mod:`jaxmon.reference`);
- :func:`safe_norm`: a 2-norm whose gradient is finite at 0 (optax's ``safe_norm``);
- :func:`sin_cos`: sin and cos of float64 angles from one range reduction and two polynomials,
  in vectorisable operations (XLA on CPU calls the C library's scalar ``sin`` / ``cos`` once
  per element, a large share of a sweep block's run time; docs/speed.md).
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


# Cody-Waite range reduction by pi/2 (three parts of pi/2, so that x - k pi/2 is exact to
# ~1e-25 for the |k| < 2^20 of any angle here) and the minimax polynomials of sin and cos on
# [-pi/4, pi/4] of Sun Microsystems' fdlibm (k_sin.c, k_cos.c; error < 2^-58 relative).
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # next 33 bits
_PIO2_3 = 2.02226624879595063154e-21  # the rest
_TWO_OVER_PI = 6.36619772367581382433e-01
_S = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
      2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_C = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
      -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)


def _horner(z, coeffs):
    acc = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        acc = c + z * acc
    return acc


@jax.custom_jvp
def sin_cos(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(sin x, cos x) of a float64 ``x`` with |x| < 1e6, to within 2 ulp of NumPy's (tested).

    One range reduction x = k pi/2 + r, |r| <= pi/4, the fdlibm polynomials of sin r and cos r
    and the quadrant k mod 4 by selects: every operation vectorises. The derivative is the
    exact pair (cos x, -sin x) of the same values (``jax.custom_jvp``). Other dtypes use
    ``jnp.sin`` / ``jnp.cos`` (the polynomials are float64's).
    """
    if x.dtype != jnp.float64:
        return jnp.sin(x), jnp.cos(x)
    k = jnp.round(x * _TWO_OVER_PI)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    s = r + r * z * _horner(z, _S)
    c = 1.0 - 0.5 * z + z * z * _horner(z, _C)
    n = k.astype(jnp.int32) & 3
    sin = jnp.where(n == 0, s, jnp.where(n == 1, c, jnp.where(n == 2, -s, -c)))
    cos = jnp.where(n == 0, c, jnp.where(n == 1, -s, jnp.where(n == 2, -c, s)))
    return sin, cos


@sin_cos.defjvp
def _sin_cos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sin_cos(x)
    return (s, c), (c * dx, -s * dx)


__all__ = ["rounded", "safe_norm", "sin_cos"]
