"""Impact detector on the residual's numerical derivative, eq. (8)-(9).

Exactly this reading of the paper:

- dr_k = (r_k - r_{k-1}) / (t_k - t_{k-1}) for k >= 1 (eq. 8) and dr_0 = 0;
- step k >= 1 is an impact time iff for some joint i: |dr_{k,i}| >= r_b,i and
  |dr_{k-1,i}| < r_b,i (eq. 9; the "previous below threshold" rule makes one detection per
  rising edge). Step 0 is never an impact time.

NaN in r: every comparison with NaN is false, so a NaN residual never triggers (nor, at the next
step, re-arms) a detection; the monitor reports non-finite samples separately (``nan_seen``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class DetectorState(NamedTuple):
    """State of the detector between two samples.

    Attributes:
        r_prev: [n] previous residual r_{k-1}.
        dr_prev: [n] previous derivative dr_{k-1} (0 before the first step).
        t_prev: previous sample time t_{k-1} (scalar).
        started: False until the first sample (k = 0) has been seen.
    """

    r_prev: jax.Array
    dr_prev: jax.Array
    t_prev: jax.Array
    started: jax.Array


class DetectorOutput(NamedTuple):
    """One step's output.

    Attributes:
        impact: () bool, step k is an impact time (eq. 9).
        dr: [n] the derivative dr_k of eq. (8).
        dt: () t_k - t_{k-1} (undefined, 1.0, at k = 0, where nothing uses it).
    """

    impact: jax.Array
    dr: jax.Array
    dt: jax.Array


def detector_init(n: int, dtype: jnp.dtype | None = None) -> DetectorState:
    """Initial detector state for ``n`` joints (before sample k = 0)."""
    dtype = dtype or jnp.zeros(()).dtype
    z = jnp.zeros((n,), dtype)
    return DetectorState(z, z, jnp.zeros((), dtype), jnp.zeros((), bool))


# The formulas of eq. (8)-(9), written once: for one step (:func:`detector_step`) and, with a
# leading time axis, for a whole log (:func:`jaxmon._src.monitor.algorithm1.detect_log`).


def sample_period(t: jax.Array, t_prev: jax.Array, started: jax.Array) -> jax.Array:
    """dt_k = t_k - t_{k-1} where ``started`` (k >= 1), else 1 (k = 0, where nothing uses it)."""
    return jnp.where(started, t - t_prev, jnp.ones_like(t))


def derivative(r: jax.Array, r_prev: jax.Array, dt: jax.Array, started: jax.Array) -> jax.Array:
    """Eq. (8): dr_k = (r_k - r_{k-1}) / dt_k where ``started`` (k >= 1), dr_0 = 0."""
    return jnp.where(started, (r - r_prev) / dt, jnp.zeros_like(r))


def rising_edge(dr: jax.Array, dr_prev: jax.Array, r_b: jax.Array) -> jax.Array:
    """Eq. (9) per joint: |dr_k,i| >= r_b,i and |dr_{k-1},i| < r_b,i (r_b as the caller casts
    it)."""
    return (jnp.abs(dr) >= r_b) & (jnp.abs(dr_prev) < r_b)


def detector_step(
    state: DetectorState, t: jax.Array, r: jax.Array, r_b: jax.Array
) -> tuple[DetectorState, DetectorOutput]:
    """Feed sample (t_k, r_k); r_b is a scalar or [n] threshold on |dr| (eq. 9)."""
    started = state.started
    dt = sample_period(t, state.t_prev, started)
    dr = derivative(r, state.r_prev, dt, started)  # eq. (8); dr_0 = 0
    r_b = jnp.broadcast_to(jnp.asarray(r_b, dr.dtype), dr.shape)
    edge = rising_edge(dr, state.dr_prev, r_b)  # eq. (9)
    impact = started & jnp.any(edge)
    new = DetectorState(r, dr, jnp.asarray(t, state.t_prev.dtype), jnp.ones((), bool))
    return new, DetectorOutput(impact, dr, dt)
