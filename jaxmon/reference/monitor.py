"""Plain-NumPy / plain-Python reference of the aim-aware collision monitor (one sample at a time).

The momentum observer eq. (6)-(7), the impact detector eq. (8)-(9), the causal envelope filter
eq. (15)-(16) and the classifier eq. (10)-(12), (17)-(18), Algorithm 1, written independently of
jaxmon's JAX code (nothing here imports it). A robot's 1 kHz loop would run :class:`Monitor`;
:func:`run_monitor` runs the very same per-sample step over a recorded log.

Exactly this reading of the paper, sample index k = 0, 1, ..., T - 1:

- Detector: dr_k = (r_k - r_{k-1}) / (t_k - t_{k-1}) for k >= 1, dr_0 = 0 (eq. 8). Step k >= 1
  is an impact time iff for some joint i, |dr_{k,i}| >= r_b,i and |dr_{k-1,i}| < r_b,i (eq. 9).
  Step 0 is never an impact time.
- Envelope over e_vel = qd - qd_d (eq. 14): x_min, x_max over samples max(0, k - m) .. k
  (eq. 15), then lb_k = min(x_min, (1 - a dt) lb_{k-1} + a dt x_min), likewise ub with max
  (eq. 16), dt = t_k - t_{k-1}. lb_0 = ub_0 = e_vel,0.
- Algorithm 1. Start: Impact = YetUnknown, Inst = YetUnknown, Post = Off, m = 1. At step k:

  1. if k is an impact time: m = 1; record t_j = t_k, q(t_j); if (10) |t_j - t_d| <= zeta,
     (11) ||q(t_j) - q_d||_2 <= epsilon and (12) |t_j - t_{j-1}| <= iota hold for ALL impacts
     recorded so far (a violation at an earlier impact makes every later one Unexpected), then
     Inst = Expected, Post = YetUnknown, else Inst = Post = Unexpected; lb_k = ub_k = e_vel,k.
     Else (k >= 1) lb_k, ub_k by eq. (15)-(16) with window m, from lb_{k-1}, ub_{k-1}.
  2. if Post = YetUnknown: if NOT (17) [for all joints i lb_k,i - e_m,i <= 0 <= ub_k,i + e_m,i]
     and (18) [t_k >= m_c dt + t_j] then Post = Unexpected, else if t_k - t_j > xi then
     Post = Expected. e_m,i = e_m for every joint, or the tuning gives one e_m per joint.
  3. if Post is neither YetUnknown nor Off and t_k - t_j > xi: Impact = Expected if Inst and
     Post are both Expected, else Unexpected. (Impact keeps its value across a later impact
     until this rule fires again.)
  4. if m < m_max: m = m + 1.

  dt = t_k - t_{k-1}; at k = 0 nothing uses dt (no impact, Post = Off), so the online monitor
  needs no look-ahead.

Floating-point forms, exactly as evaluated (the JAX side uses the same so that the integer
outputs agree bit for bit): ``abs((r_k - r_p) / (t_k - t_p)) >= r_b``;
``abs(t_j - t_d) <= zeta``; ``sqrt(sum((q_j - q_d) ** 2)) <= epsilon``;
``abs(t_j - t_prev_impact) <= iota``; ``adt = a * dt``; ``(1 - adt) * lb + adt * x_min``;
``not (lb_i - e_m,i <= 0 and 0 <= ub_i + e_m,i)``; ``t_k >= m_c * dt + t_j``; ``t_k - t_j > xi``.

Two margins of a run:

- ``margin``: the signed verdict margin mu, >= 0 iff the verdict is Expected, kept step by step
  (:func:`jaxmon.reference.margin.verdict_margin` gives it from a whole log's arrays, the
  definition is there): min of the scaled slacks of (10)-(12) over the impacts up to the last
  decided one and of (17) over that impact's window; YetUnknown strictly negative.
- ``margin17``: the smallest (17) slack [rad/s], the minimum over the steps where rule 2
  evaluated (17) with (18) true while Post was YetUnknown (every impact's window), of min over
  joints of min(ub_i + e_m,i, e_m,i - lb_i); +inf if never. It is negative exactly when some
  such step violated (17), which an Expected verdict allows when a later impact restarted Post.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

import numpy as np

from jaxmon.reference._checks import check_finite, check_rb, check_sample, check_signal, check_time
from jaxmon.reference.margin import YET_UNKNOWN_CAP
from jaxmon.reference.observer import MomentumObserver
from jaxmon.reference.robot import RobotModel
from jaxmon.reference.tuning import as_tuning, e_m_per_joint

__all__ = ["Mode", "Monitor", "MonitorResult", "detect_impacts", "envelope", "run_monitor"]



class Mode(enum.IntEnum):
    """Classifier modes of Algorithm 1 (Impact, InstImpact, Post-Impact)."""

    YET_UNKNOWN = 0
    EXPECTED = 1
    UNEXPECTED = 2
    OFF = 3
    # the paper's spelling (also jaxmon.Mode's), as aliases
    YetUnknown = 0
    Expected = 1
    Unexpected = 2
    Off = 3


_YET, _EXP, _UNEXP, _OFF = 0, 1, 2, 3  # plain ints in the hot path
_MODES = tuple(Mode)


# ------------------------------------------------------------------------------------------
# Detector, eq. (8)-(9), and envelope, eq. (15)-(16), over whole signals
# ------------------------------------------------------------------------------------------


def detect_impacts(t: Any, r: Any, r_b: Any) -> np.ndarray:
    """Impact times by eq. (8)-(9): ``[T]`` bool (step 0 never; dr_0 = 0).

    Args:
        t: [T] strictly increasing sample times.
        r: [T, n] observer residuals.
        r_b: detection bound, scalar or [n], > 0.
    """
    t = check_time(t)
    r = np.asarray(r, dtype=float)
    if r.ndim != 2 or r.shape[0] != t.shape[0]:
        raise ValueError(f"r has shape {r.shape}; allowed: [T, n] with T = {t.shape[0]}")
    check_finite(r, "r")
    rb = np.asarray(check_rb(r_b, r.shape[1]))
    dr = np.zeros_like(r)
    dr[1:] = (r[1:] - r[:-1]) / (t[1:] - t[:-1])[:, None]  # eq. (8)
    over = np.abs(dr) >= rb
    hit = np.zeros(t.shape[0], bool)
    hit[1:] = (over[1:] & ~over[:-1]).any(axis=1)  # eq. (9)
    return hit


def envelope(x: Any, window: int, decay: float, dt: Any) -> tuple[np.ndarray, np.ndarray]:
    """Causal envelope filter eq. (15)-(16) with a fixed window.

    lb_0 = ub_0 = x_0; for k >= 1, x_min / x_max over samples max(0, k - window) .. k (15),
    lb_k = min(x_min, (1 - a dt) lb_{k-1} + a dt x_min), ub_k likewise with max (16), a = decay.

    Args:
        x: [T, n] (or [T]) signal.
        window: m >= 0, samples back (the window holds up to m + 1 samples).
        decay: a > 0 [1/s].
        dt: sampling time, scalar, or [T] per step (entry k = t_k - t_{k-1}; entry 0 unused).

    Returns:
        (lb, ub), each shaped like x.
    """
    x = np.asarray(x, dtype=float)
    vec = x.ndim == 1
    if vec:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"x has shape {x.shape}; allowed: [T, n] or [T] with T >= 1")
    check_finite(x, "x")
    if int(window) != window or window < 0:
        raise ValueError(f"window = {window!r}; allowed: an integer >= 0")
    window = int(window)
    decay = float(decay)
    if not (math.isfinite(decay) and decay > 0):
        raise ValueError(f"decay = {decay!r}; allowed: a finite value > 0")
    T = x.shape[0]
    dts = np.asarray(dt, dtype=float)
    dts = np.full(T, float(dts)) if dts.ndim == 0 else dts
    if dts.shape != (T,):
        raise ValueError(f"dt has shape {dts.shape}; allowed: a scalar or [{T}]")
    check_finite(dts[1:], "dt[1:]")
    if T > 1 and ((dts[1:] <= 0).any() or (decay * dts[1:] >= 1).any()):
        k = int(np.argmax((dts[1:] <= 0) | (decay * dts[1:] >= 1))) + 1
        raise ValueError(f"dt[{k}] = {float(dts[k])!r}; allowed: dt > 0 with decay * dt < 1")
    # eq. (15): sliding min / max over samples max(0, k - window) .. k
    pad = np.concatenate([np.repeat(x[:1], window, axis=0), x], axis=0)
    win = np.lib.stride_tricks.sliding_window_view(pad, window + 1, axis=0)  # [T, n, m+1]
    xmin, xmax = win.min(axis=2), win.max(axis=2)
    lb = np.empty_like(x)
    ub = np.empty_like(x)
    lb[0] = ub[0] = x[0]
    for k in range(1, T):  # eq. (16)
        adt = decay * dts[k]
        lb[k] = np.minimum(xmin[k], (1 - adt) * lb[k - 1] + adt * xmin[k])
        ub[k] = np.maximum(xmax[k], (1 - adt) * ub[k - 1] + adt * xmax[k])
    return (lb[:, 0], ub[:, 0]) if vec else (lb, ub)


# ------------------------------------------------------------------------------------------
# The monitor: detector + envelope + Algorithm 1, one sample at a time
# ------------------------------------------------------------------------------------------


class Monitor:
    """Online aim-aware collision monitor (Algorithm 1), one 1 kHz sample per :meth:`update`.

    Args:
        tuning: :class:`TuningParams`, any object with the 8 fields (e.g. ``jm.Tuning``), or a
            mapping.
        t_d: desired impact time [s] (10).
        q_d: [n] desired impact configuration (11).
        r_b: detection bound (9), scalar or [n], > 0.
        robot, K_O: optional; with both, :meth:`update_raw` runs a :class:`MomentumObserver`
            on (q, qd, tau_J, dtau_J) and feeds its residual to :meth:`update`.
        observer_method: the observer's discretisation, "trapezoid" (default) or "rectangle".

    Attributes (after each update; lists of n floats or Mode values):
        impact, inst, post: the modes of Algorithm 1 (impact is the verdict).
        detected: whether this sample was an impact time (9).
        lb, ub: the envelope of e_vel.
        k: samples seen; n_impacts; first_impact_t (nan before any); t_j (last impact time);
        margin: the signed verdict margin so far (nan before any sample; module docstring);
        margin17: the smallest (17) slack so far (+inf until a step evaluates (17) under (18)).
    """

    def __init__(
        self,
        tuning: Any,
        t_d: float,
        q_d: Any,
        r_b: Any,
        robot: RobotModel | str | None = None,
        K_O: Any = None,
        observer_method: str = "trapezoid",
    ):
        tp = as_tuning(tuning)
        self.tuning = tp
        qd_ = np.asarray(q_d, dtype=float)
        if qd_.ndim != 1 or qd_.shape[0] < 1:
            raise ValueError(f"q_d has shape {qd_.shape}; allowed: [n] with n >= 1")
        check_finite(qd_, "q_d")
        self.n = n = qd_.shape[0]
        self.q_d = qd_.tolist()
        self.t_d = float(t_d)
        if not math.isfinite(self.t_d):
            raise ValueError(f"t_d = {t_d!r}; allowed: a finite time")
        self.r_b = check_rb(r_b, n)
        self.observer = None
        if (robot is None) != (K_O is None):
            raise ValueError("give both robot and K_O (observer included) or neither")
        if robot is not None:
            self.observer = MomentumObserver(robot, K_O, observer_method)
            if self.observer.n != n:
                raise ValueError(f"q_d has {n} entries; robot has n = {self.observer.n}")
        self._win = tp.m_max + 1  # the longest window holds m_max + 1 samples
        # the tuning as plain floats (attribute access in the hot path)
        self._m_max, self._m_c, self._a = tp.m_max, tp.m_c, tp.a
        self._epsilon, self._zeta, self._xi = tp.epsilon, tp.zeta, tp.xi
        self._e_m, self._iota = e_m_per_joint(tp, n), tp.iota  # e_m: n floats
        self.reset()

    def reset(self) -> None:
        """Back to the initial state of Algorithm 1 (and of the observer, if any)."""
        n = self.n
        self.k = 0
        self.t_prev = -math.inf
        self._r_prev = [0.0] * n
        self._over_prev = [False] * n  # |dr_{k-1}| >= r_b
        self._hist = [[] for _ in range(n)]  # e_vel history per joint (the last <= 2 windows)
        self._lb = [0.0] * n
        self._ub = [0.0] * n
        self.m = 1
        self._impact = _YET
        self._inst = _YET
        self._post = _OFF
        self.detected = False
        self.t_j = math.nan
        self._all_ok = True  # (10)-(12) held at every impact so far
        self.n_impacts = 0
        self.first_impact_t = math.nan
        self.margin17 = math.inf
        # the verdict margin, step by step: max |dr| / r_b (no impact yet, eq. 8-9), the (10)-(12)
        # slacks up to the current impact, its (17) window's slack, the last decided impact's mu
        self._ratio = 0.0
        self._inst_min = math.inf
        self._cur_inst = math.inf
        self._cur_post = math.inf
        self._cur_open = False
        self._decided_mu = None
        if self.observer is not None:
            self.observer.reset()

    @property
    def margin(self) -> float:
        """The signed verdict margin of the samples so far (>= 0 iff :attr:`verdict` is
        Expected; nan before the first sample)."""
        if self._decided_mu is not None:
            return self._decided_mu
        if self.k == 0:
            return math.nan
        if self.n_impacts:  # impacts, none decided: how far the log is from t_j + xi
            return min((self.t_prev - self.t_j - self._xi) / self._xi, YET_UNKNOWN_CAP)
        return min(self._ratio - 1.0, YET_UNKNOWN_CAP)  # no impact: how far (9) was from firing

    @property
    def verdict(self) -> Mode:
        """The current Impact verdict of Algorithm 1."""
        return _MODES[self._impact]

    @property
    def impact(self) -> Mode:
        """Impact mode (the verdict)."""
        return _MODES[self._impact]

    @property
    def inst(self) -> Mode:
        """InstImpact mode."""
        return _MODES[self._inst]

    @property
    def post(self) -> Mode:
        """Post-Impact mode."""
        return _MODES[self._post]

    @property
    def lb(self) -> np.ndarray:
        """[n] lower envelope of e_vel at the last sample."""
        return np.array(self._lb)

    @property
    def ub(self) -> np.ndarray:
        """[n] upper envelope of e_vel at the last sample."""
        return np.array(self._ub)

    @property
    def e_m(self) -> np.ndarray:
        """[n] the tuning's e_m per joint (eq. 17) [rad/s]."""
        return np.array(self._e_m)

    def update(self, t: float, r: Any, q: Any, qd: Any, qd_d: Any) -> Mode:
        """Feed one sample (t, r, q, qd, qd_d); returns the Impact verdict.

        Raises:
            ValueError: a wrong length, a non-finite value, t not after the previous sample, or
                a * dt >= 1 (the state is left unchanged).
        """
        n = self.n
        t = float(t)
        if not math.isfinite(t) or t <= self.t_prev:
            raise ValueError(f"t = {t!r}; allowed: finite and > the previous t {self.t_prev!r}")
        if self.k and self.tuning.a * (t - self.t_prev) >= 1.0:
            raise ValueError(
                f"t = {t!r}: dt = {t - self.t_prev!r} gives a * dt >= 1; allowed: a * dt < 1"
            )
        self._step(
            t, check_sample(r, n, "r"), check_sample(q, n, "q"), check_sample(qd, n, "qd"),
            check_sample(qd_d, n, "qd_d"),
        )  # fmt: skip
        return _MODES[self._impact]

    def update_raw(self, t: float, q: Any, qd: Any, tau_J: Any, dtau_J: Any, qd_d: Any) -> Mode:
        """Observer included: r from (q, qd, tau_J, dtau_J) by eq. (6)-(7), then :meth:`update`."""
        if self.observer is None:
            raise ValueError("update_raw needs Monitor(..., robot=..., K_O=...)")
        n = self.n
        t = float(t)
        if not math.isfinite(t) or t <= self.t_prev:
            raise ValueError(f"t = {t!r}; allowed: finite and > the previous t {self.t_prev!r}")
        if self.k and self.tuning.a * (t - self.t_prev) >= 1.0:
            raise ValueError(f"t = {t!r}: a * dt >= 1; allowed: a * dt < 1")
        q, qd = check_sample(q, n, "q"), check_sample(qd, n, "qd")
        tau_J, dtau_J = check_sample(tau_J, n, "tau_J"), check_sample(dtau_J, n, "dtau_J")
        qd_d = check_sample(qd_d, n, "qd_d")
        r = self.observer.update(t, q, qd, tau_J, dtau_J, check=False)
        self._step(t, r, q, qd, qd_d)
        return _MODES[self._impact]

    def _step(self, t: float, r: list, q: list, qd: list, qd_d: list) -> None:
        """One step of eq. (8)-(9), (15)-(16) and Algorithm 1 on checked float lists.

        Plain Python floats on purpose: for n <= 7 NumPy's per-call overhead would dominate.
        """
        k = self.k
        hist = self._hist
        win2 = 2 * self._win
        # --- e_vel (14) into the window history; detector (8)-(9), dr_0 = 0
        if k == 0:
            dt = math.nan  # nothing uses dt at k = 0 (no impact; Post = Off)
            for h, a, b in zip(hist, qd, qd_d):
                h.append(a - b)
            over = [0.0 >= b for b in self.r_b]
            detected = False
        else:
            dt = t - self.t_prev
            over = []
            detected = False
            for h, a, b, ri, rp, rb, op in zip(
                hist, qd, qd_d, r, self._r_prev, self.r_b, self._over_prev
            ):
                h.append(a - b)
                if len(h) > win2:
                    del h[: -self._win]
                x = abs((ri - rp) / dt)
                o = x >= rb  # (8), (9)
                if x / rb > self._ratio:
                    self._ratio = x / rb
                over.append(o)
                if o and not op:
                    detected = True
        self._r_prev = r
        self._over_prev = over
        self.detected = detected
        post = self._post
        # --- Algorithm 1
        if detected:
            self.m = 1
            qn = math.sqrt(math.fsum([(a - b) ** 2 for a, b in zip(q, self.q_d)]))
            ok = abs(t - self.t_d) <= self._zeta and qn <= self._epsilon  # (10), (11)
            s_inst = min((self._zeta - abs(t - self.t_d)) / self._zeta,
                         (self._epsilon - qn) / self._epsilon)
            if self.n_impacts:
                ok = ok and abs(t - self.t_j) <= self._iota  # (12)
                s_inst = min(s_inst, (self._iota - abs(t - self.t_j)) / self._iota)
            else:
                self.first_impact_t = t
            self._inst_min = min(self._inst_min, s_inst)
            self._cur_inst, self._cur_post, self._cur_open = self._inst_min, math.inf, True
            self._all_ok = self._all_ok and ok
            self.t_j = t
            self.n_impacts += 1
            if self._all_ok:
                self._inst, post = _EXP, _YET
            else:
                self._inst, post = _UNEXP, _UNEXP
            lb = [h[-1] for h in hist]
            ub = list(lb)
        elif k == 0:
            lb = [h[-1] for h in hist]
            ub = list(lb)
        else:  # eq. (15)-(16), window m: samples max(0, k - m) .. k
            L = -(min(k, self.m) + 1)
            adt = self._a * dt
            c = 1.0 - adt
            lb, ub = [], []
            for h, lo, hi in zip(hist, self._lb, self._ub):
                w = h[L:]
                xmin = min(w)
                xmax = max(w)
                lo = c * lo + adt * xmin
                hi = c * hi + adt * xmax
                lb.append(xmin if xmin < lo else lo)  # noqa: FURB136 (min() is slower here)
                ub.append(xmax if xmax > hi else hi)  # noqa: FURB136
        self._lb = lb
        self._ub = ub
        t_j = self.t_j
        if post == _YET:
            c18 = t >= self._m_c * dt + t_j  # (18)
            ok17 = True  # (17)
            mg = math.inf
            for lo, hi, e_m in zip(lb, ub, self._e_m):
                if not (lo - e_m <= 0.0 <= hi + e_m):
                    ok17 = False
                mg = min(mg, hi + e_m, e_m - lo)
            if c18 and mg < self.margin17:
                self.margin17 = mg
            if not ok17 and c18:
                post = _UNEXP
            elif t - t_j > self._xi:
                post = _EXP
        self._post = post
        if self._cur_open:  # the verdict margin's window: (18), up to the first step past xi
            if t >= self._m_c * dt + t_j:
                for lo, hi, e_m in zip(lb, ub, self._e_m):
                    e_s = e_m if e_m > 0 else 1.0
                    self._cur_post = min(self._cur_post, (hi + e_m) / e_s, (e_m - lo) / e_s)
            if t - t_j > self._xi:
                self._cur_open = False
                p = self._cur_post
                self._decided_mu = self._cur_inst if math.isinf(p) else min(self._cur_inst, p)
        if post != _YET and post != _OFF and t - t_j > self._xi:
            self._impact = _EXP if (self._inst == _EXP and post == _EXP) else _UNEXP
        if self.m < self._m_max:
            self.m += 1
        self.k = k + 1
        self.t_prev = t


@dataclasses.dataclass(frozen=True)
class MonitorResult:
    """Algorithm 1 over a whole log.

    Attributes:
        impact, inst, post: [T] int, Mode codes (0 YetUnknown, 1 Expected, 2 Unexpected, 3 Off).
        lb, ub: [T, n] envelope of e_vel.
        detected: [T] bool, impact times (9).
        verdict: the Impact mode at the last sample.
        n_impacts: number of detected impacts.
        first_impact_t: time of the first detected impact (nan if none).
        margin: the signed verdict margin (>= 0 iff ``verdict`` is Expected; module docstring).
        margin17: the smallest (17) slack [rad/s] (+inf if never evaluated under (18)).
    """

    impact: np.ndarray
    inst: np.ndarray
    post: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    detected: np.ndarray
    verdict: Mode
    n_impacts: int
    first_impact_t: float
    margin: float
    margin17: float


def run_monitor(
    tuning: Any,
    t: Any,
    r: Any,
    q: Any,
    qd: Any,
    qd_d: Any,
    t_d: float,
    q_d: Any,
    r_b: Any,
) -> MonitorResult:
    """Run the detector and Algorithm 1 over a log, sample by sample (:class:`Monitor`'s step).

    Args:
        tuning: see :class:`Monitor`.
        t: [T] strictly increasing times.
        r: [T, n] observer residuals; q, qd, qd_d: [T, n] positions, velocities, desired
            (post-impact reference) velocities.
        t_d: desired impact time; q_d: [n] desired impact configuration; r_b: scalar or [n].

    Raises:
        ValueError: mismatched shapes, non-increasing t, non-finite samples, a * dt >= 1, or an
            invalid tuning, naming the argument and the index.
    """
    tp = as_tuning(tuning)
    t = check_time(t)
    r = np.asarray(r, dtype=float)
    if r.ndim != 2 or r.shape[0] != t.shape[0] or r.shape[1] < 1:
        raise ValueError(f"r has shape {r.shape}; allowed: [T, n] with T = len(t) = {len(t)}")
    shape = r.shape
    r = check_signal(r, "r", shape)
    q = check_signal(q, "q", shape)
    qd = check_signal(qd, "qd", shape)
    qd_d = check_signal(qd_d, "qd_d", shape)
    if np.shape(q_d) != (shape[1],):
        raise ValueError(f"q_d has shape {np.shape(q_d)}; allowed: ({shape[1]},) like r[k]")
    if t.shape[0] > 1:
        adt = tp.a * np.diff(t)
        if (adt >= 1).any():
            k = int(np.argmax(adt >= 1)) + 1
            raise ValueError(
                f"t[{k}] - t[{k - 1}] = {float(t[k] - t[k - 1])!r} gives a * dt >= 1 "
                f"(a = {tp.a}); allowed: a * dt < 1"
            )
    mon = Monitor(tp, t_d, q_d, r_b)
    T = shape[0]
    impact = np.empty(T, np.int64)
    inst = np.empty(T, np.int64)
    post = np.empty(T, np.int64)
    detected = np.empty(T, bool)
    lb = np.empty(shape)
    ub = np.empty(shape)
    rl, ql, qdl, qddl = r.tolist(), q.tolist(), qd.tolist(), qd_d.tolist()
    step = mon._step
    for k, tk in enumerate(t.tolist()):
        step(tk, rl[k], ql[k], qdl[k], qddl[k])
        impact[k] = mon._impact
        inst[k] = mon._inst
        post[k] = mon._post
        detected[k] = mon.detected
        lb[k] = mon._lb
        ub[k] = mon._ub
    return MonitorResult(
        impact=impact,
        inst=inst,
        post=post,
        lb=lb,
        ub=ub,
        detected=detected,
        verdict=Mode(int(impact[-1])),
        n_impacts=mon.n_impacts,
        first_impact_t=mon.first_impact_t,
        margin=mon.margin,
        margin17=mon.margin17,
    )
