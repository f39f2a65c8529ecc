"""Forward vs gradient cost of the verdict margin over a batch of scenarios.

    python benchmarks/bench_margin.py [--batch 64] [--no-checkpoint] [--temperature 0.01]

Times, for B scenarios of the paper grid (alpha, x_imp, beta drawn from it): the forward sweep
(simulate + exact margin, ``jit(vmap)``) and the gradient (``jit(vmap(value_and_grad))`` w.r.t.
every float field of scenario and tuning), steady state (second call), plus XLA's buffer
estimate of each compiled program (``memory_analysis``: arguments + outputs + temporaries) and
the process's peak RSS; extrapolates both to the 7161-scenario grid by linearity in B. Run one
configuration per process so that the peak RSS belongs to it.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxmon as jm
from jaxmon._src.analysis.margin import margin
from jaxmon._src.analysis.sensitivity import margin_and_grad

GRID = 7161


def _bytes(compiled) -> float:
    m = compiled.memory_analysis()
    if m is None:
        return float("nan")
    return float(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--no-checkpoint", action="store_true")
    ap.add_argument("--temperature", type=float, default=0.0)
    ap.add_argument("--tuning", default="fig7b")
    ap.add_argument("--what", choices=("both", "forward", "grad"), default="both")
    args = ap.parse_args()

    rng = np.random.default_rng(0)
    B = args.batch
    alpha = rng.choice(np.arange(60.0, 121.0, 2.0), B)
    x_imp = rng.choice(np.round(np.arange(0.20, 0.401, 0.02), 2), B)
    beta = rng.choice(np.arange(-10.0, 10.1, 1.0), B)
    scen = jm.Scenario(
        alpha_deg=jnp.asarray(alpha), x_imp=jnp.asarray(x_imp), beta_deg=jnp.asarray(beta),
        seed=jnp.zeros(B, jnp.uint32), noise_q=jnp.zeros(B), noise_qd=jnp.zeros(B),
        noise_tau=jnp.zeros(B), z_offset=jnp.zeros(B), K_scale=jnp.ones(B),
        k_contact_scale=jnp.ones(B),
    )
    tu = jm.tuning(args.tuning)
    cfg = jm.SimConfig(checkpoint=not args.no_checkpoint)
    T = args.temperature
    res = {"batch": B, "checkpoint": cfg.checkpoint, "temperature": T,
           "device": str(jax.devices()[0])}

    def timed(fn):
        lowered = jax.jit(fn).lower(scen)
        t0 = time.perf_counter()
        comp = lowered.compile()
        t_compile = time.perf_counter() - t0
        jax.block_until_ready(comp(scen))
        t0 = time.perf_counter()
        jax.block_until_ready(comp(scen))
        return time.perf_counter() - t0, t_compile, _bytes(comp)

    if args.what in ("both", "forward"):
        fwd = jax.vmap(lambda s: margin(tu, s, T, cfg, max_window=int(tu.m_max)))
        t, tc, mem = timed(fwd)
        res.update(forward_s=t, forward_compile_s=tc, forward_xla_bytes=mem)
    if args.what in ("both", "grad"):
        grad = jax.vmap(lambda s: margin_and_grad(tu, s, T, cfg, max_window=int(tu.m_max)))
        t, tc, mem = timed(grad)
        res.update(grad_s=t, grad_compile_s=tc, grad_xla_bytes=mem)
    if "forward_s" in res and "grad_s" in res:
        res["grad_over_forward"] = res["grad_s"] / res["forward_s"]
    for k in ("forward", "grad"):
        if f"{k}_s" in res:
            res[f"{k}_s_grid_extrapolated"] = res[f"{k}_s"] * GRID / B
            res[f"{k}_xla_GB_grid_if_one_batch"] = res[f"{k}_xla_bytes"] * GRID / B / 1e9
            res[f"{k}_xla_MB_per_scenario"] = res[f"{k}_xla_bytes"] / B / 1e6
    res["peak_rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
