"""``jaxmon bench``: the paper sweep's speed against MuJoCo C, the NumPy reference and MJX, as a
table on stdout and optionally JSON (what is measured and how:
:mod:`jaxmon._src.analysis.bench`)."""

from __future__ import annotations

import argparse
import json
import os
import pathlib

from jaxmon._src.analysis.bench import measure, panda_loop, panda_plant
from jaxmon._src.analysis.grids import Grid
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
    parser.add_argument("--robot", choices=("panda_planar", "panda"), default="panda_planar",
                        help="panda_planar (default): the paper sweep; panda: the 7-joint 3-D "
                             "plant and closed-loop sweep against MuJoCo C on the 7-joint scene")


def run(args: argparse.Namespace) -> int:
    """``jaxmon bench``: run the measurements, print the table, optionally write JSON."""
    if args.cpu_devices is not None and args.cpu_devices < 1:
        raise UsageError(f"--cpu-devices {args.cpu_devices}; allowed: an integer >= 1")
    if args.out:
        parent = pathlib.Path(args.out).expanduser().resolve().parent
        if not parent.is_dir() or not os.access(parent, os.W_OK):
            raise UsageError(f"--out {args.out}: folder {str(parent)!r} is not writable")
    if args.robot == "panda":
        setup_runtime(x64=True, cpu_devices=args.cpu_devices or os.cpu_count() or 1,
                      cache=False)
        r = panda_plant(16 if args.quick else 256, 0.005 if args.quick else 0.05)
        grid = (Grid((90.0,), (0.3,), (0.0, 2.0), name="quick") if args.quick
                else (args.grid or "small"))
        r["loop"] = lp = panda_loop(grid)
        r["loop_ratio"] = lp["rate"] / r["mujoco"]
        print(f"7-joint flexible plant, {r['n_scenarios']} scenarios x {r['n_steps']} steps of "
              f"{r['plant_dt']:g} s:\n"
              f"  jaxmon rfj3d (vmap, {r['devices']} CPU devices): {r['jaxmon']:.3g} "
              "scenario-steps/s "
              f"(compile {r['compile_s']:.1f} s)\n"
              f"  MuJoCo C rollout ({r['nthread']} threads): {r['mujoco']:.3g} scenario-steps/s\n"
              f"  ratio jaxmon / MuJoCo C: {r['ratio']:.3g}\n"
              f"7-joint closed-loop sweep ({lp['n_scenarios']} scenarios, fig7b, noise-free): "
              f"{lp['rate']:.3g} plant scenario-steps/s, the whole loop included "
              f"({lp['wall_s'] - lp['compile_s']:.1f} s, compile {lp['compile_s']:.1f} s; "
              f"{lp['not_ok']} not ok)\n"
              f"  ratio loop / MuJoCo C's plant: {r['loop_ratio']:.3g}")
        if args.out:
            pathlib.Path(args.out).write_text(json.dumps(r, indent=1, default=float) + "\n")
            print(f"wrote {args.out}")
        return 0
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


# ---------------------------------------------------------------------------------------------
# report


def _fmt_s(s: float) -> str:
    if s >= 3600:
        return f"{s / 3600:.1f} h"
    if s >= 100:
        return f"{s / 60:.1f} min"
    return f"{s:.1f} s"


def _short(op_name: str) -> str:
    """A readable name of one of the sweep program's while loops (from its op_name)."""
    s = op_name.replace("jit(sweep_block)/", "")
    names = {"vmap(jit(closed_loop))/while": "closed loop (1 kHz)",
             "vmap(jit(closed_loop))/while/body/closed_call/while": "plant substeps",
             "vmap(vmap(jit(_run_monitor_jit)))/while": "monitor (1 kHz x tunings)"}
    if s in names:
        return names[s]
    return "sensor-noise RNG" if "_normal" in s else s


def report(r: dict) -> str:
    """The printed table of a ``bench`` result."""
    j = r["jaxmon"]["float64_cold"]
    w = r["jaxmon"].get("float64_warm")
    f32 = r["jaxmon"].get("float32")
    steps = j["plant_steps"]
    lines = [
        f"jaxmon bench: grid {j['grid']} ({j['scenarios']} scenarios x "
        f"{len(j['tunings'])} tunings, "
        f"{j['duration_s']:g} s at plant dt {j['plant_dt']:g} s = {steps / 1e6:.1f} M plant "
        f"scenario-steps), {r['machine']['cpus']} CPUs ({r['machine']['cpu']}), "
        f"jax {j['jax_version']}, {j['devices']} XLA CPU devices",
        f"load average before / after: {r['load']['before']:.2f} / {r['load']['after']:.2f}",
        "",
        f"{'what':44s} {'M steps/s':>10s} {'paper sweep':>12s} {'jaxmon x':>9s}",
    ]
    base = j["rate"]

    def row(name: str, rate: float, note: str = "") -> None:
        t = r["paper_steps"] / rate
        lines.append(f"{name:44s} {rate / 1e6:10.3f} {_fmt_s(t):>12s} {base / rate:9.1f}  {note}")

    row("jaxmon float64 (compute, compile apart)", base)
    row("jaxmon float64, cold compile included", j["rate_with_compile"],
        f"compile {j['compile_s']:.1f} s (empty cache)")
    if w:
        row("jaxmon float64, warm compile included", w["rate_with_compile"],
            f"compile {w['compile_s']:.1f} s (persistent cache); compute {w['rate'] / 1e6:.2f} M/s")
    fo = r["jaxmon"].get("float64_folded")
    if fo:
        row("jaxmon float64, params folded (compute)", fo["rate"],
            "default params as compile-time constants (the pre-Params program)")
    if f32:
        row("jaxmon float32 (compute)", f32["rate"], f"compile {f32['compile_s']:.1f} s (cold)")
    m = r["mujoco"]
    row(f"MuJoCo C rollout, {m['nthread']} threads", m["rate"],
        f"{m['n_scenarios']} scen x {m['nstep']} steps, {m['wall_s']:.2f} s")
    ref = r["reference"]
    row("NumPy reference, 1 core", ref["rate"], f"{ref['s_per_scenario']:.2f} s/scenario "
        f"({ref['n_scenarios']} scen)")
    row(f"NumPy reference, ideal {r['machine']['cpus']} processes",
        ref["rate"] * r["machine"]["cpus"])
    x = r["mjx"]
    row(f"MJX CPU, batch {x['batch']} on {x['devices']} devices", x["rate"],
        f"{x['steps']} steps, compile {x['compile_s']:.1f} s")
    lines.append("")
    lines.append(f"ratios (jaxmon float64 compute rate / other): MuJoCo C {base / m['rate']:.1f}x, "
                 f"reference {base / ref['rate']:.0f}x (1 core) / "
                 f"{base / (ref['rate'] * r['machine']['cpus']):.0f}x (ideal all cores), "
                 f"MJX {base / x['rate']:.0f}x")
    if fo:
        tr = w["rate"] if w else base
        lines.append(f"traced params (jm.Params inputs) vs params folded as constants: compute "
                     f"{tr / 1e6:.3f} vs {fo['rate'] / 1e6:.3f} M steps/s: traced takes "
                     f"{100 * (fo['rate'] / tr - 1):+.1f} % time")
    rss = [f"{k} {v['maxrss_mb']:.0f} MB" for k, v in r["jaxmon"].items()]
    lines.append("peak RSS (ru_maxrss) per sweep process: " + ", ".join(rss)
                 + f"; bench process {r['maxrss_mb']:.0f} MB")
    if "flops_total" in j:
        peak = r["machine"]["peak_fp64"]
        lines.append(
            "FLOPs (float64 sweep, HLO walk with trip counts): "
            f"{j['flops_total'] / 1e12:.2f} TFLOP "
            f"+ {j['transcendentals_total'] / 1e9:.1f} G transcendentals -> "
            f"{j['flop_rate'] / 1e9:.1f} GFLOP/s = {100 * j['flop_rate'] / peak:.1f} % of "
            f"{peak / 1e9:.0f} GFLOP/s fp64 peak ({j['flops_total'] / steps:.0f} flops per plant "
            f"scenario-step; XLA's own count, loop bodies once: {j['flops_xla']:.3g}, "
            f"this walk once: {j['flops_once']:.3g})")
        big = sorted(j["loops"].items(), key=lambda kv: -kv[1][1])[:4]
        lines.append("  share of the flops (loop: trip count): " + "; ".join(
            f"{_short(k)} x{v[0]}: {100 * v[1] / j['flops_total']:.0f} %" for k, v in big))
        lines.append("  transcendentals per plant scenario-step: "
                     f"{j['transcendentals_total'] / steps:.0f}")
        lf = j.get("loop_fusions") or {}
        step = next((v for k, v in lf.items() if k.endswith("vmap(jit(closed_loop))/while")), None)
        sub = next((v for k, v in lf.items()
                    if k.endswith("vmap(jit(closed_loop))/while/body/closed_call/while")), None)
        if step and sub:
            lines.append(
                f"  fusions per 1 kHz step: {step['fusions']} in the step + {sub['fusions']} x "
                f"{sub['trips']} substeps = {step['fusions'] + sub['trips'] * sub['fusions']}; "
                f"sin / cos per substep: {sub['sine']} / {sub['cosine']} (range reductions of "
                f"numerics.sin_cos: {sub.get('round', 0)}); XLA_FLAGS: "
                f"{j.get('xla_flags') or '(none)'}")
    if f32 and "disagreement" in r:
        for k, d in r["disagreement"].items():
            lines.append(f"float32 vs float64 verdicts ({k}): {d['differ']} of {d['rows']} rows "
                         f"differ (max per tuning {d['max_per_tuning']}: "
                         f"{100 * d['max_fraction_per_tuning']:.2f} %)")
    return "\n".join(lines)
