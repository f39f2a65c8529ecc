"""The robot log every reader returns (:class:`RobotLog`, :class:`LogError`) and what the
readers share: the JSON sidecar, the CSV rows, the gap policy. NumPy only.

The readers sit above this module: :mod:`jaxmon._src.io.logs` (jaxmon's own CSV format, and
``read_log`` for any format), :mod:`jaxmon._src.io.franka_log` (libfranka's CSV) and
:mod:`jaxmon._src.io.franka_bag` (franka_ros bags).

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
the time. The readers are strict by default (``max_gap=0``); ``jaxmon monitor`` and
``jaxmon reference`` bridge up to ``--max-gap`` (default :data:`DEFAULT_MAX_GAP`) samples.

Errors are :class:`LogError` (a ``ValueError``) with ONE line that names the file, and the line /
sample and column or the sidecar key.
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

#: version of the robot log format
LOG_FORMAT = "jaxmon-robot-log/1"

#: sidecar keys every log must have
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


def is_number(x: Any) -> bool:
    """An int or float as JSON gives them (not a bool, a string, a list or an object)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _vector(meta: Mapping, key: str, n: int, where: str, *, scalar_ok: bool) -> np.ndarray:
    """meta[key] as [n] floats (a scalar broadcast when scalar_ok), else LogError."""
    x = meta[key]
    if scalar_ok and is_number(x):
        return np.full(n, float(x))
    if not (isinstance(x, list) and all(is_number(e) for e in x)):
        kind = "a number or a list" if scalar_ok else "a list"
        raise LogError(f"{where}: key {key!r} = {x!r}; allowed: {kind} of {n} numbers")
    if len(x) != n:
        raise LogError(f"{where}: key {key!r} has {len(x)} entries; the robot has n = {n} joints")
    return np.asarray(x, dtype=float)


def read_sidecar(path: str | pathlib.Path, formats: Sequence[str] = (LOG_FORMAT,)) -> dict:
    """Read and check a sidecar JSON (the keys of this module's docstring).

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
    if not (is_number(t_d) and math.isfinite(t_d)):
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
    if dt is not None and not (is_number(dt) and math.isfinite(dt) and dt > 0):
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


def read_csv_rows(path: pathlib.Path) -> tuple[list[str], list[int], list[list[str]]]:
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


# ------------------------------------------------------------------------------------------
# Gap policy
# ------------------------------------------------------------------------------------------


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
