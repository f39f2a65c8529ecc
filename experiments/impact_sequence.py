"""The impact sequence on a tilted surface against eq. (4) on the ACTUAL surface.

    python experiments/impact_sequence.py [--out DIR] [--param NAME=VALUE ...]

Where the surface is tilted the plate's corners land one after the other. A rigid frictionless
sequence of inelastic impacts with nothing acting in between ends with the simultaneous
impact's velocity (nested M_r-orthogonal projections), so once both corners are down the
plate's sliding velocity along the surface should be eq. (4)'s from the joint velocity just
before the first contact; what the controller's interim mode does between the landings stays in
it. ``jm.impact_sequence_error`` measures the difference (the mean over 10..20 ms after full
contact, against the approach speed) on alpha 60..120 step 15 x x_imp 0.2 / 0.3 / 0.4 x beta
-6 .. 6 (0 excluded), noise-free; ``--param`` overrides ``jm.Params`` leaves (e.g.
``control.interim_tangential=1``). Writes DIR/impact_sequence.csv (default
out/impact_sequence): alpha, x_imp, beta, error; prints the mean and max per beta.

Measured (docs/fidelity.md, Measured fidelity, "The impact sequence"), mean per beta, with the
interim mode leaving the tangential motion and the orientation free: 0.010-0.080 at beta -6 ..
-1 (max 0.130) and 0.015-0.099 at +1 .. +6 (max 0.153).
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import sys

import numpy as np

ALPHAS = (60.0, 75.0, 90.0, 105.0, 120.0)
X_IMPS = (0.2, 0.3, 0.4)
BETAS = (-6.0, -4.0, -3.0, -2.0, -1.0, 1.0, 2.0, 3.0, 4.0, 6.0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="out/impact_sequence", help="output folder")
    from jaxmon.cli import UsageError
    from jaxmon.cli.params import add_param_flag, params_from_args

    add_param_flag(p)
    args = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)

    import jaxmon as jm
    from jaxmon._src.analysis.sweep import grid_scenarios
    from jaxmon._src.model.robot import load_robot
    from jaxmon._src.plant.simulate import believed_robot, closed_loop

    cfg = jm.SimConfig(sensor_noise=False)
    try:
        params = params_from_args(args, cfg)  # the command line's own --param (validated)
    except UsageError as e:
        print(f"impact_sequence: error: {e}", file=sys.stderr)
        return 2
    robot = believed_robot(load_robot(cfg.robot), params, cfg)  # the plant (no model error)
    sc = grid_scenarios(jm.Grid(ALPHAS, X_IMPS, BETAS), config=cfg, params=params)
    cases = list(zip(*(np.asarray(v).tolist() for v in (sc.alpha_deg, sc.x_imp, sc.beta_deg))))
    logs = jax.jit(lambda s: jax.lax.map(lambda one: closed_loop(one, cfg, params), s,
                                         batch_size=50))(sc)
    comps = jm.contact_completions(logs)
    rows = []
    for i, ((a, x, b), c) in enumerate(zip(cases, comps)):
        if int(logs.status[i]) != 0 or not np.isfinite(c.t_full):
            rows.append((a, x, b, float("nan")))  # flagged, never averaged in
            continue
        log = jax.tree_util.tree_map(lambda v, i=i: v[i], logs)
        rows.append((a, x, b, jm.impact_sequence_error(robot, params, log, b, c.t_full)))
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "impact_sequence.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["alpha_deg", "x_imp", "beta_deg", "error_over_speed"])
        w.writerows(rows)
    err = np.array([r[3] for r in rows])
    beta = np.array([r[2] for r in rows])
    for b in BETAS:
        e = err[beta == b]
        ok = np.isfinite(e)
        print(f"beta {b:+.0f}: mean {np.mean(e[ok]):.3f}  max {np.max(e[ok]):.3f}  "
              f"({(~ok).sum()} not ok / not full)")
    print(f"wrote {out}/impact_sequence.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
