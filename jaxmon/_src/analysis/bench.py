"""``jaxmon bench``: the paper sweep's speed against MuJoCo C, the NumPy reference and MJX.

A benchmark, not a test: it measures, in one run on the machine it runs on,

- jaxmon: :func:`jaxmon._src.analysis.sweep` of the paper grid (7161 scenarios, default) with the
  tunings fig7a, fig7b, fig7c, exactly as ``jaxmon sweep --grid paper --tuning fig7a fig7b fig7c``
  runs it (the real pipeline: closed loop + Algorithm 1 per tuning, the CPU split into one XLA
  device per core), in fresh worker processes: float64 with an EMPTY persistent compilation
  cache (a temporary folder: the cold compile), float64 again on the now filled cache (the warm
  compile), and float32 without x64 (as ``--dtype float32`` runs); each reports the whole
  sweep's wall time, its compile time apart, the plant scenario-steps per second (scenarios x
  duration / plant_dt / compute time) and its peak RSS; float32's verdicts are compared with
  float64's on the small grid (a subset of the paper grid) and on the whole grid;
- MuJoCo C: :func:`jaxmon._src.analysis.crosscheck.mujoco_rollout_rate`, the rigid planar contact
  scene stepped by ``mujoco.rollout`` on all cores at the same plant step (a few hundred scenarios x
  0.2 s);
- the NumPy reference: :func:`jaxmon.reference.simulate` + ``classify`` (3 tunings) for a few
  scenarios, sequentially;
- MJX on the CPU: ``jit(scan(vmap(mjx.step)))`` of the same rigid scene for a small batch
  sharded over the CPU devices, a few hundred steps after the compile, float64;

everything extrapolated linearly to the paper sweep (scenarios x duration / plant_dt plant
steps), with the ratios to jaxmon's compute rate. FLOP/s: XLA's cost analysis counts a
while-loop body ONCE, whatever its trip count; :func:`jaxmon._src.analysis.hlo.hlo_flops` therefore
walks the compiled chunk program's optimised HLO, counts each instruction as XLA's
``HloCostAnalysis`` does (elementwise 1 per element, transcendentals apart, dot 2 per multiply-add,
reduce per reduced element, a conditional's costliest branch) and multiplies every while body by its
known trip count (the 1 kHz scans, the plant substeps). With all trip counts set to 1 it reproduces
XLA's own number (checked on every run: ``flops_xla`` vs ``flops_once``).

Run ``jaxmon bench`` (a few minutes) or ``jaxmon bench --quick`` (small grid, tiny comparisons:
a smoke test of the code, not a measurement). The machine's load average is recorded before and
after; measure on an idle machine.
"""

from __future__ import annotations

import copy
import json
import math
import os
import pathlib
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxmon import reference as ref
from jaxmon import runtime
from jaxmon._src.analysis import batching
from jaxmon._src.analysis.grids import get_grid
from jaxmon._src.analysis.hlo import hlo_flops, loop_fusions
from jaxmon._src.analysis.sweep import (
    resolve_tunings,
    run_config,
    scenario_arrays,
    stacked_tunings,
    sweep,
    sweep_block,
)
from jaxmon._src.model.params import default_params
from jaxmon._src.model.robot import load_robot
from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.plant import rfj3d
from jaxmon._src.plant.simulate import plant_params
from jaxmon._src.plant.trajectory import plan, planar_chain, planar_ik, planar_jacobian

#: tunings of the paper's Fig. 7 (the sweep classifies each scenario with all of them)
TUNINGS = ("fig7a", "fig7b", "fig7c")
#: fp64 peak per core [FLOP/s] of an AVX-512 core: 2 FMA units x 8 doubles x 2 flops x ~2.6 GHz;
#: float32 doubles it
PEAK_FP64_PER_CORE = 83e9
#: NumPy reference scenarios (alpha_deg, x_imp, beta_deg) on the paper grid
REFERENCE_SCENARIOS = ((90.0, 0.30, 0.0), (70.0, 0.24, -6.0), (110.0, 0.36, 8.0))
#: sizes of the comparisons: full run and --quick
SIZES = {
    "full": dict(mujoco_n=300, mujoco_t=0.2, reference_n=3, mjx_batch=32, mjx_steps=300),
    "quick": dict(mujoco_n=16, mujoco_t=0.02, reference_n=1, mjx_batch=4, mjx_steps=20),
}


# ---------------------------------------------------------------------------------------------
# worker: one jaxmon sweep in a fresh process


def _worker(spec: dict) -> dict:
    """Run one sweep as ``jaxmon sweep`` would (in this fresh process) and describe it.

    ``spec``: dtype, grid, cache_dir, result (JSON path), verdicts (npz path), optionally flops
    (analyse the chunk program), hlo_out (write its HLO text) and sensor_noise (False: the
    what-if of a sweep that skips the noise draws of noise-free scenarios).
    """
    # as `jaxmon sweep` (inherited from the bench process already); before the backend starts
    runtime.apply_xla_flags()
    jax.config.update("jax_enable_x64", spec["dtype"] == "float64")
    runtime.enable_compilation_cache(spec["cache_dir"])
    config = SimConfig(dtype=spec["dtype"], sensor_noise=spec.get("sensor_noise", True))
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    res = sweep(list(TUNINGS), spec["grid"], 1, config=config,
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
        named = resolve_tunings(list(TUNINGS))
        plan = batching.Plan.make(info["scenarios"], info["block"], info["chunk"])
        points = get_grid(spec["grid"]).points()
        host = scenario_arrays(points, 1, plan.index(0, 0), config)
        dev = jax.local_devices()[0]
        blocks = jax.device_put(Scenario(**host), dev)
        tun = jax.device_put(stacked_tunings(named, config), dev)
        par = jax.device_put(default_params(config), dev)
        max_window = max(int(tu.m_max) for _, tu in named)
        # the program the sweep ran (one seed: no sensor-noise draws)
        compiled = sweep_block.lower(blocks, tun, par, config=run_config(config, 1),
                                         max_window=max_window).compile()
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
            transcendentals_total=full["transcendentals"] * calls,
            unknown_trips=full["unknown_trips"],
            loops={k: [v[0], v[1] * calls] for k, v in full["loops"].items()},
            hlo_counts={op: len(re.findall(rf"\s{op}\(", text))
                        for op in ("fusion", "conditional", "while", "sine", "cosine",
                                   "custom-call")},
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
        r = subprocess.run([sys.executable, "-m", "jaxmon._src.analysis.bench", spec_path], env=env,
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
    # deferred (MuJoCo, MJX): the sweep workers import this module and measure their peak RSS
    import mujoco
    from mujoco import mjx

    from jaxmon._src.analysis.crosscheck import mujoco_rollout_rate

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
        The numbers :func:`jaxmon.cli.bench.report` formats (``jaxmon bench --out`` writes them as
        JSON).
    """
    size = SIZES["quick" if quick else "full"]
    n_cpu = n_cpu or os.cpu_count() or 1
    load_before = os.getloadavg()[0]
    result: dict[str, Any] = dict(jaxmon={})
    with tempfile.TemporaryDirectory(prefix="jaxmon-bench-") as tmp:
        cache = os.path.join(tmp, "cache")

        def spec(name: str, dtype: str, **kw: Any) -> dict:
            return dict(dtype=dtype, grid=grid, cache_dir=cache,
                        result=os.path.join(tmp, name + ".json"),
                        verdicts=os.path.join(tmp, name + ".npz"), **kw)

        timeout = 900.0
        print(f"jaxmon bench: sweeps of grid {grid} (float64 cold cache, warm cache, params folded"
              f"{', float32' if float32 else ''}) ...", file=sys.stderr, flush=True)
        result["jaxmon"]["float64_cold"] = _run_worker(spec("cold", "float64", flops=True), n_cpu,
                                                       timeout)
        result["jaxmon"]["float64_warm"] = _run_worker(spec("warm", "float64"), n_cpu, timeout)
        # the same sweep with the default params baked in as constants instead of traced
        # inputs: the cost of traced physical parameters
        result["jaxmon"]["float64_folded"] = _run_worker(
            spec("folded", "float64", fold_params=True), n_cpu, timeout)
        if float32:
            result["jaxmon"]["float32"] = _run_worker(spec("f32", "float32"), n_cpu, timeout)
            a, b = os.path.join(tmp, "cold.npz"), os.path.join(tmp, "f32.npz")
            result["disagreement"] = {"small grid": verdict_disagreement(a, b, "small")}
            if grid != "small":
                result["disagreement"][f"{grid} grid"] = verdict_disagreement(a, b, None)

    print("jaxmon bench: MuJoCo C rollout ...", file=sys.stderr, flush=True)
    # deferred (MuJoCo): the sweep workers import this module and measure their peak RSS
    from jaxmon._src.analysis.crosscheck import mujoco_rollout_rate

    result["mujoco"] = mujoco_rollout_rate(size["mujoco_n"], size["mujoco_t"],
                                           nthread=os.cpu_count())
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


def panda_plant(n_scenarios: int = 256, duration: float = 0.05,
                nthread: int | None = None) -> dict[str, Any]:
    """The 7-joint flexible plant in 3-D (``rfj3d``) against MuJoCo C stepping the same 7-joint
    flexible scene (``mujoco.rollout`` on ``nthread`` threads) at the same plant step.

    The scenarios: approach angles alpha 60 .. 120 deg at x_imp 0.3 m, each started 3 mm before
    its planned impact pose with the planned approach velocity (the planar configuration: joints
    1, 3, 5 at 0, 7 at the planar task's value), the motors holding the start pose's gravity
    torque, the plate landing within the run. jaxmon: ``jit(vmap(fori_loop(rfj3d.step)))`` of
    all of them, the batch split over the CPU devices (``jaxmon bench`` makes one per core),
    contact and friction (mu 0.3) on; MuJoCo: its own soft contact (frictionless). The plant
    alone; :func:`panda_loop` times the closed loop on it.

    Returns:
        ``jaxmon`` and ``mujoco`` scenario-steps per second, their ``ratio``, and the sizes.
    """
    # deferred (MuJoCo): the sweep workers import this module and measure their peak RSS
    import mujoco  # noqa: PLC0415
    from mujoco import rollout  # noqa: PLC0415

    from jaxmon._src.analysis.crosscheck import H, panda_state  # noqa: PLC0415
    from jaxmon._src.model.mjcf import scene_mjmodel  # noqa: PLC0415

    nthread = nthread or os.cpu_count() or 1
    config = SimConfig()
    robot3, robot = load_robot("panda_planar"), load_robot("panda")
    w = default_params(config).world
    chain = planar_chain(robot3)

    @jax.jit
    @jax.vmap
    def start(alpha):  # 3 mm before the planned impact pose, at the planned approach velocity
        sc = Scenario(alpha_deg=alpha, x_imp=0.3, beta_deg=0.0)
        pl = plan(robot3, sc, config)
        V = pl.V_imp
        q3 = planar_ik(chain, pl.P_imp - 0.003 * V / jnp.linalg.norm(V))
        sp = plant_params(robot3, sc, config).surf_point
        return q3, jnp.linalg.solve(planar_jacobian(chain, q3), V), sp

    q3s, qd3s, sps = (np.asarray(x) for x in start(jnp.linspace(60.0, 120.0, n_scenarios)))
    pairs = [panda_state(q3, qd3) for q3, qd3 in zip(q3s, qd3s)]
    qs = jnp.asarray(np.array([q for q, _ in pairs]))
    qds = jnp.asarray(np.array([qd for _, qd in pairs]))
    points = jnp.asarray(np.stack([sps[:, 0], np.zeros(n_scenarios), sps[:, 1]], axis=1))
    n_steps = max(1, round(duration / H))

    def one(q, qd, point):
        p = rfj3d.PlantParams(robot.B, robot.K, robot.D, point, jnp.array([0.0, 0.0, 1.0]),
                              w.k_c, w.c_hc, w.delta0, jnp.asarray(0.3), w.v_stick)
        s = rfj3d.rest_state(robot, p, q)._replace(qd=qd, theta_d=qd)
        tau = rfj3d.gravity_3d(robot, q)
        s = jax.lax.fori_loop(0, n_steps, lambda i, x: rfj3d.step(robot, p, x, tau, H), s)
        return s.q

    f = jax.jit(jax.vmap(one))
    devs = jax.devices()
    if len(devs) > 1 and n_scenarios % len(devs) == 0:  # the batch split over the CPU devices
        shard = jax.sharding.NamedSharding(jax.sharding.Mesh(np.array(devs), ("b",)),
                                           jax.sharding.PartitionSpec("b"))
        qs, qds, points = (jax.device_put(x, shard) for x in (qs, qds, points))
    t0 = time.perf_counter()
    jax.block_until_ready(f(qs, qds, points))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(qs, qds, points))
    wall_j = time.perf_counter() - t0

    model, info = scene_mjmodel("flexible", robot="panda")
    d = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    states = np.zeros((n_scenarios, mujoco.mj_stateSize(model, spec)))
    ctrl = np.zeros((n_scenarios, n_steps, model.nu))
    pbody = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "platform")
    models = []
    g = np.asarray(jax.jit(jax.vmap(lambda q: rfj3d.gravity_3d(robot, q)))(qs))
    theta = np.asarray(qs) + g / np.asarray(robot.K)  # at rest: K (theta - q) = g(q)
    for i in range(n_scenarios):
        mujoco.mj_resetData(model, d)
        info.set(d, np.asarray(qs[i]), np.asarray(qds[i]), theta[i], np.asarray(qds[i]))
        mujoco.mj_getState(model, d, states[i], spec)
        ctrl[i, :, info.actuators] = g[i][:, None]
        mi = copy.copy(model)
        mi.body_pos[pbody] = np.asarray(points[i])
        models.append(mi)
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    with rollout.Rollout(nthread=nthread) as r:
        r.rollout(models, datas, states, ctrl, nstep=n_steps)  # warm-up (thread pool)
        t0 = time.perf_counter()
        r.rollout(models, datas, states, ctrl, nstep=n_steps)
        wall_m = time.perf_counter() - t0
    steps = n_scenarios * n_steps
    rate_j, rate_m = steps / wall_j, steps / wall_m
    return dict(jaxmon=rate_j, mujoco=rate_m, ratio=rate_j / rate_m, n_scenarios=n_scenarios,
                devices=len(devs),
                n_steps=n_steps, plant_dt=H, nthread=nthread, compile_s=compile_s,
                final_finite=bool(np.all(np.isfinite(np.asarray(out)))))


def panda_loop(grid: Any = "small") -> dict[str, Any]:
    """The 7-joint closed loop's sweep (``SimConfig(robot="panda")`` at MuJoCo's plant step,
    noise-free, fig7b): plant scenario-steps per second of the whole loop (controller,
    observer, monitor and its ``substeps`` plant steps per 1 ms), compile time apart, to put
    beside MuJoCo C's plant rate of :func:`panda_plant`.

    Returns:
        ``rate`` (plant scenario-steps / s), ``wall_s``, ``compile_s``, ``n_scenarios``,
        ``plant_steps``, ``diverged`` + ``invalid`` counts.
    """
    # deferred (MuJoCo): the crosscheck module imports it; the sweep workers import this one
    from jaxmon._src.analysis.crosscheck import H  # noqa: PLC0415

    # at MuJoCo's plant step H (1e-4 s; the loop's own default is half of it)
    config = SimConfig(robot="panda")
    config = config.replace(substeps=max(1, round(config.dt / H)))
    res = sweep("fig7b", grid, 1, config=config, sensor_noise=False)
    info = res.info
    n = int(info["scenarios"])
    steps = n * (config.n_steps - 1) * config.substeps
    compute = float(info["wall_s"]) - float(info["compile_s"])
    c = info["counts"]
    return dict(rate=steps / compute, wall_s=float(info["wall_s"]),
                compile_s=float(info["compile_s"]), n_scenarios=n, plant_steps=steps,
                plant_dt=config.plant_dt, not_ok=int(c["diverged"]) + int(c["invalid"]))


def _cpu_name() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def worker_main(spec_path: str) -> int:
    """One sweep worker: ``python -m jaxmon._src.analysis.bench SPEC.json`` (what
    :func:`measure` starts; ``jaxmon bench`` is the command line)."""
    spec = json.loads(pathlib.Path(spec_path).read_text())
    out = _worker(spec)
    pathlib.Path(spec["result"]).write_text(json.dumps(out, default=float))
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m jaxmon._src.analysis.bench SPEC.json (a bench worker; "
                 "the benchmark is `jaxmon bench`)")
    sys.exit(worker_main(sys.argv[1]))
