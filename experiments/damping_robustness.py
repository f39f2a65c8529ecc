"""Where the calibrated closed loop loses stability under a joint-damping model error.

    python experiments/damping_robustness.py [--out DIR] [--scales S,S,...] [--variants NAME,...]

The TRUE joint damping ``world.robot.D`` is scaled by 1.5 .. 0.4 while the robot's model
(``believed``) stays nominal, and the closed loop is run noise-free at two scenarios. Variants,
each isolating one path:

- ``defaults``: the calibrated loop;
- ``believed_follows``: the believed damping scaled WITH the world's (no model error, only a
  differently damped joint);
- ``k_m_post_0``: the post mode's contact-moment feedback off (``control.k_m_post = 0``);
- ``no_dead_band`` / ``D_phi_post_low`` / ``k_S_0``: one of the three robustness devices
  removed (``rho_post = 0``; the post mode's orientation damping D_phi_post lowered to
  :data:`D_PHI_POST_LOW`; the torque loop's derivative gain k_S = 0);
- ``without_all_three``: all three removed.

Measured (see docs/fidelity.md, "Known limits"): the defaults stay ok from D x 1.5 down to 0.4
(tails 0.001 / 0.06 rad/s there); ``without_all_three`` oscillates at 1.5 (~1.6 rad/s) and
diverges at 0.6; ``D_phi_post_low`` oscillates at 0.6 (4.2 rad/s) and diverges at 0.4 (the post
mode's orientation damping is the device that matters), ``k_S_0`` diverges at 0.4.
The destabilising path is the MODEL ERROR through the observer: its residual r carries
(D_believed - D_true) (theta_d - q_d), the contact moment estimated from r is fed back with
k_m_post after the impact, and the joint torque loop amplifies the commanded torque (1 + k_T)
times: the plate rocks on its two corners with a growing amplitude.

Writes DIR/damping_robustness.csv (default out/damping_robustness): variant, scenario, D scale,
status (0 ok, 1 diverged) and max |qd - qd_d| over the last 0.1 s.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import sys

SCALES = (1.5, 1.0, 0.8, 0.6, 0.4)
SCENARIOS = ((90.0, 0.3, 0.0), (60.0, 0.3, -4.0))
#: the post mode's orientation damping of the ``D_phi_post_low`` variants [Nms/rad] (a literal:
#: no leaf of the defaults holds this value)
D_PHI_POST_LOW = 2.088
#: {leaf: value}
VARIANTS = {
    "defaults": {},
    "believed_follows": {"believed_follows": True},
    "k_m_post_0": {"control.k_m_post": 0.0},
    "no_dead_band": {"control.rho_post": 0.0},
    "D_phi_post_low": {"control.D_phi_post": D_PHI_POST_LOW},
    "k_S_0": {"control.k_S": 0.0},
    "without_all_three": {"control.rho_post": 0.0, "control.D_phi_post": D_PHI_POST_LOW,
                          "control.k_S": 0.0},
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="out/damping_robustness")
    p.add_argument("--scales", default=",".join(str(s) for s in SCALES),
                   help="scales of the true joint damping (default %(default)s)")
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help="variants to run (default all: %(default)s)")
    args = p.parse_args(argv)
    try:
        scales = [float(s) for s in args.scales.split(",")]
    except ValueError:
        print(f"damping_robustness: --scales {args.scales!r}: not a list of numbers",
              file=sys.stderr)
        return 2
    variants = args.variants.split(",")
    bad = [v for v in variants if v not in VARIANTS]
    if bad or not all(s > 0 for s in scales):
        print(f"damping_robustness: variants {bad} unknown (allowed: {', '.join(VARIANTS)})"
              if bad else f"damping_robustness: --scales {args.scales}: must be > 0",
              file=sys.stderr)
        return 2
    from jaxmon.runtime import setup_runtime

    setup_runtime(x64=True, split_cpu=False)
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxmon as jm
    from jaxmon._src.model.params import get_leaf, set_leaf

    config = jm.SimConfig(sensor_noise=False)
    base = jm.default_params(config)

    @jax.jit
    def run(params, a, x, b):
        lg = jm.simulate(jm.Scenario(alpha_deg=a, x_imp=x, beta_deg=b), config, params)
        tail = lg.t >= lg.t[-1] - 0.1 + 1e-9
        return lg.status, jnp.max(jnp.where(tail[:, None], jnp.abs(lg.qd - lg.qd_d), 0.0))

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in variants:
        var = VARIANTS[name]
        p0 = base
        for leaf, v in var.items():
            if leaf != "believed_follows":
                p0 = set_leaf(p0, leaf, np.asarray(v))
        for a, x, b in SCENARIOS:
            for s in scales:
                p = set_leaf(p0, "world.robot.D", get_leaf(p0, "world.robot.D") * s)
                if var.get("believed_follows"):
                    p = set_leaf(p, "believed.D", get_leaf(p0, "believed.D") * s)
                status, err = (float(v) for v in run(p, a, x, b))
                rows.append([name, f"alpha {a:g} x_imp {x:g} beta {b:g}", s, int(status), err])
                print(f"{name:17s} alpha {a:5g} beta {b:4g}  D x {s:.1f}: "
                      f"{'ok      ' if status == 0 else 'DIVERGED'} "
                      f"tail |qd - qd_d| {err:.3g} rad/s",
                      flush=True)
    with open(out / "damping_robustness.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", "scenario", "D_scale", "status", "tail_vel_err"])
        w.writerows(rows)
    print(f"wrote {out / 'damping_robustness.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
