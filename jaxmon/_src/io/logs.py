"""Robot logs: the CSV + JSON sidecar format of ``jaxmon simulate --log`` and ``jaxmon monitor``.

A log is a CSV file with a header row and one row per sample at a fixed rate, plus a JSON sidecar
with the same name and the suffix ``.json`` (``run.csv`` -> ``run.json``). Column names follow
libfranka's ``RobotState`` where one exists; joints are numbered ``1..n`` in the robot model's
order (``panda_planar``: the Panda's joints 2, 4, 6). Column order is free; unknown columns are
ignored.

========== ======== ========= ==================================================================
column     unit     required  meaning
========== ======== ========= ==================================================================
time       s        yes       sample time, strictly increasing, fixed step (see RATE_TOL)
q_i        rad      yes       measured link position
dq_i       rad/s    yes       measured link velocity
tau_J_i    Nm       yes       measured joint (spring) torque
dtau_J_i   Nm/s     no        its derivative; missing: the causal backward difference of tau_J
theta_i    rad      no        motor position (read and checked, not used by the monitor)
q_d_i      rad      no        post-impact position reference (read and checked, not used)
dq_d_i     rad/s    no        post-impact velocity reference qd_d of eq. (14); missing: 0
========== ======== ========= ==================================================================

Sidecar keys: ``t_d`` [s] (desired impact time, eq. 10), ``q_d`` (q_d(t_d), [n] rad, eq. 11),
``r_b`` (detection threshold, scalar or [n], Nm/s, eq. 9), ``robot`` (``"panda_planar"`` or
``"panda"``) and ``K_O`` (momentum observer gain, scalar or [n], 1/s, eq. 7) are required;
``format`` (``"jaxmon-robot-log/1"``), ``dt`` [s] (the nominal step; default: the median step of
``time``), ``n_joints``, ``joint_names``, ``columns``, ``status`` and ``scenario`` are optional
(checked where they constrain the log).

Dropped packets (gap policy, :func:`bridge_gaps`): a step of k * dt (k >= 2, within
``rate_tol * dt``) is a gap of k - 1 missing samples. With ``max_gap`` = K > 0, a gap of at most K
missing samples is bridged by linear interpolation in time of every signal (a note per gap names
its time and lines); a longer gap, or more than :data:`MAX_MISSING_FRACTION` of the samples
missing in all (the rate is then likely not dt), is refused with one line naming the lines and
the time. :func:`read_robot_log` is strict by default (``max_gap=0``); ``jaxmon monitor`` and
``jaxmon reference`` bridge up to ``--max-gap`` (default :data:`DEFAULT_MAX_GAP`) samples.

:func:`read_log` reads this format, a libfranka CSV (:mod:`jaxmon._src.io.franka_log`) or a franka_ros
bag (:mod:`jaxmon._src.io.franka_bag`), told apart by suffix and header (:func:`detect_format`).

Everything here is NumPy only (:func:`write_robot_log`, the writer of a simulated ``jaxmon.Log``,
imports the JAX side when it is called). Errors are :class:`LogError` (a ``ValueError``) with
ONE line that names the file, and the line / sample and column or the sidecar key.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_MAX_GAP",
    "LOG_COLUMNS",
    "LOG_FORMAT",
    "MAX_MISSING_FRACTION",
    "RATE_TOL",
    "REQUIRED_SIDECAR_KEYS",
    "LogError",
    "RobotLog",
    "bridge_gaps",
    "detect_format",
    "read_log",
    "read_robot_log",
    "read_sidecar",
    "sidecar_path",
    "write_log_csv",
    "write_robot_log",
]

#: version of the robot log format
LOG_FORMAT = "jaxmon-robot-log/1"
#: CSV column groups in the order written: prefix -> ``jaxmon.Log`` field
LOG_COLUMNS = (
    ("q", "q"),
    ("dq", "qd"),
    ("tau_J", "tau_J"),
    ("dtau_J", "dtau_J"),
    ("theta", "theta"),
    ("q_d", "q_d"),
    ("dq_d", "qd_d"),
)
#: joint-column prefixes a log must have (plus ``time``)
REQUIRED_PREFIXES = ("q", "dq", "tau_J")
#: joint-column prefixes a log may have
OPTIONAL_PREFIXES = ("dtau_J", "theta", "q_d", "dq_d")
REQUIRED_SIDECAR_KEYS = ("t_d", "q_d", "r_b", "robot", "K_O")
#: "fixed rate": every step t_k - t_{k-1} within RATE_TOL * dt of the nominal step dt
RATE_TOL = 0.01
#: consecutive missing samples the CLI bridges by default (``--max-gap``)
DEFAULT_MAX_GAP = 5
#: more missing samples than this fraction of the (bridged) log: refused, whatever max_gap
MAX_MISSING_FRACTION = 0.05
#: joint counts of the robot models
ROBOT_JOINTS = {"panda_planar": 3, "panda": 7}


class LogError(ValueError):
    """A bad robot log or sidecar; the message is one line naming the place."""


def sidecar_path(csv_path: str | pathlib.Path) -> pathlib.Path:
    """The JSON sidecar of a robot log CSV: FILE.csv -> FILE.json."""
    return pathlib.Path(csv_path).with_suffix(".json")


@dataclasses.dataclass(frozen=True)
class RobotLog:
    """A validated robot log.

    Attributes:
        path: the CSV file.
        t: [T] sample times [s].
        q, dq, tau_J, dtau_J: [T, n] measured link positions, velocities, joint torques and
            their derivatives (dtau_J estimated when the log lacks it, see ``notes``).
        dq_d: [T, n] post-impact velocity reference (zeros when the log lacks it).
        theta, q_d: [T, n] or None (not in the log).
        robot: the robot model's name; n: its joint count.
        t_d: desired impact time [s]; q_d_impact: [n] q_d(t_d); r_b: [n]; K_O: [n].
        dt: the nominal sampling step [s].
        joint_names: n names (the sidecar's, else ``joint1`` ...).
        notes: what was filled in or estimated (one line each).
        meta: the sidecar as read.
    """

    path: pathlib.Path
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau_J: np.ndarray
    dtau_J: np.ndarray
    dq_d: np.ndarray
    theta: np.ndarray | None
    q_d: np.ndarray | None
    robot: str
    n: int
    t_d: float
    q_d_impact: np.ndarray
    r_b: np.ndarray
    K_O: np.ndarray
    dt: float
    joint_names: tuple[str, ...]
    notes: tuple[str, ...]
    meta: dict

    @property
    def n_samples(self) -> int:
        """Number of samples T."""
        return int(self.t.shape[0])


# ------------------------------------------------------------------------------------------
# Sidecar
# ------------------------------------------------------------------------------------------


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _vector(meta: Mapping, key: str, n: int, where: str, *, scalar_ok: bool) -> np.ndarray:
    """meta[key] as [n] floats (a scalar broadcast when scalar_ok), else LogError."""
    x = meta[key]
    if scalar_ok and _is_num(x):
        return np.full(n, float(x))
    if not (isinstance(x, list) and all(_is_num(e) for e in x)):
        kind = "a number or a list" if scalar_ok else "a list"
        raise LogError(f"{where}: key {key!r} = {x!r}; allowed: {kind} of {n} numbers")
    if len(x) != n:
        raise LogError(f"{where}: key {key!r} has {len(x)} entries; the robot has n = {n} joints")
    return np.asarray(x, dtype=float)


def read_sidecar(path: str | pathlib.Path, formats: Sequence[str] = (LOG_FORMAT,)) -> dict:
    """Read and check a sidecar JSON (the keys of the module docstring).

    Args:
        path: the JSON file.
        formats: the ``format`` values accepted (a missing key means the first).

    Returns:
        The sidecar as a dict, plus ``n`` (the robot's joint count) and the checked ``q_d``,
        ``r_b``, ``K_O`` as [n] arrays, ``t_d`` and ``dt`` (None if absent) as floats.

    Raises:
        LogError: a missing or unreadable file, invalid JSON, a missing key (all named) or a
            value out of range (the key named).
    """
    path = pathlib.Path(path)
    where = f"sidecar {path}"
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise LogError(
            f"{where} not found (needs keys {', '.join(REQUIRED_SIDECAR_KEYS)})"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{where}: {getattr(exc, 'strerror', None) or exc}") from None
    if not text.strip():
        raise LogError(f"{where} is empty (needs keys {', '.join(REQUIRED_SIDECAR_KEYS)})")
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LogError(f"{where}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}")
    if not isinstance(meta, dict):
        raise LogError(f"{where}: expected a JSON object, got {type(meta).__name__}")
    missing = [k for k in REQUIRED_SIDECAR_KEYS if k not in meta]
    if missing:
        raise LogError(f"{where}: missing key(s) {', '.join(missing)}")
    fmt = meta.get("format", formats[0])
    allowed = " or ".join(map(repr, formats))
    if not (isinstance(fmt, str) and fmt.split("/")[0] in {f.split("/")[0] for f in formats}):
        raise LogError(f"{where}: key 'format' = {fmt!r}; allowed: {allowed}")
    if fmt not in formats:
        raise LogError(f"{where}: format {fmt!r} is not supported; this jaxmon reads {allowed}")
    robot = meta["robot"]
    if robot not in ROBOT_JOINTS:
        raise LogError(
            f"{where}: key 'robot' = {robot!r}; allowed: {', '.join(map(repr, ROBOT_JOINTS))}"
        )
    n = ROBOT_JOINTS[robot]
    if "n_joints" in meta and meta["n_joints"] != n:
        raise LogError(
            f"{where}: key 'n_joints' = {meta['n_joints']!r}, but robot {robot!r} has {n} joints"
        )
    t_d = meta["t_d"]
    if not (_is_num(t_d) and math.isfinite(t_d)):
        raise LogError(f"{where}: key 't_d' = {t_d!r}; allowed: a finite time [s]")
    q_d = _vector(meta, "q_d", n, where, scalar_ok=False)
    if not np.isfinite(q_d).all():
        i = int(np.argmax(~np.isfinite(q_d)))
        raise LogError(f"{where}: key 'q_d'[{i}] = {float(q_d[i])!r}; allowed: finite values")
    r_b = _vector(meta, "r_b", n, where, scalar_ok=True)
    if (np.isnan(r_b) | (r_b <= 0)).any():
        i = int(np.argmax(np.isnan(r_b) | (r_b <= 0)))
        raise LogError(
            f"{where}: key 'r_b'[{i}] = {float(r_b[i])!r}; allowed: > 0 (Infinity: never)"
        )
    K_O = _vector(meta, "K_O", n, where, scalar_ok=True)
    if (~np.isfinite(K_O) | (K_O <= 0)).any():
        i = int(np.argmax(~np.isfinite(K_O) | (K_O <= 0)))
        raise LogError(f"{where}: key 'K_O'[{i}] = {float(K_O[i])!r}; allowed: finite and > 0")
    dt = meta.get("dt")
    if dt is not None and not (_is_num(dt) and math.isfinite(dt) and dt > 0):
        raise LogError(f"{where}: key 'dt' = {dt!r}; allowed: a finite step > 0 [s]")
    names = meta.get("joint_names")
    if names is not None and not (
        isinstance(names, list) and len(names) == n and all(isinstance(s, str) for s in names)
    ):
        raise LogError(f"{where}: key 'joint_names' = {names!r}; allowed: a list of {n} strings")
    out = dict(meta)
    out.update(
        n=n,
        t_d=float(t_d),
        q_d=q_d,
        r_b=r_b,
        K_O=K_O,
        dt=None if dt is None else float(dt),
    )
    return out


# ------------------------------------------------------------------------------------------
# CSV
# ------------------------------------------------------------------------------------------


def _joint_columns(header: Sequence[str], prefix: str) -> dict[int, int]:
    """{joint number: column index} of the columns ``prefix_<int>``."""
    out = {}
    for j, name in enumerate(header):
        head, sep, tail = name.rpartition("_")
        if sep and head == prefix and tail.isdigit() and not tail.startswith("0"):
            out[int(tail)] = j
    return out


def _read_csv(path: pathlib.Path) -> tuple[list[str], list[int], list[list[str]]]:
    """Header, file line numbers and fields of the data rows (blank lines skipped)."""
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = None
            lines, rows = [], []
            for row in reader:
                if not row or all(not c.strip() for c in row):
                    continue
                if header is None:
                    header = [c.strip() for c in row]
                    continue
                lines.append(reader.line_num)
                rows.append(row)
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a directory, not a CSV file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise LogError(f"{path}: cannot read as CSV: {getattr(exc, 'strerror', None) or exc}")
    if header is None:
        raise LogError(f"{path}: empty file (no header row, no samples)")
    return header, lines, rows


def backward_difference(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """dx/dt [T, n] of samples x [T, n] at times t [T] by the CAUSAL backward difference (as an
    online monitor can compute it): 0 at the first sample, (x_k - x_{k-1}) / (t_k - t_{k-1})
    after it."""
    dx = np.zeros_like(x)
    dx[1:] = np.diff(x, axis=0) / np.diff(t)[:, None]
    return dx


def parse_rows(path, ncol: int, lines: Sequence[int], rows: Sequence[Sequence[str]],
               used: Sequence[str], idx: Sequence[int]) -> np.ndarray:
    """The CSV fields ``idx`` (named ``used``) of every row as a finite float matrix [rows, used].

    Raises:
        LogError: one line naming the file, the line / sample and the column: a row with another
            field count than the header's ``ncol``, a field that is not a number, or one that is
            not finite.
    """
    data = np.empty((len(rows), len(used)))
    for k, (line, row) in enumerate(zip(lines, rows)):
        if len(row) != ncol:
            raise LogError(
                f"{path}: line {line} (sample {k}) has {len(row)} fields; the header has {ncol}"
            )
        try:
            data[k] = [float(row[j]) for j in idx]
        except ValueError:
            for c, j in zip(used, idx):
                try:
                    float(row[j])
                except ValueError:
                    raise LogError(
                        f"{path}: line {line} (sample {k}), column {c}: {row[j].strip()!r} "
                        "is not a number"
                    ) from None
    bad = ~np.isfinite(data)
    if bad.any():
        k, jj = (int(v) for v in np.argwhere(bad)[0])
        raise LogError(
            f"{path}: line {lines[k]} (sample {k}), column {used[jj]}: value "
            f"{float(data[k, jj])!r} is not finite"
        )
    return data


def read_robot_log(
    path: str | pathlib.Path,
    sidecar: str | pathlib.Path | None = None,
    *,
    rate_tol: float = RATE_TOL,
    max_gap: int = 0,
) -> RobotLog:
    """Read and validate a robot log (CSV + sidecar JSON; the format of the module docstring).

    Checks, each failure a :class:`LogError` with one line naming the place: the sidecar (see
    :func:`read_sidecar`); an empty file or one without samples; duplicate, missing (all named)
    or extra joint columns (a joint count other than the robot's); rows with the wrong number of
    fields or a non-number (line, sample and column); NaN / inf values (the first, by line and
    column); ``time`` not strictly increasing, or a step off the nominal ``dt`` by more than
    ``rate_tol * dt`` (line and sample).

    Args:
        path: the CSV file.
        sidecar: its JSON sidecar (default: :func:`sidecar_path`).
        rate_tol: relative tolerance of the fixed rate (default :data:`RATE_TOL`, 1 %).

    Returns:
        The :class:`RobotLog`.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file (the log CSV; see the README's log format)")
    meta = read_sidecar(sidecar_path(path) if sidecar is None else sidecar)
    n, robot = meta["n"], meta["robot"]
    header, lines, rows = _read_csv(path)
    seen: dict[str, int] = {}
    for j, name in enumerate(header):
        if name in seen:
            raise LogError(
                f"{path}: column {name!r} appears twice (columns {seen[name] + 1}, {j + 1})"
            )
        seen[name] = j
    # the joint count: any joint column numbered above n, or a required group longer than n
    for prefix in REQUIRED_PREFIXES + OPTIONAL_PREFIXES:
        extra = sorted(i for i in _joint_columns(header, prefix) if i > n)
        if extra:
            m = max(extra)
            raise LogError(
                f"{path}: column {prefix}_{m} found, but robot {robot!r} (sidecar) has "
                f"n = {n} joints; columns {prefix}_1..{prefix}_{n} expected"
            )
    missing = [] if "time" in seen else ["time"]
    missing += [
        f"{p}_{i}" for p in REQUIRED_PREFIXES for i in range(1, n + 1) if f"{p}_{i}" not in seen
    ]
    if missing:
        raise LogError(
            f"{path}: missing column(s) {', '.join(missing)} (robot {robot!r}, n = {n}; "
            f"required: time, q_1..q_{n}, dq_1..dq_{n}, tau_J_1..tau_J_{n})"
        )
    groups = {}
    for p in OPTIONAL_PREFIXES:
        have = [i for i in range(1, n + 1) if f"{p}_{i}" in seen]
        if have and len(have) != n:
            gone = [f"{p}_{i}" for i in range(1, n + 1) if f"{p}_{i}" not in seen]
            raise LogError(
                f"{path}: missing column(s) {', '.join(gone)} (the optional group {p}_* is "
                f"partly present; give all {n} or none)"
            )
        groups[p] = bool(have)
    if not rows:
        raise LogError(f"{path}: empty file (a header row but no samples)")
    if len(rows) < 2:
        raise LogError(f"{path}: only 1 sample (line {lines[0]}); at least 2 needed")
    used = ["time"] + [
        f"{p}_{i}"
        for p in REQUIRED_PREFIXES + tuple(p for p in OPTIONAL_PREFIXES if groups[p])
        for i in range(1, n + 1)
    ]
    col = {c: j for j, c in enumerate(used)}  # name -> column of `data`
    idx = [seen[c] for c in used]  # ... -> field of the CSV row; other columns are not parsed
    data = parse_rows(path, len(header), lines, rows, used, idx)
    t = data[:, col["time"]]
    d = np.diff(t)
    if (d <= 0).any():
        k = int(np.argmax(d <= 0)) + 1
        raise LogError(
            f"{path}: line {lines[k]} (sample {k}), column time: t = {float(t[k])!r} is not after "
            f"the previous sample's t = {float(t[k - 1])!r}; time must be strictly increasing"
        )
    dt = meta["dt"] if meta["dt"] is not None else float(np.median(d))
    t, data, gap_notes = bridge_gaps(
        t, data, dt, max_gap=max_gap, rate_tol=rate_tol, where=str(path), lines=lines
    )

    def block(p: str) -> np.ndarray:
        return data[:, [col[f"{p}_{i}"] for i in range(1, n + 1)]]

    notes = list(gap_notes)
    tau_J = block("tau_J")
    if groups["dtau_J"]:
        dtau_J = block("dtau_J")
    else:
        dtau_J = backward_difference(t, tau_J)
        notes.append("no dtau_J_* columns: dtau_J estimated by backward differences of tau_J")
    if groups["dq_d"]:
        dq_d = block("dq_d")
    else:
        dq_d = np.zeros_like(tau_J)
        notes.append("no dq_d_* columns: the post-impact reference velocity dq_d taken as 0")
    names = meta.get("joint_names") or [f"joint{i}" for i in range(1, n + 1)]
    return RobotLog(
        path=path,
        t=t,
        q=block("q"),
        dq=block("dq"),
        tau_J=tau_J,
        dtau_J=dtau_J,
        dq_d=dq_d,
        theta=block("theta") if groups["theta"] else None,
        q_d=block("q_d") if groups["q_d"] else None,
        robot=robot,
        n=n,
        t_d=meta["t_d"],
        q_d_impact=meta["q_d"],
        r_b=meta["r_b"],
        K_O=meta["K_O"],
        dt=dt,
        joint_names=tuple(names),
        notes=tuple(notes),
        meta=meta,
    )


def bridge_gaps(
    t: np.ndarray,
    data: np.ndarray,
    dt: float,
    *,
    max_gap: int,
    rate_tol: float = RATE_TOL,
    where: str = "log",
    lines: Sequence[int] | None = None,
    column: str = "time",
    row: str = "line",
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The gap policy: check the fixed rate and bridge short runs of missing samples.

    A step t_k - t_(k-1) within ``rate_tol * dt`` of m * dt, m >= 2, is a gap of m - 1 missing
    samples (a dropped packet each). Gaps of at most ``max_gap`` samples are filled at
    t_(k-1) + i (t_k - t_(k-1)) / m, i = 1 .. m - 1, every column of ``data`` interpolated
    linearly between the two samples around the gap; each gap is one note. Anything else is a
    :class:`LogError`: a step that is no multiple of dt, a gap longer than ``max_gap``, or more
    than :data:`MAX_MISSING_FRACTION` of the bridged log's samples missing.

    Args:
        t: [T] strictly increasing sample times [s].
        data: [T, c] the samples (the ``time`` column among them is interpolated too).
        dt: the nominal step [s].
        max_gap: the longest gap bridged (consecutive missing samples; 0: none).
        rate_tol: relative tolerance of a step.
        where: the file, for messages.
        lines: [T] file line of each sample, for messages (default: sample + 2).
        column: the time column's name, for messages.
        row: what ``lines`` count ("line" of a file, "message" of a bag), for messages.

    Returns:
        (t, data, notes): the bridged [T'] times and [T', c] samples, and one note per gap.
    """
    lines = list(range(2, t.shape[0] + 2)) if lines is None else list(lines)
    d = np.diff(t)
    m = np.maximum(np.rint(d / dt), 1.0)
    off = np.abs(d - m * dt) > rate_tol * dt
    if off.any():
        k = int(np.argmax(off)) + 1
        raise LogError(
            f"{where}: {row} {lines[k]} (sample {k}), column {column}: step t_k - t_(k-1) = "
            f"{d[k - 1]:.6g} s, not the fixed rate dt = {dt:.6g} s "
            f"(tolerance {rate_tol:g} * dt)"
        )
    missing = (m - 1).astype(int)
    gaps = np.flatnonzero(missing)
    if gaps.size == 0:
        return t, data, []
    for g in gaps:
        if missing[g] > max_gap:
            k = int(g) + 1
            what = "not the fixed rate" if max_gap == 0 else "a gap longer than max_gap at the rate"
            raise LogError(
                f"{where}: {row} {lines[k]} (sample {k}), column {column}: step t_k - t_(k-1) = "
                f"{d[g]:.6g} s, {what} dt = {dt:.6g} s: {missing[g]} sample(s) missing "
                f"between t = {t[g]:.6g} and {t[g + 1]:.6g} s; at most max_gap = {max_gap} "
                "are bridged"
            )
    total = int(missing.sum())
    if total > MAX_MISSING_FRACTION * (t.shape[0] + total):
        raise LogError(
            f"{where}: {total} of {t.shape[0] + total} samples missing in {gaps.size} gaps "
            f"(more than {MAX_MISSING_FRACTION:.0%}; first after {row} {lines[int(gaps[0])]}): "
            f"is dt = {dt:.6g} s the log's rate?"
        )
    pieces_t, pieces_x, notes = [], [], []
    start = 0
    for g in gaps:
        g = int(g)
        pieces_t.append(t[start : g + 1])
        pieces_x.append(data[start : g + 1])
        frac = np.arange(1, missing[g] + 1) / (missing[g] + 1.0)
        pieces_t.append(t[g] + frac * (t[g + 1] - t[g]))
        pieces_x.append(data[g] + frac[:, None] * (data[g + 1] - data[g]))
        notes.append(
            f"gap: {missing[g]} sample(s) missing between t = {t[g]:.6g} and {t[g + 1]:.6g} s "
            f"({row}s {lines[g]}-{lines[g + 1]}), bridged by linear interpolation"
        )
        start = g + 1
    pieces_t.append(t[start:])
    pieces_x.append(data[start:])
    return np.concatenate(pieces_t), np.concatenate(pieces_x), notes


def detect_format(path: str | pathlib.Path) -> str:
    """``"franka_ros"`` for a ``.bag`` file; ``"libfranka"`` if the CSV's header is libfranka's
    ``logToCSV`` one; else ``"jaxmon"``.

    libfranka >= 0.10 names state columns ``state.q[0]`` ...; older versions ``q[0]`` after a
    ``duration`` column. A file that cannot be read is ``"jaxmon"`` (its reader names the error).
    """
    if pathlib.Path(path).suffix.lower() == ".bag":
        return "franka_ros"
    try:
        with open(path, newline="") as f:
            for row in csv.reader(f):
                cells = [c.strip() for c in row]
                if not any(cells):
                    continue
                if "state.q[0]" in cells or ("duration" in cells and "q[0]" in cells):
                    return "libfranka"
                return "jaxmon"
    except (OSError, UnicodeDecodeError, csv.Error):
        pass
    return "jaxmon"


#: ``--format`` values of :func:`read_log`
LOG_FORMATS = ("auto", "jaxmon", "libfranka", "franka_ros")


def read_log(
    path: str | pathlib.Path,
    sidecar: str | pathlib.Path | None = None,
    *,
    fmt: str = "auto",
    max_gap: int = 0,
) -> RobotLog:
    """Read a robot log of any format: jaxmon's (:func:`read_robot_log`), libfranka's CSV
    (:func:`jaxmon._src.io.franka_log.read_franka_log`) or a franka_ros bag of FrankaState messages
    (:func:`jaxmon._src.io.franka_bag.read_franka_bag`, needs ``rosbags``); ``fmt="auto"`` tells them by
    the suffix ``.bag`` and the CSV header.

    Args:
        path: the CSV file.
        sidecar: its JSON sidecar (default: :func:`sidecar_path`).
        fmt: one of :data:`LOG_FORMATS`.
        max_gap: the gap policy's longest bridged gap (see :func:`bridge_gaps`).
    """
    if fmt not in LOG_FORMATS:
        raise LogError(f"format {fmt!r}; allowed: {', '.join(LOG_FORMATS)}")
    if fmt == "auto":
        fmt = detect_format(path)
    if fmt == "libfranka":
        from jaxmon._src.io.franka_log import read_franka_log

        return read_franka_log(path, sidecar, max_gap=max_gap)
    if fmt == "franka_ros":
        from jaxmon._src.io.franka_bag import read_franka_bag

        return read_franka_bag(path, sidecar, max_gap=max_gap)
    return read_robot_log(path, sidecar, max_gap=max_gap)


def write_log_csv(
    path: str | pathlib.Path,
    t: Any,
    signals: Mapping[str, Any],
    meta: Mapping[str, Any],
) -> None:
    """Write a robot log: the CSV (``time`` then ``prefix_1..prefix_n`` per signal) and its sidecar.

    Args:
        path: the CSV file; the sidecar goes to :func:`sidecar_path`.
        t: [T] sample times.
        signals: prefix -> [T, n] values, in column order (e.g. the :data:`LOG_COLUMNS` prefixes).
        meta: the sidecar's keys (``columns`` is added: the CSV header).
    """
    path = pathlib.Path(path)
    t = np.asarray(t, float)
    names = ["time"]
    blocks = [t[:, None]]
    for prefix, x in signals.items():
        x = np.asarray(x, float)
        names += [f"{prefix}_{i + 1}" for i in range(x.shape[1])]
        blocks.append(x)
    data = np.hstack(blocks)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    out = dict(meta)
    out["columns"] = names
    sidecar_path(path).write_text(json.dumps(out, indent=2) + "\n")


def write_robot_log(
    path: pathlib.Path, log: Any, config: Any, scenario: Any = None, params: Any = None
) -> None:
    """Write a simulated ``Log`` as a robot log: a 1 kHz CSV plus a JSON sidecar.

    CSV columns (libfranka ``RobotState`` names where one exists, joints numbered 1..n in the
    robot model's order): ``time`` [s], ``q_i`` [rad], ``dq_i`` [rad/s], ``tau_J_i`` [Nm],
    ``dtau_J_i`` [Nm/s], ``theta_i`` [rad] (motor position), ``q_d_i`` [rad], ``dq_d_i`` [rad/s]
    (the post-impact reference, extended before t_d). The sidecar FILE.json holds ``format``,
    ``robot``, ``joint_names``, ``n_joints``, ``dt`` [s], ``t_d`` [s], ``q_d`` (q_d(t_d), [rad]),
    ``r_b`` ([Nm/s] per joint), ``K_O`` [1/s], ``columns`` and, for simulated logs, the
    ``scenario`` and ``status``.

    Args:
        path: the CSV file (its sidecar is :func:`sidecar_path`).
        log: a single-scenario ``jaxmon.Log``.
        config: the ``jaxmon.SimConfig`` it was simulated with.
        scenario: the ``jaxmon.Scenario`` (recorded in the sidecar when given).
        params: the ``jaxmon.Params`` it was simulated with (default: the defaults).
    """
    from jaxmon._src.model.params import default_params
    from jaxmon._src.plant.simulate import STATUS_NAMES

    n = np.asarray(log.q).shape[1]
    joint_names = {3: ["panda_joint2", "panda_joint4", "panda_joint6"]}.get(
        n, [f"panda_joint{i + 1}" for i in range(n)]
    )
    meta = {
        "format": LOG_FORMAT,
        "robot": config.robot,
        "joint_names": joint_names,
        "n_joints": n,
        "dt": float(config.dt),
        "t_d": float(log.t_d),
        "q_d": np.asarray(log.q_d_impact, float).tolist(),
        "r_b": np.broadcast_to(np.asarray(log.r_b, float), (n,)).tolist(),
        "K_O": float(np.asarray((params if params is not None else default_params(config)).monitor.K_O)),
        "columns": None,  # filled in by write_log_csv
        "status": STATUS_NAMES[int(log.status)],
    }
    if scenario is not None:
        meta["scenario"] = {
            f.name: (int(v) if f.name == "seed" else float(v))
            for f in dataclasses.fields(scenario)
            for v in [np.asarray(getattr(scenario, f.name)).item()]
        }
    signals = {prefix: getattr(log, field) for prefix, field in LOG_COLUMNS}
    write_log_csv(path, log.t, signals, meta)
