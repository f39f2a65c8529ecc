"""Signed verdict margin of Algorithm 1: hard (exact, sign = verdict) and soft (differentiable).

``mu >= 0`` iff Algorithm 1's final verdict is Expected; ``mu < 0`` iff it is Unexpected or
YetUnknown. mu combines the slack of every condition Algorithm 1 tests, each divided by its
threshold so that all are dimensionless ("fractions of the threshold") and comparable:

- (10) ``s10_j = (zeta - |t_j - t_d|) / zeta``
- (11) ``s11_j = (epsilon - ||q(t_j) - q_d||_2) / epsilon``
- (12) ``s12_j = (iota - |t_j - t_{j-1}|) / iota``  (impacts j >= 2)
- (17) ``s17_k = min_i min(ub_k,i + e_m,i, e_m,i - lb_k,i) / e_s,i``, ``e_s,i = e_m,i`` (1 rad/s
  where e_m,i = 0); e_m,i = e_m for every joint unless the tuning gives one e_m per joint

Which impacts and windows count (the classifier's exact reading, :mod:`jaxmon._src.monitor.classifier`):
every detected impact (eq. 9) resets the envelope and Post; Inst is Expected only if (10)-(12)
held at ALL impacts so far (sticky); the verdict ``Impact`` is (re)written at every step k with
``t_k - t_j > xi`` (t_j the last impact), from that impact's Inst and Post. So the final
verdict is the decision of the LAST DECIDED impact j* (the last impact followed by a step more
than xi later; impacts after it, too close to the end of the log, never overwrite it):

    inst = min over impacts j <= j* of min(s10_j, s11_j, s12_j)
    post = min of s17_k over j*'s window: steps k >= k_j* with (18) t_k >= m_c dt + t_j* and
           t_{k-1} - t_j* <= xi (the steps where Post is still YetUnknown if (17) never failed;
           a failure stops Algorithm 1's evaluation, the margin keeps the whole window: the
           sign is the same)
    mu   = min(inst, post)                 (+inf slacks: an empty window counts as passed)

YetUnknown (no impact decided) gets a strictly negative mu, so a sweep counts it as not
Expected, with a meaning: with no impact at all, ``mu = max_k,i |dr_k,i| / r_b,i - 1`` (in
[-1, 0): how far the detector was from firing, eq. 9); with impacts but none decided (the log
ends less than xi after each), ``mu = min((t_end - t_J - xi) / xi, -1e-12)``. ``decided`` in
:class:`MarginParts` flags the case. A log with a non-finite sample (or a failed run-time check
of the tuning, or a non-ok simulation status) gives NaN, as :func:`jaxmon.run_monitor`'s
``margin`` does; Algorithm 1 says Unexpected there (the other fields of such a log, ``bad``
True, are not meaningful).

The equations are :mod:`jaxmon._src.monitor.algorithm1`'s, shared with the online classifier and the tuner:
temperature 0 is its exact :class:`~jaxmon._src.monitor.algorithm1.Reading`, T > 0 the smooth one.

Soft version (``temperature = T > 0``), all min / max replaced by smooth ones that tend to the
exact ones as T -> 0 (``softmin_T(x) = -T log sum exp(-x / T)``, a lower bound of min within
T log N; temperatures are in the scaled units, i.e. T * threshold in physical units):

- the envelope's window min / max (15) and the (16) min / max, at temperature ``T * e_s,i`` on
  joint i;
- the joints / sides of (17), the window over k, the impacts and conditions, inst vs post;
- the detection time: at the detection step k, the crossing of |dr| (eq. 9) is interpolated
  between t_{k-1} and t_k at fraction f = (r_b - |dr_{k-1}|) / (|dr_k| - |dr_{k-1}|) in (0, 1]
  (the earliest crossing joint), and t_j = t_{k-1} + dt phi_T(f), q(t_j) likewise, with the
  smooth staircase ``phi_T(f) = (1 - exp(-f / T)) / (1 - exp(-1 / T))``: phi_T -> 1 (the sample
  t_k, Algorithm 1's t_j) as T -> 0 and -> f (linear interpolation) for large T.

What stays discrete in both versions (so its derivative is zero): WHICH step detects an impact,
the windows' membership (xi, m_c, m_max) and ``decided``. The margin is therefore differentiable
almost everywhere with respect to every float field of the scenario and of the tuning; the
derivative with respect to xi is 0 (the verdict is piecewise constant in xi).
"""

from __future__ import annotations

import numbers
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.monitor import algorithm1 as A1
from jaxmon._src.monitor.tuning import Tuning, check_e_m_joints
from jaxmon._src.numerics import rounded
from jaxmon._src.plant.simulate import STATUS_OK, Log, simulate
from jaxmon._src.pytree import concrete

#: The strictly negative cap of the "impacts but none decided" YetUnknown margin.
YET_UNKNOWN_CAP = -1e-12


class MarginParts(NamedTuple):
    """The margin and its pieces for one log (all scalars; leading axes under ``vmap``).

    Attributes:
        mu: signed margin (>= 0 iff Expected), see the module docstring.
        inst: scaled slack of (10)-(12), minimum over the impacts up to the deciding one
            (+inf if no impact was decided).
        post: scaled slack of (17) over the deciding impact's window (+inf if none or empty).
        decided: bool, some impact reached its final decision (the verdict is not YetUnknown).
        k_decide: int32 step index of the deciding impact (-1 if none).
        need_zeta, need_epsilon, need_iota: the smallest zeta / epsilon / iota under which
            (10) / (11) / (12) hold at every impact up to the deciding one (max of
            |t_j - t_d|, ||q(t_j) - q_d||, |t_j - t_{j-1}|; 0 if none; with the other tuning
            fields fixed), for threshold tuning.
        need_e_m: the smallest e_m under which (17) holds over the window: max over the window
            and joints of max(-ub, lb) (the envelope does not depend on e_m); -inf if empty.
        need_e_m_joint: [n] the same per joint (max over the window of max(-ub_i, lb_i)): (17)
            holds over the window iff e_m,i >= need_e_m_joint[i] for every joint i.
        bad: bool, non-finite sample, failed run-time check or non-ok status (mu is NaN).
    """

    mu: jax.Array
    inst: jax.Array
    post: jax.Array
    decided: jax.Array
    k_decide: jax.Array
    need_zeta: jax.Array
    need_epsilon: jax.Array
    need_iota: jax.Array
    need_e_m: jax.Array
    need_e_m_joint: jax.Array
    bad: jax.Array


# ------------------------------------------------------------------------------------------
# the margin of one log
# ------------------------------------------------------------------------------------------


def _parts_impl(tuning: Tuning, log: Log, temperature, max_window: int,
                envelope: tuple[jax.Array, jax.Array] | None = None) -> MarginParts:
    """:class:`MarginParts` of one log: Algorithm 1 (:mod:`jaxmon._src.monitor.algorithm1`) over the whole
    log, every min / max read exactly (temperature 0) or smoothly; ``envelope``: the exact
    (lb, ub) [T, n] of eq. (15)-(16) if the caller has them (see :func:`margin_parts`)."""
    T = temperature
    rd = A1.Reading(T)
    t, r, q, qd, qd_d = log.t, log.r, log.q, log.qd, log.qd_d
    dtype = r.dtype
    # materialise t: XLA may otherwise recompute it (e.g. k * dt from the simulation's iota)
    # inside a fusion and contract t_k - t_j into an FMA, which flips the exact ties of a uniform
    # grid (t_k - t_j == xi) that the classifier, fed t as an array, evaluates as rounded
    t = rounded(t.astype(dtype))
    n = r.shape[1]
    W = max_window + 1
    r_b = jnp.broadcast_to(jnp.asarray(log.r_b, dtype), (n,))
    t_d = jnp.asarray(log.t_d, dtype)
    q_d = jnp.asarray(log.q_d_impact, dtype)

    # detector, eq. (8)-(9), and the impacts it finds
    d = A1.detect_log(t, r, r_b)
    k, dt, det, kj = d.k, d.dt, d.det, d.kj
    tj_hard = t[jnp.maximum(kj, 0)]

    # detection times t_j and q(t_j): the sample, or the smoothed crossing (soft)
    if rd.exact:
        tj_at = t
        qj_at = q
    else:
        f = (r_b - d.adr_prev) / jnp.where(d.cross, d.adr - d.adr_prev, 1.0)
        f = jnp.min(jnp.where(d.cross, f, 1.0), axis=1)  # earliest crossing joint, in (0, 1]
        phi = jnp.expm1(-f / T) / jnp.expm1(-1.0 / T)
        tj_at = d.t_prev + dt * phi
        q_prev = jnp.concatenate([q[:1], q[:-1]])
        qj_at = q_prev + phi[:, None] * (q - q_prev)
    tj_prev_at = tj_at[jnp.maximum(d.kj_prev, 0)]

    # instantaneous slacks at each impact, eq. (10)-(12), scaled by their thresholds
    dev10 = A1.dev10(tj_at, t_d)
    dev11 = A1.dev11(qj_at, q_d)
    dev12 = A1.dev12(tj_at, tj_prev_at)
    s10 = (tuning.zeta - dev10) / tuning.zeta
    s11 = (tuning.epsilon - dev11) / tuning.epsilon
    s12 = (tuning.iota - dev12) / tuning.iota
    has12 = det & (d.kj_prev >= 0)

    # the deciding impact j* and its window: (18), and Post still undecided
    dec = A1.last_decided(t, d, tuning.xi)
    decided, j_star = dec.decided, dec.j_star
    win = dec.win & A1.holds18(t, tj_hard, tuning.m_c, dt)

    # envelope of e_vel (eq. 14-16) with Algorithm 1's resets and growing window, its min / max
    # at temperature T e_s,i on joint i
    e_m = jnp.asarray(tuning.e_m, dtype)  # () or [n] (per joint)
    e_s = jnp.where(e_m > 0, e_m, 1.0)
    if envelope is None:
        e_vel = qd - qd_d
        rd_env = A1.EXACT if rd.exact else A1.Reading(T * e_s)
        oldest = A1.oldest_age(A1.window_length(d, tuning.m_max), k, W)
        x_min, x_max = A1.window_bounds_log(e_vel, oldest, W, rd_env)  # eq. (15)
        w, adt = A1.decay_weights(tuning.a, dt)
        lb, ub = A1.envelope_log(e_vel, x_min, x_max, (k == 0) | det, w, adt, rd_env)  # eq. (16)
    else:
        lb, ub = (jnp.asarray(v, dtype) for v in envelope)

    # time-window slack, eq. (17), each joint's in units of its own e_m. The divisor is
    # materialised at full shape: XLA may rewrite x / broadcast(y) into x * (1 / y), which is
    # not correctly rounded (seen: a per-joint [e, e, e] 1 ulp off the scalar e)
    e_sf = rounded(jnp.broadcast_to(e_s, ub.shape))
    hi, lo = A1.sides17(lb, ub, e_m)
    s17 = rd.min(jnp.concatenate([hi / e_sf, lo / e_sf], axis=1), axis=1)  # [T, 2n] -> [T]
    post = rd.min(s17, where=win)
    imp = dec.imp
    inst = rd.min(
        jnp.stack([s10, s11, s12], axis=1),
        where=jnp.stack([imp, imp, imp & has12], axis=1),
    )
    # +inf post (empty window) or inst (nothing decided): keep the smooth min's inputs finite
    # so that its (unused) gradient stays finite
    inst_f = jnp.where(jnp.isinf(inst), 0.0, inst)
    post_f = jnp.where(jnp.isinf(post), 0.0, post)
    mu_dec = jnp.where(jnp.isinf(post), inst, rd.min2(inst_f, post_f))

    # YetUnknown: strictly negative
    s_det = jnp.max(d.adr / r_b) - 1.0
    t_last_imp = t[jnp.max(jnp.where(det, k, 0))]
    s_time = jnp.minimum((t[-1] - t_last_imp - tuning.xi) / tuning.xi, YET_UNKNOWN_CAP)
    mu_yet = jnp.where(jnp.any(det), s_time, jnp.minimum(s_det, YET_UNKNOWN_CAP))
    mu = jnp.where(decided, mu_dec, mu_yet)

    # thresholds that would flip the verdict (exact, for tuning)
    need_zeta, need_epsilon, need_iota = A1.instant_needs(dec, has12, dev10, dev11, dev12)
    need_e_m_joint = jnp.max(
        jnp.where(win[:, None], A1.need17(lb, ub), -jnp.inf), axis=0, initial=-jnp.inf
    )
    need_e_m = jnp.max(need_e_m_joint)

    # what forces Unexpected in jaxmon.run_monitor, plus a non-ok simulation status
    finite = (
        jnp.all(jnp.isfinite(t)) & jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(q))
        & jnp.all(jnp.isfinite(qd)) & jnp.all(jnp.isfinite(qd_d))
    )
    bad_dt = jnp.any((k > 0) & A1.bad_step(dt, tuning.a))
    bad_tuning = A1.bad_tuning(tuning.m_max, tuning.m_c, W)
    bad = ~finite | bad_dt | bad_tuning | (jnp.asarray(log.status) != STATUS_OK)
    nan = jnp.asarray(jnp.nan, dtype)
    return MarginParts(
        mu=jnp.where(bad, nan, mu),
        inst=inst,
        post=post,
        decided=decided & ~bad,
        k_decide=jnp.where(decided, j_star, -1).astype(jnp.int32),
        need_zeta=need_zeta,
        need_epsilon=need_epsilon,
        need_iota=need_iota,
        need_e_m=need_e_m,
        need_e_m_joint=need_e_m_joint,
        bad=bad,
    )


_parts = jax.jit(_parts_impl, static_argnames=("temperature", "max_window"))
_parts_traced_T = jax.jit(_parts_impl, static_argnames=("max_window",))


def max_window_of(tuning: Tuning, max_window: int | None, where: str) -> int:
    """The static envelope capacity for ``tuning``: ``max_window`` after checking it is >= every
    m_max, or (None) the concrete scalar ``tuning.m_max``.

    Raises:
        ValueError: ``where``: a traced or batched m_max without ``max_window``, or a
            ``max_window`` below m_max.
    """
    m_max = concrete(tuning.m_max)
    if max_window is None:
        if m_max is None or m_max.ndim != 0:
            raise ValueError(
                f"{where}: tuning.m_max is traced or batched, so the envelope's window capacity "
                "cannot be derived from it; pass max_window=<int >= every m_max>"
            )
        return int(m_max)
    if m_max is not None and m_max.size and int(m_max.max()) > int(max_window):
        raise ValueError(f"{where}: max_window = {max_window} < tuning.m_max = {int(m_max.max())}")
    return int(max_window)


def _temperature(temperature) -> float | jax.Array:
    if isinstance(temperature, numbers.Number):
        if not temperature >= 0:
            raise ValueError(f"temperature = {temperature!r}: must be a number >= 0")
        return float(temperature)
    return temperature


def margin_parts(
    tuning: Tuning, log: Log, temperature: float = 0.0, *, max_window: int | None = None,
    envelope: tuple[jax.Array, jax.Array] | None = None,
) -> MarginParts:
    """The margin of ONE simulated log and its pieces (see the module docstring).

    Args:
        tuning: one :class:`jaxmon.Tuning` (e_m a scalar or [n] per joint).
        log: one :class:`jaxmon.Log` (from :func:`jaxmon._src.plant.simulate`).
        temperature: 0 (exact: ``mu >= 0`` iff Algorithm 1 says Expected) or > 0 (smooth).
            A Python number (it selects the code path); a traced value means > 0.
        max_window: static envelope capacity (>= m_max); default the concrete ``tuning.m_max``.
        envelope: optional ``(lb, ub)`` [T, n], the envelope of eq. (15)-(16) that the online
            classifier computed over the SAME log with the SAME tuning (``jm.run_monitor``'s
            ``lb`` / ``ub``, e.g. :func:`jaxmon._src.plant.simulate.classify`): the exact margin
            then reads it instead of computing it again. It is the same envelope bit for bit
            (the same :func:`~jaxmon._src.monitor.algorithm1.envelope_update`, exact min / max;
            ``tests/analysis/test_margin.py`` checks it), and a sweep, which runs both, saves the
            margin's costliest part (eq. 16's scan). Exact margin only (temperature 0).

    Returns:
        :class:`MarginParts`.

    Raises:
        ValueError: ``envelope`` with a temperature other than 0, or of a shape other than
            the log's [T, n].
    """
    T = _temperature(temperature)
    mw = max_window_of(tuning, max_window, "margin_parts")
    check_e_m_joints(tuning.e_m, log.r.shape[-1], "margin_parts: tuning")
    if envelope is not None:
        if not (isinstance(T, float) and T == 0.0):
            raise ValueError(
                f"margin_parts: envelope given with temperature = {temperature!r}; allowed: "
                "only the exact margin (temperature 0) reads the online classifier's envelope"
            )
        lb, ub = envelope
        if jnp.shape(lb) != log.r.shape or jnp.shape(ub) != log.r.shape:
            raise ValueError(
                f"margin_parts: envelope of shapes {jnp.shape(lb)} / {jnp.shape(ub)}; allowed: "
                f"the log's [T, n] = {log.r.shape} each"
            )
        return _parts(tuning, log, 0.0, mw, (lb, ub))
    if isinstance(T, float):
        return _parts(tuning, log, T, mw)
    return _parts_traced_T(tuning, log, T, mw)



def margins(
    tuning: Tuning, logs: Log, temperature: float = 0.0, *, max_window: int | None = None
) -> jax.Array:
    """Margin mu of precomputed log(s): one :class:`jaxmon.Log`, or a batch (leading axes).

    Works inside ``jit`` / ``vmap`` (pass ``max_window`` when m_max is traced), so a sweep can
    fill its ``margin`` column from the logs it already has, without simulating again.

    Returns:
        mu, shaped like the logs' batch axes (``()`` for one log).
    """
    batch = logs.t.ndim - 1
    mw = max_window_of(tuning, max_window, "margins")
    f = lambda lg: margin_parts(tuning, lg, temperature, max_window=mw).mu
    for _ in range(batch):
        f = jax.vmap(f)
    return f(logs)


def default_config() -> SimConfig:
    """The closed loop :func:`margin` uses by default: ``SimConfig(checkpoint=True)``."""
    return SimConfig(checkpoint=True)


def margin(
    tuning: Tuning,
    scenario: Scenario,
    temperature: float = 0.0,
    config: SimConfig | None = None,
    *,
    params=None,
    max_window: int | None = None,
) -> jax.Array:
    """Signed verdict margin of one scenario: simulate its closed loop, then :func:`margin_parts`.

    ``mu >= 0`` iff Expected (temperature 0: exactly Algorithm 1's verdict; YetUnknown < 0).
    Differentiable (``jax.grad``, ``jax.jacfwd``) with respect to every float field of the
    scenario, of the tuning and of ``params`` (every float leaf of ``jm.Params``), and vmappable. The integer fields (``Scenario.seed``,
    ``Tuning.m_max``, ``m_c``) are not differentiable: differentiate a function of the float
    fields (:func:`jaxmon._src.analysis.sensitivity.margin_and_grad` does) or pass ``allow_int=True``.

    Args:
        tuning: one :class:`jaxmon.Tuning`.
        scenario: one :class:`jaxmon.Scenario` (traced fields allowed).
        temperature: 0 for the exact margin, > 0 for the smooth one (see module docstring).
        config: closed-loop settings; default :func:`default_config` (``checkpoint=True``, so
            reverse-mode gradients keep one state per 1 kHz step instead of every substep's
            intermediates). For gradients with respect to the noise levels keep
            ``sensor_noise=True`` (the default under tracing).
        params: the physical numbers, ``jm.Params`` (traced); None: ``jm.default_params``.
        max_window: static envelope capacity (>= m_max); default the concrete ``tuning.m_max``.

    Returns:
        () mu (NaN for an invalid or diverged simulation).
    """
    config = default_config() if config is None else config
    mw = max_window_of(tuning, max_window, "margin")
    log = simulate(scenario, config, params)
    return margin_parts(tuning, log, temperature, max_window=mw).mu


__all__ = [
    "YET_UNKNOWN_CAP", "MarginParts", "default_config", "margin", "margin_parts", "margins",
    "max_window_of",
]
