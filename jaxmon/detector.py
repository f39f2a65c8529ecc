"""Impact detector on the residual's numerical derivative, eq. (8)-(9).

Exactly this reading of the paper (issue 3):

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


def detector_step(
    state: DetectorState, t: jax.Array, r: jax.Array, r_b: jax.Array
) -> tuple[DetectorState, DetectorOutput]:
    """Feed sample (t_k, r_k); r_b is a scalar or [n] threshold on |dr| (eq. 9)."""
    started = state.started
    dt = jnp.where(started, t - state.t_prev, jnp.ones_like(t))
    dr = jnp.where(started, (r - state.r_prev) / dt, jnp.zeros_like(r))  # eq. (8); dr_0 = 0
    r_b = jnp.broadcast_to(jnp.asarray(r_b, dr.dtype), dr.shape)
    edge = (jnp.abs(dr) >= r_b) & (jnp.abs(state.dr_prev) < r_b)  # eq. (9)
    impact = started & jnp.any(edge)
    new = DetectorState(r, dr, jnp.asarray(t, state.t_prev.dtype), jnp.ones((), bool))
    return new, DetectorOutput(impact, dr, dt)
