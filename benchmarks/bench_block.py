"""Where one sweep block's time goes: closed loop, online classifier, exact margin.

    python benchmarks/bench_block.py [--block 256] [--runs 5] [--tunings fig7a fig7b fig7c]

Times, on ONE XLA CPU device (the unit a sweep dispatches to each core; XLA may still split
large operations over the thread pool of all cores), the first ``--block``
scenarios of the paper grid, float64, with the command line's XLA flags
(:data:`jaxmon.runtime.XLA_CPU_FLAGS`), steady state (minimum of ``--runs`` calls after a
compile):

- ``block``: the sweep's own block program (``summarize`` vmapped: simulate, classify with
  every tuning, margin from the classifier's envelope);
- ``closed loop``: the simulation alone (the log fields the monitor reads, reduced so that none
  is dropped);
- ``classifier``: ``jm.classify`` of every log with every tuning (logs precomputed);
- ``margin``: the exact margin of every log and tuning as a sweep computes it (fed the
  classifier's envelope) and as :func:`jaxmon.margin_parts` computes it alone (its own eq. (16)
  scan), both from precomputed logs and envelopes.

Prints seconds and the shares of the block. Timings on a shared machine vary by ~+-20 %: compare
runs made back to back. Not a test.
"""

from __future__ import annotations

import argparse
import os
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--block", type=int, default=256, help="scenarios per block (default 256)")
    p.add_argument("--runs", type=int, default=5, help="timed calls per program (default 5)")
    p.add_argument("--tunings", nargs="+", default=["fig7a", "fig7b", "fig7c"])
    a = p.parse_args(argv)
    if a.block < 1 or a.runs < 1:
        p.error(f"--block {a.block} / --runs {a.runs}: both must be >= 1")

    from jaxmon import runtime

    runtime.apply_xla_flags()
    import jax

    jax.config.update("jax_enable_x64", True)
    import importlib

    import numpy as np

    import jaxmon as jm
    from jaxmon._src.analysis.margin import margin_parts
    from jaxmon._src.model.scenario import Scenario
    from jaxmon._src.plant.simulate import closed_loop

    sw = importlib.import_module("jaxmon._src.analysis.sweep")
    cfg = sw.run_config(jm.SimConfig(sensor_noise=False), 1)
    named = sw.resolve_tunings(a.tunings)
    tun = sw.stacked_tunings(named, cfg)
    par = jm.default_params(cfg)
    mw = max(int(t.m_max) for _, t in named)
    pts = jm.get_grid("paper").points()
    n = min(a.block, len(next(iter(pts.values()))))
    sc = Scenario(**sw.scenario_arrays(pts, 1, np.arange(n), cfg, par, False))

    def best(f, *args):
        jax.block_until_ready(f(*args))
        ts = []
        for _ in range(a.runs):
            t0 = time.perf_counter()
            jax.block_until_ready(f(*args))
            ts.append(time.perf_counter() - t0)
        return min(ts)

    block = jax.jit(jax.vmap(lambda s: sw.summarize(s, tun, par, cfg, mw, None)))

    def loop_only(s):
        lg = closed_loop(s, cfg, par)
        return lg.status, lg.r.sum() + lg.q.sum() + lg.qd.sum() + lg.qd_d.sum()

    logs = jax.jit(jax.vmap(lambda s: closed_loop(s, cfg, par)))(sc)
    per_log = lambda f: jax.jit(jax.vmap(lambda lg: jax.vmap(lambda tu: f(tu, lg))(tun)))  # noqa: E731
    cls = per_log(lambda tu, lg: jm.classify(tu, lg, max_window=mw))
    out = cls(logs)
    fed = jax.jit(jax.vmap(lambda lg, lb, ub: jax.vmap(
        lambda tu, l, u: margin_parts(tu, lg, max_window=mw, envelope=(l, u)).mu)(tun, lb, ub)))
    own = per_log(lambda tu, lg: margin_parts(tu, lg, max_window=mw).mu)

    t_block = best(block, sc)
    rows = [
        ("block (the sweep's program)", t_block),
        ("closed loop", best(jax.jit(jax.vmap(loop_only)), sc)),
        ("classifier", best(per_log(lambda tu, lg: jm.classify(tu, lg, max_window=mw).verdict),
                            logs)),
        ("margin, fed the envelope", best(fed, logs, out.lb, out.ub)),
        ("margin, its own envelope", best(own, logs)),
    ]
    print(f"block of {n} scenarios x {len(named)} tunings ({', '.join(a.tunings)}), float64, "
          f"one device, min of {a.runs} runs; XLA_FLAGS: {os.environ.get('XLA_FLAGS', '')}")
    for name, t in rows:
        print(f"  {name:30s} {t:7.3f} s  {100 * t / t_block:5.1f} % of the block")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
