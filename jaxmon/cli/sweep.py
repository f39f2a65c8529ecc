"""``jaxmon sweep``: a Monte Carlo sweep of scenarios x tunings -> results.csv,
expected_vs_beta.csv, fig7.png, run.json (the library: :func:`jaxmon._src.analysis.sweep.sweep`);
several processes with ``--coordinator`` / ``--num-processes`` / ``--process-id`` or
``--distributed``."""

from __future__ import annotations

import argparse
import pathlib
from typing import Any

import jax

from jaxmon._src.analysis.grids import GRID_NAMES, get_grid
from jaxmon._src.analysis.sweep import (
    BLOCK,
    CHUNK_BLOCKS,
    MIN_BLOCK,
    SweepInputError,
    always_expected_band,
    check_out_dir,
    resolve_tunings,
    sweep,
)
from jaxmon._src.model.scenario import ROBOTS, SimConfig
from jaxmon._src.model.uncertainty import load_uncertainty
from jaxmon._src.monitor.tuning import TUNING_NAMES
from jaxmon.cli import UsageError
from jaxmon.cli.params import add_param_flag, params_from_args
from jaxmon.runtime import (
    DEFAULT_CACHE_DIR,
    finish_distributed,
    init_distributed,
    parse_coordinator,
    setup_runtime,
)


def register(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``jaxmon sweep``."""
    parser.add_argument("--grid", default="small",
                        help="paper (7161 scenarios), small (99, default) or a grid TOML file")
    parser.add_argument("--tuning", action="extend", nargs="+", metavar="NAME|FILE.toml",
                        help=f"classifier tuning(s), several per flag or the flag repeated: "
                             f"{', '.join(TUNING_NAMES)} or a TOML file (default fig7b)")
    parser.add_argument("--seeds", type=int, default=1,
                        help="seeds per grid point: 0 = noise-free, 1.. = sensor noise (default 1)")
    parser.add_argument("--out", metavar="DIR", help="output folder (default out/sweep-GRID)")
    parser.add_argument("--chunk", type=int, default=None,
                        help=f"scenarios per chunk (the unit of resume; at most the sweep's), "
                             "rounded up to a multiple of the block "
                             f"(default {CHUNK_BLOCKS} blocks)")
    parser.add_argument("--block", type=int, default=None,
                        help=f"scenarios vmapped together per device ({MIN_BLOCK} .. {BLOCK} "
                             "by default, from the sweep's size); results are bit-identical "
                             "across device counts for the same block")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an output folder holding a sweep with other settings")
    parser.add_argument("--uncertainty", metavar="default|none|FILE.toml", default="none",
                        help="model-uncertainty Monte Carlo: seeds >= 1 also draw the Params "
                             "leaves the file names (default file: models/uncertainty.toml; "
                             "format: jaxmon/_src/model/uncertainty.py); results.csv gets a "
                             "scale_<leaf> or offset_<leaf> column per drawn leaf (default none)")
    parser.add_argument("--no-sensor-noise", action="store_true",
                        help="seeds >= 1 without sensor noise (model draws only)")
    add_param_flag(parser)
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    parser.add_argument("--robot", choices=ROBOTS, default="panda_planar",
                        help="panda_planar (default: the paper's planar task) or panda (all "
                             "seven joints in 3-D)")
    parser.add_argument("--arm-limits", action=argparse.BooleanOptionalAction, default=None,
                        help="apply the arm's torque (87 / 12 Nm) and torque-rate (1000 Nm/s) "
                             "limits to the command, or not (default: jm.SimConfig's "
                             "arm_limits); "
                             "results.csv's saturated_ms counts the steps beyond them either way")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="simulated time per scenario [s] "
                             "(default from models/closed_loop.toml)")
    parser.add_argument("--substeps", type=int, metavar="N",
                        help="plant steps per 1 ms control step (default 10 from "
                             "models/closed_loop.toml; with friction 40: docs/fidelity.md)")
    parser.add_argument("--cpu-devices", type=int, metavar="N",
                        help="split the CPU into N XLA devices to shard over (default: 1 per core "
                             "when no accelerator is used; results are the same for any N)")
    parser.add_argument("--cache-dir", metavar="DIR",
                        help="JAX persistent compilation cache (default $JAXMON_CACHE_DIR or "
                             f"{DEFAULT_CACHE_DIR})")
    parser.add_argument("--no-cache", action="store_true", help="no persistent compilation cache")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    g = parser.add_argument_group(
        "several processes (jax.distributed)",
        "N processes, on one machine or several, share one sweep: process K computes chunks K, "
        "K + N, K + 2N, ... on its own devices and writes them to --out, which every process "
        "must see (a shared file system); process 0 writes results.csv, expected_vs_beta.csv, "
        "fig7.png and run.json (with the process count) once every chunk is there. A process "
        "that is killed can be started again with the same command: it rejoins, computes its "
        "missing chunks and the sweep completes. Process 0 serves the coordination: if it "
        "dies, the others stop too; start them all again and they resume from the chunks on "
        "disk. Results are the same bits as a single-process sweep of the same --block.")
    g.add_argument("--coordinator", metavar="HOST:PORT",
                   help="address of process 0 (it listens on PORT), e.g. node0:12345; needs "
                        "--num-processes and --process-id")
    g.add_argument("--num-processes", type=int, metavar="N", help="processes in the run")
    g.add_argument("--process-id", type=int, metavar="K", help="this process: 0 .. N-1")
    g.add_argument("--distributed", action="store_true",
                   help="join the cluster that jax.distributed.initialize() finds in the "
                        "environment (SLURM, Open MPI, Kubernetes, Cloud TPU ...) instead of "
                        "the three flags above")


def distributed_args(args: argparse.Namespace) -> dict[str, Any] | None:
    """The ``jax.distributed`` settings of ``--coordinator`` / ``--num-processes`` /
    ``--process-id`` / ``--distributed`` ({} : from the environment; None: one process);
    UsageError naming a bad combination."""
    coord, n, k = (getattr(args, a, None) for a in ("coordinator", "num_processes", "process_id"))
    given = [f for f, v in (("--coordinator", coord), ("--num-processes", n),
                            ("--process-id", k)) if v is not None]
    if getattr(args, "distributed", False):
        if given:
            raise UsageError(f"--distributed with {', '.join(given)}; allowed: --distributed "
                             "alone (the cluster's environment) or --coordinator HOST:PORT "
                             "--num-processes N --process-id K")
        return {}
    if not given:
        return None
    if len(given) < 3:
        missing = [f for f in ("--coordinator", "--num-processes", "--process-id")
                   if f not in given]
        raise UsageError(f"{' '.join(given)} without {' and '.join(missing)}; allowed: all "
                         "three, --coordinator HOST:PORT --num-processes N --process-id K")
    try:
        parse_coordinator(coord)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if n < 1:
        raise UsageError(f"--num-processes {n}; allowed: an integer >= 1")
    if not 0 <= k < n:
        raise UsageError(f"--process-id {k}; allowed: 0 .. {n - 1} (--num-processes {n})")
    return {"coordinator": coord, "num_processes": n, "process_id": k}


def run(args: argparse.Namespace) -> int:
    """``jaxmon sweep``: validate, run, write the outputs, print a summary."""
    if args.seeds < 1:
        raise UsageError(f"--seeds {args.seeds}; allowed: an integer >= 1 (seed 0 is the "
                         "noise-free run, seeds 1 .. N-1 add sensor noise)")
    for what in ("chunk", "block"):
        v = getattr(args, what)
        if v is not None and v < 1:
            raise UsageError(f"--{what} {v}; allowed: an integer >= 1")
    if args.cpu_devices is not None and args.cpu_devices < 1:
        raise UsageError(f"--cpu-devices {args.cpu_devices}; allowed: an integer >= 1")
    try:
        grid = get_grid(args.grid)
        named = resolve_tunings(args.tuning or ["fig7b"])
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    dist = distributed_args(args)
    if args.substeps is not None and not args.substeps >= 1:
        raise UsageError(f"--substeps {args.substeps}; allowed: an integer >= 1")
    config = SimConfig(robot=args.robot, dtype=args.dtype)
    if args.arm_limits is not None:
        config = config.replace(arm_limits=args.arm_limits)
    if args.substeps is not None:
        config = config.replace(substeps=args.substeps)
    out = args.out or (
        f"out/sweep-{grid.name if grid.name in GRID_NAMES else pathlib.Path(grid.name).stem}")
    try:
        check_out_dir(out)
    except SweepInputError as exc:
        raise UsageError(str(exc)) from None

    # entry-point settings (never on import): x64, CPU devices, compilation cache; before the
    # params, whose arrays start the backend. float32 runs without x64, so nothing is promoted
    # to float64 behind the config's back
    setup_runtime(x64=args.dtype == "float64", cpu_devices=args.cpu_devices,
                  cache=not args.no_cache, cache_dir=args.cache_dir)
    if dist is not None:  # join the other processes, still before the backend starts
        try:
            init_distributed(**dist)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    params = params_from_args(args, config)
    t_d = float(params.task.t_d)
    if args.duration is not None:
        if not args.duration > t_d:
            raise UsageError(f"--duration {args.duration}; allowed: > t_d = {t_d} s")
        config = config.replace(duration=args.duration)
    try:
        uncertainty = load_uncertainty(args.uncertainty, params)
    except ValueError as exc:
        raise UsageError(str(exc)) from None

    try:
        res = sweep(dict(named), grid, args.seeds, config=config, params=params,
                    uncertainty=uncertainty, sensor_noise=not args.no_sensor_noise,
                    chunk=args.chunk, block=args.block, out_dir=out,
                    overwrite=args.overwrite, progress=not args.no_progress)
    except SweepInputError as exc:
        raise UsageError(str(exc)) from None
    finish_distributed()  # every process done: process 0 has written the outputs
    info = res.info
    c = info["counts"]
    print(f"{info['scenarios']} scenarios x {len(res.tunings)} tuning(s) on "
          f"{info['devices']['count']} {info['devices']['platform']} device(s): "
          f"{info['wall_s']:.1f} s (compile {info['compile_s']:.1f} s; "
          f"{info['chunks_computed']} chunk(s) computed, {info['chunks_resumed']} resumed); "
          f"diverged {c['diverged']}, invalid {c['invalid']}")
    evb = res.expected_vs_beta()
    for name in res.tunings:
        band = always_expected_band(evb, name)
        txt = f"beta {band[0]:g} .. {band[1]:g} deg" if band else "no beta"
        print(f"  {name}: always expected for {txt}")
    p_idx, p_cnt = jax.process_index(), jax.process_count()
    if p_idx == 0:
        print(f"wrote {out}/: results.csv, expected_vs_beta.csv, fig7.png, run.json"
              + (f" (process 0 of {p_cnt})" if p_cnt > 1 else ""))
    else:
        print(f"process {p_idx} of {p_cnt}: done; process 0 wrote {out}/: results.csv, "
              "expected_vs_beta.csv, fig7.png, run.json")
    return 0
