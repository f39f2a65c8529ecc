"""Reproduce the paper's Fig. 4 (residual and its derivative) and Fig. 6a (envelope of e_vel).

Simulates an expected (beta = 0) and an unexpected (beta = 8 deg by default) simultaneous
impact at alpha = 90 deg, x_imp = 0.3 m, classifies both with a paper tuning (Tab. 1) and writes
into OUT_DIR:

- ``fig4_expected.png``, ``fig4_unexpected.png``: r and dr/dt with the threshold r_b;
- ``fig6a.png``: e_vel with its envelope, expected (left) and unexpected (right);
- ``fig4_<case>.csv``: time, r_i, dr_i (eq. 8), detected;
- ``fig6a_<case>.csv``: time, e_vel_i, lb_i, ub_i, shown, checked, fails_i (see
  :func:`jaxmon._src.io.plots.fig6a_data`);
- ``summary.json``: per case the verdict, detected impact times, first contact time, margin.

Usage::

    python experiments/fig4_fig6.py OUT_DIR [--tuning fig7b] [--beta-unexpected 8]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np


def _write_csv(path: pathlib.Path, columns: dict[str, np.ndarray]) -> None:
    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], float) for k in names])
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.10g")


def run_case(jm, tuning, alpha: float, x_imp: float, beta: float):
    """Simulate and classify one scenario; return (log, monitor output) as NumPy."""
    import jax

    log = jm.simulate(jm.Scenario(alpha_deg=alpha, x_imp=x_imp, beta_deg=beta))
    out = jm.classify(tuning, log)
    return jax.tree_util.tree_map(np.asarray, log), jax.tree_util.tree_map(np.asarray, out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", type=pathlib.Path)
    parser.add_argument("--tuning", default="fig7b", help="paper tuning name or TOML file")
    parser.add_argument("--alpha", type=float, default=90.0, help="approach angle [deg]")
    parser.add_argument("--x-imp", type=float, default=0.3, help="impact location [m]")
    parser.add_argument(
        "--beta-unexpected",
        type=float,
        default=8.0,
        help="surface inclination of the unexpected case [deg]",
    )
    args = parser.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import jaxmon as jm
    from jaxmon._src.io import plots

    tuning = (
        jm.load_tuning(args.tuning) if args.tuning.endswith(".toml") else jm.tuning(args.tuning)
    )
    out_dir = args.out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    cases = {"expected": 0.0, "unexpected": args.beta_unexpected}
    summary, panels = {}, []
    for name, beta in cases.items():
        log, out = run_case(jm, tuning, args.alpha, args.x_imp, beta)
        t = log.t
        verdict = jm.Mode(int(out.verdict)).name
        det = t[out.detected]
        F = log.contact_force.max(axis=1)
        summary[name] = {
            "alpha_deg": args.alpha,
            "x_imp": args.x_imp,
            "beta_deg": beta,
            "tuning": args.tuning,
            "verdict": verdict,
            "inst": jm.Mode(int(out.inst[-1])).name,
            "post": jm.Mode(int(out.post[-1])).name,
            "impact_times": det.tolist(),
            "first_contact": float(t[np.argmax(F > 1e-3)]) if (F > 1e-3).any() else None,
            "margin": float(out.margin),
        }
        label = f"{name}: $\\beta$ = {beta:g} deg ({verdict})"
        fig = plots.fig4(
            t, log.r, log.r_b, out.detected, t_d=float(log.t_d), title=f"Fig. 4, {label}"
        )
        fig.savefig(out_dir / f"fig4_{name}.png", dpi=150)
        plt.close(fig)
        dr = plots.fig4_data(t, log.r)
        n = log.r.shape[1]
        cols = {"time": t}
        cols.update({f"r_{i + 1}": log.r[:, i] for i in range(n)})
        cols.update({f"dr_{i + 1}": dr[:, i] for i in range(n)})
        cols["detected"] = out.detected
        _write_csv(out_dir / f"fig4_{name}.csv", cols)
        case = plots.monitor_case(log, out, title=label)
        panels.append(case)
        d = plots.fig6a_data(
            case["t"],
            case["qd"],
            case["qd_d"],
            case["lb"],
            case["ub"],
            case["detected"],
            e_m=float(tuning.e_m),
            m_c=int(tuning.m_c),
            xi=float(tuning.xi),
        )
        cols = {"time": t}
        cols.update({f"e_vel_{i + 1}": d["e_vel"][:, i] for i in range(n)})
        cols.update({f"lb_{i + 1}": d["lb"][:, i] for i in range(n)})
        cols.update({f"ub_{i + 1}": d["ub"][:, i] for i in range(n)})
        cols.update({"shown": d["shown"], "checked": d["checked"]})
        cols.update({f"fails_{i + 1}": d["fails"][:, i] for i in range(n)})
        _write_csv(out_dir / f"fig6a_{name}.csv", cols)
    fig = plots.fig6a(panels, e_m=float(tuning.e_m), m_c=int(tuning.m_c), xi=float(tuning.xi))
    fig.savefig(out_dir / "fig6a.png", dpi=150)
    plt.close(fig)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    for name, s in summary.items():
        times = ", ".join(f"{x:.3f}" for x in s["impact_times"])
        print(
            f"{name:10s} beta = {s['beta_deg']:g} deg: {s['verdict']} "
            f"(inst {s['inst']}, post {s['post']}); impacts at [{times}] s"
        )
    print(f"wrote {out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
