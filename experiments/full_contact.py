"""Fidelity of the simulated impact: time from the first detected impact to full contact (both
plate corners >= 5 N until the end of the run), against the surface inclination beta, and the
post-impact velocity error against eq. (4) at beta = 0.

    python experiments/full_contact.py [--out DIR]

Writes into DIR (default ``out/full_contact``): ``full_contact.csv`` (alpha, x_imp, beta, time
of the first detection, time to full contact, number of detections), ``velocity_error.csv``
(beta = 0, over t_d + 0.1 .. 0.3 s: rel_error = |mean qd - mean qd_d| / |mean qd_d|, abs_error =
|mean qd - mean qd_d| [rad/s], ref_norm = |mean qd_d|, rel_to_approach = abs_error / |qd^-|, the
joint velocity of the approach that eq. (4) maps) and
``full_contact.png``.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import sys

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="out/full_contact", help="output folder")
    args = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import jaxmon as jm
    from jaxmon._src.analysis.sweep import grid_scenarios
    from jaxmon._src.plant.simulate import closed_loop

    cfg = jm.SimConfig(sensor_noise=False)
    grid = jm.Grid(np.arange(60.0, 121.0, 10.0), (0.2, 0.3, 0.4), np.arange(-10.0, 10.5, 1.0))
    alphas, x_imps = grid.alpha_deg, grid.x_imp
    sc = grid_scenarios(grid, config=cfg)
    A, X, B = (np.asarray(v) for v in (sc.alpha_deg, sc.x_imp, sc.beta_deg))
    n = A.size
    logs = jax.lax.map(lambda s: closed_loop(s, cfg), sc, batch_size=64)
    comps = jm.contact_completions(logs)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "full_contact.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["alpha_deg", "x_imp", "beta_deg", "status", "t_first_detection",
                    "full_contact_delay_s", "n_detections"])
        for i, c in enumerate(comps):
            w.writerow([A[i], X[i], B[i], int(logs.status[i]), c.t_first_detection, c.delay,
                        c.n_detections])
    t = np.asarray(logs.t)[0]
    t_d = float(jm.default_params(cfg).task.t_d)
    win = (t >= t_d + 0.1 - 1e-9) & (t < t_d + 0.3 - 1e-9)
    with open(out / "velocity_error.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["alpha_deg", "x_imp", "rel_error", "abs_error", "ref_norm", "rel_to_approach"])
        for i in np.nonzero(B == 0.0)[0]:
            m = np.asarray(logs.qd[i])[win].mean(0)
            r = np.asarray(logs.qd_d[i])[win].mean(0)
            e = float(np.linalg.norm(m - r))
            # against the joint velocity of the approach, qd^- of eq. (4): the jump's scale
            approach = float(np.linalg.norm(np.asarray(logs.plan.qd_minus[i])))
            w.writerow([A[i], X[i], e / float(np.linalg.norm(r)), e, float(np.linalg.norm(r)),
                        e / approach])
    d = np.array([c.delay for c in comps]) * 1e3
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for a in alphas:
        for x in x_imps:
            k = (A == a) & (X == x)
            ax.plot(B[k], d[k], ".-", lw=0.6, ms=3, alpha=0.7)
    ax.axhline(100, color="k", ls="--", lw=0.8)
    ax.axhline(250, color="k", ls=":", lw=0.8)
    ax.axvspan(-4, 4, color="tab:blue", alpha=0.08)
    ax.set_xlabel(r"surface inclination $\beta$ [deg]")
    ax.set_ylabel("first detection -> full contact [ms]")
    ax.set_title(r"time to full contact ($\alpha$ 60..120, $x_{imp}$ 0.2/0.3/0.4 m)")
    fig.tight_layout()
    fig.savefig(out / "full_contact.png", dpi=150)
    never = int(np.isnan(d).sum())
    small = d[np.abs(B) <= 4]
    print(f"{n} scenarios; full contact never reached in {never}; "
          f"|beta|<=4: max {np.nanmax(small):.0f} ms; all: max {np.nanmax(d):.0f} ms; wrote {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
