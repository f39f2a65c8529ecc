"""Per-call cost of the rigid-body terms: jaxmon's own functions vs MJX's smooth dynamics.

For ``--batch`` (default 1000) vmapped configurations under ``jax.jit``, float64, on the
available CPU, for the planar and the full Panda (with the flat plate), it times

- jaxmon: ``mass_matrix`` (M), ``coriolis_matrix`` (C, Christoffel symbols), ``bias_forces``
  (C qd + g, Newton-Euler), ``gravity`` (g), ``corner_jacobians``;
- MJX on the MuJoCo model of ``jaxmon._src.model.mjcf`` (collision meshes dropped: they do not enter
  the smooth dynamics but make ``put_model`` slow): M = ``kinematics -> com_pos -> crb -> full_m``,
  C qd + g = ``kinematics -> com_pos -> com_vel -> rne`` (``qfrc_bias``), g = the same at qd = 0,
  corner Jacobians = ``kinematics -> com_pos -> mjx.jac`` at the corner sites. MJX has no C matrix.

Each timing: compile, one warm-up call, then the median of ``--repeats`` calls, each ended by
``block_until_ready``. It prints a table (ms per batched call, and ns per configuration), the
MJX / jaxmon ratio, the max difference between the two (a sanity check), and XLA's
``cost_analysis()`` flops of jaxmon's M and bias for the batch.

Run: ``python benchmarks/bench_robot.py [--batch 1000] [--repeats 20]``. Not a test.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
from mujoco import mjx

import jaxmon as jm
from jaxmon._src.model import mjcf


def _time(f, *args, repeats: int) -> tuple[float, float, object]:
    """(compile seconds, median seconds per call, output) of jitted ``f``."""
    t0 = time.perf_counter()
    compiled = jax.jit(f).lower(*args).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))  # warm-up
    if time.perf_counter() - t0 > 1.0:  # a slow path (MJX on the 7-DoF model): fewer repeats
        repeats = min(repeats, 3)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return t_compile, statistics.median(times), out


def _flops(f, *args) -> float:
    cost = jax.jit(f).lower(*args).compile().cost_analysis()
    if isinstance(cost, list | tuple):  # older jax: one dict per computation
        cost = cost[0]
    return float(cost.get("flops", float("nan")))


def jaxmon_fns(robot):
    """Batched jaxmon functions of (q [B, n], qd [B, n])."""
    v = lambda f: jax.vmap(f)
    return {
        "M": lambda q, qd: v(lambda x: jm.mass_matrix(robot, x))(q),
        "C": lambda q, qd: v(lambda x, y: jm.coriolis_matrix(robot, x, y))(q, qd),
        "C qd + g": lambda q, qd: v(lambda x, y: jm.bias_forces(robot, x, y))(q, qd),
        "g": lambda q, qd: v(lambda x: jm.gravity(robot, x))(q),
        "corner J": lambda q, qd: v(lambda x: jm.corner_jacobians(robot, x))(q),
    }


def mjx_fns(name: str):
    """Batched MJX smooth-dynamics functions of (q [B, n], qd [B, n])."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m, info = mjcf.panda_mjmodel(name, "flat", meshes=False)
        mx = mjx.put_model(m)
        d0 = mjx.make_data(mx)
    qadr, vadr = jnp.asarray(info.qpos_adr), jnp.asarray(info.dof_adr)
    sites = jnp.asarray(info.corner_sites)
    site_body = jnp.asarray(m.site_bodyid[info.corner_sites])

    def state(x, y):
        return d0.replace(qpos=d0.qpos.at[qadr].set(x), qvel=d0.qvel.at[vadr].set(y))

    def full_m(x):
        d = mjx.crb(mx, mjx.com_pos(mx, mjx.kinematics(mx, state(x, jnp.zeros_like(x)))))
        return mjx.full_m(mx, d)[jnp.ix_(vadr, vadr)]

    def bias(x, y):
        d = mjx.kinematics(mx, state(x, y))
        d = mjx.com_vel(mx, mjx.com_pos(mx, d))
        return mjx.rne(mx, d).qfrc_bias[vadr]

    def corner_j(x):
        d = mjx.com_pos(mx, mjx.kinematics(mx, state(x, jnp.zeros_like(x))))  # jac needs cdof
        jacp = jax.vmap(lambda s, b: mjx.jac(mx, d, d.site_xpos[s], b)[0])(sites, site_body)
        return jnp.swapaxes(jacp[:, vadr, :], 1, 2)  # [n_c, 3, n]

    v = jax.vmap
    return {
        "M": lambda q, qd: v(full_m)(q),
        "C qd + g": lambda q, qd: v(bias)(q, qd),
        "g": lambda q, qd: v(bias)(q, jnp.zeros_like(qd)),
        "corner J": lambda q, qd: v(corner_j)(q),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument(
        "--mjx-batch",
        type=int,
        default=None,
        help="batch for MJX (default: --batch); its cost is compared per configuration",
    )
    args = parser.parse_args()
    print(
        f"jax {jax.__version__}, devices {jax.devices()}, CPUs {os.cpu_count()}, float64, "
        f"batch {args.batch}, median of {args.repeats}"
    )
    nb = args.mjx_batch or args.batch
    if nb != args.batch:
        print(f"MJX timed at batch {nb}, scaled linearly to {args.batch}")
    rows = []
    for name in ("panda_planar", "panda"):
        robot = jm.load_robot(name, "flat")
        rng = np.random.default_rng(0)
        q = jnp.asarray(rng.uniform(-1.5, 1.5, size=(args.batch, robot.n)))
        qd = jnp.asarray(rng.normal(size=(args.batch, robot.n)))
        ours, theirs = jaxmon_fns(robot), mjx_fns(name)
        for key, f in ours.items():
            c_ours, t_ours, out_ours = _time(f, q, qd, repeats=args.repeats)
            row = [name, key, c_ours, t_ours, None, None, None]
            if key in theirs:
                c_mjx, t_mjx, out_mjx = _time(theirs[key], q[:nb], qd[:nb], repeats=args.repeats)
                ref = out_ours[:nb]
                err = float(jnp.max(jnp.abs(out_mjx - ref)) / jnp.max(jnp.abs(ref)))
                row[4:] = [c_mjx, t_mjx * args.batch / nb, err]  # scaled to --batch
            rows.append(row)
            print(
                "  done",
                name,
                key,
                [f"{x:.4g}" if isinstance(x, float) else x for x in row[2:]],
                flush=True,
            )
        fl_m = _flops(ours["M"], q, qd)
        fl_b = _flops(ours["C qd + g"], q, qd)
        rows.append((name, "flops", fl_m, fl_b))

    hdr = (
        f"{'model':<13} {'term':<9} {'jaxmon ms':>10} {'ns/cfg':>8} {'MJX ms':>9} "
        f"{'ns/cfg':>8} {'MJX/jaxmon':>10} {'rel diff':>9} {'compile s (ours/MJX)':>21}"
    )
    print(hdr)
    print("-" * len(hdr))
    flops = []
    for row in rows:
        if row[1] == "flops":
            flops.append(row)
            continue
        name, key, c_o, t_o, c_m, t_m, err = row
        ns = 1e9 / args.batch
        mjx_cols = (
            f"{t_m * 1e3:9.3f} {t_m * ns:8.0f} {t_m / t_o:10.1f} {err:9.1e}"
            if t_m is not None
            else f"{'-':>9} {'-':>8} {'-':>10} {'-':>9}"
        )
        comp = f"{c_o:.1f} / {c_m:.1f}" if c_m is not None else f"{c_o:.1f} / -"
        print(f"{name:<13} {key:<9} {t_o * 1e3:10.3f} {t_o * ns:8.0f} {mjx_cols} {comp:>21}")
    print("\nXLA cost_analysis of jaxmon (whole batch):")
    for name, _, fl_m, fl_b in flops:
        print(
            f"  {name:<13} M: {fl_m:.3e} flops ({fl_m / args.batch:.0f}/cfg)   "
            f"C qd + g: {fl_b:.3e} flops ({fl_b / args.batch:.0f}/cfg)"
        )


if __name__ == "__main__":
    main()
