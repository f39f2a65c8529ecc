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
    Mjx,
    Row,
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
        metavar="ALPHA,X_IMP,BETA",
        help="a scenario (deg, m, deg); repeat for several (default: 5 built-in ones)",
    )


def _parse_scenarios(items: Sequence[str] | None) -> list[tuple[float, float, float]]:
    if not items:
        return list(SCENARIOS)
    out = []
    for it in items:
        try:
            a, x, b = (float(v) for v in it.split(","))
        except ValueError:
            raise UsageError(f"--scenario {it!r}: need ALPHA,X_IMP,BETA (three numbers)") from None
        if not (0 < a < 180 and 0.15 <= x <= 0.45 and -15 <= b <= 15) or not all(
            map(math.isfinite, (a, x, b))
        ):
            raise UsageError(
                f"--scenario {it!r}: allowed 0 < alpha < 180, 0.15 <= x_imp <= 0.45, "
                "-15 <= beta <= 15"
            )
        out.append((a, x, b))
    return out


def run(args: argparse.Namespace) -> int:
    """``jaxmon crosscheck``: run the scenarios, write crosscheck.csv and plots, print a summary."""
    import jax

    jax.config.update("jax_enable_x64", True)
    scenarios = _parse_scenarios(args.scenario)
    out = pathlib.Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {args.out!r}: {exc.strerror}") from None
    runner = None if args.no_mjx else Mjx()
    t0 = time.perf_counter()
    rows: list[Row] = []
    for a, x, b in scenarios:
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
        else ", MJX skipped"
    )
    print(
        f"crosscheck: {n_pass}/{len(rows)} quantities inside tolerance over "
        f"{len(scenarios)} scenarios "
        f"(worst: {worst.quantity} [{worst.scenario}] err {worst.abs_err:.2e} "
        f"/ tol {worst.tol:.1e})"
        f"{mjx_note}; {time.perf_counter() - t0:.0f} s; wrote {out / 'crosscheck.csv'}"
    )
    return 0 if n_pass == len(rows) else 1
