"""Algorithm 1 and its envelope filter, eq. (8)-(18), written once for the whole package.

Three users read the same equations:

- the online monitor, one sample at a time (:func:`jaxmon.envelope_step`,
  :func:`jaxmon.classifier_step`, composed by :func:`jaxmon.run_monitor`);
- the signed verdict margin of a whole log, exact or smooth (:mod:`jaxmon._src.analysis.margin`);
- the tuner's per-log thresholds for many structural tunings at once
  (:mod:`jaxmon._src.analysis.tune`).

Each equation is one function here, and every min / max that Algorithm 1 takes goes through a
:class:`Reading`: :data:`EXACT` (``jnp.minimum`` / ``jnp.maximum``, Algorithm 1 itself) or
``Reading(T)``, the smooth min / max at temperature T > 0 (the differentiable margin). The exact
reading performs the very floating-point operations of the online classifier, which is what
makes the margin's sign at T = 0 the classifier's verdict and the tuner's thresholds exact.

What is not one formulation, and why:

- The window min / max of eq. (15) is one function, :func:`window_bounds`, over a window axis;
  the windows it is given come in three shapes. Online, only the last ``max_window + 1``
  samples exist (a shift register, :func:`jaxmon._src.monitor.envelope.envelope_window_minmax`);
  over a whole log the margin takes every step's window from the log (:func:`window_bounds_log`, [T,
  W, n], read exactly or smoothly); the tuner needs the windows of MANY m_max at once and takes them
  from the running min / max over ages 0 .. L for every L (:func:`window_bounds_by_age`, computed
  once and indexed per m_max: O(W T n) instead of O(C_m W T n) memory; exact only, which is all the
  tuner needs).
- Algorithm 1's bookkeeping (which impact is the last one, which steps are in its window) is a
  state machine online (:func:`jaxmon.classifier_step`) and closed-form masks over a whole log
  (:func:`detect_log`, :func:`last_decided`); both evaluate (10)-(12), (17), (18) and the xi
  timeout with the functions below. The whole-log masks are checked against the online
  classifier by the margin's and the tuner's tests (the verdict's sign, the thresholds' flips).
- The detector (eq. 8-9) is :mod:`jaxmon._src.monitor.detector`'s formulas, applied one step at a
  time online and over a leading time axis here (:func:`detect_log`).

Bit-level: products that feed a sum are passed through :func:`jaxmon._src.numerics.rounded`, which
keeps XLA from contracting them into fused multiply-adds (the NumPy reference rounds twice).
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from jaxmon._src.monitor.detector import derivative, rising_edge, sample_period
from jaxmon._src.numerics import rounded, safe_norm

# ------------------------------------------------------------------------------------------
# the two readings of min / max
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Reading:
    """How Algorithm 1's min / max are taken: exactly (temperature 0) or smoothly (T > 0).

    ``softmin_T(x) = -T log sum exp(-x / T)``, a lower bound of min within T log N that tends to
    it as T -> 0 (softmax its mirror). The temperature may be an array that broadcasts against
    the reduced values (the envelope's per-joint ``T * e_s,i``).

    Attributes:
        temperature: 0 (a Python number: the exact reading) or > 0 (a number or a traced array).
    """

    temperature: float | jax.Array = 0.0

    @property
    def exact(self) -> bool:
        """True for the exact reading (temperature a Python number equal to 0)."""
        T = self.temperature
        return isinstance(T, numbers.Number) and T == 0

    def min(self, x: jax.Array, axis=None, where: jax.Array | None = None) -> jax.Array:
        """min of ``x`` over ``axis``; entries with ``where`` False, +inf or NaN left out (+inf if
        none). Smooth: stabilised by the exact min, finite gradients also when nothing is left."""
        T = self.temperature
        if where is None:
            where = jnp.ones(x.shape, bool)
        where = jnp.broadcast_to(where, x.shape) & (x < jnp.inf)
        hard = jnp.min(jnp.where(where, x, jnp.inf), axis=axis)
        if self.exact:
            return hard
        any_ = jnp.any(where, axis=axis)
        m = lax.stop_gradient(jnp.where(any_, hard, 0.0))
        mk = jnp.expand_dims(m, axis) if axis is not None else m
        z = jnp.where(where, (x - mk) / T, 0.0)
        s = jnp.sum(jnp.where(where, jnp.exp(-z), 0.0), axis=axis)
        s = jnp.where(any_, s, 1.0)
        return jnp.where(any_, m - T * jnp.log(s), jnp.inf)

    def max(self, x: jax.Array, axis=None, where: jax.Array | None = None) -> jax.Array:
        """max, the mirror of :meth:`min` (-inf if no entry)."""
        return -self.min(-x, axis=axis, where=where)

    def min2(self, a: jax.Array, b: jax.Array) -> jax.Array:
        """Element-wise min of two arrays (smooth: of two finite arrays)."""
        if self.exact:
            return jnp.minimum(a, b)
        T = self.temperature
        return -T * jnp.logaddexp(-a / T, -b / T)

    def max2(self, a: jax.Array, b: jax.Array) -> jax.Array:
        """Element-wise max, the mirror of :meth:`min2`."""
        if self.exact:
            return jnp.maximum(a, b)
        return -self.min2(-a, -b)


#: Algorithm 1 as written: exact min / max.
EXACT = Reading(0.0)


# ------------------------------------------------------------------------------------------
# one function per equation (shapes: one step, or a leading time axis, or batched: broadcasts)
# ------------------------------------------------------------------------------------------


def dev10(t_j: jax.Array, t_d: jax.Array) -> jax.Array:
    """|t_j - t_d|: (10) holds iff it is <= zeta."""
    return jnp.abs(t_j - t_d)


def dev11(q_j: jax.Array, q_d: jax.Array) -> jax.Array:
    """||q(t_j) - q_d||_2 over the last axis: (11) holds iff it is <= epsilon."""
    return safe_norm(q_j - q_d)


def dev12(t_j: jax.Array, t_prev: jax.Array) -> jax.Array:
    """|t_j - t_{j-1}| (consecutive impacts): (12) holds iff it is <= iota."""
    return jnp.abs(t_j - t_prev)


def oldest_age(m: jax.Array, k: jax.Array, W: int) -> jax.Array:
    """The window of eq. (15) at step k covers ages 0 .. this (samples max(0, k - m) .. k), with
    m clipped to the capacity W - 1."""
    return jnp.minimum(jnp.clip(m, 0, W - 1), k)


def window_bounds(
    win: jax.Array, mask: jax.Array, axis: int, reading: Reading = EXACT
) -> tuple[jax.Array, jax.Array]:
    """(x_min,k, x_max,k) of eq. (15): min / max of ``win`` over ``axis`` where ``mask``.

    Exact: a masked ``jnp.min`` / ``jnp.max``, the online classifier's (whether a NaN in the
    window propagates is XLA's choice, which depends on the reduction's shape; the monitor
    flags such a sample as ``nan_seen`` and the margin as ``bad`` anyway). Smooth:
    :meth:`Reading.min` / :meth:`Reading.max` (NaN entries left out).
    """
    if reading.exact:
        return (jnp.min(jnp.where(mask, win, jnp.inf), axis=axis),
                jnp.max(jnp.where(mask, win, -jnp.inf), axis=axis))
    return reading.min(win, axis=axis, where=mask), reading.max(win, axis=axis, where=mask)


def decay_weights(a: jax.Array, dt: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(1 - a dt, a dt), the weights of eq. (16), each rounded (see the module docstring)."""
    adt = rounded(a * dt)
    return rounded(1 - adt), adt


def envelope_update(
    lb: jax.Array,
    ub: jax.Array,
    x: jax.Array,
    x_min: jax.Array,
    x_max: jax.Array,
    w: jax.Array,
    adt: jax.Array,
    fresh: jax.Array,
    reading: Reading = EXACT,
) -> tuple[jax.Array, jax.Array]:
    """(lb_k, ub_k) by eq. (16) from (lb_{k-1}, ub_{k-1}), or x_k where ``fresh`` (k = 0, impact).

    ``lb_k = min(x_min,k, (1 - a dt) lb_{k-1} + a dt x_min,k)``, ub_k its mirror with max;
    ``w, adt`` from :func:`decay_weights`.
    """
    lb = reading.min2(x_min, rounded(w * lb) + rounded(adt * x_min))  # eq. (16)
    ub = reading.max2(x_max, rounded(w * ub) + rounded(adt * x_max))
    return jnp.where(fresh, x, lb), jnp.where(fresh, x, ub)


def holds17(lb: jax.Array, ub: jax.Array, e_m: jax.Array) -> jax.Array:
    """(17) over the last axis (joints): lb_k,i - e_m,i <= 0 <= ub_k,i + e_m,i for every i."""
    return jnp.all(lb - e_m <= 0, axis=-1) & jnp.all(0 <= ub + e_m, axis=-1)


def sides17(lb: jax.Array, ub: jax.Array, e_m: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The slacks of (17)'s two sides per joint, ``(ub + e_m, e_m - lb)``: (17) holds iff all >=
    0."""
    return ub + e_m, e_m - lb


def need17(lb: jax.Array, ub: jax.Array) -> jax.Array:
    """``max(lb, -ub)`` per joint: (17) holds on joint i iff e_m,i >= it (the envelope does not
    depend on e_m)."""
    return jnp.maximum(lb, -ub)


def holds18(t: jax.Array, t_j: jax.Array, m_c: jax.Array, dt: jax.Array) -> jax.Array:
    """(18) t_k >= m_c dt + t_j, evaluated as written (m_c dt rounded, then added)."""
    return t >= rounded(m_c * dt) + t_j


def timed_out(t: jax.Array, t_j: jax.Array, xi: jax.Array) -> jax.Array:
    """t_k - t_j > xi: Algorithm 1 decides Post (step 2) and the verdict (step 3)."""
    return t - t_j > xi


def bad_step(dt: jax.Array, a: jax.Array) -> jax.Array:
    """Run-time check of a step (beyond the paper): dt <= 0 or a dt >= 1."""
    return (dt <= 0) | (a * dt >= 1)


def bad_tuning(m_max: jax.Array, m_c: jax.Array, W: int) -> jax.Array:
    """Run-time check of a (traced) tuning: m_max < 1, m_c < 0 or m_max > W - 1 (the capacity)."""
    return (m_max < 1) | (m_c < 0) | (m_max > W - 1)


# ------------------------------------------------------------------------------------------
# a whole log at once (the margin's and the tuner's closed forms of Algorithm 1's bookkeeping)
# ------------------------------------------------------------------------------------------


def _shift(x: jax.Array, fill) -> jax.Array:
    """x_{k-1} along axis 0, ``fill`` at k = 0."""
    return jnp.concatenate([jnp.full_like(x[:1], fill), x[:-1]])


class Detection(NamedTuple):
    """The detector over a whole log (eq. 8-9) and the impacts it finds.

    Attributes:
        k: [T] step index.
        t_prev: [T] t_{k-1} (t_0 at k = 0).
        dt: [T] t_k - t_{k-1} (1 at k = 0), rounded.
        adr, adr_prev: [T, n] |dr_k|, |dr_{k-1}| (eq. 8; dr_0 = 0, |dr_{-1}| = 0).
        cross: [T, n] eq. (9) per joint; det: [T] bool, step k is an impact time.
        kj: [T] int, the last impact at or before k (-1: none); kj_prev: [T] kj_{k-1}, at an
            impact the one before it (-1: none).
    """

    k: jax.Array
    t_prev: jax.Array
    dt: jax.Array
    adr: jax.Array
    adr_prev: jax.Array
    cross: jax.Array
    det: jax.Array
    kj: jax.Array
    kj_prev: jax.Array


def detect_log(t: jax.Array, r: jax.Array, r_b: jax.Array) -> Detection:
    """Eq. (8)-(9) over a log, t [T] and r [T, n], with
    :func:`jaxmon._src.monitor.detector.detector_step`'s formulas
    (:func:`jaxmon._src.monitor.detector.derivative`,
    :func:`jaxmon._src.monitor.detector.rising_edge`); r_b a scalar or [n]."""
    k = jnp.arange(t.shape[0])
    started = k > 0
    t_prev = jnp.concatenate([t[:1], t[:-1]])
    dt = rounded(sample_period(t, t_prev, started))
    r_prev = jnp.concatenate([r[:1], r[:-1]])
    dr = derivative(r, r_prev, dt[:, None], started[:, None])  # eq. (8), dr_0 = 0
    adr = jnp.abs(dr)
    adr_prev = _shift(adr, 0)
    cross = rising_edge(dr, _shift(dr, 0), r_b)  # eq. (9), per joint
    det = started & jnp.any(cross, axis=1)
    kj = lax.cummax(jnp.where(det, k, -1))
    return Detection(k, t_prev, dt, adr, adr_prev, cross, det, kj, _shift(kj, -1))


def window_length(d: Detection, m_max: jax.Array) -> jax.Array:
    """Algorithm 1's m at each step: 1 at k = 0 and at an impact, + 1 per step up to m_max."""
    base = jnp.where(d.kj >= 0, d.kj, 0)
    return jnp.minimum(1 + d.k - base, m_max)


class Decision(NamedTuple):
    """Which impact decides the final verdict, and over which steps (see
    :mod:`jaxmon._src.analysis.margin`).

    Attributes:
        decided: () bool, some impact is followed by a step more than xi later.
        j_star: () int, the last such impact's step (-1 if none).
        imp: [T] bool, the impacts up to j* (their (10)-(12) count).
        win: [T] bool, j*'s time window before (18): its steps up to and including the first
            with t_k - t_j* > xi (where Post is still YetUnknown at step 2 if (17) held).
    """

    decided: jax.Array
    j_star: jax.Array
    imp: jax.Array
    win: jax.Array


def last_decided(t: jax.Array, d: Detection, xi: jax.Array) -> Decision:
    """:class:`Decision` of a log for one xi (t as the classifier sees it)."""
    has = d.kj >= 0
    tj = t[jnp.maximum(d.kj, 0)]
    timeout = has & timed_out(t, tj, xi)
    timeout_prev = _shift(timeout, False)
    same_prev = jnp.concatenate([jnp.zeros((1,), bool), d.kj[1:] == d.kj[:-1]])
    decided = jnp.any(timeout)
    k_star = jnp.max(jnp.where(timeout, d.k, -1))
    j_star = jnp.where(decided, d.kj[jnp.maximum(k_star, 0)], -1)
    imp = d.det & (d.k <= j_star) & decided
    win = has & ~(timeout_prev & same_prev) & (d.kj == j_star) & decided
    return Decision(decided, j_star, imp, win)


def window_bounds_by_shift(
    sample: Callable[[int], jax.Array], oldest: jax.Array, W: int
) -> tuple[jax.Array, jax.Array]:
    """(x_min,k, x_max,k) of eq. (15), exact, as a running element-wise min / max over ages:
    ``sample(a)`` is x_{k-a} (a = 0 .. W - 1, any leading shape), taken where a <= ``oldest``
    (broadcast against it from the left, e.g. [T] against [T, n]).

    Min and max are exact, so this is bit for bit the masked reduction of
    :func:`window_bounds` over the same samples (``tests/monitor/test_algorithm1.py``). Over a
    whole log XLA CPU fuses the chain of static shifts into one loop, where the windows of
    :func:`window_bounds` need a gather and a reduce: over a paper block's logs (256 scenarios
    x 3 tunings, one core) those took 0.15 of the exact margin's 0.18 s, this chain 0.01 s.
    Online (one step, slots of the shift register) the masked reduce is the faster one: this
    chain made the monitor's scan ~2x slower there, so the online stage keeps
    :func:`window_bounds`."""
    lo = hi = sample(0)
    for a in range(1, W):
        xa = sample(a)
        take = jnp.reshape(a <= oldest, jnp.shape(oldest) + (1,) * (xa.ndim - jnp.ndim(oldest)))
        lo = jnp.where(take, jnp.minimum(lo, xa), lo)
        hi = jnp.where(take, jnp.maximum(hi, xa), hi)
    return lo, hi


def window_bounds_log(
    x: jax.Array, oldest: jax.Array, W: int, reading: Reading = EXACT
) -> tuple[jax.Array, jax.Array]:
    """Eq. (15) at every step of x [T, n]: the window of step k is ages 0 .. ``oldest[k]``
    (< W, from :func:`oldest_age`; ``oldest[k] <= k``).

    Exact: :func:`window_bounds_by_shift` over W static shifts of the log. Smooth: the
    windows gathered, [T, W, n], and read with :func:`window_bounds`."""
    nT = x.shape[0]
    if reading.exact:
        p = W - 1
        # x[max(k, 0)], k >= -p
        xp = jnp.concatenate([jnp.broadcast_to(x[:1], (p,) + x.shape[1:]), x])
        return window_bounds_by_shift(lambda a: xp[p - a:p - a + nT], oldest, W)  # x[max(k - a, 0)]
    age = jnp.arange(W)
    idx = jnp.arange(nT)[:, None] - age[None, :]  # [T, W]
    win = x[jnp.clip(idx, 0, nT - 1)]  # [T, W, n]
    mask = jnp.broadcast_to((age[None, :] <= oldest[:, None])[:, :, None], win.shape)
    return window_bounds(win, mask, 1, reading)


def window_bounds_by_age(x: jax.Array, W: int) -> tuple[jax.Array, jax.Array]:
    """Eq. (15) for every window length at once (exact): ``[W, T, n]`` min / max of x [T, n]
    over ages 0 .. L, L = 0 .. W - 1 (samples before 0 left out). Index ``[oldest_k, k]``."""
    n = x.shape[1]
    mins, maxs = [x], [x]
    for age in range(1, W):
        sh = jnp.concatenate([jnp.full((age, n), jnp.inf, x.dtype), x[:-age]])
        shm = jnp.concatenate([jnp.full((age, n), -jnp.inf, x.dtype), x[:-age]])
        mins.append(jnp.minimum(mins[-1], sh))
        maxs.append(jnp.maximum(maxs[-1], shm))
    return jnp.stack(mins), jnp.stack(maxs)


def envelope_log(
    x: jax.Array,
    x_min: jax.Array,
    x_max: jax.Array,
    fresh: jax.Array,
    w: jax.Array,
    adt: jax.Array,
    reading: Reading = EXACT,
    emit: Callable[[jax.Array, jax.Array], object] | None = None,
):
    """Eq. (16) over a log ([T, n]; ``fresh``, ``w``, ``adt`` [T]): one ``lax.scan`` of
    :func:`envelope_update`. Returns ``emit(lb_k, ub_k)`` stacked over k (default (lb, ub)):
    what a caller reduces per step stays inside the loop (the tuner keeps [T], not [T, 2n])."""

    def step(carry, inp):
        xk, mn, mx, fr, wk, ak = inp
        lb, ub = envelope_update(*carry, xk, mn, mx, wk, ak, fr, reading)
        return (lb, ub), ((lb, ub) if emit is None else emit(lb, ub))

    z = jnp.zeros_like(x[0])
    _, out = lax.scan(step, (z, z), (x, x_min, x_max, fresh, w, adt))
    return out


def instant_needs(
    dec: Decision, has12: jax.Array, d10: jax.Array, d11: jax.Array, d12: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The smallest zeta, epsilon, iota under which (10), (11), (12) hold at every impact up to
    j* (0 if none): the maxima of :func:`dev10` / :func:`dev11` / :func:`dev12` over them."""
    return (jnp.max(jnp.where(dec.imp, d10, 0.0)), jnp.max(jnp.where(dec.imp, d11, 0.0)),
            jnp.max(jnp.where(dec.imp & has12, d12, 0.0)))


__all__ = [
    "EXACT", "Decision", "Detection", "Reading", "bad_step", "bad_tuning", "decay_weights",
    "detect_log", "dev10", "dev11", "dev12", "envelope_log", "envelope_update", "holds17",
    "holds18", "instant_needs", "last_decided", "need17", "oldest_age", "sides17", "timed_out",
    "window_bounds", "window_bounds_by_age", "window_bounds_by_shift", "window_bounds_log",
    "window_length",
]
