"""The online monitor for a robot's 1 kHz loop: one raw sample in, the verdict out, and why.

:class:`OnlineMonitor` wraps :class:`jaxmon.reference.monitor.Monitor` with the momentum
observer (eq. 6-7) and records *why* Algorithm 1 decided: which condition failed, when, and at
which impact or joint. A control loop builds it once and calls :meth:`OnlineMonitor.update`
every sample::

    from jaxmon.reference.online import OnlineMonitor, Sample

    mon = OnlineMonitor("fig7b", t_d=0.25, q_d=q_d, r_b=6000.0, robot="panda_planar", K_O=100.0)
    while running:                                # 1 kHz
        s = read_robot_state()                    # e.g. libfranka's RobotState
        verdict = mon.update(Sample(s.time, s.q, s.dq, s.tau_J, s.dtau_J, dq_d))
        if verdict is Mode.Unexpected:
            ...                                   # e.g. switch to a safe reaction
    print(mon.why())

:func:`classify_log` runs it over a whole recorded :class:`jaxmon._src.io.logs.RobotLog` (``jaxmon
monitor``).

Sample fields (any object with these attributes; :class:`Sample` is a ready NamedTuple), joints
in the robot model's order, each a sequence of n floats (a 1-D float NumPy array is fastest):

- ``t`` [s]: sample time, strictly increasing (a * dt < 1 for the tuning's decay a);
- ``q`` [rad], ``dq`` [rad/s]: measured link position and velocity;
- ``tau_J`` [Nm]: measured joint torque;
- ``dtau_J`` [Nm/s]: its derivative, or None: then the backward difference
  (tau_J,k - tau_J,k-1) / (t_k - t_k-1) (0 at the first sample), as ``jaxmon._src.io.logs`` does
  for a log without ``dtau_J_*`` columns;
- ``dq_d`` [rad/s]: the post-impact velocity reference of eq. (14), or None for 0.

Plain NumPy / Python; nothing here imports jaxmon's JAX code.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from jaxmon.reference.monitor import Mode, Monitor
from jaxmon.reference.robot import RobotModel
from jaxmon.reference.tuning import as_tuning, load_tuning

__all__ = ["MODE_NAMES", "Failure", "OnlineMonitor", "Sample", "classify_log"]

#: the paper's spelling of the modes, by code
MODE_NAMES = ("YetUnknown", "Expected", "Unexpected", "Off")
_YET, _EXP, _UNEXP = Mode.YET_UNKNOWN, Mode.EXPECTED, Mode.UNEXPECTED


class Sample(NamedTuple):
    """One 1 kHz sample for :meth:`OnlineMonitor.update` (see the module docstring).

    Attributes:
        t: sample time [s].
        q: [n] link positions [rad].
        dq: [n] link velocities [rad/s].
        tau_J: [n] joint torques [Nm].
        dtau_J: [n] joint torque derivatives [Nm/s], or None (backward difference).
        dq_d: [n] post-impact reference velocity [rad/s], or None (0).
    """

    t: float
    q: Any
    dq: Any
    tau_J: Any
    dtau_J: Any = None
    dq_d: Any = None


class Failure(NamedTuple):
    """A condition of Algorithm 1 that failed (or, for ``xi`` / ``(9)``, kept the verdict open).

    Attributes:
        condition: "(10)", "(11)", "(12)", "(17)"; "xi" (not yet elapsed) or "(9)" (no impact
            detected) for a YetUnknown verdict.
        t: time of the sample where it was found [s].
        impact: 1-based index j of the impact concerned (0: none).
        joint: 1-based joint for (17), else None.
        value: the quantity compared (e.g. |t_j - t_d| [s], lb - e_m [rad/s]).
        bound: what it was compared with (zeta, epsilon, iota, 0, xi).
        message: one line for a person.
    """

    condition: str
    t: float
    impact: int
    joint: int | None
    value: float
    bound: float
    message: str

    def as_dict(self) -> dict:
        """JSON-ready dict (NaN / inf -> None)."""
        d = self._asdict()
        for k in ("value", "bound"):
            if not math.isfinite(d[k]):
                d[k] = None
        return d


class OnlineMonitor:
    """Momentum observer + detector + Algorithm 1, one raw sample per :meth:`update`, with reasons.

    Args:
        tuning: a tuning name ("fig7a" ... "fig8b"), a TOML path, a ``TuningParams``, or any
            object / mapping with the 8 fields.
        t_d: desired impact time [s] (10).
        q_d: [n] desired impact configuration q_d(t_d) [rad] (11).
        r_b: detection bound (9) [Nm/s], scalar or [n].
        robot: the reference robot model or its name ("panda_planar", "panda").
        K_O: observer gain [1/s], scalar or [n].
        observer_method: "trapezoid" (default, as the JAX closed loop) or "rectangle".
        joint_names: n names for the messages (default "joint 1" ...).

    Attributes:
        monitor: the wrapped :class:`Monitor` (its ``lb``, ``ub``, ``detected`` ... per sample).
        impact_times: detected impact times t_j [s] (list).
        failures: :class:`Failure` s of (10), (11), (12), (17), in the order found.
        n_samples: samples seen; t: the last sample's time (nan before any).
    """

    def __init__(
        self,
        tuning: Any,
        t_d: float,
        q_d: Any,
        r_b: Any,
        robot: RobotModel | str,
        K_O: Any,
        observer_method: str = "trapezoid",
        joint_names: Any = None,
    ):
        if isinstance(tuning, str) or hasattr(tuning, "__fspath__"):
            tuning = load_tuning(tuning)
        self.tuning = tp = as_tuning(tuning)
        self.monitor = Monitor(
            tp, t_d, q_d, r_b, robot=robot, K_O=K_O, observer_method=observer_method
        )
        self.n = n = self.monitor.n
        if joint_names is None:
            joint_names = [f"joint {i}" for i in range(1, n + 1)]
        self.joint_names = [str(s) for s in joint_names]
        if len(self.joint_names) != n:
            raise ValueError(f"joint_names has {len(self.joint_names)} entries; n = {n}")
        self._zeros = [0.0] * n
        self.reset()

    def reset(self) -> None:
        """Back to the state before the first sample."""
        self.monitor.reset()
        self.impact_times: list[float] = []
        self.failures: list[Failure] = []
        self.n_samples = 0
        self.t = math.nan
        self._post = self.monitor.post
        self._all_ok = True
        self._tau_prev = None

    # --- the 1 kHz call ---------------------------------------------------------------------

    def update(self, sample: Any) -> Mode:
        """Feed one sample (fields: see the module docstring); returns the Impact verdict.

        Raises:
            ValueError: a wrong length, a non-finite value, t not after the previous sample, or
                a * dt >= 1 (the state is left unchanged).
        """
        mon = self.monitor
        t = sample.t
        tau_J = sample.tau_J
        dtau_J = sample.dtau_J
        dq_d = sample.dq_d
        if dtau_J is None:
            dt = float(t) - mon.t_prev
            if (
                self._tau_prev is None
                or not dt > 0
                or not hasattr(tau_J, "__len__")
                or len(tau_J) != self.n
            ):
                dtau_J = self._zeros  # first sample; or bad input that update_raw reports
            else:
                dtau_J = [(a - b) / dt for a, b in zip(tau_J, self._tau_prev)]
        verdict = mon.update_raw(
            t, sample.q, sample.dq, tau_J, dtau_J, self._zeros if dq_d is None else dq_d
        )
        if dtau_J is not sample.dtau_J:
            self._tau_prev = [float(x) for x in tau_J]
        t = mon.t_prev
        self.t = t
        self.n_samples += 1
        post = mon.post
        impact_ok = True
        if mon.detected:
            impact_ok = self._on_impact(t, sample.q)
        # (17) decided this step: Post went YetUnknown -> Unexpected without (10)-(12) failing
        if post is _UNEXP and (impact_ok if mon.detected else self._post is _YET):
            self._on_envelope(t)
        self._post = post
        return verdict

    # --- reasons ----------------------------------------------------------------------------

    def _on_impact(self, t: float, q: Any) -> bool:
        """Record impact j and which of (10)-(12) failed at it (the Monitor's float forms)."""
        tp = self.tuning
        mon = self.monitor
        j = len(self.impact_times) + 1
        at = f"at impact {j} (t_j = {t:.4f} s)"
        ok = True
        dtd = abs(t - mon.t_d)
        if not dtd <= tp.zeta:
            ok = False
            self.failures.append(Failure(
                "(10)", t, j, None, dtd, tp.zeta,
                f"(10) |t_j - t_d| = {dtd * 1e3:.4g} ms > zeta = {tp.zeta * 1e3:.4g} ms {at}, "
                f"t_d = {mon.t_d:.4f} s",
            ))  # fmt: skip
        qn = math.sqrt(math.fsum([(float(a) - b) ** 2 for a, b in zip(q, mon.q_d)]))
        if not qn <= tp.epsilon:
            ok = False
            self.failures.append(Failure(
                "(11)", t, j, None, qn, tp.epsilon,
                f"(11) ||q(t_j) - q_d|| = {qn:.4g} rad > epsilon = {tp.epsilon:.4g} rad {at}",
            ))  # fmt: skip
        if self.impact_times:
            t_p = self.impact_times[-1]
            dti = abs(t - t_p)
            if not dti <= tp.iota:
                ok = False
                self.failures.append(Failure(
                    "(12)", t, j, None, dti, tp.iota,
                    f"(12) |t_j - t_(j-1)| = {dti * 1e3:.4g} ms > iota = {tp.iota * 1e3:.4g} ms "
                    f"{at}, t_(j-1) = {t_p:.4f} s",
                ))  # fmt: skip
        self.impact_times.append(t)
        self._all_ok = self._all_ok and ok
        return self._all_ok

    def _on_envelope(self, t: float) -> None:
        """Record the joints whose envelope excluded 0 by more than e_m (17) (e_m,i per joint)."""
        j = len(self.impact_times)
        m = self.monitor
        for i, (lo, hi, e_m) in enumerate(zip(m.lb.tolist(), m.ub.tolist(), m.e_m.tolist())):
            name = self.joint_names[i]
            if lo - e_m > 0.0:
                v, side = lo - e_m, f"lb - e_m = {lo - e_m:.4g} rad/s > 0"
            elif hi + e_m < 0.0:
                v, side = hi + e_m, f"ub + e_m = {hi + e_m:.4g} rad/s < 0"
            else:
                continue
            self.failures.append(Failure(
                "(17)", t, j, i + 1, v, 0.0,
                f"(17) envelope excluded 0 at t = {t:.4f} s for {name}: {side} "
                f"({(t - self.impact_times[-1]) * 1e3:.4g} ms after impact {j})",
            ))  # fmt: skip

    def open_conditions(self) -> list[Failure]:
        """Why a YetUnknown verdict is still open: no impact (9), or xi not yet elapsed."""
        if self.verdict is not _YET:
            return []
        xi = self.tuning.xi
        if not self.impact_times:
            return [Failure(
                "(9)", self.t, 0, None, math.nan, math.nan,
                "no impact detected (9): |dr/dt| never crossed r_b from below",
            )]  # fmt: skip
        t_j = self.impact_times[-1]
        return [Failure(
            "xi", self.t, len(self.impact_times), None, self.t - t_j, xi,
            f"xi = {xi * 1e3:.4g} ms not yet elapsed after impact {len(self.impact_times)} at "
            f"t_j = {t_j:.4f} s: the last sample is at t = {self.t:.4f} s "
            f"(needs t > {t_j + xi:.4f} s)",
        )]  # fmt: skip

    def superseded(self, f: Failure) -> bool:
        """Whether a later impact restarted the time window after this (17) failure.

        A new impact sets Post back to YetUnknown (Algorithm 1, rule 1) when (10)-(12) hold, so
        only the (17) failures after the last impact (and every (10)-(12) failure) decide.
        """
        return f.condition == "(17)" and f.impact < len(self.impact_times)

    def why(self) -> list[str]:
        """One line per reason for the current verdict (superseded (17) failures marked)."""
        v = self.verdict
        lines = []
        fails = [
            f"superseded by impact {f.impact + 1}: {f.message}" if self.superseded(f) else f.message
            for f in self.failures
        ]
        if v is _EXP:
            lines.append(
                f"all {len(self.impact_times)} impact(s) met (10)-(12) and (17) held over the "
                f"deciding impact's window, until xi = {self.tuning.xi * 1e3:.4g} ms after it "
                f"(verdict margin {self.monitor.margin:.4g}, >= 0 iff Expected)"
            )
            if self.monitor.margin17 < 0:
                lines.append(
                    f"a window that a later impact superseded had (17) slack "
                    f"{self.monitor.margin17:.4g} rad/s < 0 (it does not decide)"
                )
            lines += [f"pending: {m}" for m in fails]
        else:
            lines += fails
            lines += [f.message for f in self.open_conditions()]
        return lines

    # --- state ------------------------------------------------------------------------------

    @property
    def verdict(self) -> Mode:
        """The Impact mode of Algorithm 1."""
        return self.monitor.verdict

    @property
    def inst(self) -> Mode:
        """InstImpact mode (10)-(12)."""
        return self.monitor.inst

    @property
    def post(self) -> Mode:
        """Post-Impact mode (17)-(18)."""
        return self.monitor.post

    @property
    def margin(self) -> float:
        """The signed verdict margin so far (>= 0 iff :attr:`verdict` is Expected; nan before
        the first sample): :attr:`jaxmon.reference.monitor.Monitor.margin`."""
        return self.monitor.margin

    @property
    def margin17(self) -> float:
        """The smallest (17) slack so far over every impact's window [rad/s] (+inf until (17) is
        evaluated under (18)); negative with an Expected verdict when a later impact restarted
        the window."""
        return self.monitor.margin17

    def report(self) -> dict:
        """The state as one JSON-ready dict (modes by the paper's names; inf / nan -> None)."""
        mg, m17 = self.monitor.margin, self.monitor.margin17
        return {
            "verdict": MODE_NAMES[self.verdict],
            "impact_times": list(self.impact_times),
            "failed_conditions": [
                {**f.as_dict(), "superseded": self.superseded(f)}
                for f in self.failures + self.open_conditions()
            ],
            "why": self.why(),
            "inst": MODE_NAMES[self.inst],
            "post": MODE_NAMES[self.post],
            "margin": mg if math.isfinite(mg) else None,
            "margin17": m17 if math.isfinite(m17) else None,
            "n_samples": self.n_samples,
            "n_impacts": len(self.impact_times),
            "t_end": self.t if math.isfinite(self.t) else None,
            "t_d": self.monitor.t_d,
        }


def classify_log(log: Any, tuning: Any, record: bool = False) -> tuple[OnlineMonitor, dict | None]:
    """Run the online monitor over a :class:`jaxmon._src.io.logs.RobotLog`, sample by sample.

    Args:
        log: the validated log.
        tuning: a reference ``TuningParams`` (or anything ``OnlineMonitor`` takes).
        record: also return the per-sample envelope and detections (for plots).

    Returns:
        (monitor, trace): the :class:`OnlineMonitor` after the last sample and, with ``record``,
        a dict with ``lb``, ``ub`` [T, n] and ``detected`` [T] (else None).

    Raises:
        ValueError: a sample the monitor refuses (message prefixed with the sample index).
    """
    given = log.meta.get("joint_names")
    names = [f"joint {i + 1}" + (f" ({given[i]})" if given else "") for i in range(log.n)]
    mon = OnlineMonitor(
        tuning, log.t_d, log.q_d_impact, log.r_b, log.robot, log.K_O, joint_names=names
    )
    T, n = log.q.shape
    trace = None
    if record:
        trace = {"lb": np.empty((T, n)), "ub": np.empty((T, n)), "detected": np.empty(T, bool)}
    t = log.t.tolist()
    q, dq, tau, dtau, dqd = log.q, log.dq, log.tau_J, log.dtau_J, log.dq_d
    for k in range(T):
        try:
            mon.update(Sample(t[k], q[k], dq[k], tau[k], dtau[k], dqd[k]))
        except ValueError as exc:
            raise ValueError(f"sample {k}: {exc}") from None
        if record:
            trace["lb"][k] = mon.monitor.lb
            trace["ub"][k] = mon.monitor.ub
            trace["detected"][k] = mon.monitor.detected
    return mon, trace
