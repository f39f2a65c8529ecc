"""``jaxmon bench``: the paper sweep's speed against MuJoCo C, the NumPy reference and MJX, as a
table on stdout and optionally JSON (what is measured and how: :mod:`jaxmon.bench`)."""

from __future__ import annotations

import argparse
import json
import os
import pathlib

from jaxmon.bench import measure, report
from jaxmon.cli import UsageError
from jaxmon.runtime import setup_runtime


def register(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``jaxmon bench``."""
    parser.add_argument("--quick", action="store_true",
                        help="small grid, tiny comparisons, no float32 (a smoke test, < 1 min)")
    parser.add_argument("--grid", choices=("paper", "small"), default=None,
                        help="sweep grid (default paper; small with --quick)")
    parser.add_argument("--out", metavar="FILE.json", help="write all numbers to this JSON file")
    parser.add_argument("--no-float32", action="store_true", help="skip the float32 sweep")
    parser.add_argument("--cpu-devices", type=int, metavar="N",
                        help="XLA CPU devices of the sweeps (default: one per core)")


def run(args: argparse.Namespace) -> int:
    """``jaxmon bench``: run the measurements, print the table, optionally write JSON."""
    if args.cpu_devices is not None and args.cpu_devices < 1:
        raise UsageError(f"--cpu-devices {args.cpu_devices}; allowed: an integer >= 1")
    if args.out:
        parent = pathlib.Path(args.out).expanduser().resolve().parent
        if not parent.is_dir() or not os.access(parent, os.W_OK):
            raise UsageError(f"--out {args.out}: folder {str(parent)!r} is not writable")
    grid = args.grid or ("small" if args.quick else "paper")
    n_cpu = args.cpu_devices or os.cpu_count() or 1
    do_f32 = not (args.quick or args.no_float32)

    # entry point: the runtime of `jaxmon sweep` (XLA flags, inherited by the worker processes),
    # x64 and CPU devices for the in-process parts (MuJoCo set-up, MJX)
    setup_runtime(x64=True, cpu_devices=n_cpu, cache=False)

    result = measure(grid, n_cpu, quick=args.quick, float32=do_f32)
    print(report(result))
    if args.out:
        pathlib.Path(args.out).write_text(json.dumps(result, indent=1, default=float) + "\n")
        print(f"wrote {args.out}")
    return 0
