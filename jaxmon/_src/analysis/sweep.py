"""Vectorized Monte Carlo sweeps: chunked ``jit(vmap(...))``, device-sharded, resumable on disk.

A sweep runs every (grid point, seed) scenario through the closed loop ONCE and classifies its
log with EVERY given tuning inside the same jitted function (the tunings are stacked and
``run_monitor`` is vmapped over them), reducing each scenario to a small summary on the device
(status, and per tuning: verdict, final inst / post codes, n_impacts, first_impact_t, the signed
verdict margin of :func:`jaxmon.margin_parts`, computed from the classifier's own envelope of
eq. (15)-(16) rather than a second pass, and the smallest (17) slack over the impact windows,
margin17) so no log ever travels back to the host.

Scenarios are processed in chunks of a fixed size (at most the sweep's, rounded up to a block);
a chunk is split into blocks of ``block`` scenarios, the last chunk into as many as hold its rows,
its last block padded (with copies of its last scenario, dropped afterwards). ONE single-device
program (a vmapped block) is traced once and compiled once per device used (as many as get at
least :data:`jaxmon.runtime.MIN_BLOCKS_PER_DEVICE` blocks each), and the blocks go to the
devices round-robin, dispatched asynchronously (:func:`jaxmon._src.analysis.batching.run_chunks`,
the batching engine of every batched pass). The program, and with it every result bit, is the same
for any device count (an SPMD ``shard_map`` program is compiled differently for 1 and N devices, and
with the physical numbers as traced inputs its results then differ in the last bits).

Seeds: seed 0 is the noise-free nominal run; seed s > 0 switches on the sensor noise levels
(``Params.noise``, see :func:`jaxmon._src.model.params.scenario_with_noise`) with PRNG key s.
``seeds=N`` runs seeds 0 .. N-1. With a model uncertainty (:mod:`jaxmon._src.model.uncertainty`),
seed s > 0 also draws the spec'd ``jm.Params`` leaves from its own stream (``fold_in(PRNGKey(s),
STREAM)``), inside the jitted block: each scenario then simulates its own params (vmapped), and the
table gets a ``scale_<leaf>`` / ``offset_<leaf>`` column per drawn leaf (1 / 0 at seed 0).

With ``out_dir``, each finished chunk is written atomically to ``out_dir/chunks/`` next to a
``manifest.json`` of the run's settings; calling again with the same settings computes only the
missing chunks (resume after a crash or ``kill -9``), and different settings are refused unless
``overwrite=True`` (:class:`jaxmon._src.analysis.batching.ChunkStore`). Several processes
(``jax.distributed``: ``jaxmon sweep --coordinator HOST:PORT --num-processes N --process-id K`` or
``--distributed``) share one ``out_dir`` on a shared file system: process p computes chunks p,
p + P, p + 2P, ... on its local devices, waits for the others' chunks, and process 0 writes the
outputs.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import pathlib
import subprocess
import time
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmon import __version__
from jaxmon._src.analysis import batching
from jaxmon._src.analysis.grids import GRID_NAMES, Grid, get_grid
from jaxmon._src.io.results import (
    RESULT_COLUMNS,
    Table,
    expected_vs_beta,
    plot_expected_vs_beta,
    write_atomic,
)
from jaxmon._src.model.params import Params, astype, leaves, resolve, validate
from jaxmon._src.model.robot import load_robot
from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.model.uncertainty import Uncertainty, load_uncertainty
from jaxmon._src.monitor.classifier import Mode
from jaxmon._src.monitor.tuning import (
    TUNING_FIELDS,
    TUNING_NAMES,
    Tuning,
    load_tuning,
    stack_tunings,
    tuning,
)
from jaxmon._src.plant.simulate import STATUS_NAMES, STATUS_OK, classify, closed_loop
from jaxmon.runtime import (
    check_sweep_memory,
    lower_cached,
    sweep_devices,
)

#: Largest default block: scenarios vmapped together on one device. Small blocks leave XLA's
#: vectorised loops short and its per-operation overhead dominant (blocks of 8 ran the paper
#: grid ~3x slower than blocks of 256); the default block is sized from the sweep instead.
BLOCK = 256
#: Smallest default block.
MIN_BLOCK = 8
#: Default chunk (the unit of resume) = CHUNK_BLOCKS blocks.
CHUNK_BLOCKS = 4
DEFAULT_CHUNK = CHUNK_BLOCKS * BLOCK


def default_block(n_scenarios: int) -> int:
    """The default block of a sweep of ``n_scenarios``: a power of two, MIN_BLOCK .. BLOCK, so
    that the sweep fills about CHUNK_BLOCKS blocks. It depends on the sweep alone (not on the
    device count), so results stay bit-identical on any number of devices."""
    b = 1 << max(0, math.ceil(math.log2(max(1, math.ceil(n_scenarios / CHUNK_BLOCKS)))))
    return int(min(BLOCK, max(MIN_BLOCK, b)))
_FORMAT = 2  # version of the on-disk chunk / manifest layout
_OUTPUTS = ("results.csv", "expected_vs_beta.csv", "fig7.png", "run.json")
#: incremented when :func:`sweep_block` is traced (once per device and sweep; tests check that
#: same-shaped sweeps do not retrace)
TRACES = {"chunk": 0}


class SweepInputError(ValueError):
    """Bad input to a sweep (grid, tunings, seeds, chunk, output folder): say what is allowed."""


class Summary(NamedTuple):
    """Per-scenario result of a chunk (leading axis: scenarios; T = number of tunings).

    Attributes:
        status: [B] int32, 0 ok / 1 diverged / 2 invalid (``jaxmon.STATUS_NAMES``).
        verdict, inst, post: [B, T] int32 :class:`jaxmon.Mode` codes at the end of the log.
        n_impacts: [B, T] int32 detected impacts.
        first_impact_t: [B, T] time of the first detected impact (NaN if none).
        margin: [B, T] hard verdict margin mu of :func:`jaxmon.margin_parts` (temperature 0):
            >= 0 iff the verdict is Expected, computed from the same log.
        margin17: [B, T] the smallest (17) slack over every impact's window [rad/s] (+inf if
            never evaluated; ``jm.MonitorOutput.margin17``).
        saturated_ms: [B] time with any joint's command at the arm's torque or torque-rate
            limit [ms] (``jm.Log.saturated``).
        draws: [B, U] the scenario's model-uncertainty draws (scales / offsets; U = 0 without).
    """

    status: Any
    verdict: Any
    inst: Any
    post: Any
    n_impacts: Any
    first_impact_t: Any
    margin: Any
    margin17: Any
    saturated_ms: Any
    draws: Any


def summarize(scenario: Scenario, tunings: Tuning, params: Params, config: SimConfig,
              max_window: int, uncertainty: Uncertainty | None) -> Summary:
    """One scenario: simulate once, classify with every tuning (vmap), keep the summary only."""
    if uncertainty is not None:
        draws = uncertainty.draw(scenario.seed, config.jdtype)
        params = uncertainty.apply(params, draws)
    else:
        draws = jnp.zeros((0,), config.jdtype)
    log = closed_loop(scenario, config, params)
    # classify's margin reads the classifier's envelope (bit-identical) instead of recomputing it
    out = jax.vmap(lambda tu: classify(tu, log, max_window=max_window))(tunings)
    return Summary(
        status=log.status,
        verdict=out.verdict,
        inst=out.inst[:, -1],
        post=out.post[:, -1],
        n_impacts=out.n_impacts,
        first_impact_t=out.first_impact_t,
        margin=out.margin,
        margin17=out.margin17,
        saturated_ms=jnp.sum(jnp.any(log.saturated, axis=1)) * (1e3 * config.dt),
        draws=draws,
    )


class _Folded:
    """Params as a static (hashable by identity) jit argument: baked in as constants."""

    def __init__(self, params: Params):
        self.params = params


@functools.partial(jax.jit, static_argnames=("config", "max_window", "uncertainty", "folded"))
def sweep_block(block: Scenario, tunings: Tuning, params: Params | None, config: SimConfig,
                max_window: int, uncertainty: Uncertainty | None = None,
                folded: _Folded | None = None) -> Summary:
    """One block of ``block`` scenarios on ONE device, vmapped (the unit a sweep dispatches).

    The sweep compiles this single-device program once per device it uses and sends each block
    to a device round-robin. The program, and with it every result bit, is therefore the same
    for any device count: an SPMD program over a mesh (``shard_map``) is compiled differently
    for 1 and for N devices, and with the physical numbers as traced inputs (``jm.Params``)
    its results then differ in the last bits.
    """
    TRACES["chunk"] += 1
    if folded is not None:  # concrete arrays: constants of the program
        params = folded.params
    return jax.vmap(summarize, in_axes=(0, None, None, None, None, None))(
        block, tunings, params, config, max_window, uncertainty)


@dataclasses.dataclass
class SweepResult:
    """What :func:`sweep` returns.

    Attributes:
        table: one row per (scenario, tuning), columns
            :data:`jaxmon._src.io.results.RESULT_COLUMNS`.
        info: the run's description (what ``run.json`` holds).
        tunings: the tunings' names, in order.
    """

    table: Table
    info: dict[str, Any]
    tunings: tuple[str, ...]

    def expected_vs_beta(self) -> Table:
        """Expected percentage per (tuning, beta), diverged / invalid excluded and counted apart."""
        return expected_vs_beta(self.table, self.tunings)


# ---------------------------------------------------------------------------------------------
# inputs


def resolve_tunings(
    tunings: str | Tuning | Sequence[str | Tuning | os.PathLike] | Mapping[str, Tuning | str],
) -> list[tuple[str, Tuning]]:
    """(name, Tuning) pairs from paper names, TOML paths, Tuning objects or a {name: tuning} map.

    Raises:
        SweepInputError: unknown name, invalid file, a batched tuning or repeated names.
    """
    if isinstance(tunings, (str, os.PathLike, Tuning)):
        items: list[tuple[str | None, Any]] = [(None, tunings)]
    elif isinstance(tunings, Mapping):
        items = list(tunings.items())
    else:
        items = [(None, t) for t in tunings]
    if not items:
        raise SweepInputError("no tuning given; allowed: " + ", ".join(TUNING_NAMES)
                              + " or a TOML file")
    out = []
    for i, (name, t) in enumerate(items):
        if isinstance(t, Tuning):
            if t.batch_shape != ():
                raise SweepInputError(f"tuning {name or i}: pass single tunings, "
                                      "not a stacked batch")
            out.append((name or f"tuning{i}", t))
            continue
        s = os.fspath(t)
        if s in TUNING_NAMES:
            out.append((name or s, tuning(s)))
        elif s.endswith(".toml") or pathlib.Path(s).is_file():
            try:
                out.append((name or pathlib.Path(s).stem, load_tuning(s)))
            except FileNotFoundError:
                raise SweepInputError(f"tuning file {s!r} not found") from None
            except ValueError as exc:
                raise SweepInputError(f"invalid tuning file: {exc}") from None
        else:
            raise SweepInputError(
                f"unknown tuning {s!r}; allowed: {', '.join(TUNING_NAMES)} or a tuning TOML file"
            )
    names = [n for n, _ in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SweepInputError(f"tuning names must be unique, repeated: {', '.join(dup)}")
    return out


def run_config(config: SimConfig, seeds: Any, sensor_noise: bool = True) -> SimConfig:
    """The config a sweep of ``seeds`` seeds compiles: seed 0 alone (or ``sensor_noise``
    False) is noise-free, so the (zero-scaled) noise draws are skipped, ~10 % of the sweep."""
    one_seed = isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool) and seeds == 1
    return config.replace(sensor_noise=False) if one_seed or not sensor_noise else config


def _check_dtype(config: SimConfig) -> None:
    if config.dtype not in ("float64", "float32"):
        raise SweepInputError(f"dtype {config.dtype!r}; allowed: float64, float32")
    if config.dtype == "float64" and not jax.config.jax_enable_x64:
        raise SweepInputError(
            "float64 sweeps need jax_enable_x64: call jax.config.update('jax_enable_x64', True) "
            "first, or use SimConfig(dtype='float32')"
        )


def stacked_tunings(tunings: list[tuple[str, Tuning]], config: SimConfig) -> Tuning:
    """The named tunings as one batched ``Tuning`` (leading axis: the tunings), float fields of
    ``config``'s dtype (``m_max`` / ``m_c`` stay integers)."""
    stacked = stack_tunings([t for _, t in tunings])
    fdt = config.jdtype
    return stacked.replace(**{
        f: jnp.asarray(getattr(stacked, f), fdt) for f in TUNING_FIELDS if f not in ("m_max", "m_c")
    })


def scenario_arrays(grid_points: dict[str, np.ndarray], seeds: int, idx: np.ndarray,
                    config: SimConfig, params: Params | None = None,
                    sensor_noise: bool = True) -> dict[str, np.ndarray]:
    """Host arrays of the scenarios with global indices ``idx`` (seed outermost)."""
    n_grid = len(grid_points["alpha_deg"])
    seed, p = np.divmod(idx, n_grid)
    fdt = np.float32 if config.dtype == "float32" else np.float64
    noisy = ((seed > 0) & sensor_noise).astype(np.float64)
    nz = resolve(params, config).noise
    cols = {
        "alpha_deg": grid_points["alpha_deg"][p],
        "x_imp": grid_points["x_imp"][p],
        "beta_deg": grid_points["beta_deg"][p],
        "noise_q": float(nz.q) * noisy,
        "noise_qd": float(nz.qd) * noisy,
        "noise_tau": float(nz.tau_J) * noisy,
        "z_offset": np.zeros(len(idx)),
        "K_scale": np.ones(len(idx)),
        "k_contact_scale": np.ones(len(idx)),
        "gamma_deg": (grid_points["gamma_deg"][p] if "gamma_deg" in grid_points
                      else np.zeros(len(idx))),
    }
    out = {k: v.astype(fdt) for k, v in cols.items()}
    out["seed"] = seed.astype(np.uint32)
    return out


def grid_scenarios(grid: Grid | str, seeds: int = 1, config: SimConfig | None = None,
                   params: Params | None = None) -> Scenario:
    """Every scenario of ``grid`` x ``seeds`` as one batched ``Scenario`` (seed outermost, then
    the grid's points; seed 0 noise-free, seeds >= 1 with the sensor noise of ``params.noise``):
    the rows a sweep simulates, for scripts that vmap or ``lax.map`` over them themselves."""
    config = config or SimConfig()
    points = get_grid(grid).points()
    cols = scenario_arrays(points, seeds, np.arange(seeds * len(points["alpha_deg"])), config,
                            params)
    return Scenario(**{k: jnp.asarray(v) for k, v in cols.items()})


# ---------------------------------------------------------------------------------------------
# the output folder


def _settings(grid: Grid, seeds: int, tunings: list[tuple[str, Tuning]], config: SimConfig,
              chunk: int, block: int, params: Params, uncertainty: Uncertainty | None,
              sensor_noise: bool) -> dict[str, Any]:
    d = {
        "format": _FORMAT,
        "grid": grid.as_dict(),
        "seeds": seeds,
        "tunings": [{"name": n, **t.as_dict()} for n, t in tunings],
        # sensor_noise follows from seeds (seeds == 1: noise-free, no draws): not a setting
        "config": {k: v for k, v in dataclasses.asdict(config).items() if k != "sensor_noise"},
        "params": {k: np.asarray(v, np.float64).tolist() for k, v in leaves(params).items()},
        "uncertainty": uncertainty.as_dict() if uncertainty is not None else None,
        "sensor_noise": bool(sensor_noise),
        "chunk": chunk,
        "block": block,
    }
    return json.loads(json.dumps(d))  # tuples -> lists, as read back


def check_out_dir(out_dir: str | os.PathLike) -> pathlib.Path:
    """Create ``out_dir`` if needed and check that files can be written there.

    Raises:
        SweepInputError: naming the folder and the OS's reason.
    """
    try:
        return batching.check_out_dir(out_dir)
    except batching.BatchError as exc:
        raise SweepInputError(str(exc)) from None


def _shapes(plan: batching.Plan, n_tunings: int, n_draws: int):
    """The arrays of chunk i (what a chunk file must hold: anything else is recomputed)."""

    def shapes(i: int) -> dict[str, tuple]:
        r = plan.rows(i)
        return {f: (r,) if f in ("status", "saturated_ms") else (r, n_draws) if f == "draws"
                else (r, n_tunings) for f in Summary._fields}

    return shapes


# ---------------------------------------------------------------------------------------------
# the sweep


def _git_commit() -> str | None:
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], check=False,
                           cwd=pathlib.Path(__file__).parent,
                           capture_output=True, text=True, timeout=5)
        return r.stdout.strip() or None if r.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def _mode_names(codes: np.ndarray) -> np.ndarray:
    names = np.array([m.name for m in sorted(Mode, key=int)])
    return names[codes]


def _table(grid_points: dict[str, np.ndarray], seeds: int, names: Sequence[str], s: Summary,
           draw_columns: Sequence[str] = ()) -> Table:
    n_s, n_t = s.verdict.shape
    n_grid = len(grid_points["alpha_deg"])
    idx = np.arange(n_s)
    seed, p = np.divmod(idx, n_grid)
    rep = functools.partial(np.repeat, repeats=n_t)
    ok = rep(s.status == STATUS_OK)
    blank = np.where(ok, 0, 1).astype(bool)

    def codes(c):
        return np.where(blank, "", _mode_names(c.reshape(-1)))

    cols = {
        "scenario": rep(idx),
        "alpha_deg": rep(grid_points["alpha_deg"][p]),
        "x_imp": rep(grid_points["x_imp"][p]),
        "beta_deg": rep(grid_points["beta_deg"][p]),
        "seed": rep(seed),
        "tuning": np.tile(np.asarray(names, dtype=str), n_s),
        "verdict": codes(s.verdict),
        "inst": codes(s.inst),
        "post": codes(s.post),
        "n_impacts": np.where(blank, -1, s.n_impacts.reshape(-1)).astype(np.int64),
        "first_impact_t": np.where(blank, np.nan, s.first_impact_t.reshape(-1).astype(np.float64)),
        "margin": np.where(blank, np.nan, s.margin.reshape(-1).astype(np.float64)),
        "margin17": np.where(blank, np.nan, s.margin17.reshape(-1).astype(np.float64)),
        "saturated_ms": np.where(blank, np.nan, rep(np.asarray(s.saturated_ms, np.float64))),
        "status": rep(np.asarray(STATUS_NAMES)[s.status]),
    }
    assert tuple(cols) == RESULT_COLUMNS
    if "gamma_deg" in grid_points:  # a grid with the surface rolled out of the plane
        cols["gamma_deg"] = rep(grid_points["gamma_deg"][p])
    for j, c in enumerate(draw_columns):  # model-uncertainty draws: scale_<leaf> / offset_<leaf>
        cols[c] = rep(np.asarray(s.draws[:, j], np.float64))
    return Table(cols)


def sweep(
    tunings: str | Tuning | Sequence[str | Tuning] | Mapping[str, Tuning] = "fig7b",
    grid: str | os.PathLike | Grid = "small",
    seeds: int = 1,
    *,
    config: SimConfig | None = None,
    params: Params | None = None,
    uncertainty: Uncertainty | str | os.PathLike | None = None,
    sensor_noise: bool = True,
    fold_params: bool = False,
    chunk: int | None = None,
    block: int | None = None,
    out_dir: str | os.PathLike | None = None,
    overwrite: bool = False,
    progress: bool = False,
    devices: Sequence[jax.Device] | None = None,
    process_index: int | None = None,
    process_count: int | None = None,
    write_outputs: bool = True,
) -> SweepResult:
    """Simulate every (grid point, seed) scenario once and classify it with every tuning.

    Args:
        tunings: paper tuning names (``jaxmon.TUNING_NAMES``), tuning TOML paths, ``Tuning``
            objects, or a ``{name: Tuning}`` mapping.
        grid: "paper" (7161 points), "small" (99), a grid TOML path (see
            :mod:`jaxmon._src.analysis.grids`) or a :class:`jaxmon._src.analysis.grids.Grid`.
        seeds: number of seeds N >= 1: seed 0 noise-free and nominal, seeds 1 .. N-1 with the
            sensor noise levels of ``params.noise`` (PRNG key = seed) and, with
            ``uncertainty``, their own draw of the model.
        config: the closed loop's static settings (default ``SimConfig()``); its ``dtype``
            (float64 needs ``jax_enable_x64``).
        params: the nominal physical numbers, ``jm.Params`` (default ``jm.default_params``).
        uncertainty: model-uncertainty spec (:func:`jaxmon._src.model.uncertainty.load_uncertainty`:
            ``"default"``, a TOML path, an ``Uncertainty``; None / ``"none"``: no draws).
        sensor_noise: False keeps seeds >= 1 noise-free (model draws only).
        fold_params: bake ``params`` into the compiled program as constants instead of passing
            them as traced inputs (the program before ``jm.Params`` existed: a benchmark
            baseline, ``jaxmon bench``; a changed value then recompiles). Not with
            ``uncertainty``.
        chunk: scenarios per chunk (the unit of resume); clamped to the number of scenarios,
            then rounded up to a multiple of ``block``. The last chunk computes the blocks that
            hold its rows, its last block padded with copies of its last scenario. Default
            ``CHUNK_BLOCKS * block``.
        block: scenarios vmapped together on one device; each device loops over its blocks.
            Results are bit-identical across device counts for the same ``block``. Default
            ``default_block(number of scenarios)`` (8 .. 256).
        out_dir: if given, finished chunks are written there (resumable) and, at the end,
            ``results.csv``, ``expected_vs_beta.csv``, ``fig7.png`` and ``run.json``.
        overwrite: replace an ``out_dir`` that holds a sweep with other settings.
        progress: show a tqdm bar (chunks, scenarios/s, ETA) on stderr.
        devices: devices to shard the scenario axis over, all of them (default: of this
            process's local devices as many as get >= ``jaxmon.runtime.MIN_BLOCKS_PER_DEVICE``
            blocks each, :func:`jaxmon.runtime.sweep_devices`; at least one).
        process_index, process_count: this process's share of the chunks (default
            ``jax.process_index()`` / ``jax.process_count()``, i.e. from ``jax.distributed``);
            with several processes ``out_dir`` must be a folder all of them see.
        write_outputs: write the final CSV / PNG / JSON files (only process 0 does).

    Returns:
        :class:`SweepResult` with one table row per (scenario, tuning), scenario-major in the
        order seed, alpha_deg, x_imp, beta_deg (outermost first), tunings in the given order.

    Raises:
        SweepInputError: bad grid, tunings, seeds, chunk, dtype or output folder, or a sweep
            whose size does not fit in memory (:func:`jaxmon.runtime.check_sweep_memory`).
    """
    t_start = time.perf_counter()
    config = config or SimConfig()
    _check_dtype(config)
    sensor_noise = bool(sensor_noise)
    config = run_config(config, seeds, sensor_noise)
    params = astype(resolve(params, config), config.jdtype)
    try:
        validate(params, n=load_robot(config.robot).n)
        uncertainty = load_uncertainty(uncertainty, params)
    except ValueError as exc:
        raise SweepInputError(str(exc)) from None
    n_draws = len(uncertainty.spreads) if uncertainty is not None else 0
    if fold_params and uncertainty is not None:
        raise SweepInputError("fold_params: the params of an uncertainty sweep are drawn per "
                              "scenario, they cannot be compile-time constants")
    try:
        grid = get_grid(grid)
    except ValueError as exc:
        raise SweepInputError(str(exc)) from None
    if grid.has_gamma and config.robot != "panda":
        raise SweepInputError(
            f"grid {grid.name}: gamma_deg = {list(grid.gamma_deg)}; allowed: [0] with robot "
            f"{config.robot!r} (a surface rolled out of the approach plane needs robot 'panda')")
    named = resolve_tunings(tunings)
    for name, t in named:
        try:
            t.validate(dt=config.dt, n=load_robot(config.robot).n)  # a per-joint e_m: one per joint
        except ValueError as exc:
            raise SweepInputError(f"tuning {name}: {exc}") from None
    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
        raise SweepInputError(
            f"seeds = {seeds!r}; allowed: an integer >= 1 (seed 0 is the noise-free run, "
            "seeds 1 .. N-1 add sensor noise)"
        )
    if block is None:
        block = default_block(len(grid) * int(seeds))
    if chunk is None:
        chunk = CHUNK_BLOCKS * block
    for what, v in (("chunk", chunk), ("block", block)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise SweepInputError(f"{what} = {v!r}; allowed: an integer >= 1")
    block = int(block)
    explicit_devices = devices is not None
    devices = list(devices) if explicit_devices else jax.local_devices()
    n_dev = len(devices)
    n_scen = len(grid) * int(seeds)
    # a chunk larger than the sweep is clamped to the sweep (rounded up to a block): the blocks
    # it drops held padding only. The chunk, and with it the chunk files, do not depend on the
    # devices: a run can resume on another device count
    plan = batching.Plan.make(n_scen, block, chunk)
    chunk = plan.chunk
    try:  # refused before anything is allocated (the grid's points, the chunks, the compile)
        check_sweep_memory(len(grid), int(seeds), len(named), block, chunk,
                           n_dev if explicit_devices
                           else len(sweep_devices(devices, plan.n_blocks)),
                           config.n_steps, np.dtype(config.jdtype).itemsize)
    except ValueError as exc:
        raise SweepInputError(str(exc)) from None
    p_idx = jax.process_index() if process_index is None else int(process_index)
    p_cnt = jax.process_count() if process_count is None else int(process_count)
    if not 0 <= p_idx < p_cnt:
        raise SweepInputError(f"process_index {p_idx} outside 0 .. {p_cnt - 1}")
    if p_cnt > 1 and out_dir is None:
        raise SweepInputError("a sweep over several processes needs a shared out_dir")

    names = tuple(n for n, _ in named)
    seeds = int(seeds)
    points = grid.points()
    n_chunks = plan.n_chunks
    settings = _settings(grid, seeds, named, config, chunk, block, params, uncertainty,
                         sensor_noise)
    out_path = pathlib.Path(out_dir) if out_dir is not None else None
    store = None
    if out_path is not None:
        try:
            store = batching.ChunkStore(out_path, settings, overwrite=overwrite, outputs=_OUTPUTS,
                                        process_index=p_idx, process_count=p_cnt,
                                        name="jaxmon sweep", kind="sweep")
        except batching.BatchError as exc:
            raise SweepInputError(str(exc)) from None

    max_window = max(int(t.m_max) for _, t in named)
    tun_host = stacked_tunings(named, config)
    folded = _Folded(params) if fold_params else None

    def host_block(idx: np.ndarray) -> Scenario:
        """The scenarios of global row indices ``idx`` on the host."""
        return Scenario(**scenario_arrays(points, seeds, idx, config, params, sensor_noise))

    programs = {"traced": 0, "from_cache": 0}  # block programs traced here / from the cache

    def program(dev: jax.Device, example: np.ndarray):
        """The block program on ``dev`` (traced once per device, compiled there)."""
        tun = jax.device_put(tun_host, dev)
        par = None if fold_params else jax.device_put(params, dev)
        example_block = jax.device_put(host_block(example), dev)
        # the traced program from an earlier process where the compilation cache is on (not
        # with the params folded in as constants: the key would not describe them)
        what = None if fold_params else repr((
            "jaxmon.sweep.sweep_block", config, max_window,
            uncertainty.as_dict() if uncertainty is not None else None))
        lowered, hit = lower_cached(
            lambda b, t, p: sweep_block(b, t, p, config=config, max_window=max_window,
                                         uncertainty=uncertainty, folded=folded),
            (example_block, tun, par), what)
        programs["from_cache" if hit else "traced"] += 1
        exe = lowered.compile()
        rest = jax.tree_util.tree_leaves((tun, par))

        def run_block(idx: np.ndarray) -> dict[str, np.ndarray]:
            out = exe(*jax.tree_util.tree_leaves(jax.device_put(host_block(idx), dev)), *rest)
            return {f: np.asarray(x) for f, x in zip(Summary._fields, jax.device_get(out),
                                                     strict=True)}

        return run_block

    done = batching.run_chunks(plan, program, devices, all_devices=explicit_devices, store=store,
                              shapes=_shapes(plan, len(names), n_draws), process_index=p_idx,
                              process_count=p_cnt, progress=progress, desc="sweep",
                              unit="scen")
    n_used, compile_s = done.devices_used, done.compile_s
    summary = Summary(**done.out)
    table = _table(points, seeds, names, summary,
                   uncertainty.columns if uncertainty is not None else ())
    status = summary.status
    dev0 = devices[0]
    info = {
        "scenarios": n_scen,
        "grid": grid.name,
        "grid_shape": list(grid.shape) + ([len(grid.gamma_deg)] if grid.has_gamma else []),
        "tunings": list(names),
        "seeds": seeds,
        "rows": len(table),
        "robot": config.robot,
        "plant_dt": config.plant_dt,
        "dt": config.dt,
        "duration_s": config.duration,
        "dtype": config.dtype,
        "uncertainty": uncertainty.as_dict() if uncertainty is not None else None,
        "sensor_noise": sensor_noise,
        "devices": {"count": n_dev, "used": n_used, "platform": dev0.platform,
                    "kind": dev0.device_kind, "processes": p_cnt,
                    "global": jax.device_count()},
        "chunk": chunk,
        "block": block,
        "chunks": n_chunks,
        "chunks_resumed": done.resumed,
        "chunks_computed": done.computed,
        "chunks_other_processes": n_chunks - done.resumed - done.computed,
        "wall_s": None,
        "compile_s": compile_s,
        "programs": dict(programs),
        "scenarios_per_s": None,
        "jaxmon_version": __version__,
        "git_commit": _git_commit(),
        "counts": {name: int((status == code).sum()) for code, name in enumerate(STATUS_NAMES)},
        "jax_version": jax.__version__,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
    result = SweepResult(table, info, names)
    if out_path is not None and write_outputs and p_idx == 0:
        table.to_csv(out_path / "results.csv")
        evb = result.expected_vs_beta()
        evb.to_csv(out_path / "expected_vs_beta.csv")
        plot_expected_vs_beta(evb, out_path / "fig7.png", title=_title(grid, seeds, config))
    wall = time.perf_counter() - t_start
    info["wall_s"] = wall
    computed = done.computed_rows
    run_s = wall - compile_s
    info["scenarios_per_s"] = computed / run_s if computed and run_s > 0 else None
    if out_path is not None and write_outputs and p_idx == 0:
        write_atomic(out_path / "run.json", (json.dumps(info, indent=1) + "\n").encode())
    return result


def _title(grid: Grid, seeds: int, config: SimConfig) -> str:
    g = grid.name if grid.name in GRID_NAMES else pathlib.Path(grid.name).name
    return (f"grid {g} ({len(grid)} points) x {seeds} seed(s), {config.dtype}, "
            f"plant dt {config.plant_dt:g} s")


def always_expected_band(evb: Table, name: str) -> tuple[float, float] | None:
    """The widest contiguous beta range of tuning ``name`` classified Expected 100 % (or None)."""
    t = evb.where(evb["tuning"] == name)
    best, run = None, []
    for b, p in zip(t["beta_deg"].tolist(), t["expected_percent"].tolist(), strict=True):
        run = run + [b] if p >= 100.0 else []
        if run and (best is None or len(run) > best[2]):
            best = (run[0], run[-1], len(run))
    return None if best is None else (best[0], best[1])
