"""The impact classifier: eq. (10)-(12), (17)-(18) and Algorithm 1, as a pure init / step pair.

The equations are :mod:`jaxmon._src.monitor.algorithm1`'s (shared with the margin and the tuner);
this module is Algorithm 1's online state machine over them.

Exactly this reading of the paper, over e_vel = qd - qd_d (eq. 14):

Start: Impact = YetUnknown, InstImpact = YetUnknown, PostImpact = Off, m = 1. At each step k,
with dt = t_k - t_{k-1} (at k = 0 nothing below uses dt: no impact, lb = ub = e_vel, Post Off):

1. if k is an impact time (eq. 9): m = 1; record t_j = t_k and q(t_j); if (10)
   |t_j - t_d| <= zeta, (11) ||q(t_j) - q_d||_2 <= epsilon and (12) |t_j - t_{j-1}| <= iota
   (consecutive impacts) hold for ALL impacts recorded so far, then Inst = Expected,
   Post = YetUnknown, else Inst = Unexpected, Post = Unexpected; lb_k = ub_k = e_vel,k.
   Otherwise (k >= 1) lb_k, ub_k by eq. (15)-(16) with window m (samples max(0, k - m) .. k)
   from lb_{k-1}, ub_{k-1}; at k = 0, lb_0 = ub_0 = e_vel,0.
2. if Post = YetUnknown: if NOT(17) [for all joints i lb_k,i - e_m,i <= 0 <= ub_k,i + e_m,i;
   e_m is one number for every joint or one per joint] and (18)
   [t_k >= m_c dt + t_j] then Post = Unexpected; else if t_k - t_j > xi then Post = Expected.
3. if Post is neither YetUnknown nor Off and t_k - t_j > xi: Impact = Expected if Inst and Post
   are both Expected, else Unexpected.
4. if m < m_max: m = m + 1.

The window thus reaches one sample before a reset at the step after an impact (m = 2 there), as
eq. (15) with Algorithm 1's m says.

Beyond the paper (documented behaviour inside jit):

- Non-finite samples: ``nan_seen`` becomes (and stays) True at the first step whose t, q, e_vel
  (or, in the monitor, r) holds a NaN or inf; from that step on Impact, Inst and Post are forced to
  Unexpected, so a NaN sample never yields Expected.
- Run-time checks of a traced tuning / time grid: ``invalid`` becomes (and stays) True if
  t_k <= t_{k-1}, a dt >= 1, m_max < 1, m_c < 0 or m_max > max_window (the shift register's
  capacity); it forces Unexpected the same way.
- ``margin17``: the smallest (17) slack over the impact windows [rad/s], the minimum over the
  steps where Post was YetUnknown at step 2 and (18) held, of min over joints of
  min(ub_k + e_m, e_m - lb_k); +inf if (17) was never evaluated so (with e_m,i for a per-joint
  e_m). margin17 < 0 iff some such step made Post Unexpected through (17), in ANY impact's
  window: a later impact restarts Post, so an Expected verdict may follow a negative margin17.
  The signed verdict margin (>= 0 iff Expected) is :func:`jaxmon.margin_parts`' ``mu``.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src.monitor.algorithm1 import (
    bad_step,
    bad_tuning,
    dev10,
    dev11,
    dev12,
    holds17,
    holds18,
    sides17,
    timed_out,
)
from jaxmon._src.monitor.envelope import EnvelopeState, envelope_init, envelope_step
from jaxmon._src.monitor.tuning import Tuning


class Mode(enum.IntEnum):
    """Classification codes of Algorithm 1 (int32 inside jit)."""

    YetUnknown = 0
    Expected = 1
    Unexpected = 2
    Off = 3


_YET, _EXP, _UNEXP, _OFF = (int(Mode.YetUnknown), int(Mode.Expected), int(Mode.Unexpected),
                            int(Mode.Off))


class ClassifierState(NamedTuple):
    """Algorithm 1's memory.

    Attributes:
        env: envelope filter state (shift register of e_vel, lb_{k-1}, ub_{k-1}).
        m: () int32, window length to use at the next step.
        impact, inst, post: () int32 :class:`Mode` codes after the previous step.
        t_j: () time of the last detected impact (0 before any).
        n_impacts: () int32, impacts detected so far.
        all_ok: () bool, (10)-(12) held at every impact so far.
        first_impact_t: () time of the first impact (nan before any).
        margin17: () running smallest (17) slack [rad/s] (+inf before any evaluation).
        nan_seen: () bool, a non-finite sample was seen (sticky).
        invalid: () bool, a run-time check failed (sticky), see the module docstring.
    """

    env: EnvelopeState
    m: jax.Array
    impact: jax.Array
    inst: jax.Array
    post: jax.Array
    t_j: jax.Array
    n_impacts: jax.Array
    all_ok: jax.Array
    first_impact_t: jax.Array
    margin17: jax.Array
    nan_seen: jax.Array
    invalid: jax.Array


class ClassifierOutput(NamedTuple):
    """One step's output.

    Attributes:
        impact, inst, post: () int32 :class:`Mode` codes at step k.
        lb, ub: [n] envelope of e_vel at step k.
    """

    impact: jax.Array
    inst: jax.Array
    post: jax.Array
    lb: jax.Array
    ub: jax.Array


def classifier_init(n: int, max_window: int, dtype: jnp.dtype | None = None) -> ClassifierState:
    """Algorithm 1's initialisation for ``n`` joints; ``max_window`` >= every m_max used."""
    dtype = dtype or jnp.zeros(()).dtype
    i32 = lambda v: jnp.asarray(v, jnp.int32)
    f = lambda v: jnp.asarray(v, dtype)
    no = jnp.zeros((), bool)
    return ClassifierState(
        env=envelope_init(n, max_window, dtype),
        m=i32(1),
        impact=i32(_YET),
        inst=i32(_YET),
        post=i32(_OFF),
        t_j=f(0.0),
        n_impacts=i32(0),
        all_ok=jnp.ones((), bool),
        first_impact_t=f(jnp.nan),
        margin17=f(jnp.inf),
        nan_seen=no,
        invalid=no,
    )


def classifier_step(
    tuning: Tuning,
    t_d: jax.Array,
    q_d: jax.Array,
    state: ClassifierState,
    t: jax.Array,
    dt: jax.Array,
    is_impact: jax.Array,
    q: jax.Array,
    e_vel: jax.Array,
    sample_ok: jax.Array = True,
) -> tuple[ClassifierState, ClassifierOutput]:
    """One step of Algorithm 1 (see the module docstring for the exact rules).

    Args:
        tuning: one (unbatched) :class:`Tuning` (e_m a scalar or [n]).
        t_d: desired impact time (scalar); q_d: [n] desired impact configuration.
        state: the previous :class:`ClassifierState`.
        t: t_k; dt: t_k - t_{k-1} (ignored at k = 0).
        is_impact: () bool, k is an impact time (eq. 9, from the detector).
        q: [n] q(t_k); e_vel: [n] qd_k - qd_d,k (eq. 14).
        sample_ok: () bool, False if another input of this sample (e.g. r) was non-finite.

    Returns:
        (new state, :class:`ClassifierOutput`).
    """
    s = state
    W = s.env.buf.shape[0]
    first = s.env.k == 0
    imp = jnp.asarray(is_impact, bool) & ~first

    # Step 1: impact time -> reset and instantaneous classification, eq. (10)-(12).
    ok10 = dev10(t, t_d) <= tuning.zeta
    ok11 = dev11(q, q_d) <= tuning.epsilon
    ok12 = (s.n_impacts == 0) | (dev12(t, s.t_j) <= tuning.iota)
    all_ok = jnp.where(imp, s.all_ok & ok10 & ok11 & ok12, s.all_ok)
    m = jnp.where(imp, 1, s.m).astype(jnp.int32)
    inst = jnp.where(imp, jnp.where(all_ok, _EXP, _UNEXP), s.inst).astype(jnp.int32)
    post = jnp.where(imp, jnp.where(all_ok, _YET, _UNEXP), s.post).astype(jnp.int32)
    first_impact_t = jnp.where(imp & (s.n_impacts == 0), t, s.first_impact_t)
    t_j = jnp.where(imp, t, s.t_j)
    n_impacts = s.n_impacts + imp.astype(jnp.int32)
    env, (lb, ub) = envelope_step(s.env, e_vel, m, tuning.a, dt, reset=imp)  # eq. (15)-(16)

    # Step 2: time-window classification, eq. (17)-(18).
    e_m = tuning.e_m  # () or [n]: broadcasts against lb, ub
    yet = post == _YET
    ok17 = holds17(lb, ub, e_m)  # eq. (17)
    c18 = holds18(t, t_j, tuning.m_c, dt)  # eq. (18)
    timeout = timed_out(t, t_j, tuning.xi)
    slack17 = jnp.min(jnp.minimum(*sides17(lb, ub, e_m)))
    margin17 = jnp.where(yet & c18, jnp.minimum(s.margin17, slack17), s.margin17)
    post = jnp.where(
        yet, jnp.where(~ok17 & c18, _UNEXP, jnp.where(timeout, _EXP, post)), post
    ).astype(jnp.int32)

    # Step 3: final verdict once t_k - t_j > xi.
    final = (post != _YET) & (post != _OFF) & timeout
    both = (inst == _EXP) & (post == _EXP)
    impact = jnp.where(final, jnp.where(both, _EXP, _UNEXP), s.impact).astype(jnp.int32)

    # Step 4: grow the window.
    m_next = jnp.where(m < tuning.m_max, m + 1, m).astype(jnp.int32)

    # Beyond the paper: non-finite samples and failed run-time checks force Unexpected.
    finite = (
        jnp.isfinite(t) & jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(e_vel))
        & jnp.asarray(sample_ok, bool)
    )
    nan_seen = s.nan_seen | ~finite
    invalid = (s.invalid | (~first & bad_step(dt, tuning.a))
               | bad_tuning(tuning.m_max, tuning.m_c, W))
    bad = nan_seen | invalid
    impact = jnp.where(bad, _UNEXP, impact).astype(jnp.int32)
    inst = jnp.where(bad, _UNEXP, inst).astype(jnp.int32)
    post = jnp.where(bad, _UNEXP, post).astype(jnp.int32)

    new = ClassifierState(
        env=env, m=m_next, impact=impact, inst=inst, post=post, t_j=t_j, n_impacts=n_impacts,
        all_ok=all_ok, first_impact_t=first_impact_t, margin17=margin17, nan_seen=nan_seen,
        invalid=invalid,
    )
    return new, ClassifierOutput(impact, inst, post, lb, ub)
