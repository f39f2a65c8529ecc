"""The 7-joint loop against the planar loop, measured: in the approach plane they should agree.

    python experiments/consistency_3d.py [--grid small|paper|FILE.toml] [--tuning fig7b]
        [--block 33] [--out out/consistency_3d]

At gamma = 0 and mu = 0 the whole arm (``SimConfig(robot="panda")``) should be the planar loop
plus out-of-plane joints that the in-plane forces barely excite. For each scenario of the grid
(noise-free, beta from the grid, gamma = 0) both loops are simulated at the same plant step
(the planar loop's default, 1e-4 s) and classified with the tuning; per scenario the script
writes the largest difference over the run of the joint 2 / 4 / 6 velocities between the two
loops (and its time), the largest out-of-plane joint speed (joints 1 / 3 / 5 / 7), both
verdicts and margins and both first detections, and prints how many verdicts agree. Where they
do not, the margins say how close to (17)'s bound the two were.

Writes ``consistency_3d.csv`` and prints a summary. About 2 min on 2 cores for the small grid
(most of it the 7-joint loop's compilation and run).
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import sys
import time

COLUMNS = ("alpha_deg", "x_imp", "beta_deg", "status_3d", "status_planar", "dqd_inplane_max",
           "t_dqd_max", "qd_out_of_plane_max", "verdict_3d", "verdict_planar", "margin_3d",
           "margin_planar", "t_detect_3d", "t_detect_planar")


def run(grid: str, tuning_name: str, block: int):
    """Both loops over ``grid``; returns the rows (dicts of COLUMNS)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxmon as jm

    cfg2 = jm.SimConfig(sensor_noise=False)
    cfg3 = jm.SimConfig(robot="panda", sensor_noise=False, substeps=cfg2.substeps)
    p3, p2 = jm.default_params(cfg3), jm.default_params(cfg2)
    tun = jm.tuning(tuning_name)
    pts = jm.get_grid(grid).points()
    n = len(pts["alpha_deg"])
    inplane = jnp.asarray([1, 3, 5])
    outplane = jnp.asarray([0, 2, 4, 6])

    def one(a, x, b):
        sc = jm.Scenario(alpha_deg=a, x_imp=x, beta_deg=b)
        l3 = jm.simulate(sc, cfg3, p3)
        l2 = jm.simulate(sc, cfg2, p2)
        o3, o2 = jm.classify(tun, l3), jm.classify(tun, l2)
        d = jnp.max(jnp.abs(l3.qd[:, inplane] - l2.qd), axis=1)
        k = jnp.argmax(d)

        def t_det(lg):
            return jnp.where(jnp.any(lg.detected), lg.t[jnp.argmax(lg.detected)], jnp.nan)

        return dict(status_3d=l3.status, status_planar=l2.status, dqd_inplane_max=d[k],
                    t_dqd_max=l3.t[k], qd_out_of_plane_max=jnp.max(jnp.abs(l3.qd[:, outplane])),
                    verdict_3d=o3.verdict, verdict_planar=o2.verdict, margin_3d=o3.margin,
                    margin_planar=o2.margin, t_detect_3d=t_det(l3), t_detect_planar=t_det(l2))

    f = jax.jit(jax.vmap(one))
    rows = []
    for i0 in range(0, n, block):
        idx = np.arange(i0, min(n, i0 + block))
        pad = np.concatenate([idx, np.full(block - idx.size, idx[-1])])
        out = f(*(jnp.asarray(pts[k][pad]) for k in ("alpha_deg", "x_imp", "beta_deg")))
        out = {k: np.asarray(v)[: idx.size] for k, v in out.items()}
        for j, gi in enumerate(idx):
            row = {k: float(pts[k][gi]) for k in ("alpha_deg", "x_imp", "beta_deg")}
            row.update({k: v[j].item() for k, v in out.items()})
            rows.append(row)
        print(f"  {len(rows)}/{n} scenarios", file=sys.stderr)
    return rows


def summarize(rows: list[dict]) -> dict:
    """Counts and extremes of the rows (both loops ok only)."""
    import numpy as np

    ok = [r for r in rows if r["status_3d"] == 0 and r["status_planar"] == 0]
    agree = [r for r in ok if r["verdict_3d"] == r["verdict_planar"]]
    d = np.array([r["dqd_inplane_max"] for r in ok])
    return {
        "scenarios": len(rows), "both_ok": len(ok), "agree": len(agree),
        "agree_percent": 100.0 * len(agree) / max(len(ok), 1),
        "dqd_inplane_median": float(np.median(d)) if d.size else float("nan"),
        "dqd_inplane_max": float(d.max()) if d.size else float("nan"),
        "qd_out_of_plane_max": max((r["qd_out_of_plane_max"] for r in ok), default=float("nan")),
        "disagree": [r for r in ok if r["verdict_3d"] != r["verdict_planar"]],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grid", default="small", help="small (default), paper or a grid TOML file")
    p.add_argument("--tuning", default="fig7b", help="tuning name (default %(default)s)")
    p.add_argument("--block", type=int, default=33, help="scenarios vmapped together")
    p.add_argument("--out", default="out/consistency_3d")
    args = p.parse_args(argv)
    if args.block < 1:
        print(f"consistency_3d: --block {args.block}; allowed: >= 1", file=sys.stderr)
        return 2
    import jax

    jax.config.update("jax_enable_x64", True)
    t0 = time.time()
    rows = run(args.grid, args.tuning, args.block)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "consistency_3d.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in COLUMNS})
    s = summarize(rows)
    print(f"grid {args.grid}, tuning {args.tuning}: {s['both_ok']} of {s['scenarios']} scenarios "
          f"ok in both loops; verdicts agree on {s['agree']} ({s['agree_percent']:.1f} %)")
    print(f"joint 2/4/6 velocity difference, largest per scenario: median "
          f"{s['dqd_inplane_median']:.4g} rad/s, max {s['dqd_inplane_max']:.4g} rad/s; "
          f"out-of-plane joint speed max {s['qd_out_of_plane_max']:.4g} rad/s")
    for r in s["disagree"]:
        print(f"  disagree: alpha {r['alpha_deg']:g} x_imp {r['x_imp']:g} beta {r['beta_deg']:g}:"
              f" 3-D verdict {r['verdict_3d']} margin {r['margin_3d']:+.4f}, planar "
              f"{r['verdict_planar']} margin {r['margin_planar']:+.4f}")
    print(f"wrote {out / 'consistency_3d.csv'} ({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
