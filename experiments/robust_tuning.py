"""What model error costs: the narrowest band a robust tuning holds on model draws it never saw,
for the default model uncertainty scaled by 0, 0.5, 1 and 2.

For each scale s every spread of ``models/uncertainty.toml`` is multiplied by s (normal /
lognormal / normal_abs: the spread; uniform: the range about 1; uniform_abs: the range about 0;
s = 0 is the nominal model on every seed, sensor noise only). The grid is simulated once on N
draws (seeds 0 .. N-1, seed 0 nominal) and once on N fresh ones (seeds N .. 2N-1), the draws
``jaxmon sweep --uncertainty`` makes. Then, for B = 0, one beta step, two, ... (while B + 3 is on
the grid), ``jm.tune(B, ...)`` tunes on the first draws and is re-classified on the fresh ones
(what ``jaxmon tune --band B --uncertainty FILE --seeds N`` does). A band is HELD on the fresh
draws when, pooled over them, at least 100 - T % of the scenarios with |beta| <= B are Expected
and at most T % of those with |beta| >= B + 3 (T = ``--tolerance``, default 2 %); ``strict`` counts
the fresh draws that hold it exactly (100 % / 0 %). The narrowest held B is that scale's answer,
with the fresh curve's ambiguous strip on each side: the betas strictly between its 100 % range
and the beta from which it stays at 0 %, times the beta step.

    python experiments/robust_tuning.py [--grid FILE.toml|small] [--seeds 12] [--scales 0,0.5,1,2]
        [--quantile 1] [--tolerance 2] [--out out/robust_tuning] [--full-search]

Defaults: alpha 60 / 90 / 120 deg x x_imp 0.3 m x beta -10 .. 10 step 1 (63 points), 12 draws tuned
on + 12 fresh per scale, a reduced search (a 1, 18, 50; m_max 1, 5, 15; m_c 0, 2, 15, 30; xi 0.05,
0.1: 72 candidates, holding the nominal tuner's optima for bands 0, 2, 4); ``--full-search``
takes the tuner's default 3500. About 1 min on 2 cores (4 scales x 2 x 756 simulated
scenarios, one compilation of the closed loop per scale; with 6 draws a side the narrowest
band moves by a band or so between runs of other seeds). Writes ``robust_tuning.csv`` (one row
per scale and band tried; ``narrowest`` marks the answer) and ``robust_tuning.png``; prints the
table.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import math
import os
import pathlib
import sys
import time

import numpy as np

#: The reduced search of the default run (the nominal optima of bands 0 / 2 / 4 on the paper
#: grid are in it: a 1 / 1 / 50, m_max 1 / 1 / 15, m_c 0 / 2 / 30, xi 0.05).
SEARCH = {"a": [1.0, 18.0, 50.0], "m_max": [1, 5, 15], "m_c": [0, 2, 15, 30], "xi": [0.05, 0.1]}
COLUMNS = ("scale", "band_deg", "band_held_deg", "narrowest", "held_tuned", "held_fresh",
           "strict_fresh_draws", "tuned_in_band_percent", "tuned_out_percent",
           "fresh_in_band_percent", "fresh_in_band_min_percent", "fresh_out_percent",
           "fresh_out_max_percent", "fresh_always_lo_deg", "fresh_always_hi_deg",
           "fresh_zero_from_neg_deg", "fresh_zero_from_pos_deg", "fresh_strip_neg_deg",
           "fresh_strip_pos_deg", "n_ok_tuned", "n_ok_fresh", "a", "m_max", "m_c", "xi", "e_m",
           "epsilon", "zeta", "iota")


def scaled(u, s: float):
    """The uncertainty ``u`` with every spread scaled by ``s`` (0: every draw nominal)."""
    from jaxmon._src.model.uncertainty import Uncertainty

    out = []
    for sp in u.spreads:
        if sp.dist in ("normal", "lognormal", "normal_abs"):
            out.append(dataclasses.replace(sp, spread=sp.spread * s))
        elif sp.dist == "uniform":  # a relative range about 1
            out.append(dataclasses.replace(sp, low=1 + s * (sp.low - 1),
                                           high=1 + s * (sp.high - 1)))
        else:  # uniform_abs: an offset range about 0
            out.append(dataclasses.replace(sp, low=s * sp.low, high=s * sp.high))
    return Uncertainty(f"{u.name} x {s:g}", tuple(out))


def row(scale: float, band: float, res, tol: float) -> dict:
    r = res.report
    t, f = r["tuned_on"], r["fresh"]
    f_in, f_out = f["in_band"]["percent"], f["out_of_band"]["percent"]
    ae = f["always_expected_deg"]
    step = float(np.min(np.diff(f["beta_deg"])))
    tu = r["tuning"]
    return {
        "scale": scale, "band_deg": band, "band_held_deg": r["band_held_deg"], "narrowest": False,
        "held_tuned": t["draws_held"] == t["draws"],
        "held_fresh": (r["band_held_deg"] == band and f_in is not None and f_in >= 100 - tol
                       and (f_out is None or f_out <= tol)),
        "strict_fresh_draws": f["draws_held"],
        "tuned_in_band_percent": t["in_band"]["percent"],
        "tuned_out_percent": t["out_of_band"]["percent"],
        "fresh_in_band_percent": f["in_band"]["percent"],
        "fresh_in_band_min_percent": f["in_band"]["min_percent"],
        "fresh_out_percent": f["out_of_band"]["percent"],
        "fresh_out_max_percent": f["out_of_band"]["max_percent"],
        "fresh_always_lo_deg": ae[0] if ae else math.nan,
        "fresh_always_hi_deg": ae[1] if ae else math.nan,
        "fresh_zero_from_neg_deg": _nan(f["strip"]["neg"]["outer_zero_from"]),
        "fresh_zero_from_pos_deg": _nan(f["strip"]["pos"]["outer_zero_from"]),
        "fresh_strip_neg_deg": _strip(f["strip"]["neg"], band, step),
        "fresh_strip_pos_deg": _strip(f["strip"]["pos"], band, step),
        "n_ok_tuned": sum(t["n_ok"]),
        "n_ok_fresh": sum(f["n_ok"]),
        **{k: float(np.max(tu[k])) if k == "e_m" else tu[k]
           for k in ("a", "m_max", "m_c", "xi", "e_m", "epsilon", "zeta", "iota")},
    }


def _nan(x):
    return math.nan if x is None else float(x)


def _strip(side: dict, band: float, step: float) -> float:
    """Width [deg] of the betas strictly between the band's edge and the beta from which the
    curve stays at 0 % (NaN: never 0 % on that side)."""
    z = side["outer_zero_from"]
    return math.nan if z is None else max(0.0, abs(z) - band - step)


def figure(rows: list[dict], scales: list[float], title: str, beta_max: float):
    """Left, per scale: the narrowest band held on the fresh draws (green: 100 % Expected on
    them, where it is), its ambiguous strips (orange) and the 0 % region beyond (grey). Right: the
    fresh draws' Expected percentage inside the band and from B + 3 for every band tried."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 0.7 * len(scales) + 2.0))
    ax, ax2 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 2]})
    colors = ["#08519c", "#238b45", "#d94801", "#cb181d", "#6a51a3", "#525252"]
    for k, s in enumerate(scales):
        rs = sorted((r for r in rows if r["scale"] == s), key=lambda r: r["band_deg"])
        b = [r["band_deg"] for r in rs]
        c = colors[k % len(colors)]
        ax2.plot(b, [r["fresh_in_band_percent"] for r in rs], "o-", color=c, ms=3.5, lw=1.2,
                 label=f"x {s:g}: |beta| <= B")
        ax2.plot(b, [r["fresh_out_percent"] for r in rs], "s--", color=c, ms=3, lw=0.9,
                 label=f"x {s:g}: |beta| >= B + 3")
    ax2.set_xlabel("band B [deg] asked of the tuner")
    ax2.set_ylabel("Expected on the fresh draws [%]")
    ax2.set_ylim(-3, 103)
    ax2.grid(True, lw=0.3, alpha=0.6)
    ax2.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=6, frameon=False)
    top = beta_max + 0.5
    labeled: set[str] = set()
    for y, s in enumerate(scales):
        (r,) = [r for r in rows if r["scale"] == s and r["narrowest"]] or [None]
        if r is None:
            ax.text(0, y, "no band held on the fresh draws", ha="center", va="center", fontsize=8)
            continue
        b = r["band_deg"]
        lo, hi = -b - 0.5, b + 0.5  # the band's grid betas, half a step either side
        zn, zp = r["fresh_zero_from_neg_deg"] + 0.5, r["fresh_zero_from_pos_deg"] - 0.5

        def bar(a0, a1, color, label, y=y):
            if not (math.isnan(a0) or math.isnan(a1)) and a1 > a0:
                ax.barh(y, a1 - a0, left=a0, height=0.5, color=color,
                        label=None if label in labeled else label)
                labeled.add(label)

        bar(lo, hi, "#74c476", "the band (held)")
        bar(zn, lo, "#fdae6b", "ambiguous")
        bar(hi, zp, "#fdae6b", "ambiguous")
        bar(-top, zn, "#d9d9d9", "0 % Expected")
        bar(zp, top, "#d9d9d9", "0 % Expected")
        ax.text(top + 0.3, y, f"B = {b:g}", va="center", fontsize=8)
    ax.set_yticks(range(len(scales)), [f"x {s:g}" for s in scales])
    ax.set_ylim(-0.6, len(scales) - 0.4)
    ax.set_ylabel("default uncertainty scaled")
    ax.set_xlabel(r"$\beta$ [deg] (fresh draws)")
    ax.set_xlim(-top, top + 2.5)
    ax.grid(True, axis="x", lw=0.3, alpha=0.6)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=7, frameon=False,
                  ncols=3)
    fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    """Run the experiment; print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grid", default=None,
                   help="small, paper or a grid TOML file (default: alpha 60/90/120, x_imp 0.3, "
                        "beta -10..10 step 1)")
    p.add_argument("--seeds", type=int, default=12,
                   help="draws tuned on, and fresh ones (default 12)")
    p.add_argument("--quantile", type=float, default=1.0, help="the tuner's --quantile (default 1)")
    p.add_argument("--tolerance", type=float, default=2.0,
                   help="T [%%]: held on the fresh draws if >= 100 - T %% Expected inside and <= T "
                        "%% from B + 3 (default 2)")
    p.add_argument("--scales", default="0,0.5,1,2", help="uncertainty scales (default 0,0.5,1,2)")
    p.add_argument("--out", default="out/robust_tuning", help="output folder")
    p.add_argument("--full-search", action="store_true", help="the tuner's default search")
    args = p.parse_args(argv)
    scales = [float(s) for s in args.scales.split(",")]
    if args.seeds < 1 or any(not s >= 0 for s in scales) or not 0 <= args.tolerance < 50:
        p.error("--seeds >= 1, scales >= 0, 0 <= --tolerance < 50")

    from jaxmon.runtime import setup_runtime

    setup_runtime(x64=True, cpu_devices=os.cpu_count() or 1)
    import jaxmon as jm
    from jaxmon._src.analysis.tune import TuneError, simulate_heldout, simulate_logs, tune
    from jaxmon._src.io.results import Table, write_atomic
    from jaxmon._src.model.uncertainty import load_uncertainty

    t_start = time.perf_counter()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    grid = (jm.get_grid(args.grid) if args.grid else
            jm.Grid((60.0, 90.0, 120.0), (0.3,), tuple(float(b) for b in range(-10, 11)),
                    name="alpha 60 90 120, x_imp 0.3, beta -10..10 step 1"))
    top = float(np.max(np.abs(grid.beta_deg)))
    bands = sorted({abs(float(b)) for b in grid.beta_deg if abs(b) + 3 <= top})
    search = {} if args.full_search else SEARCH
    base = load_uncertainty("default")
    rows: list[dict] = []
    for s in scales:
        u = scaled(base, s)
        t0 = time.perf_counter()
        logs = simulate_logs(grid, args.seeds, uncertainty=u, progress=True)
        fresh = simulate_heldout(logs, progress=True)
        print(f"scale {s:g}: simulated 2 x {len(logs.status)} scenarios in "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
        for b in bands:
            try:
                res = tune(b, logs=logs, heldout=fresh, quantile=args.quantile, **search)
            except TuneError as exc:
                print(f"scale {s:g}, band {b:g}: {exc}", file=sys.stderr)
                continue
            rows.append(row(s, b, res, args.tolerance))
            print(f"scale {s:g}, band {b:g}: {res.report['statement'][1]}", file=sys.stderr,
                  flush=True)
        held = [r for r in rows if r["scale"] == s and r["held_fresh"]]
        if held:
            min(held, key=lambda r: r["band_deg"])["narrowest"] = True
    table = Table({c: np.asarray([r[c] for r in rows]) for c in COLUMNS})
    table.to_csv(out / "robust_tuning.csv")
    buf = io.BytesIO()
    title = (f"narrowest band held on {args.seeds} fresh draws (to {args.tolerance:g} %), "
             f"{args.seeds} tuned on, quantile {args.quantile:g}; grid "
             f"{pathlib.Path(grid.name).name}")
    figure(rows, scales, title, top).savefig(buf, format="png", dpi=150)
    write_atomic(out / "robust_tuning.png", buf.getvalue())

    print(f"\n{'scale':>6} {'narrowest B':>12} {'fresh in band':>14} {'fresh |b|>=B+3':>15} "
          f"{'100 % range':>13} {'0 % from':>13} {'strip -/+ [deg]':>16} {'strict':>7}")
    for s in scales:
        sel = [r for r in rows if r["scale"] == s and r["narrowest"]]
        if not sel:
            tried = ", ".join(f"{r['band_deg']:g}" for r in rows if r["scale"] == s)
            print(f"{s:>6g} {'none':>12}   (tried B = {tried or '-'})")
            continue
        r = sel[0]
        lo, hi = r["fresh_always_lo_deg"], r["fresh_always_hi_deg"]
        always = "none" if math.isnan(lo) else f"{lo:g} .. {hi:g}"
        print(f"{s:>6g} {r['band_deg']:>12g} {r['fresh_in_band_percent']:>13.1f}% "
              f"{r['fresh_out_percent']:>14.1f}% "
              f"{always:>13} "
              f"{r['fresh_zero_from_neg_deg']:>5g} / {r['fresh_zero_from_pos_deg']:<5g} "
              f"{r['fresh_strip_neg_deg']:>7g} / {r['fresh_strip_pos_deg']:<6g} "
              f"{r['strict_fresh_draws']:>3d}/{args.seeds}")
    print(f"wrote {out}/robust_tuning.csv, robust_tuning.png "
          f"({time.perf_counter() - t_start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
