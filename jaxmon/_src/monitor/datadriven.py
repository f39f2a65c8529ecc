"""Data-driven post-impact reference (paper Sec. IV-B): qd_d of eq. (14) from nominal runs.

On the real robot the paper replaced the model-based post-impact reference (the impact map
eq. 4 embedded in the reference-spreading trajectories) by "data-driven predictions extracted
from post-impact motion behavior of the [...] nominal impact scenarios in the nominal condition
beta = 0". This module does that extraction:

- **aligned**: each nominal run at its FIRST detected impact k_i, found from the log itself by
  the NumPy reference's momentum observer eq. (6)-(7) on the logged q, dq, tau_J, dtau_J and the
  detector eq. (8)-(9) with the log's r_b and K_O (exactly what ``jaxmon monitor`` detects), so
  tau = t - t_(k_i) = 0 is the sample of the first detection in every run; runs share the rate
  dt, so the alignment is a whole-sample shift (no resampling);
- **averaged**: the measured joint velocity dq over the runs, sample by sample on the common
  grid tau_j = j dt (mean and, as the spread, the standard deviation over runs, ddof = 0);
- **window** [0, T]: from the first detection to the end of the shortest run,
  T = min_i (t_end,i - t_(k_i)); ``window=`` may shorten it.

The mean is the reference: it holds the gross velocity jump (dq just before vs after the
impact) and the post-impact motion that follows, oscillations included (averaged over runs).
:func:`apply_reference` replaces a log's dq_d from ITS first detected impact k on by the
reference shifted there (dq_d[k + j] = mean[j]; after T the last value is held); before k the
log's own dq_d is kept (the classifier does not look at e_vel before the first impact).
:func:`biased` scales the jump, mean - dq_minus, by 1 + b (dq_minus: the mean velocity at the
sample before the detection), to study how a biased prediction skews the classification (the
paper's explanation of Fig. 8's asymmetry).

A reference is saved as JSON (:data:`REFERENCE_FORMAT`). NumPy only (no JAX); errors are
:class:`ReferenceError` (a :class:`jaxmon._src.io.logs.LogError`) with one line.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxmon._src.io.robot_log import RATE_TOL, LogError, RobotLog
from jaxmon.reference.monitor import detect_impacts
from jaxmon.reference.observer import momentum_observer

__all__ = [
    "REFERENCE_FORMAT",
    "Reference",
    "ReferenceError",
    "apply_reference",
    "biased",
    "build_reference",
    "first_impact_index",
    "load_reference",
    "reference_from_logs",
    "reference_values",
    "save_reference",
]

REFERENCE_FORMAT = "jaxmon-reference/1"
#: nominal runs "of the same trajectory": their sidecars' q_d(t_d) agree to this [rad] ...
Q_D_TOL = 1e-3
#: ... and their t_d to this fraction of dt
T_D_TOL = 0.5


class ReferenceError(LogError):
    """A bad reference, or logs a reference cannot be built from / applied to (one line)."""


@dataclasses.dataclass(frozen=True)
class Reference:
    """A data-driven post-impact joint velocity reference.

    Attributes:
        tau: [K] time since the first detected impact, j dt, j = 0 .. K - 1 [s].
        dq: [K, n] mean measured joint velocity over the runs [rad/s] (the reference).
        dq_std: [K, n] its standard deviation over the runs (0 for one run).
        dq_minus: [n] mean joint velocity at the sample before the first detection [rad/s].
        dt: the runs' sampling step [s].
        robot: robot model name; joint_names: its n joints.
        t_d: () desired impact time of the runs [s]; q_d: [n] q_d(t_d) [rad].
        sources: the runs' files (or names); impact_times: [runs] each one's first detected
            impact time [s].
        bias: the jump's relative bias applied (:func:`biased`; 0 for an extracted reference).
    """

    tau: np.ndarray
    dq: np.ndarray
    dq_std: np.ndarray
    dq_minus: np.ndarray
    dt: float
    robot: str
    joint_names: tuple[str, ...]
    t_d: float
    q_d: np.ndarray
    sources: tuple[str, ...]
    impact_times: tuple[float, ...]
    bias: float = 0.0

    @property
    def n(self) -> int:
        """Joint count."""
        return int(self.dq.shape[1])

    @property
    def window(self) -> float:
        """T: the reference's last time since the impact [s]."""
        return float(self.tau[-1])

    @property
    def n_runs(self) -> int:
        return len(self.sources)


def first_impact_index(log: RobotLog) -> int | None:
    """Index of the log's first detected impact (eq. 6-9, as ``jaxmon monitor``), or None."""
    r = momentum_observer(log.robot, log.K_O, log.t, log.q, log.dq, log.tau_J, log.dtau_J)
    hit = np.flatnonzero(detect_impacts(log.t, r, log.r_b))
    return int(hit[0]) if hit.size else None


def build_reference(
    dq: Sequence[np.ndarray],
    impact_index: Sequence[int],
    dt: float,
    *,
    robot: str,
    t_d: float,
    q_d: Any,
    joint_names: Sequence[str] | None = None,
    sources: Sequence[str] | None = None,
    t: Sequence[np.ndarray] | None = None,
    window: float | None = None,
) -> Reference:
    """The reference from runs given as arrays (see the module docstring for the method).

    Args:
        dq: per run, [T_i, n] measured joint velocities at the fixed rate dt.
        impact_index: per run, the sample of its first detected impact (>= 1).
        dt: the common sampling step [s].
        robot, t_d, q_d, joint_names: recorded in the reference.
        sources: per run, a name (default ``run 1`` ...).
        t: per run, [T_i] sample times (for the recorded impact times; default k dt).
        window: shorten the window to [0, window] [s] (default: to the shortest run's end).

    Raises:
        ReferenceError: no runs, mismatched joint counts, an impact index out of range, a
            window longer than the shortest run.
    """
    if len(dq) == 0:
        raise ReferenceError("no nominal runs given")
    if len(impact_index) != len(dq):
        raise ReferenceError(f"{len(dq)} runs but {len(impact_index)} impact indices")
    sources = (tuple(sources) if sources is not None
               else tuple(f"run {i + 1}" for i in range(len(dq))))
    dq = [np.asarray(x, float) for x in dq]
    n = dq[0].shape[1]
    for src, x, k in zip(sources, dq, impact_index):
        if x.ndim != 2 or x.shape[1] != n:
            raise ReferenceError(f"{src}: dq has shape {x.shape}; the first run has n = {n} joints")
        if not 1 <= k < x.shape[0]:
            raise ReferenceError(f"{src}: impact sample {k} outside 1 .. {x.shape[0] - 1}")
    K = min(x.shape[0] - k for x, k in zip(dq, impact_index))
    if window is not None:
        want = int(math.floor(window / dt + 1e-9)) + 1
        if not 1 <= want <= K:
            raise ReferenceError(
                f"window = {window:g} s; allowed: 0 .. {(K - 1) * dt:g} s (the shortest run's end)"
            )
        K = want
    post = np.stack([x[k : k + K] for x, k in zip(dq, impact_index)])  # [runs, K, n]
    minus = np.stack([x[k - 1] for x, k in zip(dq, impact_index)])  # [runs, n]
    times = [
        float(ti[k]) if t is not None else k * dt
        for ti, k in zip(t if t is not None else [None] * len(dq), impact_index)
    ]
    names = (tuple(joint_names) if joint_names is not None
             else tuple(f"joint{i + 1}" for i in range(n)))
    return Reference(
        tau=np.arange(K) * dt,
        dq=post.mean(axis=0),
        dq_std=post.std(axis=0),
        dq_minus=minus.mean(axis=0),
        dt=float(dt),
        robot=robot,
        joint_names=names,
        t_d=float(t_d),
        q_d=np.asarray(q_d, float),
        sources=sources,
        impact_times=tuple(times),
    )


def reference_from_logs(logs: Sequence[RobotLog], *, window: float | None = None) -> Reference:
    """The reference from nominal (beta = 0) robot logs of one trajectory (module docstring).

    Each log's first impact is detected from the log (:func:`first_impact_index`). The logs must
    share robot, joint count, rate (within ``RATE_TOL``), t_d (within half a step) and q_d(t_d)
    (within :data:`Q_D_TOL`): "the same trajectory".

    Raises:
        ReferenceError: one line naming the offending log.
    """
    if not logs:
        raise ReferenceError("no nominal logs given")
    first = logs[0]
    idx = []
    for lg in logs:
        for what, a, b in (("robot", lg.robot, first.robot), ("n", lg.n, first.n)):
            if a != b:
                raise ReferenceError(f"{lg.path}: {what} = {a!r}, but {first.path} has {b!r}")
        if abs(lg.dt - first.dt) > RATE_TOL * first.dt:
            raise ReferenceError(
                f"{lg.path}: dt = {lg.dt:.6g} s, but {first.path} has {first.dt:.6g} s; "
                "all runs need the same rate"
            )
        if abs(lg.t_d - first.t_d) > T_D_TOL * first.dt:
            raise ReferenceError(
                f"{lg.path}: t_d = {lg.t_d:.6g} s, but {first.path} has {first.t_d:.6g} s; "
                "a reference is built from runs of ONE trajectory"
            )
        dq_d = float(np.max(np.abs(lg.q_d_impact - first.q_d_impact)))
        if dq_d > Q_D_TOL:
            raise ReferenceError(
                f"{lg.path}: q_d differs from {first.path}'s by {dq_d:.3g} rad (> {Q_D_TOL:g}); "
                "a reference is built from runs of ONE trajectory"
            )
        k = first_impact_index(lg)
        if k is None:
            raise ReferenceError(
                f"{lg.path}: no impact detected (eq. 9, r_b from its sidecar); not a nominal run"
            )
        idx.append(k)
    return build_reference(
        [lg.dq for lg in logs],
        idx,
        first.dt,
        robot=first.robot,
        t_d=first.t_d,
        q_d=first.q_d_impact,
        joint_names=first.joint_names,
        sources=[str(lg.path) for lg in logs],
        t=[lg.t for lg in logs],
        window=window,
    )


def biased(ref: Reference, bias: float) -> Reference:
    """The reference with its velocity jump scaled by 1 + bias: dq_minus + (1 + b)(dq -
    dq_minus)."""
    b = float(bias)
    jump = ref.dq - ref.dq_minus
    return dataclasses.replace(ref, dq=ref.dq_minus + (1.0 + b) * jump, bias=ref.bias + b)


def reference_values(ref: Reference, n_samples: int, impact_index: int) -> np.ndarray:
    """[n_samples - impact_index, n]: the reference from a log's impact sample on (held after T)."""
    m = n_samples - impact_index
    K = ref.dq.shape[0]
    if m <= K:
        return ref.dq[:m].copy()
    return np.concatenate([ref.dq, np.broadcast_to(ref.dq[-1], (m - K, ref.n))])


def apply_reference(ref: Reference, log: RobotLog) -> RobotLog:
    """The log with dq_d from its first detected impact on replaced by the reference.

    Before the first detected impact the log's own dq_d is kept; after the reference's window T
    its last value is held (a note says so). A log without a detected impact is returned with
    a note only (its verdict is YetUnknown anyway).

    Raises:
        ReferenceError: a robot, joint count or rate other than the reference's.
    """
    if log.robot != ref.robot or log.n != ref.n:
        raise ReferenceError(
            f"{log.path}: robot {log.robot!r} (n = {log.n}), but the reference is for "
            f"{ref.robot!r} (n = {ref.n})"
        )
    if abs(log.dt - ref.dt) > RATE_TOL * ref.dt:
        raise ReferenceError(
            f"{log.path}: dt = {log.dt:.6g} s, but the reference was sampled at {ref.dt:.6g} s"
        )
    k = first_impact_index(log)
    if k is None:
        note = "--reference: no impact detected, so the data-driven reference was not applied"
        return dataclasses.replace(log, notes=(*log.notes, note))
    dq_d = log.dq_d.copy()
    dq_d[k:] = reference_values(ref, log.n_samples, k)
    note = (
        f"dq_d from t = {log.t[k]:.6g} s (first detected impact) on: the data-driven reference "
        f"of {ref.n_runs} run(s), window {ref.window:.6g} s"
        + (f", jump bias {ref.bias:+g}" if ref.bias else "")
    )
    if log.t[-1] - log.t[k] > ref.window + 0.5 * ref.dt:
        note += f"; held at its last value after t = {log.t[k] + ref.window:.6g} s"
    return dataclasses.replace(log, dq_d=dq_d, notes=(*log.notes, note))


# ------------------------------------------------------------------------------------------
# JSON
# ------------------------------------------------------------------------------------------


def save_reference(ref: Reference, path: str | pathlib.Path) -> None:
    """Write the reference as JSON (:data:`REFERENCE_FORMAT`; arrays as nested lists)."""
    path = pathlib.Path(path)
    obj = {
        "format": REFERENCE_FORMAT,
        "robot": ref.robot,
        "joint_names": list(ref.joint_names),
        "dt": ref.dt,
        "t_d": ref.t_d,
        "q_d": ref.q_d.tolist(),
        "window": ref.window,
        "n_runs": ref.n_runs,
        "sources": list(ref.sources),
        "impact_times": list(ref.impact_times),
        "bias": ref.bias,
        "aligned": "first detected impact (eq. 9) of each run: tau = t - t_1",
        "averaged": "dq over runs, mean and standard deviation (ddof 0) per sample of tau",
        "dq_minus": ref.dq_minus.tolist(),
        "tau": ref.tau.tolist(),
        "dq": ref.dq.tolist(),
        "dq_std": ref.dq_std.tolist(),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, allow_nan=False) + "\n")


def _array(obj: dict, key: str, shape: tuple, where: str) -> np.ndarray:
    try:
        x = np.asarray(obj[key], dtype=float)
    except (TypeError, ValueError):
        raise ReferenceError(f"{where}: key {key!r} is not an array of numbers") from None
    if x.shape != shape:
        raise ReferenceError(f"{where}: key {key!r} has shape {x.shape}; expected {shape}")
    if not np.isfinite(x).all():
        raise ReferenceError(f"{where}: key {key!r} has non-finite values")
    return x


def load_reference(path: str | pathlib.Path) -> Reference:
    """Read a reference JSON written by :func:`save_reference`.

    Raises:
        ReferenceError: a missing / unreadable file, invalid JSON, another format, a missing
            key or an array of the wrong shape (one line naming the file and key).
    """
    path = pathlib.Path(path)
    where = f"reference {path}"
    try:
        obj = json.loads(path.read_text())
    except FileNotFoundError:
        raise ReferenceError(f"{where} not found (write one with jaxmon reference)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ReferenceError(f"{where}: {getattr(exc, 'strerror', None) or exc}") from None
    except json.JSONDecodeError as exc:
        raise ReferenceError(
            f"{where}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}"
        ) from None
    if not isinstance(obj, dict) or obj.get("format") != REFERENCE_FORMAT:
        got = obj.get("format") if isinstance(obj, dict) else type(obj).__name__
        raise ReferenceError(f"{where}: format {got!r}; allowed: {REFERENCE_FORMAT!r}")
    missing = [k for k in ("robot", "dt", "t_d", "q_d", "tau", "dq", "dq_std", "dq_minus")
               if k not in obj]  # fmt: skip
    if missing:
        raise ReferenceError(f"{where}: missing key(s) {', '.join(missing)}")
    dq = np.asarray(obj["dq"], dtype=float) if isinstance(obj["dq"], list) else np.empty(0)
    if dq.ndim != 2 or dq.shape[0] < 1:
        raise ReferenceError(f"{where}: key 'dq' must be a [K, n] array with K >= 1")
    K, n = dq.shape
    dt = obj["dt"]
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ReferenceError(f"{where}: key 'dt' = {dt!r}; allowed: a finite step > 0 [s]")
    names = obj.get("joint_names") or [f"joint{i + 1}" for i in range(n)]
    for key in ("t_d", "bias"):
        v = obj.get(key, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ReferenceError(f"{where}: key {key!r} = {v!r}; allowed: a finite number")
    return Reference(
        tau=_array(obj, "tau", (K,), where),
        dq=_array(obj, "dq", (K, n), where),
        dq_std=_array(obj, "dq_std", (K, n), where),
        dq_minus=_array(obj, "dq_minus", (n,), where),
        dt=float(dt),
        robot=str(obj["robot"]),
        joint_names=tuple(names),
        t_d=float(obj["t_d"]),
        q_d=_array(obj, "q_d", (n,), where),
        sources=tuple(obj.get("sources", [])),
        impact_times=tuple(obj.get("impact_times", [])),
        bias=float(obj.get("bias", 0.0)),
    )
