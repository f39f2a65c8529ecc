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
        margin: () hard margin of (17): the minimum, over the steps where Algorithm 1 evaluated
            (17) with (18) true while PostImpact was YetUnknown, of
            min_i min(ub_i + e_m,i, e_m,i - lb_i); +inf if never evaluated; nan if ``nan_seen`` or
            ``invalid``. Negative iff (17) failed at such a step.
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


_TRACES = {"run_monitor": 0}  # incremented when _run_monitor_jit is traced (tests: no retrace)


@functools.partial(jax.jit, static_argnames=("max_window",))
def _run_monitor_jit(tuning, t, r, q, qd, qd_d, t_d, q_d, r_b, *, max_window):
    _TRACES["run_monitor"] += 1
    n = r.shape[1]
    dtype = r.dtype
    params = MonitorParams(tuning, t_d, q_d, r_b)

    def step(state, sample):
        return monitor_step(params, state, MonitorSample(*sample))

    final, out = lax.scan(step, monitor_init(n, max_window, dtype), (t, r, q, qd, qd_d))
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
        margin=jnp.where(bad, jnp.nan, cls.margin),
    )


def run_monitor(
    tuning: Tuning,
    t: jax.Array,
    r: jax.Array,
    q: jax.Array,
    qd: jax.Array,
    qd_d: jax.Array,
    t_d: jax.Array,
    q_d: jax.Array,
    r_b: jax.Array,
    *,
    max_window: int | None = None,
) -> MonitorOutput:
    """Run the monitor (eq. 8-18, Algorithm 1) over a recorded log of ONE scenario.

    One ``lax.scan`` of :func:`monitor_step`; ``jax.vmap`` it over a leading batch axis of all
    inputs, the tuning included.

    Args:
        tuning: one :class:`Tuning` (fields scalar here, e_m a scalar or [n] per joint;
            batched under ``vmap``).
        t: [T] sample times (strictly increasing).
        r: [T, n] observer residual; q, qd: [T, n] joint positions / velocities; qd_d: [T, n]
            desired (post-impact reference) joint velocity; e_vel = qd - qd_d (eq. 14).
        t_d: () desired impact time; q_d: [n] desired impact configuration.
        r_b: () or [n] detection threshold on |dr/dt| (eq. 9).
        max_window: static capacity of the envelope's shift register (>= m_max). Default: the
            concrete ``tuning.m_max``; required when m_max is traced (inside ``jit`` / ``vmap``).

    Returns:
        :class:`MonitorOutput`.

    Raises:
        ValueError: bad shapes, a missing / too small ``max_window``, and, for concrete inputs,
            an invalid tuning (incl. a dt >= 1) or a non-increasing t. NaN samples do not raise:
            they are reported by ``nan_seen`` and force Unexpected.
    """
    t = jnp.asarray(t)
    dtype = jnp.result_type(t, r, q, qd, qd_d, float)
    t = t.astype(dtype)
    r, q, qd, qd_d = (jnp.asarray(x, dtype) for x in (r, q, qd, qd_d))
    q_d = jnp.asarray(q_d, dtype)
    t_d = jnp.asarray(t_d, dtype)
    r_b = jnp.asarray(r_b, dtype)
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
                "shift register's size cannot be derived from it; pass max_window=<int >= every m_max>"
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
    return _run_monitor_jit(tuning, t, r, q, qd, qd_d, t_d, q_d, r_b, max_window=int(max_window))


__all__ = [
    "Mode",
    "MonitorOutput",
    "MonitorParams",
    "MonitorSample",
    "MonitorState",
    "MonitorStepOutput",
    "monitor_init",
    "monitor_step",
    "run_monitor",
]
