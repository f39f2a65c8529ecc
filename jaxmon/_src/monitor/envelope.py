"""Causal signal envelope filter, eq. (15)-(16).

For a signal x_k in R^n, window m and decay rate a (this reading of the paper):

- lb_0 = ub_0 = x_0;
- for k >= 1: x_min,k / x_max,k = element-wise min / max over the samples
  max(0, k - m) .. k (m + 1 samples, eq. 15), then (eq. 16)
  lb_k = min(x_min,k, (1 - a dt) lb_{k-1} + a dt x_min,k),
  ub_k = max(x_max,k, (1 - a dt) ub_{k-1} + a dt x_max,k), dt = t_k - t_{k-1}.

The window length m may be traced (it changes every step in Algorithm 1 and may come from a
vmapped tuning), so the last samples live in a shift register of STATIC capacity
``max_window + 1`` (newest first) and the window is a mask over it; m must not exceed ``max_window``
(:func:`envelope_step` clips it, and :func:`jaxmon.run_monitor` reports that as ``invalid``).

The equations themselves live in :mod:`jaxmon._src.monitor.algorithm1` (shared with the margin and
the tuner); this module is their online stage: the shift register and the init / step pair.
"""

from __future__ import annotations

import operator
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from jaxmon._src.monitor.algorithm1 import decay_weights, envelope_update, oldest_age, window_bounds


class EnvelopeState(NamedTuple):
    """State of the envelope filter.

    Attributes:
        buf: [W, n] the last W = max_window + 1 samples, newest first (slot a holds sample
            k - 1 - a; slots before sample 0 hold zeros and are never read).
        k: () int, index of the next sample.
        lb, ub: [n] lower / upper envelope at the previous sample.
    """

    buf: jax.Array
    k: jax.Array
    lb: jax.Array
    ub: jax.Array


def envelope_init(n: int, max_window: int, dtype: jnp.dtype | None = None) -> EnvelopeState:
    """Empty envelope for ``n`` channels and windows up to ``max_window`` (a Python int >= 0)."""
    try:
        ok = not isinstance(max_window, bool) and operator.index(max_window) >= 0
    except TypeError:
        ok = False
    if not ok:
        raise ValueError(f"max_window = {max_window!r}: must be a Python int >= 0")
    max_window = operator.index(max_window)
    dtype = dtype or jnp.zeros(()).dtype
    z = jnp.zeros((n,), dtype)
    return EnvelopeState(jnp.zeros((max_window + 1, n), dtype), jnp.zeros((), jnp.int32), z, z)


def envelope_window_minmax(state: EnvelopeState, x: jax.Array, m: jax.Array):
    """Push x_k into the shift register; return (buffer state, x_min,k, x_max,k) of eq. (15)."""
    W = state.buf.shape[0]
    k = state.k
    # shift register: slot a holds sample k - a (a static shift, no index: under vmap a
    # dynamic slot k mod W becomes a scatter, ~2x the cost of the whole monitor step on CPU)
    buf = jnp.concatenate([x[None], state.buf[:-1]])
    age = jnp.arange(W)
    mask = (age <= oldest_age(m, k, W))[:, None]  # samples max(0, k - m) .. k
    x_min, x_max = window_bounds(buf, mask, 0)  # eq. (15)
    return state._replace(buf=buf, k=k + 1), x_min, x_max


def envelope_step(
    state: EnvelopeState,
    x: jax.Array,
    m: jax.Array,
    a: jax.Array,
    dt: jax.Array,
    reset: jax.Array = False,
) -> tuple[EnvelopeState, tuple[jax.Array, jax.Array]]:
    """Feed x_k with window m (clipped to max_window), decay a and dt = t_k - t_{k-1}.

    At k = 0, or where ``reset`` (Algorithm 1 at an impact), lb_k = ub_k = x_k; otherwise eq.
    (15)-(16) from lb_{k-1}, ub_{k-1}. The buffer always records x_k (a window after a reset may
    reach back before it, exactly as eq. 15 with window m says).

    Returns:
        (new state, (lb_k, ub_k)).
    """
    first = state.k == 0
    state, x_min, x_max = envelope_window_minmax(state, x, m)
    w, adt = decay_weights(a, dt)
    lb, ub = envelope_update(state.lb, state.ub, x, x_min, x_max, w, adt, first | reset)  # (16)
    return state._replace(lb=lb, ub=ub), (lb, ub)


def envelope(
    x: jax.Array, window: int, decay: float | jax.Array, dt: float | jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Causal envelope of ``x`` [T, n] (eq. 15-16) with a fixed window (a Python int >= 0).

    Args:
        x: [T, n] (or [T]) signal.
        window: m, the window covers samples max(0, k - m) .. k.
        decay: a [1/s] of eq. (16).
        dt: sampling time [s], a scalar or [T] (dt[k] = t_k - t_{k-1}; dt[0] unused).

    Returns:
        (lb, ub), each shaped like ``x``.
    """
    x = jnp.asarray(x)
    if x.ndim not in (1, 2):
        raise ValueError(f"envelope: x must be [T, n] or [T], got shape {x.shape}")
    squeeze = x.ndim == 1
    if squeeze:
        x = x[:, None]
    T, n = x.shape
    dts = jnp.broadcast_to(jnp.asarray(dt, x.dtype), (T,))
    m = jnp.asarray(window, jnp.int32)

    def step(s, inp):
        xk, dk = inp
        return envelope_step(s, xk, m, decay, dk)

    _, (lb, ub) = lax.scan(step, envelope_init(n, window, x.dtype), (x, dts))
    if squeeze:
        lb, ub = lb[:, 0], ub[:, 0]
    return lb, ub
