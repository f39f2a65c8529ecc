"""``jaxmon sensitivity``: d mu / d(scenario, tuning, jm.Params leaves) over a grid ->
sensitivity.csv, dmu_dbeta.png, mu_vs_beta.png; with ``--boundary`` the beta where mu = 0 ->
boundary.csv, boundary.png (the computation and the columns:
:mod:`jaxmon._src.analysis.sensitivity_grid`)."""

from __future__ import annotations

import argparse
import math
import pathlib
import time

import numpy as np

from jaxmon._src.analysis.batching import even_block
from jaxmon._src.analysis.grids import GRID_NAMES, get_grid
from jaxmon._src.analysis.sensitivity import check_sensitivity_memory
from jaxmon._src.analysis.sensitivity_grid import (
    CHUNK,
    grid_boundary,
    grid_sensitivity,
    heat_beta,
    plot_boundary,
    plot_heatmap,
    plot_mu_vs_beta,
    wrt_columns,
)
from jaxmon._src.analysis.sweep import SweepInputError, check_out_dir, resolve_tunings
from jaxmon._src.model.params import default_t_d
from jaxmon._src.model.scenario import SimConfig
from jaxmon._src.monitor.tuning import TUNING_NAMES
from jaxmon.cli import UsageError
from jaxmon.cli.params import add_param_flag, params_from_args
from jaxmon.runtime import DEFAULT_CACHE_DIR, setup_runtime


def register(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``jaxmon sensitivity``."""
    parser.add_argument("--tuning", action="extend", nargs="+", metavar="NAME|FILE.toml",
                        help=f"classifier tuning(s): {', '.join(TUNING_NAMES)} or a TOML file "
                             "(default fig7b)")
    parser.add_argument("--grid", default="small",
                        help="small (99 scenarios, default), paper (7161) or a grid TOML file")
    parser.add_argument("--temperature", type=float, default=0.0, metavar="T",
                        help="0: exact margin (default); > 0: the smooth margin")
    parser.add_argument("--out", metavar="DIR", help="output folder (default out/sensitivity-GRID)")
    parser.add_argument("--boundary", action="store_true",
                        help="also find, per (alpha, x_imp), the beta where mu = 0 on each side "
                             "(boundary.csv, boundary.png; about 25 s per point, mostly compile)")
    parser.add_argument("--robot", choices=("panda_planar", "panda"), default="panda_planar",
                        help="panda_planar (default: the paper's planar task) or panda (all "
                             "seven joints in 3-D)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="simulated time per scenario [s] (default from closed_loop.toml)")
    parser.add_argument("--wrt", action="append", default=[], metavar="NAME",
                        help="also write d mu / d(a jm.Params leaf), by its dotted name, e.g. "
                             "world.robot.K[1], world.k_c, control.f_press, believed.K "
                             "(repeatable; an array leaf without [i]: every entry; names: "
                             "jaxmon params)")
    add_param_flag(parser)
    parser.add_argument("--chunk", type=int, default=CHUNK,
                        help=f"most scenarios vmapped together (default {CHUNK})")
    parser.add_argument("--cache-dir", metavar="DIR",
                        help="JAX persistent compilation cache (default $JAXMON_CACHE_DIR or "
                             f"{DEFAULT_CACHE_DIR})")
    parser.add_argument("--no-cache", action="store_true", help="no persistent compilation cache")


def run(args: argparse.Namespace) -> int:
    """``jaxmon sensitivity``: validate, compute, write the CSV(s) and plots, print a summary."""
    if not (math.isfinite(args.temperature) and args.temperature >= 0):
        raise UsageError(f"--temperature {args.temperature}; allowed: a number >= 0")
    if args.chunk < 1:
        raise UsageError(f"--chunk {args.chunk}; allowed: an integer >= 1")
    try:
        grid = get_grid(args.grid)
        named = resolve_tunings(args.tuning or ["fig7b"])
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if grid.has_gamma and args.robot != "panda":
        raise UsageError(f"grid {grid.name}: gamma_deg = {list(grid.gamma_deg)}; allowed: [0] with "
                         f"--robot {args.robot} (a surface rolled out of the approach plane needs "
                         "--robot panda)")
    config = SimConfig(robot=args.robot, checkpoint=True, sensor_noise=False)  # noise-free
    if args.duration is not None:
        t_d = default_t_d()
        if not args.duration > t_d:
            raise UsageError(f"--duration {args.duration}; allowed: > t_d = {t_d} s")
        config = config.replace(duration=args.duration)
    try:  # refused before anything is allocated or written
        check_sensitivity_memory(len(grid), len(named), even_block(len(grid), args.chunk), config)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    gname = grid.name if grid.name in GRID_NAMES else pathlib.Path(grid.name).stem
    out = pathlib.Path(args.out or f"out/sensitivity-{gname}")
    try:
        check_out_dir(out)
    except SweepInputError as exc:
        raise UsageError(str(exc)) from None

    # entry-point settings, as `jaxmon sweep`: x64 and the persistent compilation cache (one
    # device: the run is dominated by compilation, sharding would not shorten it)
    setup_runtime(x64=True, split_cpu=False, cache=not args.no_cache, cache_dir=args.cache_dir)
    params = params_from_args(args, config)
    try:
        wrt_columns(args.wrt, params)
    except ValueError as exc:
        raise UsageError(f"--wrt: {exc}") from None

    t0 = time.perf_counter()
    table = grid_sensitivity(named, grid, float(args.temperature), config, chunk=args.chunk,
                             params=params, wrt=tuple(args.wrt))
    t_grad = time.perf_counter() - t0
    table.to_csv(out / "sensitivity.csv")
    title = (f"grid {gname} ({len(grid)} points), T = {args.temperature:g}, "
             f"duration {config.duration:g} s")
    plot_heatmap(table, grid, out / "dmu_dbeta.png", title)
    plot_mu_vs_beta(table, grid, out / "mu_vs_beta.png", title)
    wrote = ["sensitivity.csv", "dmu_dbeta.png", "mu_vs_beta.png"]

    counts = {s: int(np.sum(table["status"] == s)) for s in dict.fromkeys(table["status"].tolist())}
    print(f"{len(grid)} scenarios x {len(named)} tuning(s): gradients in {t_grad:.1f} s; status "
          + ", ".join(f"{k} {v}" for k, v in counts.items()))
    beta0 = heat_beta(grid)
    for name, _ in named:
        t = table.where((table["tuning"] == name) & (table["beta_deg"] == beta0)
                        & (table["status"] == "ok"))
        if len(t):
            med = {c: float(np.median(t[c])) for c in ("dmu_dbeta_deg", "dmu_de_m", "dmu_dK_scale")}
            print(f"  {name}: at beta {beta0:g} deg, median over {len(t)} ok point(s): "
                  + ", ".join(f"{k} {v:.3g}" for k, v in med.items()))
    if args.boundary:
        t1 = time.perf_counter()
        btab = grid_boundary(named, grid, table, float(args.temperature), config, params)
        btab.to_csv(out / "boundary.csv")
        plot_boundary(btab, out / "boundary.png", title)
        wrote += ["boundary.csv", "boundary.png"]
        nok = int(np.sum(btab["status"] == "ok"))
        print(f"boundary: {len(btab)} (alpha, x_imp, tuning) in {time.perf_counter() - t1:.1f} s, "
              f"{nok} ok")
    print(f"wrote {out}/: {', '.join(wrote)}")
    return 0
