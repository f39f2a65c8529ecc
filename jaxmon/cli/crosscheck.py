"""``jaxmon crosscheck``: jaxmon's plant and contact dynamics against MuJoCo C and MJX over a few
scenarios -> crosscheck.csv and impact plots (the checks and their tolerances:
:mod:`jaxmon._src.analysis.crosscheck`). Exit 0 when every quantity is inside its tolerance,
else 1."""

from __future__ import annotations

import argparse
import math
import pathlib
import time
from collections.abc import Sequence

from jaxmon._src.analysis.crosscheck import (
    SCENARIOS,
    SCENARIOS_3D,
    Mjx,
    Row,
    check_panda,
    check_scenario,
    plot_impact,
    scenario_label,
    write_csv,
)
from jaxmon.cli import UsageError


def register(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``jaxmon crosscheck``."""
    parser.add_argument("--out", default="crosscheck", help="output folder (crosscheck.csv, PNGs)")
    parser.add_argument("--no-mjx", action="store_true", help="skip MJX (MuJoCo C and jaxmon only)")
    parser.add_argument("--no-plots", action="store_true", help="write the CSV only")
    parser.add_argument(
        "--scenario",
        action="append",
        default=None,
        metavar="ALPHA,X_IMP,BETA[,GAMMA]",
        help="a scenario (deg, m, deg[, deg: --robot panda]); repeat for several (default: 5 "
        "built-in ones, 3 with --robot panda)",
    )
    parser.add_argument(
        "--robot",
        choices=("panda_planar", "panda"),
        default="panda_planar",
        help="panda_planar (default): the planar scenes, MuJoCo C and MJX; panda: the 7-joint "
        "flexible plant in 3-D with the four-corner plate against the 7-joint scenes, MuJoCo C",
    )


def _parse_scenarios(items: Sequence[str] | None, robot: str = "panda_planar") -> list[tuple]:
    full = robot == "panda"
    if not items:
        return list(SCENARIOS_3D if full else SCENARIOS)
    need = "ALPHA,X_IMP,BETA[,GAMMA] (three or four numbers)" if full else (
        "ALPHA,X_IMP,BETA (three numbers; GAMMA with --robot panda)")
    out = []
    for it in items:
        try:
            vals = [float(v) for v in it.split(",")]
        except ValueError:
            raise UsageError(f"--scenario {it!r}: need {need}") from None
        if len(vals) not in ((3, 4) if full else (3,)):
            raise UsageError(f"--scenario {it!r}: need {need}")
        a, x, b = vals[:3]
        g = vals[3] if len(vals) == 4 else 0.0
        if not (0 < a < 180 and 0.15 <= x <= 0.45 and -15 <= b <= 15 and -15 <= g <= 15) or not all(
            map(math.isfinite, vals)
        ):
            raise UsageError(
                f"--scenario {it!r}: allowed 0 < alpha < 180, 0.15 <= x_imp <= 0.45, "
                "-15 <= beta <= 15" + (", -15 <= gamma <= 15" if full else "")
            )
        out.append((a, x, b, g) if full else (a, x, b))
    return out


def run(args: argparse.Namespace) -> int:
    """``jaxmon crosscheck``: run the scenarios, write crosscheck.csv and plots, print a summary."""
    import jax

    jax.config.update("jax_enable_x64", True)
    scenarios = _parse_scenarios(args.scenario, args.robot)
    out = pathlib.Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {args.out!r}: {exc.strerror}") from None
    full = args.robot == "panda"
    runner = None if args.no_mjx else Mjx()
    t0 = time.perf_counter()
    rows: list[Row] = []
    for sc in scenarios:
        if full:
            rows += check_panda(*sc, mjx_runner=runner).rows
            continue
        a, x, b = sc
        res = check_scenario(a, x, b, use_mjx=runner is not None, mjx_runner=runner)
        rows += res.rows
        if not args.no_plots:
            lab = scenario_label(a, x, b)
            plot_impact(lab, res.traces, out / f"impact_alpha{a:g}_beta{b:+g}.png")
    write_csv(rows, out / "crosscheck.csv")
    n_pass = sum(r.passed for r in rows)
    worst = max(
        rows, key=lambda r: r.abs_err / r.tol if r.tol > 0 else (0.0 if r.passed else math.inf)
    )
    mjx_note = (
        f", MJX float64 compile {runner.compile_s:.1f} s, "
        f"{runner.steps / max(runner.run_s, 1e-9):.0f} steps/s"
        if runner is not None
        else (", MJX: the planar scenes only" if full else ", MJX skipped")
    )
    print(
        f"crosscheck: {n_pass}/{len(rows)} quantities inside tolerance over "
        f"{len(scenarios)} scenarios "
        f"(worst: {worst.quantity} [{worst.scenario}] err {worst.abs_err:.2e} "
        f"/ tol {worst.tol:.1e})"
        f"{mjx_note}; {time.perf_counter() - t0:.0f} s; wrote {out / 'crosscheck.csv'}"
    )
    return 0 if n_pass == len(rows) else 1
