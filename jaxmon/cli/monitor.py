"""``jaxmon monitor``: classify a recorded robot log with the NumPy reference's online monitor.

    jaxmon monitor LOG.csv [--sidecar LOG.json] [--tuning fig7b|FILE.toml] [--json]
                   [--plot OUT.png] [--format auto|jaxmon|libfranka|franka_ros] [--max-gap K]
                   [--reference REF.json] [--exit-code]

Reads and validates the log (:mod:`jaxmon._src.io.logs`: CSV + JSON sidecar; or libfranka's
``logToCSV`` CSV, :mod:`jaxmon._src.io.franka_log`; or a franka_ros bag,
:mod:`jaxmon._src.io.franka_bag`; dropped packets bridged up to ``--max-gap`` samples), then feeds
it sample by sample to :class:`jaxmon.reference.online.OnlineMonitor`
(:func:`jaxmon.reference.online.classify_log`): the momentum observer eq. (6)-(7) on the logged q,
dq, tau_J, dtau_J with the reference robot model, the detector eq. (8)-(9) and Algorithm 1. Prints
the verdict, the detected impact times and why (which condition failed); ``--json`` prints one JSON
object instead; ``--plot`` writes a Fig. 6a-style plot of e_vel and its envelope.
``--reference REF.json`` (from ``jaxmon reference``) replaces the log's dq_d from its first detected
impact on by the data-driven post-impact reference
(:func:`jaxmon._src.monitor.datadriven.apply_reference`). Exit 0 with a verdict, 2 on bad input (one
line on stderr); with ``--exit-code`` the verdict is the exit code: 0 Expected, 1 Unexpected, 3
YetUnknown (2 stays bad input).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from jaxmon._src.io.logs import DEFAULT_MAX_GAP, LOG_FORMATS, LogError, read_log
from jaxmon.cli import UsageError

#: ``--exit-code``: verdict -> exit status (2 is bad input)
EXIT_CODES = {"Expected": 0, "Unexpected": 1, "YetUnknown": 3}


def register(parser: argparse.ArgumentParser) -> None:
    """Add ``jaxmon monitor``'s arguments."""
    parser.add_argument("log", type=pathlib.Path, metavar="LOG.csv", help="the robot log (CSV)")
    parser.add_argument(
        "--sidecar",
        type=pathlib.Path,
        metavar="FILE.json",
        help="the log's JSON sidecar (default: LOG.json beside LOG.csv)",
    )
    parser.add_argument(
        "--tuning",
        default="fig7b",
        help="classifier tuning: a paper name (fig7a..fig8b) or a TOML file (default fig7b)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--plot", type=pathlib.Path, metavar="OUT.png", help="write a Fig. 6a-style plot"
    )
    add_log_flags(parser)
    parser.add_argument(
        "--reference",
        type=pathlib.Path,
        metavar="REF.json",
        help="classify against this data-driven post-impact reference (jaxmon reference) instead "
        "of the log's dq_d, from the log's first detected impact on",
    )
    parser.add_argument(
        "--exit-code",
        action="store_true",
        help="exit with the verdict: 0 Expected, 1 Unexpected, 3 YetUnknown (2: bad input)",
    )
    parser.add_argument(
        "--robot",
        choices=("panda_planar", "panda"),
        default=None,
        help="the arm the log must be of: panda (all seven joints, e.g. a libfranka log) or "
        "panda_planar (joints 2, 4, 6); default: the sidecar's robot, unchecked",
    )


def add_log_flags(parser: argparse.ArgumentParser) -> None:
    """``--format`` and ``--max-gap``: how a log is read (``monitor`` and ``reference``)."""
    parser.add_argument(
        "--format",
        choices=LOG_FORMATS,
        default="auto",
        help="log format: jaxmon's CSV, libfranka's logToCSV CSV or a franka_ros bag of "
        "FrankaState messages (needs rosbags), each + a JSON sidecar (default auto: told by the "
        ".bag suffix and the CSV header)",
    )
    parser.add_argument(
        "--max-gap",
        type=int,
        default=DEFAULT_MAX_GAP,
        metavar="K",
        help="bridge gaps of up to K consecutive missing samples (dropped packets) by linear "
        f"interpolation, a note each; longer gaps are refused (default {DEFAULT_MAX_GAP}; 0: none)",
    )


def read_log_args(args: argparse.Namespace, path: pathlib.Path, sidecar=None):
    """The :class:`RobotLog` at ``path`` read as ``--format`` / ``--max-gap`` say (UsageError)."""
    if args.max_gap < 0:
        raise UsageError(f"--max-gap = {args.max_gap}; allowed: an integer >= 0")
    try:
        return read_log(path, sidecar, fmt=args.format, max_gap=args.max_gap)
    except LogError as exc:
        raise UsageError(str(exc).splitlines()[0]) from None


def _tuning(spec: str):
    # deferred: the NumPy reference loads only when the command runs
    from jaxmon.reference.tuning import load_tuning

    try:
        return load_tuning(spec)
    except (ValueError, KeyError, OSError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"--tuning {spec!r}: {msg}") from None


def run(args: argparse.Namespace) -> int:
    """Read the log, run the monitor, print the verdict (text or JSON); plot when asked."""
    # deferred: the NumPy reference loads only when the command runs
    from jaxmon.reference.online import MODE_NAMES, classify_log

    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise UsageError(f"--plot {str(args.plot)!r}: the file name must end in .png")
    tuning = _tuning(args.tuning)
    log = read_log_args(args, args.log, args.sidecar)
    want = getattr(args, "robot", None)
    if want is not None and log.robot != want:
        raise UsageError(f"--robot {want}: {args.log} is a log of {log.robot!r} ({log.n} joints, "
                         f"its sidecar's robot); allowed: a log of {want}'s "
                         f"{7 if want == 'panda' else 3} joints")
    if args.reference is not None:
        log = _with_reference(args.reference, log)
    try:
        mon, trace = classify_log(log, tuning, record=args.plot is not None)
    except ValueError as exc:
        raise UsageError(f"{args.log}: {str(exc).splitlines()[0]}") from None
    rep = mon.report()
    rep.update(
        log=str(args.log),
        robot=log.robot,
        tuning=args.tuning,
        dt=log.dt,
        notes=list(log.notes),
    )
    if args.reference is not None:
        rep["reference"] = str(args.reference)
    if args.plot is not None:
        _plot(args, log, trace, tuning, rep["verdict"])
        rep["plot"] = str(args.plot)
    code = EXIT_CODES.get(rep["verdict"], 3) if args.exit_code else 0
    if args.json:
        print(json.dumps(rep, allow_nan=False))
        return code
    for note in log.notes:
        print(f"note: {note}", file=sys.stderr)
    print(
        f"log: {args.log}: {rep['n_samples']} samples, dt = {log.dt * 1e3:.4g} ms, "
        f"{log.t[0]:.4g} .. {log.t[-1]:.4g} s; robot {log.robot} (n = {log.n}); "
        f"tuning {args.tuning}"
    )
    print(f"verdict: {rep['verdict']}")
    mg, m17 = rep["margin"], rep["margin17"]
    print(
        f"  instantaneous (eq. 10-12): {MODE_NAMES[mon.inst]}; "
        f"time window (eq. 17-18): {MODE_NAMES[mon.post]}"
    )
    print(
        f"  verdict margin: {'n/a' if mg is None else f'{mg:.4g}'} (>= 0 iff Expected); "
        f"smallest (17) slack: {'n/a' if m17 is None else f'{m17:.4g} rad/s'}"
    )
    times = rep["impact_times"]
    print(
        f"  detected impacts (eq. 9): {len(times)} at [{', '.join(f'{x:.3f}' for x in times)}] s "
        f"(t_d = {log.t_d:.3f} s)"
    )
    for line in rep["why"]:
        print(f"  why: {line}")
    if args.plot is not None:
        print(f"wrote {args.plot}")
    return code


def _with_reference(path: pathlib.Path, log):
    """The log with dq_d replaced by the data-driven reference at ``path`` (UsageError)."""
    # deferred: only with --reference
    from jaxmon._src.monitor.datadriven import ReferenceError, apply_reference, load_reference

    try:
        return apply_reference(load_reference(path), log)
    except ReferenceError as exc:
        raise UsageError(str(exc).splitlines()[0]) from None


def _plot(args, log, trace, tuning, verdict: str) -> None:
    # deferred: only with --plot
    from jaxmon._src.io import plots

    case = {
        "t": log.t,
        "qd": log.dq,
        "qd_d": log.dq_d,
        "lb": trace["lb"],
        "ub": trace["ub"],
        "detected": trace["detected"],
        "title": f"{args.log.name}: {verdict} ({args.tuning})",
    }
    fig = plots.fig6a(
        [case], e_m=tuning.e_m, m_c=tuning.m_c, xi=tuning.xi, names=list(log.joint_names)
    )
    try:
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=150)
    except OSError as exc:
        raise UsageError(f"--plot {str(args.plot)!r}: {exc.strerror or exc}") from None
