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

The sidecar's keys, the gap policy (dropped packets, :func:`bridge_gaps`) and the log type every
reader returns (:class:`RobotLog`, errors :class:`LogError`) are in
:mod:`jaxmon._src.io.robot_log`, shared with the other readers and re-exported here.
:func:`read_log` reads this format, a libfranka CSV (:mod:`jaxmon._src.io.franka_log`) or a
franka_ros bag (:mod:`jaxmon._src.io.franka_bag`), told apart by suffix and header
(:func:`detect_format`).

Everything here is NumPy only: ``jaxmon monitor`` reads logs without loading JAX.
:func:`write_robot_log`, the writer of a simulated ``jaxmon.Log``, imports the JAX side when it is
called.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from jaxmon._src.io.franka_bag import read_franka_bag
from jaxmon._src.io.franka_log import read_franka_log
from jaxmon._src.io.robot_log import (
    DEFAULT_MAX_GAP,
    LOG_FORMAT,
    MAX_MISSING_FRACTION,
    RATE_TOL,
    REQUIRED_SIDECAR_KEYS,
    LogError,
    RobotLog,
    backward_difference,
    bridge_gaps,
    parse_rows,
    read_csv_rows,
    read_sidecar,
    sidecar_path,
)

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
    header, lines, rows = read_csv_rows(path)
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
    (:func:`jaxmon._src.io.franka_bag.read_franka_bag`, needs ``rosbags``); ``fmt="auto"`` tells
    them by the suffix ``.bag`` and the CSV header.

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
        return read_franka_log(path, sidecar, max_gap=max_gap)
    if fmt == "franka_ros":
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
    # deferred: the rest of this module is NumPy only (jaxmon monitor reads logs without JAX)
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
        "K_O": float(np.asarray((params if params is not None
                                 else default_params(config)).monitor.K_O)),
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
