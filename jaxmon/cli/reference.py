"""``jaxmon reference``: a data-driven post-impact reference from nominal runs (Sec. IV-B).

    jaxmon reference --from NOMINAL.csv [NOMINAL2.csv ...] --out REF.json [--window T]
                     [--bias B] [--format auto|jaxmon|libfranka|franka_ros] [--max-gap K] [--json]

Reads the nominal (beta = 0) logs of one trajectory (jaxmon or libfranka CSVs with their
sidecars), aligns them at each one's first detected impact (eq. 6-9, detected from the log as
``jaxmon monitor`` does), averages the measured joint velocity over the runs on the common grid
of times since that impact, over [0, T] with T the end of the shortest run (or ``--window``),
and writes the mean, the spread and the ante-impact velocity as JSON
(:mod:`jaxmon._src.monitor.datadriven`). ``jaxmon monitor LOG --reference REF.json`` then classifies
against it. ``--bias B`` scales the velocity jump by 1 + B (a deliberately biased prediction).
Exit 0, or 2 on bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib

import numpy as np

from jaxmon.cli import UsageError
from jaxmon.cli.monitor import add_log_flags, read_log_args


def register(parser: argparse.ArgumentParser) -> None:
    """Add ``jaxmon reference``'s arguments."""
    parser.add_argument(
        "--from",
        dest="logs",
        nargs="+",
        type=pathlib.Path,
        required=True,
        metavar="NOMINAL.csv",
        help="nominal (beta = 0) logs of one trajectory, each with its JSON sidecar",
    )
    parser.add_argument(
        "--out", type=pathlib.Path, required=True, metavar="REF.json", help="write the reference"
    )
    parser.add_argument(
        "--window",
        type=float,
        metavar="T",
        help="keep [0, T] s after the first detected impact (default: to the shortest run's end)",
    )
    parser.add_argument(
        "--bias",
        type=float,
        default=0.0,
        metavar="B",
        help="scale the velocity jump (reference - ante-impact velocity) by 1 + B (default 0)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON summary object")
    add_log_flags(parser)


def run(args: argparse.Namespace) -> int:
    """Read the logs, extract and write the reference, print a summary."""
    # deferred: the reference's extraction loads only when the command runs
    from jaxmon._src.monitor.datadriven import (
        ReferenceError,
        biased,
        reference_from_logs,
        save_reference,
    )

    if args.out.suffix.lower() != ".json":
        raise UsageError(f"--out {str(args.out)!r}: the file name must end in .json")
    for flag, v in (("--window", args.window), ("--bias", args.bias)):
        if v is not None and not math.isfinite(v):
            raise UsageError(f"{flag} = {v} is not finite")
    if args.window is not None and args.window < 0:
        raise UsageError(f"--window = {args.window:g}; allowed: >= 0 [s]")
    if args.bias <= -1.0:
        raise UsageError(f"--bias = {args.bias:g}; allowed: > -1")
    logs = [read_log_args(args, p) for p in args.logs]
    try:
        ref = reference_from_logs(logs, window=args.window)
    except ReferenceError as exc:
        raise UsageError(str(exc).splitlines()[0]) from None
    if args.bias:
        ref = biased(ref, args.bias)
    try:
        save_reference(ref, args.out)
    except OSError as exc:
        raise UsageError(f"--out {str(args.out)!r}: {exc.strerror or exc}") from None
    jump = ref.dq[min(len(ref.tau) - 1, 50)] - ref.dq_minus
    spread = float(np.max(ref.dq_std)) if ref.dq_std.size else 0.0
    summary = {
        "out": str(args.out),
        "n_runs": ref.n_runs,
        "robot": ref.robot,
        "dt": ref.dt,
        "window": ref.window,
        "impact_times": list(ref.impact_times),
        "dq_minus": ref.dq_minus.tolist(),
        "jump_50ms": jump.tolist(),
        "max_std": spread,
        "bias": ref.bias,
        "notes": sorted({n for lg in logs for n in lg.notes}),
    }
    if args.json:
        print(json.dumps(summary, allow_nan=False))
        return 0
    times = ", ".join(f"{x:.3f}" for x in ref.impact_times)
    print(
        f"reference: {ref.n_runs} run(s) of robot {ref.robot}, aligned at their first detected "
        f"impact [{times}] s; window 0 .. {ref.window:.4g} s at dt = {ref.dt * 1e3:.4g} ms"
    )
    print(
        f"  ante-impact dq = [{', '.join(f'{x:.4g}' for x in ref.dq_minus)}] rad/s; jump after "
        f"{min(len(ref.tau) - 1, 50) * ref.dt * 1e3:.0f} ms = "
        f"[{', '.join(f'{x:.4g}' for x in jump)}]"
        f" rad/s; max spread over runs {spread:.3g} rad/s"
        + (f"; jump bias {ref.bias:+g}" if ref.bias else "")
    )
    print(f"wrote {args.out}")
    return 0
