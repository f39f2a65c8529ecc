"""The plant step, measured: verdicts and margins at several plant steps, with and without friction.

    python experiments/plant_step.py [--grid small|paper|FILE.toml] [--substeps 5,10,20,40]
        [--friction 0:0.01,0.3:0.01] [--tuning fig7a fig7b fig7c] [--robot panda_planar|panda]
        [--out out/plant_step]

The closed loop runs at the 1 kHz control rate; the plant inside it takes ``substeps``
semi-implicit Euler steps per control step (``models/closed_loop.toml [timing]``; default 10:
a plant step h = 1e-4 s). For each friction setting ``mu:v_stick`` (``world.mu``,
``world.v_stick`` [m/s]) the grid is swept noise-free at every ``substeps`` and compared with the
finest: how many verdicts equal the finest step's, the largest and median margin difference
(``jm.margin_parts``'s signed verdict margin, >= 0 iff Expected), and the scenarios that did not
simulate cleanly. The default step is kept only if its verdicts equal the finest step's.

The step the friction law needs: near stick its force is a viscous -(mu F_n / v_stick) v_t; the
explicit velocity update resolves it when h mu F_n / (v_stick m_t) stays well below 2, with m_t
the plate corner's effective tangential mass (the link side: the motors sit behind the joint
springs). The script prints m_t at the desired impact pose of alpha 90 deg, x_imp 0.3 m and that
ratio for each setting at the pushing force's share per corner (``control.f_press`` / 2 on the
planar plate's two corners, / 4 on the 7-joint arm's four: ``--robot panda``).

Writes ``plant_step.csv`` (one row per friction setting, substeps and tuning) and prints the
table. About 1 min on 2 cores for the small grid (one compilation per substeps and setting).
"""

from __future__ import annotations

import argparse
import csv
import io
import pathlib
import sys
import time


def _parse_friction(text: str) -> list[tuple[float, float]]:
    out = []
    for item in text.split(","):
        mu, sep, vs = item.partition(":")
        try:
            pair = (float(mu), float(vs) if sep else 0.01)
        except ValueError:
            raise ValueError(f"--friction item {item!r}: allowed MU:V_STICK, e.g. 0.3:0.01")
        if not (pair[0] >= 0 and pair[1] > 0):
            raise ValueError(f"--friction item {item!r}: allowed mu >= 0 and v_stick > 0")
        out.append(pair)
    return out


def tangential_mass(jm, config, params, alpha=90.0, x_imp=0.3) -> float:
    """The plate's lighter corner's effective mass along the surface [kg] at the desired impact
    pose (beta 0): min over the corners of 1 / (J_T M^-1 J_T^T), J_T = t^T J_c with the world's
    link-side inertia M (the plate included; the motors sit behind the joint springs)."""
    import jax.numpy as jnp

    from jaxmon._src.model import planar
    from jaxmon._src.plant.simulate import config_robot, plant_params

    sc = jm.Scenario(alpha_deg=alpha, x_imp=x_imp, beta_deg=0.0)
    q = jnp.asarray(jm.simulate(sc, config, params).q_d_impact)
    p = plant_params(config_robot(config), sc, config, params)
    M = planar.mass_matrix(p.pp, q)
    t = jnp.stack([p.normal[1], -p.normal[0]])
    J = planar.corner_jacobians(p.pp, q)  # [n_c, 2, n]
    return min(float(1.0 / (t @ Jc @ jnp.linalg.solve(M, Jc.T @ t))) for Jc in J)


def tangential_mass_3d(jm, config, params, alpha=90.0, x_imp=0.3) -> float:
    """``tangential_mass`` of the 7-joint arm: the lightest of its four corners' effective
    masses along the surface's two tangents x and y (beta = gamma = 0) [kg]."""
    import jax.numpy as jnp

    from jaxmon._src.model.robot import corner_jacobians, mass_matrix_3d

    sc = jm.Scenario(alpha_deg=alpha, x_imp=x_imp, beta_deg=0.0)
    q = jnp.asarray(jm.simulate(sc, config, params).q_d_impact)
    robot = jm.load_robot("panda")
    M = mass_matrix_3d(robot, q)
    out = []
    for Jc in corner_jacobians(robot, q):
        for t in (jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0])):
            out.append(float(1.0 / (t @ Jc @ jnp.linalg.solve(M, Jc.T @ t))))
    return min(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grid", default="small", help="small (default), paper or a grid TOML file")
    p.add_argument("--substeps", default="5,10,20,40",
                   help="plant steps per 1 ms control step to compare (default %(default)s)")
    p.add_argument("--friction", default="0:0.01,0.3:0.01",
                   help="MU:V_STICK settings, comma separated (default %(default)s)")
    p.add_argument("--tuning", nargs="+", default=["fig7a", "fig7b", "fig7c"])
    p.add_argument("--robot", choices=("panda_planar", "panda"), default="panda_planar",
                   help="the planar loop (default) or the 7-joint loop in 3-D")
    p.add_argument("--out", default="out/plant_step")
    args = p.parse_args(argv)
    try:
        subs = sorted({int(s) for s in args.substeps.split(",")})
        friction = _parse_friction(args.friction)
    except ValueError as e:
        print(f"plant_step: {e}", file=sys.stderr)
        return 2
    if len(subs) < 2 or subs[0] < 1:
        print(f"plant_step: --substeps {args.substeps!r}: allowed two or more integers >= 1",
              file=sys.stderr)
        return 2
    from jaxmon.runtime import setup_runtime

    setup_runtime(x64=True)
    import numpy as np

    import jaxmon as jm
    from jaxmon._src.io.results import write_atomic

    t0 = time.perf_counter()
    rows = []
    base = jm.SimConfig(robot=args.robot)
    p0 = jm.default_params(base)
    if args.robot == "panda":
        m_t = tangential_mass_3d(jm, base, p0)
        f_corner = 0.25 * float(p0.control.f_press)
    else:
        m_t = tangential_mass(jm, base, p0)
        f_corner = 0.5 * float(p0.control.f_press)
    print(f"plate corner's tangential mass at alpha 90, x_imp 0.3: m_t = {m_t:.3f} kg; "
          f"per-corner push {f_corner:.0f} N")
    for mu, vs in friction:
        params = jm.set_leaf(jm.set_leaf(p0, "world.mu", mu), "world.v_stick", vs)
        res = {}
        for s in subs:
            cfg = base.replace(substeps=s)
            t1 = time.perf_counter()
            r = jm.sweep(args.tuning, args.grid, seeds=1, config=cfg, params=params,
                         write_outputs=False)
            res[s] = r.table
            print(f"mu {mu:g}, v_stick {vs:g} m/s, substeps {s} (h = {base.dt / s:.3g} s): "
                  f"{len(r.table['verdict'])} verdicts in {time.perf_counter() - t1:.0f} s")
        fine = res[subs[-1]]
        for s in subs:
            tb = res[s]
            for name in args.tuning:
                sel = fine["tuning"] == name
                v, vf = tb["verdict"][sel], fine["verdict"][sel]
                m, mf = tb["margin"][sel].astype(float), fine["margin"][sel].astype(float)
                ok = (tb["status"][sel] == "ok") & (fine["status"][sel] == "ok")
                dm = np.abs(m - mf)[ok]
                rows.append({
                    "mu": mu, "v_stick": vs, "substeps": s, "h_s": base.dt / s, "tuning": name,
                    "n": int(sel.sum()), "same_verdict": int(np.sum(v == vf)),
                    "not_ok": int(np.sum(tb["status"][sel] != "ok")),
                    "max_margin_diff": float(dm.max()) if dm.size else float("nan"),
                    "median_margin_diff": float(np.median(dm)) if dm.size else float("nan"),
                    "expected": int(np.sum(v == "Expected")),
                    "stick_ratio": base.dt / s * mu * f_corner / (vs * m_t),
                })
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fields = list(rows[0])
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    w.writerows(rows)
    write_atomic(out / "plant_step.csv", buf.getvalue().encode())
    print(f"\n{'mu':>4} {'v_stick':>8} {'h [s]':>8} {'h mu F/(v m_t)':>15} {'same verdict':>13} "
          f"{'not ok':>7} {'max |dmargin|':>14} {'median':>9} {'Expected':>9}")
    for mu, vs in friction:
        for s in subs:
            rs = [r for r in rows if r["mu"] == mu and r["v_stick"] == vs and r["substeps"] == s]
            n = sum(r["n"] for r in rs)
            same = sum(r["same_verdict"] for r in rs)
            print(f"{mu:>4g} {vs:>8g} {rs[0]['h_s']:>8.3g} {rs[0]['stick_ratio']:>15.3g} "
                  f"{same:>6d} / {n:<4d} {sum(r['not_ok'] for r in rs):>7d} "
                  f"{max(r['max_margin_diff'] for r in rs):>14.3g} "
                  f"{max(r['median_margin_diff'] for r in rs):>9.3g} "
                  f"{sum(r['expected'] for r in rs):>9d}")
    print(f"wrote {out}/plant_step.csv ({time.perf_counter() - t0:.0f} s; reference: the finest "
          "step)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
