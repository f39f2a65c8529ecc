"""The aim-aware collision monitor over a log: detector (eq. 8-9) + envelope / classifier
(Algorithm 1), and the signed verdict margin.

One single-scenario step, :func:`monitor_step`, composes
:func:`jaxmon._src.monitor.detector.detector_step` and
:func:`jaxmon._src.monitor.classifier.classifier_step`; :func:`run_monitor` runs it over ONE
log's :class:`MonitorInput` (a simulated ``Log`` gives one with ``log.monitor_input()``, a
recorded :class:`~jaxmon._src.io.logs.RobotLog` with :func:`robot_log_input`) as ONE
``lax.scan`` and reports the verdict with its signed margin (:func:`margin_parts`: >= 0 iff
Expected). Batch with ``jax.vmap`` over a leading axis of every input, the tuning included
(pass ``max_window`` then, since ``m_max`` is traced)::

    run = functools.partial(jm.run_monitor, max_window=15)
    out = jax.vmap(run)(tunings, logs.monitor_input())   # logs: a batch of jm.Log

The residual r comes from the momentum observer (:mod:`jaxmon._src.monitor.observer`), which a
closed-loop simulation runs itself (it has the sensors' tau_J, dtau_J), and
:func:`robot_log_input` runs over a recorded log; the rest of this module starts at r.
"""

from __future__ import annotations

import functools
import numbers
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxmon._src.model.robot import load_robot
from jaxmon._src.monitor import algorithm1 as A1
from jaxmon._src.monitor.classifier import ClassifierState, Mode, classifier_init, classifier_step
from jaxmon._src.monitor.detector import DetectorState, detector_init, detector_step
from jaxmon._src.monitor.observer import observer_init, observer_step
from jaxmon._src.monitor.tuning import Tuning, check_e_m_joints
from jaxmon._src.numerics import rounded
from jaxmon._src.pytree import concrete, is_traced

#: The strictly negative cap of the "impacts but none decided" YetUnknown margin.
YET_UNKNOWN_CAP = -1e-12
#: the status code of a simulation that ran cleanly (``jaxmon._src.plant.simulate.STATUS_OK``)
STATUS_OK = 0


class MonitorParams(NamedTuple):
    """What the monitor knows of the task.

    Attributes:
        tuning: one :class:`Tuning`.
        t_d: () desired impact time [s].
        q_d: [n] desired impact configuration q_d(t_d) [rad].
        r_b: () or [n] detection threshold on |dr/dt| (eq. 9).
    """

    tuning: Tuning
    t_d: jax.Array
    q_d: jax.Array
    r_b: jax.Array


class MonitorSample(NamedTuple):
    """One 1 kHz sample: t () [s], r, q, qd, qd_d [n] (residual, joints, desired velocity)."""

    t: jax.Array
    r: jax.Array
    q: jax.Array
    qd: jax.Array
    qd_d: jax.Array


class MonitorInput(NamedTuple):
    """What the monitor reads of ONE log: the arrays of eq. (8)-(18) (a leading batch axis on
    every field under ``vmap``).

    A simulated ``Log`` gives one (``log.monitor_input()``), a recorded robot log one through
    the observer (:func:`jaxmon._src.monitor.monitor.robot_log_input`).

    Attributes:
        t: [T] sample times [s], strictly increasing.
        r: [T, n] momentum-observer residual (eq. 6) [Nm].
        q, qd: [T, n] joint positions [rad] and velocities [rad/s].
        qd_d: [T, n] desired (post-impact reference) joint velocity [rad/s];
            e_vel = qd - qd_d (eq. 14).
        t_d: () desired impact time [s].
        q_d: [n] desired impact configuration q_d(t_d) [rad].
        r_b: () or [n] detection threshold on |dr/dt| (eq. 9) [Nm/s].
    """

    t: jax.Array
    r: jax.Array
    q: jax.Array
    qd: jax.Array
    qd_d: jax.Array
    t_d: jax.Array
    q_d: jax.Array
    r_b: jax.Array


class MonitorState(NamedTuple):
    """Monitor state: the detector's and the classifier's."""

    detector: DetectorState
    classifier: ClassifierState


class MonitorStepOutput(NamedTuple):
    """One step's output.

    Attributes:
        impact, inst, post: () int32 :class:`Mode` codes (Impact, InstImpact, PostImpact).
        lb, ub: [n] envelope of e_vel.
        detected: () bool, this step is an impact time (eq. 9).
    """

    impact: jax.Array
    inst: jax.Array
    post: jax.Array
    lb: jax.Array
    ub: jax.Array
    detected: jax.Array


class MonitorOutput(NamedTuple):
    """Result of :func:`run_monitor` (add a leading batch axis under ``vmap``).

    Attributes:
        impact, inst, post: [T] int32 :class:`Mode` codes per step.
        lb, ub: [T, n] envelope of e_vel = qd - qd_d.
        detected: [T] bool, impact times (eq. 9).
        verdict: () int32, ``impact[-1]``.
        n_impacts: () int32, number of detected impacts.
        first_impact_t: () time of the first detected impact (nan if none).
        nan_seen: () bool, some sample (t, r, q, qd or qd_d) was NaN / inf; the codes are
            forced to Unexpected from that step on.
        invalid: () bool, a run-time check failed (t not increasing, a dt >= 1, m_max < 1,
            m_c < 0, m_max > max_window); the codes are forced to Unexpected from then on.
        margin: () the signed verdict margin (:func:`margin_parts`' ``mu``, exact): >= 0 iff
            ``verdict`` is Expected; nan if ``nan_seen`` or ``invalid``.
        margin17: () the smallest (17) slack over the impact windows [rad/s]: the minimum,
            over every step where Algorithm 1 evaluated (17) with (18) true while PostImpact
            was YetUnknown (the windows of EVERY impact, a superseded one's included), of
            min_i min(ub_i + e_m,i, e_m,i - lb_i); +inf if never evaluated; nan if
            ``nan_seen`` or ``invalid``. Negative iff (17) failed at such a step, which an
            Expected verdict allows when a later impact restarted the window.
    """

    impact: jax.Array
    inst: jax.Array
    post: jax.Array
    lb: jax.Array
    ub: jax.Array
    detected: jax.Array
    verdict: jax.Array
    n_impacts: jax.Array
    first_impact_t: jax.Array
    nan_seen: jax.Array
    invalid: jax.Array
    margin: jax.Array
    margin17: jax.Array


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


def monitor_init(n: int, max_window: int, dtype: jnp.dtype | None = None) -> MonitorState:
    """Monitor state before the first sample; ``max_window`` >= the m_max that will be used."""
    return MonitorState(detector_init(n, dtype), classifier_init(n, max_window, dtype))


def monitor_step(
    params: MonitorParams, state: MonitorState, sample: MonitorSample
) -> tuple[MonitorState, MonitorStepOutput]:
    """One sample through the detector (eq. 8-9) and Algorithm 1 (one scenario, jit-able)."""
    det, d = detector_step(state.detector, sample.t, sample.r, params.r_b)
    e_vel = sample.qd - sample.qd_d  # eq. (14)
    r_ok = jnp.all(jnp.isfinite(sample.r)) & jnp.all(jnp.isfinite(sample.qd_d))
    cls, c = classifier_step(
        params.tuning, params.t_d, params.q_d, state.classifier, sample.t, d.dt, d.impact,
        sample.q, e_vel, r_ok,
    )
    out = MonitorStepOutput(c.impact, c.inst, c.post, c.lb, c.ub, d.impact)
    return MonitorState(det, cls), out


#: incremented when :func:`run_monitor`'s scan is traced (tests check that same-shaped inputs
#: do not retrace)
TRACES = {"run_monitor": 0}


@functools.partial(jax.jit, static_argnames=("max_window",))
def _run_monitor_jit(tuning: Tuning, inputs: MonitorInput, *, max_window: int) -> MonitorOutput:
    TRACES["run_monitor"] += 1
    n = inputs.r.shape[1]
    dtype = inputs.r.dtype
    params = MonitorParams(tuning, inputs.t_d, inputs.q_d, inputs.r_b)

    def step(state, sample):
        return monitor_step(params, state, MonitorSample(*sample))

    samples = (inputs.t, inputs.r, inputs.q, inputs.qd, inputs.qd_d)
    final, out = lax.scan(step, monitor_init(n, max_window, dtype), samples)
    cls = final.classifier
    bad = cls.nan_seen | cls.invalid
    return MonitorOutput(
        impact=out.impact,
        inst=out.inst,
        post=out.post,
        lb=out.lb,
        ub=out.ub,
        detected=out.detected,
        verdict=out.impact[-1],
        n_impacts=cls.n_impacts,
        first_impact_t=cls.first_impact_t,
        nan_seen=cls.nan_seen,
        invalid=cls.invalid,
        margin=jnp.full((), jnp.nan, dtype),  # run_monitor's margin_parts (its own jit)
        margin17=jnp.where(bad, jnp.nan, cls.margin17),
    )


# ------------------------------------------------------------------------------------------
# the signed verdict margin of one log
# ------------------------------------------------------------------------------------------


def _parts_impl(tuning: Tuning, inputs: MonitorInput, temperature, max_window: int,
                envelope: tuple[jax.Array, jax.Array] | None = None,
                status: jax.Array | None = None) -> MarginParts:
    """:class:`MarginParts` of one monitor input: Algorithm 1
    (:mod:`jaxmon._src.monitor.algorithm1`) over the whole log, every min / max read exactly
    (temperature 0) or smoothly; ``envelope``: the exact (lb, ub) [T, n] of eq. (15)-(16) if the
    caller has them (see :func:`margin_parts`);
    ``status``: a simulation's status (not ok: NaN), None for a recorded log."""
    T = temperature
    rd = A1.Reading(T)
    t, r, q, qd, qd_d = inputs.t, inputs.r, inputs.q, inputs.qd, inputs.qd_d
    dtype = r.dtype
    # materialise t: XLA may otherwise recompute it (e.g. k * dt from the simulation's iota)
    # inside a fusion and contract t_k - t_j into an FMA, which flips the exact ties of a uniform
    # grid (t_k - t_j == xi) that the classifier, fed t as an array, evaluates as rounded
    t = rounded(t.astype(dtype))
    n = r.shape[1]
    W = max_window + 1
    r_b = jnp.broadcast_to(jnp.asarray(inputs.r_b, dtype), (n,))
    t_d = jnp.asarray(inputs.t_d, dtype)
    q_d = jnp.asarray(inputs.q_d, dtype)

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

    # what forces Unexpected in the online classifier, plus a non-ok simulation status
    finite = (
        jnp.all(jnp.isfinite(t)) & jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(q))
        & jnp.all(jnp.isfinite(qd)) & jnp.all(jnp.isfinite(qd_d))
    )
    bad_dt = jnp.any((k > 0) & A1.bad_step(dt, tuning.a))
    bad_tuning = A1.bad_tuning(tuning.m_max, tuning.m_c, W)
    bad = ~finite | bad_dt | bad_tuning
    if status is not None:
        bad = bad | (jnp.asarray(status) != STATUS_OK)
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
    tuning: Tuning, log: Any, temperature: float = 0.0, *, max_window: int | None = None,
    envelope: tuple[jax.Array, jax.Array] | None = None,
) -> MarginParts:
    """The signed verdict margin mu of ONE log and its pieces, exact or smooth.

    ``mu >= 0`` iff Algorithm 1's final verdict is Expected; ``mu < 0`` iff it is Unexpected or
    YetUnknown. mu combines the slack of every condition Algorithm 1 tests, each divided by its
    threshold so that all are dimensionless ("fractions of the threshold") and comparable:

    - (10) ``s10_j = (zeta - |t_j - t_d|) / zeta``
    - (11) ``s11_j = (epsilon - ||q(t_j) - q_d||_2) / epsilon``
    - (12) ``s12_j = (iota - |t_j - t_{j-1}|) / iota``  (impacts j >= 2)
    - (17) ``s17_k = min_i min(ub_k,i + e_m,i, e_m,i - lb_k,i) / e_s,i``, ``e_s,i = e_m,i`` (1 rad/s
      where e_m,i = 0); e_m,i = e_m for every joint unless the tuning gives one e_m per joint

    Which impacts and windows count (the classifier's exact reading,
    :mod:`jaxmon._src.monitor.classifier`):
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
    of the tuning, or a non-ok simulation status) gives NaN; Algorithm 1 says Unexpected there (the
    other fields of such a log, ``bad`` True, are not meaningful).

    The equations are :mod:`jaxmon._src.monitor.algorithm1`'s, shared with the online classifier
    and the tuner: temperature 0 is its exact :class:`~jaxmon._src.monitor.algorithm1.Reading`,
    T > 0 the smooth one.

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

    Args:
        tuning: one :class:`jaxmon.Tuning` (e_m a scalar or [n] per joint).
        log: one :class:`MonitorInput`, or anything that gives one with ``monitor_input()``
            (a simulated ``jm.Log``, whose ``status`` then counts: not ok gives NaN).
        temperature: 0 (exact: ``mu >= 0`` iff Algorithm 1 says Expected) or > 0 (smooth).
            A Python number (it selects the code path); a traced value means > 0.
        max_window: static envelope capacity (>= m_max); default the concrete ``tuning.m_max``.
        envelope: optional ``(lb, ub)`` [T, n], the envelope of eq. (15)-(16) that the online
            classifier computed over the SAME log with the SAME tuning (:func:`run_monitor`'s
            ``lb`` / ``ub``): the exact margin then reads it instead of computing it again. It
            is the same envelope bit for bit (the same
            :func:`~jaxmon._src.monitor.algorithm1.envelope_update`, exact min / max;
            ``tests/analysis/test_margin.py`` checks it), and it saves the margin's costliest
            part (eq. 16's scan): :func:`run_monitor` computes its ``margin`` so. Exact margin
            only (temperature 0).

    Returns:
        :class:`MarginParts`.

    Raises:
        ValueError: ``envelope`` with a temperature other than 0, or of a shape other than
            the log's [T, n]; a negative temperature; a missing or too small ``max_window``.
    """
    if hasattr(log, "monitor_input"):
        inputs, status = log.monitor_input(), getattr(log, "status", None)
    else:
        inputs, status = log, None
    T = _temperature(temperature)
    mw = max_window_of(tuning, max_window, "margin_parts")
    check_e_m_joints(tuning.e_m, inputs.r.shape[-1], "margin_parts: tuning")
    if envelope is not None:
        if not (isinstance(T, float) and T == 0.0):
            raise ValueError(
                f"margin_parts: envelope given with temperature = {temperature!r}; allowed: "
                "only the exact margin (temperature 0) reads the online classifier's envelope"
            )
        lb, ub = envelope
        if jnp.shape(lb) != inputs.r.shape or jnp.shape(ub) != inputs.r.shape:
            raise ValueError(
                f"margin_parts: envelope of shapes {jnp.shape(lb)} / {jnp.shape(ub)}; allowed: "
                f"the log's [T, n] = {inputs.r.shape} each"
            )
        return _parts(tuning, inputs, 0.0, mw, (lb, ub), status)
    if isinstance(T, float):
        return _parts(tuning, inputs, T, mw, None, status)
    return _parts_traced_T(tuning, inputs, T, mw, None, status)


# ------------------------------------------------------------------------------------------
# the monitor over a log
# ------------------------------------------------------------------------------------------


def run_monitor(
    tuning: Tuning, inputs: MonitorInput, *, max_window: int | None = None
) -> MonitorOutput:
    """Run the monitor (eq. 8-18, Algorithm 1) over ONE log; the verdict and its signed margin.

    One ``lax.scan`` of :func:`monitor_step`, then the exact :func:`margin_parts` on the
    classifier's own envelope (``margin``); ``jax.vmap`` it over a leading batch axis of the
    inputs and the tuning.

    Args:
        tuning: one :class:`Tuning` (fields scalar here, e_m a scalar or [n] per joint;
            batched under ``vmap``).
        inputs: the log's :class:`MonitorInput` (t [T] strictly increasing; r, q, qd, qd_d
            [T, n]; t_d (); q_d [n]; r_b () or [n]): ``log.monitor_input()`` of a simulated
            ``jm.Log``, :func:`robot_log_input` of a recorded one.
        max_window: static capacity of the envelope's shift register (>= m_max). Default: the
            concrete ``tuning.m_max``; required when m_max is traced (inside ``jit`` / ``vmap``).

    Returns:
        :class:`MonitorOutput`.

    Raises:
        ValueError: bad shapes, a missing / too small ``max_window``, and, for concrete inputs,
            an invalid tuning (incl. a dt >= 1) or a non-increasing t. NaN samples do not raise:
            they are reported by ``nan_seen`` and force Unexpected.
    """
    if not isinstance(inputs, MonitorInput):
        raise TypeError(
            f"run_monitor: inputs must be a jaxmon.MonitorInput, got {type(inputs).__name__}; "
            "a simulated log gives one with log.monitor_input(), a recorded one with "
            "robot_log_input(log)"
        )
    t = jnp.asarray(inputs.t)
    dtype = jnp.result_type(t, inputs.r, inputs.q, inputs.qd, inputs.qd_d, float)
    t = t.astype(dtype)
    r, q, qd, qd_d, q_d, t_d, r_b = (
        jnp.asarray(x, dtype) for x in (inputs.r, inputs.q, inputs.qd, inputs.qd_d, inputs.q_d,
                                        inputs.t_d, inputs.r_b)
    )
    if t.ndim != 1 or t.shape[0] < 1:
        raise ValueError(f"run_monitor: t must be [T] with T >= 1, got shape {t.shape}")
    T = t.shape[0]
    if r.ndim != 2 or r.shape[0] != T:
        raise ValueError(f"run_monitor: r must be [T={T}, n], got shape {r.shape}")
    n = r.shape[1]
    for name, x in (("q", q), ("qd", qd), ("qd_d", qd_d)):
        if x.shape != (T, n):
            raise ValueError(f"run_monitor: {name} must be [T={T}, n={n}] like r, got {x.shape}")
    if q_d.shape != (n,):
        raise ValueError(f"run_monitor: q_d must be [n={n}], got shape {q_d.shape}")
    if t_d.shape != ():
        raise ValueError(f"run_monitor: t_d must be a scalar, got shape {t_d.shape}")
    if r_b.shape not in ((), (n,)):
        raise ValueError(f"run_monitor: r_b must be a scalar or [n={n}], got shape {r_b.shape}")
    if not isinstance(tuning, Tuning):
        raise TypeError(f"run_monitor: tuning must be a jaxmon.Tuning, got {type(tuning)}")
    for name in ("m_max", "m_c", "a", "epsilon", "zeta", "xi", "iota"):
        if np.ndim(getattr(tuning, name)) != 0:
            raise ValueError(
                f"run_monitor: tuning.{name} has shape {np.shape(getattr(tuning, name))}; "
                "run_monitor takes ONE tuning, vmap it for a batch"
            )
    check_e_m_joints(tuning.e_m, n, "run_monitor: tuning")  # a scalar or one per joint

    m_max = concrete(tuning.m_max)
    if max_window is None:
        if m_max is None:
            raise ValueError(
                "run_monitor: tuning.m_max is traced (inside jit / vmap), so the envelope's "
                "shift register's size cannot be derived from it; "
                "pass max_window=<int >= every m_max>"
            )
        max_window = int(m_max)
    elif m_max is not None and int(m_max) > int(max_window):
        raise ValueError(
            f"run_monitor: max_window = {max_window} < tuning.m_max = {int(m_max)}; "
            "max_window must be >= m_max"
        )
    t_c = None if is_traced(t) else np.asarray(t)
    if t_c is not None and T >= 2:
        d = np.diff(t_c)
        if np.all(np.isfinite(d)) and not np.all(d > 0):
            k = int(np.argmax(~(d > 0))) + 1
            raise ValueError(
                f"run_monitor: t must be strictly increasing; t[{k}] = {t_c[k]!r} <= "
                f"t[{k - 1}] = {t_c[k - 1]!r}"
            )
        if np.all(np.isfinite(d)):
            tuning.validate(dt=d)
    inputs = MonitorInput(t, r, q, qd, qd_d, t_d, q_d, r_b)
    out = _run_monitor_jit(tuning, inputs, max_window=int(max_window))
    # the verdict margin on the classifier's own envelope (bit-identical to its own, cheaper)
    mu = _parts(tuning, inputs, 0.0, int(max_window), (out.lb, out.ub), None).mu
    return out._replace(margin=mu)


def _observe(robot, K_O, t, q, qd, tau_J, dtau_J):
    def step(state, x):
        return observer_step(robot, K_O, state, *x)

    return lax.scan(step, observer_init(q.shape[1], q.dtype), (t, q, qd, tau_J, dtau_J))[1]


_observe_jit = jax.jit(_observe)


def robot_log_input(log: Any) -> MonitorInput:
    """The :class:`MonitorInput` of a recorded robot log (:class:`jaxmon.RobotLog`).

    The residual r by the momentum observer eq. (6)-(7) (:func:`jaxmon.observer_step`, one
    ``lax.scan``) over the logged q, dq, tau_J, dtau_J with the nominal model of ``log.robot``
    (:func:`jaxmon.load_robot`) and the log's gain ``K_O``, then the log's dq_d, t_d,
    q_d(t_d) and r_b as they are. ``jaxmon monitor`` runs the NumPy reference's observer on the
    same samples instead (no JAX there).
    """
    robot = load_robot(log.robot)
    dtype = jnp.result_type(float)
    robot = robot.astype(dtype)
    t, q, qd, tau_J, dtau_J, qd_d = (
        jnp.asarray(x, dtype) for x in (log.t, log.q, log.dq, log.tau_J, log.dtau_J, log.dq_d)
    )
    if q.shape[1] != robot.n:
        raise ValueError(
            f"robot_log_input: the log has {q.shape[1]} joints; robot {log.robot!r} has {robot.n}"
        )
    r = _observe_jit(robot, jnp.asarray(log.K_O, dtype), t, q, qd, tau_J, dtau_J)
    return MonitorInput(
        t=t, r=r, q=q, qd=qd, qd_d=qd_d, t_d=jnp.asarray(log.t_d, dtype),
        q_d=jnp.asarray(log.q_d_impact, dtype), r_b=jnp.asarray(log.r_b, dtype),
    )


__all__ = [
    "STATUS_OK",
    "TRACES",
    "YET_UNKNOWN_CAP",
    "MarginParts",
    "Mode",
    "MonitorInput",
    "MonitorOutput",
    "MonitorParams",
    "MonitorSample",
    "MonitorState",
    "MonitorStepOutput",
    "margin_parts",
    "max_window_of",
    "monitor_init",
    "monitor_step",
    "robot_log_input",
    "run_monitor",
]
