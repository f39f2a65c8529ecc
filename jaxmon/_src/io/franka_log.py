"""Robot logs as libfranka writes them: the CSV of ``franka::logToCSV`` plus a JSON sidecar.

libfranka (``src/logging/robot_state_log.cpp``, >= 0.10) writes one row per ``Record`` (the
robot state of time step n+1 and the command of step n) under the header::

    time,success_rate,state.q[0],...,state.q[6],state.q_d[0..6],state.dq[0..6],
    state.dq_d[0..6],state.tau_J[0..6],state.tau_ext_hat_filtered[0..6],cmd.q_d[0..6],
    cmd.dq_d[0..6],cmd.O_T_EE_d[0..15],cmd.O_dP_EE_d[0..5],cmd.tau_J_d[0..6]

- ``time`` is ``RobotState::time.toMSec()``: an integer number of MILLISECONDS since the robot
  started (the robot clock), converted here to seconds relative to the sidecar's ``t0`` (default:
  the first sample), so ``t_d`` in the sidecar is a time since the log's start;
- joints are indexed 0..6 in brackets: the Panda's joint j is ``[j - 1]``; the planar model's
  joints 2, 4, 6 are ``state.q[1]``, ``state.q[3]``, ``state.q[5]`` (sidecar ``joints``);
- units are libfranka's: q [rad], dq [rad/s], tau_J [Nm] (the link-side torque sensors);
- values are written by a default ``std::ostream``: 6 significant digits.

libfranka before 0.10 wrote ``duration, success rate, q[0], ...`` (", " separators, no
``state.`` prefix) and an empty ``sent commands`` column before the command's columns (which
repeat the names q_d, dq_d); both headers are read.

The CSV has no dtau_J (estimated here by the causal backward difference of tau_J, as for a
jaxmon log without ``dtau_J_*``) and no post-impact reference qd_d of eq. (14): libfranka's
``dq_d`` is the motion generator's desired velocity, which under torque control is not the
reference-spreading reference. So dq_d is 0 (with a note) unless the sidecar's ``dq_d_source``
names ``"state.dq_d"`` or ``"cmd.dq_d"``; ``jaxmon monitor --reference REF.json`` replaces it
after the first detected impact by a data-driven reference (:mod:`jaxmon._src.monitor.datadriven`).
Columns ``state.dtau_J[i]`` and ``state.theta[i]`` (RobotState fields that logToCSV omits) are
used when a lab's own logger adds them.

Sidecar (FILE.csv -> FILE.json): the keys the monitor needs, as for a jaxmon log, ``t_d`` [s
since t0], ``q_d`` ([n] rad), ``r_b`` (Nm/s), ``K_O`` (1/s), ``robot``; optional ``format``
(``"libfranka-csv/1"``; a jaxmon sidecar's ``"jaxmon-robot-log/1"`` is accepted too), ``joints``
(the n Panda joint numbers 1..7 in the model's order; default 2, 4, 6 for ``panda_planar``, 1..7
for ``panda``), ``t0`` (robot clock time [s] that is t = 0; default the first sample),
``dq_d_source``, ``dt`` [s] (default the median step, 1 ms at libfranka's 1 kHz),
``joint_names``.

Dropped packets show as a step of 2, 3 ... ms: the gap policy of
:func:`jaxmon._src.io.robot_log.bridge_gaps` bridges up to ``max_gap`` consecutive missing samples
by linear interpolation (a note each) and refuses longer gaps with one line naming the lines and the
time.

NumPy only; errors are :class:`jaxmon._src.io.robot_log.LogError` with one line naming file, line
and column.
"""

from __future__ import annotations

import pathlib

import numpy as np

from jaxmon._src.io.robot_log import (
    DEFAULT_MAX_GAP,
    LOG_FORMAT,
    RATE_TOL,
    LogError,
    RobotLog,
    backward_difference,
    bridge_gaps,
    is_number,
    parse_rows,
    read_csv_rows,
    read_sidecar,
    sidecar_path,
)

__all__ = ["FRANKA_FORMAT", "PANDA_JOINTS", "assemble", "franka_header", "read_franka_log",
           "read_sidecar_franka"]

#: sidecar ``format`` of a libfranka log
FRANKA_FORMAT = "libfranka-csv/1"
#: the Panda joints (1-based) each robot model uses, in its order
PANDA_JOINTS = {"panda_planar": (2, 4, 6), "panda": (1, 2, 3, 4, 5, 6, 7)}
#: libfranka RobotState arrays: our signal -> the CSV's field name
FIELDS = {"q": "q", "dq": "dq", "tau_J": "tau_J", "dtau_J": "dtau_J", "theta": "theta"}
DQ_D_SOURCES = ("state.dq_d", "cmd.dq_d")
#: RobotState arrays have 7 entries
N_PANDA = 7


def franka_header(n: int = N_PANDA) -> list[str]:
    """The header libfranka >= 0.10 writes (``csvRobotStateHeader`` + ``csvRobotCommandHeader``)."""

    def arr(name: str, size: int = n) -> list[str]:
        return [f"{name}[{i}]" for i in range(size)]

    cols = ["time", "success_rate"]
    for f in ("q", "q_d", "dq", "dq_d", "tau_J", "tau_ext_hat_filtered"):
        cols += arr(f"state.{f}")
    cols += arr("cmd.q_d") + arr("cmd.dq_d") + arr("cmd.O_T_EE_d", 16) + arr("cmd.O_dP_EE_d", 6)
    return cols + arr("cmd.tau_J_d")


def _normalize(header: list[str]) -> list[str]:
    """Header names as libfranka >= 0.10 writes them (the legacy header renamed)."""
    if "state.q[0]" in header or "q[0]" not in header:
        return header
    # libfranka < 0.10: "duration, success rate, q[0], ..., sent commands, q_d[0], ..."
    cut = header.index("sent commands") if "sent commands" in header else len(header)
    out = []
    for j, name in enumerate(header):
        if name == "duration":
            out.append("time")
        elif name == "success rate":
            out.append("success_rate")
        elif j < cut and "[" in name:
            out.append(f"state.{name}")
        elif j > cut and "[" in name:
            out.append(f"cmd.{name}")
        else:
            out.append(name)
    return out


def read_sidecar_franka(path: pathlib.Path, sidecar) -> tuple[dict, tuple[int, ...], str | None]:
    """The sidecar of a Franka log (module docstring): (meta, Panda joints, dq_d_source)."""
    sc = sidecar_path(path) if sidecar is None else pathlib.Path(sidecar)
    meta = read_sidecar(sc, formats=(FRANKA_FORMAT, LOG_FORMAT))
    where = f"sidecar {sc}"
    n, robot = meta["n"], meta["robot"]
    joints = meta.get("joints", list(PANDA_JOINTS[robot]))
    if not (
        isinstance(joints, list)
        and len(joints) == n
        and all(isinstance(j, int) and not isinstance(j, bool) and 1 <= j <= N_PANDA
                for j in joints)
        and len(set(joints)) == n
    ):
        raise LogError(
            f"{where}: key 'joints' = {joints!r}; allowed: {n} distinct Panda joint numbers "
            f"1..{N_PANDA} (robot {robot!r}; default {list(PANDA_JOINTS[robot])})"
        )
    src = meta.get("dq_d_source")
    if src is not None and src not in DQ_D_SOURCES:
        raise LogError(
            f"{where}: key 'dq_d_source' = {src!r}; allowed: {', '.join(map(repr, DQ_D_SOURCES))}"
            " or absent (dq_d = 0)"
        )
    t0 = meta.get("t0")
    if t0 is not None and not (is_number(t0) and np.isfinite(t0)):
        raise LogError(f"{where}: key 't0' = {t0!r}; allowed: a finite robot clock time [s]")
    return meta, tuple(joints), src


def read_franka_log(
    path: str | pathlib.Path,
    sidecar: str | pathlib.Path | None = None,
    *,
    max_gap: int = DEFAULT_MAX_GAP,
    rate_tol: float = RATE_TOL,
) -> RobotLog:
    """Read a libfranka ``logToCSV`` log (the module docstring) as a :class:`RobotLog`.

    Picks the model's joints by name (``state.q[j - 1]`` ... for the sidecar's Panda joints j),
    converts ms -> s relative to ``t0``, bridges dropped packets (gap policy of
    :func:`jaxmon._src.io.robot_log.bridge_gaps`), estimates dtau_J by backward differences and
    takes dq_d from ``dq_d_source`` (else 0); each of these is a note of the returned log.

    Args:
        path: the CSV file.
        sidecar: its JSON sidecar (default FILE.json beside FILE.csv).
        max_gap: the longest gap bridged, in consecutive missing samples (0: none).
        rate_tol: relative tolerance of a step.

    Raises:
        LogError: one line naming the file and line / column or sidecar key.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file (a libfranka logToCSV log)")
    meta, joints, src = read_sidecar_franka(path, sidecar)
    robot = meta["robot"]
    raw_header, lines, rows = read_csv_rows(path)
    header = _normalize(raw_header)
    seen: dict[str, int] = {}
    for j, name in enumerate(header):
        if name in seen and name:
            raise LogError(
                f"{path}: column {raw_header[j]!r} appears twice "
                f"(columns {seen[name] + 1}, {j + 1})"
            )
        seen[name] = j

    def cols(field: str) -> list[str]:
        return [f"{field}[{j - 1}]" for j in joints]

    want = {"q": cols("state.q"), "dq": cols("state.dq"), "tau_J": cols("state.tau_J")}
    missing = [c for c in ["time"] + sum(want.values(), []) if c not in seen]
    if missing:
        raise LogError(
            f"{path}: missing column(s) {', '.join(missing)} (libfranka logToCSV header; "
            f"robot {robot!r} uses Panda joints {', '.join(map(str, joints))})"
        )
    optional = {"dtau_J": cols("state.dtau_J"), "theta": cols("state.theta")}
    if src is not None:
        optional["dq_d"] = cols(src)
        if not all(c in seen for c in optional["dq_d"]):
            gone = [c for c in optional["dq_d"] if c not in seen]
            raise LogError(f"{path}: missing column(s) {', '.join(gone)} (sidecar dq_d_source)")
    groups = {p: c for p, c in optional.items() if all(x in seen for x in c)}
    if not rows:
        raise LogError(f"{path}: empty file (a header row but no samples)")
    if len(rows) < 2:
        raise LogError(f"{path}: only 1 sample (line {lines[0]}); at least 2 needed")
    used = ["time"] + sum(want.values(), []) + sum(groups.values(), [])
    idx = [seen[c] for c in used]
    data = parse_rows(path, len(header), lines, rows, used, idx)
    return assemble(
        path, meta, joints, src, data, used, want, groups, lines,
        max_gap=max_gap, rate_tol=rate_tol, source="libfranka log",
    )  # fmt: skip


def assemble(
    path: pathlib.Path,
    meta: dict,
    joints: tuple[int, ...],
    src: str | None,
    data: np.ndarray,
    used: list[str],
    want: dict[str, list[str]],
    groups: dict[str, list[str]],
    lines: list[int],
    *,
    max_gap: int,
    rate_tol: float,
    source: str,
    row: str = "line",
) -> RobotLog:
    """A :class:`RobotLog` from parsed Franka samples (shared by the CSV and the bag reader).

    ``data`` [T, len(used)] holds ``time`` in ms on the robot clock, then the columns ``used``
    names; ``want`` / ``groups`` map q, dq, tau_J / the optional dtau_J, theta, dq_d to their
    column names. Checks the time, converts ms -> s from ``t0``, bridges gaps, estimates dtau_J
    when absent and fills dq_d (0 unless ``src``).
    """
    n, robot = meta["n"], meta["robot"]
    data = data.copy()
    ms = data[:, 0]
    d = np.diff(ms)
    if (d <= 0).any():
        k = int(np.argmax(d <= 0)) + 1
        raise LogError(
            f"{path}: {row} {lines[k]} (sample {k}), column time: {ms[k]:.17g} ms is not after the "
            f"previous sample's {ms[k - 1]:.17g} ms; time must be strictly increasing"
        )
    ms0 = ms[0] if meta.get("t0") is None else 1e3 * float(meta["t0"])
    data[:, 0] = (ms - ms0) * 1e-3  # libfranka: Duration::toMSec(), ms on the robot clock
    t = data[:, 0]
    dt = meta["dt"] if meta["dt"] is not None else float(np.median(np.diff(t)))
    t, data, gap_notes = bridge_gaps(
        t, data, dt, max_gap=max_gap, rate_tol=rate_tol, where=str(path), lines=lines, row=row
    )
    col = {c: j for j, c in enumerate(used)}

    def block(p: str, names: dict) -> np.ndarray:
        return data[:, [col[c] for c in names[p]]]

    notes = [
        f"{source}: Panda joints {', '.join(map(str, joints))} (columns "
        f"{', '.join(want['q'])} ...); time ms -> s, t = 0 at robot time {ms0 * 1e-3:.10g} s",
        *gap_notes,
    ]
    tau_J = block("tau_J", want)
    if "dtau_J" in groups:
        dtau_J = block("dtau_J", groups)
    else:
        dtau_J = backward_difference(t, tau_J)
        notes.append(f"no dtau_J in the {source}: "
                     "dtau_J estimated by backward differences of tau_J")
    if "dq_d" in groups:
        dq_d = block("dq_d", groups)
        notes.append(f"dq_d (eq. 14) read from the {src}[i] columns (sidecar dq_d_source)")
    else:
        dq_d = np.zeros_like(tau_J)
        notes.append(
            "dq_d of eq. (14) taken as 0 (a libfranka log has no post-impact reference; "
            "give --reference REF.json or the sidecar's dq_d_source)"
        )
    names = meta.get("joint_names") or [f"panda_joint{j}" for j in joints]
    meta = dict(meta, joint_names=list(names), joints=list(joints))
    return RobotLog(
        path=path,
        t=t,
        q=block("q", want),
        dq=block("dq", want),
        tau_J=tau_J,
        dtau_J=dtau_J,
        dq_d=dq_d,
        theta=block("theta", groups) if "theta" in groups else None,
        q_d=None,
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
