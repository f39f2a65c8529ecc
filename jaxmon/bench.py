"""``jaxmon bench``: the paper sweep's speed against MuJoCo C, the NumPy reference and MJX.

A benchmark, not a test: it measures, in one run on this machine,

- jaxmon: :func:`jaxmon.sweep` of the paper grid (7161 scenarios, default) with the tunings
  fig7a, fig7b, fig7c, exactly as ``jaxmon sweep --grid paper --tuning fig7a fig7b fig7c`` runs
  it (the real pipeline: closed loop + Algorithm 1 per tuning, the CPU split into one XLA
  device per core), in fresh worker processes: float64 with an EMPTY persistent compilation
  cache (a temporary folder: the cold compile), float64 again on the now filled cache (the warm
  compile), and float32 without x64 (as ``--dtype float32`` runs); each reports the whole
  sweep's wall time, its compile time apart, the plant scenario-steps per second (scenarios x
  duration / plant_dt / compute time) and its peak RSS; float32's verdicts are compared with
  float64's on the small grid (a subset of the paper grid) and on the whole grid;
- MuJoCo C: :func:`jaxmon.crosscheck.mujoco_rollout_rate`, the rigid planar contact scene stepped
  by ``mujoco.rollout`` on all cores at the same plant step (a few hundred scenarios x 0.2 s);
- the NumPy reference: :func:`jaxmon.reference.simulate` + ``classify`` (3 tunings) for a few
  scenarios, sequentially;
- MJX on the CPU: ``jit(scan(vmap(mjx.step)))`` of the same rigid scene for a small batch
  sharded over the CPU devices, a few hundred steps after the compile, float64;

everything extrapolated linearly to the paper sweep (scenarios x duration / plant_dt plant
steps), with the ratios to jaxmon's compute rate. FLOP/s: XLA's cost analysis counts a
while-loop body ONCE, whatever its trip count; :func:`hlo_flops` therefore walks the compiled
chunk program's optimised HLO, counts each instruction as XLA's ``HloCostAnalysis`` does
(elementwise 1 per element, transcendentals apart, dot 2 per multiply-add, reduce per reduced
element, a conditional's costliest branch) and multiplies every while body by its known trip
count (the 1 kHz scans, the plant substeps). With all trip counts set to 1 it
reproduces XLA's own number (checked on every run: ``flops_xla`` vs ``flops_once``).

Run ``jaxmon bench`` (about 1.5 minutes on 2 idle cores) or ``jaxmon bench --quick`` (small grid, tiny
comparisons, well under a minute: a smoke test of the code, not a measurement). The machine's
load average is recorded before and after; measure on an idle machine.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import pathlib
import re
import resource
import subprocess
import sys
import tempfile
import time
from typing import Any

#: tunings of the paper's Fig. 7 (the sweep classifies each scenario with all of them)
TUNINGS = ("fig7a", "fig7b", "fig7c")
#: fp64 peak per core [FLOP/s]: 2 AVX-512 FMA units x 8 doubles x 2 flops x ~2.6 GHz (the issue's
#: 166 GFLOP/s for this 2-core machine); float32 doubles it
PEAK_FP64_PER_CORE = 83e9
#: NumPy reference scenarios (alpha_deg, x_imp, beta_deg) on the paper grid
REFERENCE_SCENARIOS = ((90.0, 0.30, 0.0), (70.0, 0.24, -6.0), (110.0, 0.36, 8.0))
#: sizes of the comparisons: full run and --quick
SIZES = {
    "full": dict(mujoco_n=300, mujoco_t=0.2, reference_n=3, mjx_batch=32, mjx_steps=300),
    "quick": dict(mujoco_n=16, mujoco_t=0.02, reference_n=1, mjx_batch=4, mjx_steps=20),
}

_TRANSCENDENTAL = {
    "exponential", "exponential-minus-one", "log", "log-plus-one", "logistic", "power", "sqrt",
    "cbrt", "rsqrt", "tanh", "sine", "cosine", "tan", "atan2", "erf",
}
_FREE = {
    "parameter", "constant", "get-tuple-element", "tuple", "bitcast", "broadcast", "reshape",
    "transpose", "copy", "slice", "dynamic-slice", "dynamic-update-slice", "concatenate", "pad",
    "iota", "reverse", "gather", "bitcast-convert", "optimization-barrier", "after-all",
    "partition-id", "replica-id", "copy-start", "copy-done", "rng-bit-generator",
    "rng-get-and-update-state", "custom-call", "all-reduce", "all-gather", "collective-permute",
    "send", "recv", "send-done", "recv-done", "infeed", "outfeed", "domain", "add-dependency",
}


# ---------------------------------------------------------------------------------------------
# FLOPs of an optimised HLO module, trip counts included


def _elements(shape: str) -> int:
    """Number of elements of an HLO array type such as ``f64[256,3]{1,0}`` (0 for tuples)."""
    m = re.match(r"\s*[a-z0-9]+\[([0-9,]*)\]", shape)
    if not m:
        return 0
    dims = [int(d) for d in m.group(1).split(",") if d]
    return math.prod(dims)


def _dims(shape: str) -> list[int]:
    m = re.match(r"\s*[a-z0-9]+\[([0-9,]*)\]", shape)
    return [int(d) for d in m.group(1).split(",") if d] if m else []


_INSTR = re.compile(r"^\s*(?:ROOT\s+)?%([\w.\-]+)\s*=\s*(.+?)\s+([a-z][a-z0-9\-]*)\((.*)$")
_HEADER = re.compile(r"^(?:ENTRY\s+)?%([\w.\-]+)\s*\(.*\{\s*$")


def _parse_hlo(text: str) -> tuple[dict[str, list[dict]], str]:
    """Computations of an HLO module text: name -> instructions (name, shape, opcode, rest)."""
    comps: dict[str, list[dict]] = {}
    entry, cur = "", None
    for line in text.splitlines():
        h = _HEADER.match(line)
        if h:
            cur = h.group(1)
            comps[cur] = []
            if line.startswith("ENTRY"):
                entry = cur
            continue
        if cur is None:
            continue
        if line.startswith("}"):
            cur = None
            continue
        m = _INSTR.match(line)
        if m:
            name, shape, op, rest = m.groups()
            comps[cur].append(dict(name=name, shape=shape, op=op, rest=rest))
    return comps, entry


def hlo_flops(text: str, trip_counts: bool = True) -> dict[str, Any]:
    """FLOPs and transcendentals of one run of an optimised HLO module (``compiled.as_text()``).

    Counts as XLA's ``HloCostAnalysis`` does: elementwise ops (compare, select, convert
    included) 1 per output element, transcendentals apart, ``dot`` 2 per multiply-add, ``reduce``
    (input - output elements) x its reducer's cost, fusions and calls by their bodies, a
    conditional by its costliest branch, data movement free. Unlike XLA's, a ``while`` costs
    trip count x (body + condition), the trip count read from ``known_trip_count``.

    Args:
        text: the module's text.
        trip_counts: False counts every while body once (what XLA's cost analysis reports).

    Returns:
        dict: flops, transcendentals, loops (op_name of each while nested at most 3 deep ->
        [trip count, flops of all its runs]), unknown_trips (whiles without a trip count).
    """
    comps, entry = _parse_hlo(text)
    memo: dict[tuple[str, int], tuple[float, float]] = {}
    loops: dict[str, list] = {}
    unknown = [0]

    def cost(comp: str, depth: int = 0) -> tuple[float, float]:
        key = (comp, depth)
        if key in memo:
            return memo[key]
        shapes = {i["name"]: i["shape"] for i in comps.get(comp, [])}
        fl = tr = 0.0
        for ins in comps.get(comp, []):
            op, rest, n_out = ins["op"], ins["rest"], _elements(ins["shape"])
            called = re.findall(r"(?:calls|to_apply|body|condition)=%([\w.\-]+)", rest)
            if op in ("fusion", "call"):
                for c in called:
                    f, t = cost(c, depth)
                    fl, tr = fl + f, tr + t
            elif op == "while":
                body = re.search(r"body=%([\w.\-]+)", rest).group(1)
                cond = re.search(r"condition=%([\w.\-]+)", rest).group(1)
                m = re.search(r'"known_trip_count":\{"n":"(\d+)"\}', rest)
                n = int(m.group(1)) if m else 1
                if not m:
                    unknown[0] += 1
                reps = n if trip_counts else 1
                fb, tb = cost(body, depth + 1)
                fc, tc = cost(cond, depth + 1)
                fl, tr = fl + reps * (fb + fc), tr + reps * (tb + tc)
            elif op == "conditional":
                branches = re.findall(r"%([\w.\-]+)", (re.search(
                    r"branch_computations=\{([^}]*)\}", rest) or re.search(
                    r"(true_computation=.*)", rest)).group(1))
                costs = [cost(b, depth) for b in branches if b in comps] or [(0.0, 0.0)]
                f, t = max(costs)
                fl, tr = fl + f, tr + t
            elif op == "dot":
                lhs = re.match(r"\s*%([\w.\-]+)", rest).group(1)
                cdims = re.search(r"lhs_contracting_dims=\{([0-9,]*)\}", rest)
                ld = _dims(shapes.get(lhs, ""))
                k = math.prod(ld[int(d)] for d in cdims.group(1).split(",") if d) if cdims else 1
                fl += 2.0 * n_out * k
            elif op in ("reduce", "reduce-window"):
                src = re.match(r"\s*%([\w.\-]+)", rest).group(1)
                n_in = _elements(shapes.get(src, ""))
                f, t = cost(called[0], depth) if called else (1.0, 0.0)
                out = n_out if n_out else 1
                fl, tr = fl + max(n_in - out, 0) * f, tr + max(n_in - out, 0) * t
            elif op in _TRANSCENDENTAL:
                tr += n_out
            elif op not in _FREE:
                fl += n_out
        memo[key] = (fl, tr)
        return fl, tr

    fl, tr = cost(entry)

    def walk(comp: str, mult: float, depth: int) -> None:
        """Record each while (nesting depth <= 2) with the flops of all its runs."""
        for ins in comps.get(comp, []):
            op, rest = ins["op"], ins["rest"]
            if op == "while":
                body = re.search(r"body=%([\w.\-]+)", rest).group(1)
                cond = re.search(r"condition=%([\w.\-]+)", rest).group(1)
                m = re.search(r'"known_trip_count":\{"n":"(\d+)"\}', rest)
                n = int(m.group(1)) if (m and trip_counts) else 1
                name = re.search(r'op_name="([^"]+)"', rest)
                label = name.group(1) if name else ins["name"]
                f = n * mult * (cost(body, depth + 1)[0] + cost(cond, depth + 1)[0])
                if label in loops and loops[label][0] != n:  # same op_name, another loop
                    label = f"{label} (x{n})"
                loops.setdefault(label, [n, 0.0])[1] += f
                if depth < 2:
                    walk(body, mult * n, depth + 1)
            elif op in ("call", "conditional"):
                for c in re.findall(r"(?:to_apply=|branch_computations=\{|, )%([\w.\-]+)", rest):
                    walk(c, mult, depth)

    walk(entry, 1.0, 0)
    return dict(flops=fl, transcendentals=tr, loops=loops, unknown_trips=unknown[0])


def loop_fusions(text: str) -> dict[str, dict[str, int]]:
    """Fusions in the bodies of an optimised HLO module's while loops.

    Returns ``{op_name of the loop: {"fusions": fusion instructions in its body, nested loops
    apart, "trips": known trip count (0 if unknown), "sine" / "cosine": transcendentals in the
    body's fusions}}``; loops sharing an op_name are told apart by a `` #k`` suffix.
    """
    comps, entry = _parse_hlo(text)
    out: dict[str, dict[str, int]] = {}

    def ops(comp: str, seen: frozenset = frozenset()) -> dict[str, int]:
        """Opcode counts of comp and the fusions / calls it makes (not its nested loops)."""
        counts: dict[str, int] = {}
        for ins in comps.get(comp, []):
            counts[ins["op"]] = counts.get(ins["op"], 0) + 1
            if ins["op"] in ("fusion", "call"):
                for c in re.findall(r"(?:calls|to_apply)=%([\w.\-]+)", ins["rest"]):
                    if c not in seen:
                        for k, v in ops(c, seen | {c}).items():
                            if k != "fusion" or ins["op"] == "call":
                                counts[k] = counts.get(k, 0) + v
        return counts

    def walk(comp: str, seen: frozenset) -> None:
        for ins in comps.get(comp, []):
            rest = ins["rest"]
            if ins["op"] == "while":
                body = re.search(r"body=%([\w.\-]+)", rest).group(1)
                m = re.search(r'"known_trip_count":\{"n":"(\d+)"\}', rest)
                name = re.search(r'op_name="([^"]+)"', rest)
                label = name.group(1) if name else ins["name"]
                k, base = 1, label
                while label in out:
                    k += 1
                    label = f"{base} #{k}"
                c = ops(body)
                out[label] = dict(fusions=c.get("fusion", 0), trips=int(m.group(1)) if m else 0,
                                  sine=c.get("sine", 0), cosine=c.get("cosine", 0))
                if body not in seen:
                    walk(body, seen | {body})
            elif ins["op"] in ("call", "conditional", "fusion"):
                for c in re.findall(r"(?:to_apply|calls)=%([\w.\-]+)|branch_computations=\{([^}]*)\}",
                                    rest):
                    for name in re.findall(r"[\w.\-]+", " ".join(c)):
                        if name in comps and name not in seen:
                            walk(name, seen | {name})

    walk(entry, frozenset({entry}))
    return out


# ---------------------------------------------------------------------------------------------
# worker: one jaxmon sweep in a fresh process


def _worker(spec: dict) -> dict:
    """Run one sweep as ``jaxmon sweep`` would (in this fresh process) and describe it.

    ``spec``: dtype, grid, cache_dir, result (JSON path), verdicts (npz path), optionally flops
    (analyse the chunk program), hlo_out (write its HLO text) and sensor_noise (False: the
    what-if of a sweep that skips the noise draws of noise-free scenarios).
    """
    from jaxmon import runtime

    runtime.apply_xla_flags()  # as `jaxmon sweep` (inherited from the bench process already)
    import jax

    jax.config.update("jax_enable_x64", spec["dtype"] == "float64")
    import numpy as np

    import jaxmon as jm
    from jaxmon import batching

    # the module (``jaxmon.sweep`` the attribute is the function)
    sw = importlib.import_module("jaxmon.sweep")
    from jaxmon.grids import get_grid
    from jaxmon.scenario import Scenario, SimConfig

    runtime.enable_compilation_cache(spec["cache_dir"])
    config = SimConfig(dtype=spec["dtype"], sensor_noise=spec.get("sensor_noise", True))
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    res = jm.sweep(list(TUNINGS), spec["grid"], 1, config=config,
                   fold_params=spec.get("fold_params", False))
    total = time.perf_counter() - t0
    info = res.info
    n_dev = info["devices"]["count"]
    compile_s = info["compile_s"]
    compute_s = total - compile_s
    steps = info["scenarios"] * config.duration / config.plant_dt
    out = dict(
        dtype=spec["dtype"], grid=spec["grid"], scenarios=info["scenarios"],
        tunings=list(TUNINGS), devices=n_dev, devices_used=info["devices"].get("used", n_dev),
        block=info["block"], chunk=info["chunk"], xla_flags=os.environ.get("XLA_FLAGS", ""),
        chunks=info["chunks"], duration_s=config.duration, plant_dt=config.plant_dt,
        plant_steps=steps, total_s=total, compile_s=compile_s, compute_s=compute_s,
        rate=steps / compute_s, rate_with_compile=steps / total, counts=info["counts"],
        maxrss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, load_before=load0,
        jax_version=jax.__version__,
    )
    t = res.table
    np.savez(spec["verdicts"], alpha_deg=t["alpha_deg"], x_imp=t["x_imp"], beta_deg=t["beta_deg"],
             tuning=t["tuning"].astype(str), verdict=t["verdict"].astype(str))
    if spec.get("flops"):
        # the same block program again (jit's in-memory cache / the persistent cache: no compile)
        named = sw.resolve_tunings(list(TUNINGS))
        plan = batching.Plan.make(info["scenarios"], info["block"], info["chunk"])
        points = get_grid(spec["grid"]).points()
        host = sw._scenario_arrays(points, 1, plan.index(0, 0), config)
        dev = jax.local_devices()[0]
        blocks = jax.device_put(Scenario(**host), dev)
        tun = jax.device_put(sw._stacked(named, config), dev)
        par = jax.device_put(jm.default_params(config), dev)
        max_window = max(int(tu.m_max) for _, tu in named)
        compiled = sw._sweep_block.lower(blocks, tun, par, config=config, max_window=max_window
                                         ).compile()
        cost = compiled.cost_analysis()
        cost = cost[0] if isinstance(cost, (list, tuple)) else cost
        text = compiled.as_text()
        once = hlo_flops(text, trip_counts=False)
        full = hlo_flops(text, trip_counts=True)
        # the module is the one-block program: x the blocks the sweep computed
        calls = plan.n_blocks
        mem = compiled.memory_analysis()
        out.update(
            flops_xla=float(cost.get("flops", float("nan"))),
            transcendentals_xla=float(cost.get("transcendentals", float("nan"))),
            flops_once=once["flops"], flops_per_call=full["flops"],
            transcendentals_per_call=full["transcendentals"], flops_total=full["flops"] * calls,
            transcendentals_total=full["transcendentals"] * calls, unknown_trips=full["unknown_trips"],
            loops={k: [v[0], v[1] * calls] for k, v in full["loops"].items()},
            hlo_counts={op: len(re.findall(rf"\s{op}\(", text))
                        for op in ("fusion", "conditional", "while", "sine", "cosine", "custom-call")},
            temp_mb=getattr(mem, "temp_size_in_bytes", 0) / 2**20 if mem else None,
            loop_fusions=loop_fusions(text),
        )
        out["flop_rate"] = out["flops_total"] / compute_s
        if spec.get("hlo_out"):
            pathlib.Path(spec["hlo_out"]).write_text(text)
    return out


def _run_worker(spec: dict, n_cpu: int, timeout: float) -> dict:
    """One sweep in a fresh Python process with ``n_cpu`` XLA CPU devices (set before jax loads)."""
    env = dict(os.environ)
    flags = env.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        env["XLA_FLAGS"] = (flags + f" --xla_force_host_platform_device_count={n_cpu}").strip()
    env.setdefault("JAX_PLATFORMS", "cpu")
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(spec, f)
        spec_path = f.name
    try:
        r = subprocess.run([sys.executable, "-m", "jaxmon.bench", "--worker", spec_path], env=env,
                           capture_output=True, text=True, timeout=timeout, check=False)
        if r.returncode != 0:
            tail = (r.stderr or r.stdout).strip().splitlines()[-5:]
            raise RuntimeError(f"bench worker ({spec['dtype']}) failed: " + " | ".join(tail))
        return json.loads(pathlib.Path(spec["result"]).read_text())
    finally:
        os.unlink(spec_path)


# ---------------------------------------------------------------------------------------------
# the comparisons (in the parent process)


def reference_rate(n: int) -> dict:
    """NumPy reference: simulate + classify (fig7a/b/c) of ``n`` scenarios, one after another."""
    import jaxmon.reference as ref

    times = []
    for a, x, b in REFERENCE_SCENARIOS[:n]:
        t0 = time.perf_counter()
        log = ref.simulate(ref.Scenario(alpha_deg=a, x_imp=x, beta_deg=b), ref.SimConfig())
        for name in TUNINGS:
            ref.classify(name, log)
        times.append(time.perf_counter() - t0)
    cfg = ref.SimConfig()
    per = sum(times) / len(times)
    steps = cfg.duration / cfg.plant_dt
    return dict(n_scenarios=n, s_per_scenario=per, times=times, rate=steps / per)


def mjx_rate(batch: int, steps: int) -> dict:
    """MJX on the CPU: ``steps`` steps of the rigid scene for ``batch`` copies of a scenario's
    start state, the batch sharded over the local devices; timed after compile and a warm-up."""
    import jax
    import jax.numpy as jnp
    import mujoco
    import numpy as np
    from mujoco import mjx

    from jaxmon import batching
    from jaxmon.crosscheck import mujoco_rollout_rate

    one = mujoco_rollout_rate(1, 1e-4, return_states=True)
    model = one["models"][0]
    d = mujoco.MjData(model)
    mujoco.mj_setState(model, d, one["initial_states"][0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(model, d)
    mx = mjx.put_model(model)
    dx = mjx.put_data(model, d)
    devices = jax.local_devices()
    batch = int(math.ceil(batch / len(devices)) * len(devices))
    sh = batching.row_sharding(batching.mesh(devices))
    dxb = jax.tree.map(lambda x: jax.device_put(jnp.broadcast_to(x, (batch, *x.shape)), sh), dx)

    def run(dxb):
        def body(d, _):
            # under x64, mjx 3.17 returns int64 contact ids for int32 inputs: keep the dtypes
            new = jax.vmap(lambda di: mjx.step(mx, di))(d)
            return jax.tree.map(lambda a, b: a.astype(b.dtype), new, d), None

        return jax.lax.scan(body, dxb, None, length=steps)[0]

    t0 = time.perf_counter()
    fn = jax.jit(run).lower(dxb).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(fn(dxb))
    t0 = time.perf_counter()
    outb = jax.block_until_ready(fn(dxb))
    wall = time.perf_counter() - t0
    finite = bool(np.all(np.isfinite(np.asarray(outb.qpos))))
    return dict(batch=batch, steps=steps, devices=len(devices), compile_s=compile_s, wall_s=wall,
                rate=batch * steps / wall, finite=finite, dtype=str(dx.qpos.dtype))


def verdict_disagreement(a_path: str, b_path: str, subset: str | None) -> dict:
    """Rows (scenario, tuning) whose verdicts differ between two sweeps' tables, overall and
    per tuning (max), optionally on the points of grid ``subset`` only."""
    import numpy as np

    from jaxmon.grids import get_grid

    with np.load(a_path) as za, np.load(b_path) as zb:
        a, b = dict(za), dict(zb)
    keep = np.ones(len(a["verdict"]), bool)
    if subset is not None:
        pts = get_grid(subset).points()
        want = set(zip(*(np.round(pts[k], 9) for k in ("alpha_deg", "x_imp", "beta_deg")),
                       strict=True))
        keep = np.array([p in want for p in zip(*(np.round(a[k], 9)
                                                  for k in ("alpha_deg", "x_imp", "beta_deg")),
                                                 strict=True)])
    diff = (a["verdict"] != b["verdict"]) & keep
    per = {str(t): int(diff[a["tuning"] == t].sum()) for t in np.unique(a["tuning"])}
    n_t = max(1, len(per))
    rows = int(keep.sum())
    return dict(rows=rows, differ=int(diff.sum()), fraction=float(diff.sum() / max(rows, 1)),
                max_per_tuning=max(per.values()) if per else 0,
                max_fraction_per_tuning=(max(per.values()) / max(rows // n_t, 1)) if per else 0.0,
                per_tuning=per)


# ---------------------------------------------------------------------------------------------
# report


def _fmt_s(s: float) -> str:
    if s >= 3600:
        return f"{s / 3600:.1f} h"
    if s >= 100:
        return f"{s / 60:.1f} min"
    return f"{s:.1f} s"


def _short(op_name: str) -> str:
    """A readable name of one of the sweep program's while loops (from its op_name)."""
    s = op_name.replace("jit(_sweep_block)/", "")
    names = {"vmap(jit(_simulate))/while": "closed loop (1 kHz)",
             "vmap(jit(_simulate))/while/body/closed_call/while": "plant substeps",
             "vmap(vmap(jit(_run_monitor_jit)))/while": "monitor (1 kHz x tunings)"}
    if s in names:
        return names[s]
    return "sensor-noise RNG" if "_normal" in s else s


def report(r: dict) -> str:
    """The printed table of a ``bench`` result."""
    j = r["jaxmon"]["float64_cold"]
    w = r["jaxmon"].get("float64_warm")
    f32 = r["jaxmon"].get("float32")
    steps = j["plant_steps"]
    lines = [
        f"jaxmon bench: grid {j['grid']} ({j['scenarios']} scenarios x {len(j['tunings'])} tunings, "
        f"{j['duration_s']:g} s at plant dt {j['plant_dt']:g} s = {steps / 1e6:.1f} M plant "
        f"scenario-steps), {r['machine']['cpus']} CPUs ({r['machine']['cpu']}), "
        f"jax {j['jax_version']}, {j['devices']} XLA CPU devices",
        f"load average before / after: {r['load']['before']:.2f} / {r['load']['after']:.2f}",
        "",
        f"{'what':44s} {'M steps/s':>10s} {'paper sweep':>12s} {'jaxmon x':>9s}",
    ]
    base = j["rate"]

    def row(name: str, rate: float, note: str = "") -> None:
        t = r["paper_steps"] / rate
        lines.append(f"{name:44s} {rate / 1e6:10.3f} {_fmt_s(t):>12s} {base / rate:9.1f}  {note}")

    row("jaxmon float64 (compute, compile apart)", base)
    row("jaxmon float64, cold compile included", j["rate_with_compile"],
        f"compile {j['compile_s']:.1f} s (empty cache)")
    if w:
        row("jaxmon float64, warm compile included", w["rate_with_compile"],
            f"compile {w['compile_s']:.1f} s (persistent cache); compute {w['rate'] / 1e6:.2f} M/s")
    fo = r["jaxmon"].get("float64_folded")
    if fo:
        row("jaxmon float64, params folded (compute)", fo["rate"],
            "default params as compile-time constants (the pre-Params program)")
    if f32:
        row("jaxmon float32 (compute)", f32["rate"], f"compile {f32['compile_s']:.1f} s (cold)")
    m = r["mujoco"]
    row(f"MuJoCo C rollout, {m['nthread']} threads", m["rate"],
        f"{m['n_scenarios']} scen x {m['nstep']} steps, {m['wall_s']:.2f} s")
    ref = r["reference"]
    row("NumPy reference, 1 core", ref["rate"], f"{ref['s_per_scenario']:.2f} s/scenario "
        f"({ref['n_scenarios']} scen)")
    row(f"NumPy reference, ideal {r['machine']['cpus']} processes",
        ref["rate"] * r["machine"]["cpus"])
    x = r["mjx"]
    row(f"MJX CPU, batch {x['batch']} on {x['devices']} devices", x["rate"],
        f"{x['steps']} steps, compile {x['compile_s']:.1f} s")
    lines.append("")
    lines.append(f"ratios (jaxmon float64 compute rate / other): MuJoCo C {base / m['rate']:.1f}x, "
                 f"reference {base / ref['rate']:.0f}x (1 core) / "
                 f"{base / (ref['rate'] * r['machine']['cpus']):.0f}x (ideal all cores), "
                 f"MJX {base / x['rate']:.0f}x")
    if fo:
        tr = w["rate"] if w else base
        lines.append(f"traced params (jm.Params inputs) vs params folded as constants: compute "
                     f"{tr / 1e6:.3f} vs {fo['rate'] / 1e6:.3f} M steps/s: traced takes "
                     f"{100 * (fo['rate'] / tr - 1):+.1f} % time")
    rss = [f"{k} {v['maxrss_mb']:.0f} MB" for k, v in r["jaxmon"].items()]
    lines.append("peak RSS (ru_maxrss) per sweep process: " + ", ".join(rss)
                 + f"; bench process {r['maxrss_mb']:.0f} MB")
    if "flops_total" in j:
        peak = r["machine"]["peak_fp64"]
        lines.append(
            f"FLOPs (float64 sweep, HLO walk with trip counts): {j['flops_total'] / 1e12:.2f} TFLOP "
            f"+ {j['transcendentals_total'] / 1e9:.1f} G transcendentals -> "
            f"{j['flop_rate'] / 1e9:.1f} GFLOP/s = {100 * j['flop_rate'] / peak:.1f} % of "
            f"{peak / 1e9:.0f} GFLOP/s fp64 peak ({j['flops_total'] / steps:.0f} flops per plant "
            f"scenario-step; XLA's own count, loop bodies once: {j['flops_xla']:.3g}, "
            f"this walk once: {j['flops_once']:.3g})")
        big = sorted(j["loops"].items(), key=lambda kv: -kv[1][1])[:4]
        lines.append("  share of the flops (loop: trip count): " + "; ".join(
            f"{_short(k)} x{v[0]}: {100 * v[1] / j['flops_total']:.0f} %" for k, v in big))
        lines.append(f"  transcendentals per plant scenario-step: {j['transcendentals_total'] / steps:.0f}")
        lf = j.get("loop_fusions") or {}
        step = next((v for k, v in lf.items() if k.endswith("vmap(jit(_simulate))/while")), None)
        sub = next((v for k, v in lf.items()
                    if k.endswith("vmap(jit(_simulate))/while/body/closed_call/while")), None)
        if step and sub:
            lines.append(
                f"  fusions per 1 kHz step: {step['fusions']} in the step + {sub['fusions']} x "
                f"{sub['trips']} substeps = {step['fusions'] + sub['trips'] * sub['fusions']}; "
                f"sin / cos per substep: {sub['sine']} / {sub['cosine']}; XLA_FLAGS: "
                f"{j.get('xla_flags') or '(none)'}")
    if f32 and "disagreement" in r:
        for k, d in r["disagreement"].items():
            lines.append(f"float32 vs float64 verdicts ({k}): {d['differ']} of {d['rows']} rows differ "
                         f"(max per tuning {d['max_per_tuning']}: {100 * d['max_fraction_per_tuning']:.2f} %)")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# the whole benchmark


def measure(grid: str = "paper", n_cpu: int | None = None, quick: bool = False,
            float32: bool = True) -> dict[str, Any]:
    """Every measurement of ``jaxmon bench`` (progress lines on stderr), as one dict.

    Call it from an entry point after :func:`jaxmon.runtime.setup_runtime` with x64 and
    ``n_cpu`` CPU devices (as ``jaxmon bench`` does): the worker processes inherit its XLA flags,
    the in-process parts (MuJoCo set-up, MJX) use x64 and the devices.

    Args:
        grid: the sweeps' grid, ``paper`` or ``small``.
        n_cpu: XLA CPU devices of the sweeps (default: one per core).
        quick: the tiny comparison sizes (:data:`SIZES` ``quick``; a smoke test).
        float32: also the float32 sweep and its verdict disagreement with float64.

    Returns:
        The numbers :func:`report` formats (``jaxmon bench --out`` writes them as JSON).
    """
    size = SIZES["quick" if quick else "full"]
    n_cpu = n_cpu or os.cpu_count() or 1
    load_before = os.getloadavg()[0]
    result: dict[str, Any] = dict(jaxmon={})
    with tempfile.TemporaryDirectory(prefix="jaxmon-bench-") as tmp:
        cache = os.path.join(tmp, "cache")

        def spec(name: str, dtype: str, **kw: Any) -> dict:
            return dict(dtype=dtype, grid=grid, cache_dir=cache, result=os.path.join(tmp, name + ".json"),
                        verdicts=os.path.join(tmp, name + ".npz"), **kw)

        timeout = 900.0
        print(f"jaxmon bench: sweeps of grid {grid} (float64 cold cache, warm cache, params folded"
              f"{', float32' if float32 else ''}) ...", file=sys.stderr, flush=True)
        result["jaxmon"]["float64_cold"] = _run_worker(spec("cold", "float64", flops=True), n_cpu, timeout)
        result["jaxmon"]["float64_warm"] = _run_worker(spec("warm", "float64"), n_cpu, timeout)
        # the same sweep with the default params baked in as constants (the program before
        # jm.Params): the cost of traced physical parameters
        result["jaxmon"]["float64_folded"] = _run_worker(
            spec("folded", "float64", fold_params=True), n_cpu, timeout)
        if float32:
            result["jaxmon"]["float32"] = _run_worker(spec("f32", "float32"), n_cpu, timeout)
            a, b = os.path.join(tmp, "cold.npz"), os.path.join(tmp, "f32.npz")
            result["disagreement"] = {"small grid": verdict_disagreement(a, b, "small")}
            if grid != "small":
                result["disagreement"][f"{grid} grid"] = verdict_disagreement(a, b, None)

    print("jaxmon bench: MuJoCo C rollout ...", file=sys.stderr, flush=True)
    from jaxmon.crosscheck import mujoco_rollout_rate

    result["mujoco"] = mujoco_rollout_rate(size["mujoco_n"], size["mujoco_t"], nthread=os.cpu_count())
    print("jaxmon bench: NumPy reference ...", file=sys.stderr, flush=True)
    result["reference"] = reference_rate(size["reference_n"])
    print("jaxmon bench: MJX ...", file=sys.stderr, flush=True)
    result["mjx"] = mjx_rate(size["mjx_batch"], size["mjx_steps"])

    j = result["jaxmon"]["float64_cold"]
    cpus = os.cpu_count() or 1
    result["paper_steps"] = 7161 * j["duration_s"] / j["plant_dt"]
    result["load"] = dict(before=load_before, after=os.getloadavg()[0])
    result["machine"] = dict(cpus=cpus, cpu=_cpu_name(), peak_fp64=PEAK_FP64_PER_CORE * cpus)
    result["maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    result["ratios"] = dict(
        mujoco=j["rate"] / result["mujoco"]["rate"],
        reference_1core=j["rate"] / result["reference"]["rate"],
        reference_all_cores=j["rate"] / (result["reference"]["rate"] * cpus),
        mjx=j["rate"] / result["mjx"]["rate"],
    )
    result["quick"] = bool(quick)
    return result


def _cpu_name() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def _main(argv: list[str]) -> int:
    """``python -m jaxmon.bench --worker SPEC.json`` (internal) or the same as ``jaxmon bench``."""
    if argv[:1] == ["--worker"]:
        spec = json.loads(pathlib.Path(argv[1]).read_text())
        out = _worker(spec)
        pathlib.Path(spec["result"]).write_text(json.dumps(out, default=float))
        return 0
    from jaxmon.cli import main

    return main(["bench", *argv])


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
