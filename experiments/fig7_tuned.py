"""Fig. 7 with batch-tuned thresholds: tunings for the bands |beta| <= 0, 2, 4 deg found by
``jaxmon._src.analysis.tune`` over one simulation of the grid, next to what the paper's own Tab. 1
tunings (fig7a, fig7b, fig7c) give in our simulator.

    python experiments/fig7_tuned.py [--grid paper|small|FILE.toml] [--bands 0,2,4] [--out DIR]

Simulates every scenario ONCE and classifies the stored logs many times. Writes into DIR
(default ``out/fig7_tuned``):

- ``fig7_tuned.png`` / ``fig7_tuned.csv``: expected percentage vs beta of the three tuned
  classifiers (the paper's Fig. 7 layout), ``tuning_band{B}.toml`` (loadable by
  ``jaxmon sweep --tuning FILE``);
- ``fig7_paper_tab1.png`` / ``fig7_paper_tab1.csv``: the same for the paper's Tab. 1 columns;
- ``summary.json`` / ``summary.csv``: per classifier the always-expected range, the ambiguous
  strip (betas strictly between the 100 % range and the first 0 % beta) on each side, its width,
  and the tuning.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    """Run the experiment; print a summary table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grid", default="paper", help="paper (default), small or a grid TOML file")
    p.add_argument("--bands", default="0,2,4", help="comma-separated bands [deg] (default 0,2,4)")
    p.add_argument("--seeds", type=int, default=1, help="seeds per grid point (default 1)")
    p.add_argument("--out", default="out/fig7_tuned", help="output folder")
    args = p.parse_args(argv)
    bands = [float(b) for b in args.bands.split(",")]

    # the command line's runtime: XLA CPU flags, x64, one CPU device per core, compilation cache
    from jaxmon.runtime import setup_runtime

    setup_runtime(x64=True, cpu_devices=os.cpu_count() or 1)
    import jaxmon as jm
    from jaxmon._src.analysis.tune import (
        band_stats,
        classify_logs,
        curve,
        simulate_logs,
        tune,
        widest_full_run,
    )
    from jaxmon._src.io.results import Table, plot_expected_vs_beta

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    logs = simulate_logs(args.grid, args.seeds, progress=True)
    print(f"simulated {len(logs.status)} scenarios in {logs.simulate_s:.1f} s", file=sys.stderr)
    ok = logs.status == 0

    rows, tuned_evb, paper_evb = [], [], []

    def add(name, kind, band, evb, tun, extra=None):
        if kind == "paper":  # the paper's tunings: measured around their own 100 % range
            band = widest_full_run(evb["beta_deg"], evb["expected_percent"]) or (0.0, 0.0)
        st = band_stats(evb["beta_deg"], evb["expected_percent"], band)
        rows.append({"classifier": name, "kind": kind, "band_deg": band,
                     "in_band_ok": st["in_band_ok"], "always_expected_deg": st["always_expected"],
                     "strip": {s: st[s] for s in ("neg", "pos")}, "tuning": tun.as_dict(),
                     "expected_vs_beta": dict(zip(evb["beta_deg"].tolist(),
                                                  evb["expected_percent"].tolist(), strict=True)),
                     **(extra or {})})

    for band in bands:
        t0 = time.perf_counter()
        res = tune(band, logs=logs)
        name = f"tuned |beta| <= {band:g}"
        jm.save_tuning(res.tuning, out / f"tuning_band{band:g}.toml")
        tuned_evb.append(res.evb)
        add(name, "tuned", band, res.evb, res.tuning,
            {"verify_mismatches": res.report["verify_mismatches"],
             "tune_s": time.perf_counter() - t0,
             "candidates": res.report["search"]["candidates"],
             "feasible": res.report["search"]["feasible"]})

    names = ("fig7a", "fig7b", "fig7c")
    t0 = time.perf_counter()
    verdicts = classify_logs([jm.tuning(n) for n in names], logs)
    classify_s = time.perf_counter() - t0
    for i, n in enumerate(names):
        evb = curve((verdicts[:, i] == 1) & ok, logs)
        evb = Table({k: (np.full(len(evb), f"{n} (Tab. 1)") if k == "tuning" else evb[k])
                     for k in evb.columns})
        paper_evb.append(evb)
        add(f"{n} (Tab. 1)", "paper", None, evb, jm.tuning(n))

    def cat(tables):
        return Table({k: np.concatenate([t[k] for t in tables]) for k in tables[0].columns})

    title = f"grid {pathlib.Path(logs.grid.name).name} ({len(logs.status)} scenarios)"
    for tables, stem in ((tuned_evb, "fig7_tuned"), (paper_evb, "fig7_paper_tab1")):
        t = cat(tables)
        t.to_csv(out / f"{stem}.csv")
        plot_expected_vs_beta(t, out / f"{stem}.png", title=title)
    summary = {"grid": logs.grid.name, "scenarios": len(logs.status), "ok": int(ok.sum()),
               "simulate_s": logs.simulate_s, "classify_tab1_s": classify_s, "rows": rows}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")

    lines = ["classifier,always_expected_deg,neg_first_zero,neg_strip_deg,pos_first_zero,"
             "pos_strip_deg,e_m,epsilon,zeta,iota,a,m_max,m_c,xi"]
    for r in rows:
        ae = r["always_expected_deg"]
        n_, p_ = r["strip"]["neg"], r["strip"]["pos"]
        tu = r["tuning"]
        lines.append(",".join(str(x) for x in (
            r["classifier"], "" if ae is None else f"{ae[0]:g}..{ae[1]:g}",
            n_["first_zero_beta"], n_["strip_width_deg"], p_["first_zero_beta"],
            p_["strip_width_deg"], *(f"{tu[k]:.6g}" for k in
                                     ("e_m", "epsilon", "zeta", "iota", "a", "m_max", "m_c",
                                      "xi")))))
    (out / "summary.csv").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out}/", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
