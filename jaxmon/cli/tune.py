"""``jaxmon tune``: batch-tune the classifier's thresholds to a wanted band of beta -> tuning.toml,
fig7.png, expected_vs_beta.csv, tune.json (the search and why it is exact:
:mod:`jaxmon._src.analysis.tune`); with ``--uncertainty``, on model draws and checked on fresh
ones (+ tune_report.csv)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from jaxmon._src.analysis.grids import get_grid
from jaxmon._src.analysis.sweep import check_out_dir
from jaxmon._src.analysis.tune import (
    TuneError,
    check_band,
    check_quantile,
    check_request,
    grid_name,
    heldout_text,
    resolve_base,
    tune,
    write_outputs,
)
from jaxmon._src.analysis.tune_logs import load_spec
from jaxmon._src.model.params import default_t_d
from jaxmon._src.model.scenario import SimConfig
from jaxmon._src.monitor.tuning import TUNING_NAMES
from jaxmon.cli import UsageError
from jaxmon.runtime import setup_runtime


def register(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``jaxmon tune``."""
    parser.add_argument("--band", required=True, metavar="B",
                        help="wanted band [deg]: 100 %% Expected for |beta| <= B, 0 %% beyond")
    parser.add_argument("--grid", default="paper",
                        help="paper (default), small or a grid TOML file")
    parser.add_argument("--seeds", type=int, default=1,
                        help="seeds per grid point (default 1); with --uncertainty the model "
                             "draws tuned on (seed 0 nominal), checked on as many fresh ones")
    parser.add_argument("--uncertainty", metavar="default|none|FILE.toml", default="none",
                        help="tune on model draws, as jaxmon sweep --uncertainty draws them "
                             "(default file: models/uncertainty.toml), and check the tuning on "
                             "--seeds fresh draws (seeds N .. 2N-1) it never saw; writes "
                             "tune_report.csv too (default none: the nominal model)")
    parser.add_argument("--quantile", default="1", metavar="Q",
                        help="with --uncertainty: the band must hold on at least the fraction Q "
                             "of the draws, 0 < Q <= 1 (default 1: every draw)")
    parser.add_argument("--out", metavar="DIR", help="output folder (default out/tune-B)")
    parser.add_argument("--base", default="fig7b",
                        help=f"starting tuning ({', '.join(TUNING_NAMES)} or a TOML file): its "
                             "a, m_max, m_c, xi join the search values (default fig7b)")
    parser.add_argument("--a", type=_floats, metavar="LIST",
                        help="search values of a [1/s], comma-separated")
    parser.add_argument("--m-max", type=_ints, metavar="LIST", help="search values of m_max")
    parser.add_argument("--m-c", type=_ints, metavar="LIST", help="search values of m_c")
    parser.add_argument("--xi", type=_floats, metavar="LIST", help="search values of xi [s]")
    parser.add_argument("--per-joint-e-m", action="store_true",
                        help="find one e_m per joint (a TOML list in tuning.toml) instead of one "
                             "for every joint; the rest of the search is unchanged")
    parser.add_argument("--robot", choices=("panda_planar", "panda"), default="panda_planar",
                        help="panda_planar (default: the paper's planar task) or panda (all "
                             "seven joints in 3-D)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="simulated time per scenario [s]")
    parser.add_argument("--cpu-devices", type=int, metavar="N",
                        help="split the CPU into N XLA devices (default: one per core)")
    parser.add_argument("--no-cache", action="store_true", help="no persistent compilation cache")
    parser.add_argument("--no-progress", action="store_true", help="no progress messages")


def _fmt(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
    return f"{v:.6g}"


def e_m_table(rows: Sequence[dict[str, Any]]) -> str:
    """The per-joint e_m of ``tune.json``'s ``e_m_per_joint`` as a small text table."""
    lines = ["per-joint e_m (eq. 17):", f"  {'joint':<10} {'e_m [rad/s]':>12} {'/ max':>7}"]
    top = max((row["e_m"] for row in rows), default=0.0)
    for row in rows:
        rel = row["e_m"] / top if top > 0 else float("nan")
        lines.append(f"  {row['joint']:<10} {row['e_m']:>12.6g} {rel:>7.3f}")
    return "\n".join(lines)


def _floats(s: str) -> list[float]:
    try:
        return [float(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r}: comma-separated numbers expected") from None


def _ints(s: str) -> list[int]:
    try:
        return [int(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r}: comma-separated integers expected") from None


def run(args: argparse.Namespace) -> int:
    """``jaxmon tune``: validate, simulate once, search, verify, write the outputs."""
    try:
        grid = get_grid(args.grid)
        band = check_band(args.band, grid)
        _, base_t = resolve_base(args.base)
    except (ValueError, TuneError) as exc:
        raise UsageError(str(exc)) from None
    if grid.has_gamma and args.robot != "panda":
        raise UsageError(f"grid {grid.name}: gamma_deg = {list(grid.gamma_deg)}; allowed: [0] with "
                         f"--robot {args.robot} (a surface rolled out of the approach plane needs "
                         "--robot panda)")
    if args.seeds < 1:
        raise UsageError(f"--seeds {args.seeds}; allowed: an integer >= 1")
    try:
        quantile = check_quantile(args.quantile)
    except TuneError as exc:
        raise UsageError(str(exc).replace("quantile", "--quantile", 1)) from None
    robust = args.uncertainty != "none"
    if quantile != 1.0 and not robust:
        raise UsageError(f"--quantile {args.quantile}: a fraction of the model draws, so only "
                         "with --uncertainty default|FILE.toml; allowed without: 1")
    config = SimConfig(robot=args.robot)
    if args.duration is not None:
        t_d = default_t_d()
        if not args.duration > t_d:
            raise UsageError(f"--duration {args.duration}; allowed: > t_d = {t_d} s")
        config = config.replace(duration=args.duration)
    out = args.out or f"out/tune-{band:g}"
    if args.cpu_devices is not None and args.cpu_devices < 1:
        raise UsageError(f"--cpu-devices {args.cpu_devices}; allowed: an integer >= 1")

    setup_runtime(x64=True, cpu_devices=args.cpu_devices, cache=not args.no_cache)
    try:  # refused before anything is allocated or written (the devices count in the estimate)
        unc = load_spec(args.uncertainty) if robust else None
        check_request(grid, args.seeds, config, base_t, args.a, args.m_max, args.m_c, args.xi,
                       args.per_joint_e_m, held_out=args.seeds if robust else 0)
        check_out_dir(out)
    except ValueError as exc:  # TuneError, SweepInputError
        raise UsageError(str(exc)) from None
    try:
        res = tune(band, grid, args.seeds, config=config, base=args.base, a=args.a,
                   m_max=args.m_max, m_c=args.m_c, xi=args.xi, progress=not args.no_progress,
                   per_joint_e_m=args.per_joint_e_m,
                   **({"uncertainty": unc, "quantile": quantile} if robust else {}))
    except TuneError as exc:
        raise UsageError(str(exc)) from None
    write_outputs(res, out)
    r = res.report
    if robust:
        return _print_robust(r, out, grid)
    ae = r["always_expected_deg"]
    neg, pos = r["strip"]["neg"], r["strip"]["pos"]

    def side(s):
        fz = s["first_zero_beta"]
        return (f"strip {s['strip_width_deg']:g} deg"
                + (f", 0 % from beta {fz:g}" if fz is not None else ", never 0 %"))

    print(f"band |beta| <= {band:g} deg on grid {grid_name(grid)} ({r['scenarios']} scenarios; "
          f"{r['search']['feasible']} of {r['search']['candidates']} candidates feasible): "
          f"always Expected for beta {ae[0]:g} .. {ae[1]:g} deg; negative side: {side(neg)}; "
          f"positive side: {side(pos)}; verified ({r['verify_mismatches']} mismatches)")
    print("tuning: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in r["tuning"].items()))
    if "e_m_per_joint" in r:
        print(e_m_table(r["e_m_per_joint"]))
    print(f"wrote {out}/: tuning.toml, fig7.png, expected_vs_beta.csv, tune.json"
          + (", e_m_per_joint.csv" if "e_m_per_joint" in r else ""))
    return 0


def _print_robust(r: dict[str, Any], out: str, grid: Any) -> int:
    """What ``jaxmon tune --uncertainty`` prints: what holds, the tuning, tuned-on vs fresh."""
    f = r["fresh"]["seeds"]
    t = r["tuned_on"]["seeds"]
    print(f"band |beta| <= {r['band_deg']:g} deg on grid {grid_name(grid)} under uncertainty "
          f"{r['uncertainty']['name']}: tuned on {r['seeds']} draws (seeds {t[0]} .. {t[1]}, "
          f"{r['scenarios']} scenarios; {r['search']['feasible']} of "
          f"{r['search']['candidates']} candidates feasible), checked on {r['fresh']['draws']} "
          f"fresh draws (seeds {f[0]} .. {f[1]}); verified ({r['verify_mismatches']} mismatches)")
    for line in r["statement"]:
        print(line)
    print("tuning: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in r["tuning"].items()))
    if "e_m_per_joint" in r:
        print(e_m_table(r["e_m_per_joint"]))
    print("Expected per beta, tuned-on vs fresh draws:")
    print(heldout_text(r))
    print(f"wrote {out}/: tuning.toml, fig7.png, expected_vs_beta.csv, tune_report.csv, tune.json"
          + (", e_m_per_joint.csv" if "e_m_per_joint" in r else ""))
    return 0
