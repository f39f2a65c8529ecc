"""The stored logs of a tuning run and the thresholds each log needs
(:func:`jaxmon._src.analysis.tune`'s passes).

- :func:`simulate_logs`: every scenario of a grid simulated ONCE, keeping only what Algorithm 1
  reads (:class:`Logs`: r, q, e_vel = qd - qd_d (eq. 14), q_d(t_d), status).
- :func:`compute_needs`: per scenario and for every combination of the structural fields
  (a, m_max, m_c, xi), the smallest thresholds under which Algorithm 1 says Expected
  (:class:`Needs`), in one pass: the impacts detected once (eq. 8-9), eq. (15) once for every
  window length, the envelope (16) per (a, m_max), j*'s window (18) per (m_c, xi); then

  - (10) ``need_zeta = max_{j <= j*} |t_j - t_d|``,
  - (11) ``need_epsilon = max_{j <= j*} ||q(t_j) - q_d||``,
  - (12) ``need_iota = max_{2 <= j <= j*} |t_j - t_{j-1}|``,
  - (17) ``need_e_m = max_{k in j*'s window} max_i max(lb_k,i, -ub_k,i)`` (per joint: no max_i).

- :func:`classify_logs`: Algorithm 1 itself (:func:`jaxmon.run_monitor`) over every stored log,
  for the verification of a found tuning.
- :func:`impacts_detected`: the impacts (eq. 9) detected per stored log (why a log never gets a
  verdict).
- :func:`check_tune_memory`: a run whose logs and thresholds would not fit is refused before
  anything is allocated; :class:`TuneError`, the error of every tuning input (here so that this
  module and :mod:`jaxmon._src.analysis.tune` raise the same one without a circular import).

Why these thresholds make the search exact: :mod:`jaxmon._src.analysis.tune`.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxmon._src.analysis import batching
from jaxmon._src.analysis.grids import Grid, get_grid
from jaxmon._src.analysis.sweep import scenario_arrays
from jaxmon._src.model.params import astype, resolve
from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.model.uncertainty import Uncertainty, load_uncertainty
from jaxmon._src.monitor import algorithm1 as A1
from jaxmon._src.monitor.monitor import MonitorInput, run_monitor
from jaxmon._src.monitor.tuning import Tuning
from jaxmon._src.plant.simulate import STATUS_OK, closed_loop
from jaxmon.runtime import check_memory, tune_memory

#: Scenarios per block of the simulation / feature passes (vmapped together on one device).
BLOCK = 128


class TuneError(ValueError):
    """Bad input to :func:`jaxmon._src.analysis.tune`, or a band that no tuning of the search
    reaches."""


class Logs(NamedTuple):
    """The classification inputs of every simulated scenario of a grid (host NumPy arrays).

    Attributes:
        t: [T] sample times (the same for every scenario).
        r, q, e_vel: [N, T, n] residual, joint positions, e_vel = qd - qd_d (eq. 14).
        q_d: [N, n] desired impact configuration q_d(t_d).
        t_d: () desired impact time; r_b: [n] detection threshold (eq. 9).
        status: [N] simulation status (0 ok, 1 diverged, 2 invalid).
        alpha_deg, x_imp, beta_deg: [N] scenario coordinates; seed: [N].
        grid: the :class:`jaxmon.Grid`; seeds: seeds per grid point; config: the closed loop.
        simulate_s: wall time of the simulation [s].
        uncertainty: the model-uncertainty spec the seeds drew their models from
            (:class:`jaxmon._src.model.uncertainty.Uncertainty`), or None (the nominal model).
        first_seed: the first seed (the logs hold seeds first_seed .. first_seed + seeds - 1).
    """

    t: np.ndarray
    r: np.ndarray
    q: np.ndarray
    e_vel: np.ndarray
    q_d: np.ndarray
    t_d: np.ndarray
    r_b: np.ndarray
    status: np.ndarray
    alpha_deg: np.ndarray
    x_imp: np.ndarray
    beta_deg: np.ndarray
    seed: np.ndarray
    grid: Grid
    seeds: int
    config: SimConfig
    simulate_s: float
    uncertainty: Uncertainty | None = None
    first_seed: int = 0


# ---------------------------------------------------------------------------------------------
# simulate once


def _sim_block(static: tuple, **cols) -> dict[str, jax.Array]:
    config, uncertainty = static if len(static) == 2 else (*static, None)
    if uncertainty is not None:
        params = astype(resolve(None, config), config.jdtype)

    def one(cols):
        sc = Scenario(**cols)
        if uncertainty is None:
            log = closed_loop(sc, config)
        else:  # the seed's own model, drawn as jaxmon sweep --uncertainty draws it
            drawn = uncertainty.apply(params, uncertainty.draw(sc.seed, config.jdtype))
            log = closed_loop(sc, config, drawn)
        return {"t": log.t, "r": log.r, "q": log.q, "e_vel": log.qd - log.qd_d,
                "q_d": log.q_d_impact, "t_d": log.t_d, "r_b": log.r_b, "status": log.status}

    return jax.vmap(one)(cols)


def simulate_logs(grid: str | os.PathLike | Grid = "small", seeds: int = 1, *,
                  config: SimConfig | None = None, block: int = BLOCK,
                  progress: bool = False, uncertainty: Any = None,
                  first_seed: int = 0) -> Logs:
    """Simulate every (grid point, seed) scenario once; keep what classification needs.

    Scenarios are built as in :func:`jaxmon._src.analysis.sweep` (seed 0 noise-free, seeds > 0
    with the config's sensor noise), so the logs are those a sweep classifies.

    Args:
        grid, seeds, config, block, progress: the grid, seeds per grid point, closed loop,
            scenarios per block, progress messages on stderr.
        uncertainty: a model-uncertainty spec (``"default"``, a TOML path, an
            :class:`jaxmon._src.model.uncertainty.Uncertainty`; None / ``"none"``: the nominal
            model): seed s >= 1 simulates its own draw of the model, exactly as
            ``jaxmon sweep --uncertainty`` draws it (seed 0 stays nominal).
        first_seed: simulate seeds first_seed .. first_seed + seeds - 1 (e.g. draws a tuning
            never saw: ``first_seed=seeds`` after tuning on seeds 0 .. seeds - 1).

    Raises:
        TuneError: bad grid, seeds, first seed, uncertainty or dtype.
    """
    config = config or SimConfig()
    if config.dtype != "float64" or not jax.config.jax_enable_x64:
        raise TuneError("tuning needs float64: jax_enable_x64 on and SimConfig(dtype='float64')")
    try:
        grid = get_grid(grid)
    except ValueError as exc:
        raise TuneError(str(exc)) from None
    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
        raise TuneError(f"seeds = {seeds!r}; allowed: an integer >= 1")
    seeds = int(seeds)
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
        raise TuneError(f"block = {block!r}; allowed: an integer >= 1")
    block = int(block)
    if (isinstance(first_seed, bool) or not isinstance(first_seed, (int, np.integer))
            or first_seed < 0):
        raise TuneError(f"first_seed = {first_seed!r}; allowed: an integer >= 0")
    first_seed = int(first_seed)
    unc = load_spec(uncertainty)
    n = len(grid) * seeds
    check_tune_memory(len(grid), seeds, config, block=block)  # before anything is allocated
    t0 = time.perf_counter()
    if progress:
        drawn = "" if unc is None else f" (seeds {first_seed} .. {first_seed + seeds - 1})"
        print(f"jaxmon tune: simulating {n} scenarios once{drawn} ...", file=sys.stderr,
              flush=True)
    n_grid = len(grid)
    idx = np.arange(first_seed * n_grid, first_seed * n_grid + n)  # seed = idx // n_grid
    host = scenario_arrays(grid.points(), seeds, idx, config)
    static = (config,) if unc is None else (config, unc)  # the nominal program unchanged
    # The 7-joint loop's program does not finish under shard_map over two XLA CPU devices (every
    # thread waits on a futex, the CPU idle; the sweep's one-program-per-device dispatch runs
    # it, and so does one device here): until the cause is found it runs on one device.
    devices = jax.local_devices()[:1] if config.robot == "panda" else None
    out = batching.map_blocks(_sim_block, host, n, block, static, devices=devices)
    return Logs(
        t=out["t"][0], r=out["r"], q=out["q"], e_vel=out["e_vel"], q_d=out["q_d"],
        t_d=out["t_d"][0], r_b=out["r_b"][0], status=out["status"].astype(np.int32),
        alpha_deg=host["alpha_deg"].astype(np.float64), x_imp=host["x_imp"].astype(np.float64),
        beta_deg=host["beta_deg"].astype(np.float64), seed=host["seed"].astype(np.int64),
        grid=grid, seeds=seeds, config=config, simulate_s=time.perf_counter() - t0,
        uncertainty=unc, first_seed=first_seed,
    )


def load_spec(uncertainty: Any) -> Uncertainty | None:
    """:func:`jaxmon._src.model.uncertainty.load_uncertainty` of ``uncertainty`` (None,
    ``"none"``, ``"default"``, a TOML path or an Uncertainty), its errors as :class:`TuneError`."""
    try:
        return load_uncertainty(uncertainty)
    except ValueError as exc:
        raise TuneError(str(exc)) from None
    except TypeError:
        raise TuneError(f"uncertainty {uncertainty!r}; allowed: default, none or a TOML "
                        "file") from None


# ---------------------------------------------------------------------------------------------
# classify many times: per-scenario thresholds for many structural fields at once


class Needs(NamedTuple):
    """Per-scenario verdict thresholds (leading axis: scenarios; see the module docstring).

    Attributes:
        need_e_m: [N, Cx, Ca, Cm, Cc] smallest e_m passing (17) (-inf: empty window);
            per joint ``[N, Cx, Ca, Cm, Cc, n]`` (:func:`compute_needs` with ``per_joint``).
        need_zeta, need_epsilon, need_iota: [N, Cx] smallest zeta / epsilon / iota.
        decided: [N, Cx] bool, some impact reached its decision (else YetUnknown).
        bad: [N] bool, non-finite sample or non-ok status: never Expected.
    """

    need_e_m: Any
    need_zeta: Any
    need_epsilon: Any
    need_iota: Any
    decided: Any
    bad: Any


def _needs_one(t, t_d, r_b, r, q, e_vel, q_d, status, A, M, MC, XI, W, per_joint=False):
    """:class:`Needs` of one scenario for every (xi, a, m_max, m_c): Algorithm 1's exact reading
    (:mod:`jaxmon._src.monitor.algorithm1`, as :mod:`jaxmon._src.analysis.margin` reads it at
    temperature 0), with eq. (15) taken once for every window length; ``per_joint``: need_e_m per
    joint."""
    d = A1.detect_log(t, r, r_b)  # eq. (8)-(9)
    k, dt = d.k, d.dt
    tj = t[jnp.maximum(d.kj, 0)]

    # eq. (15) for every window length at once, then each m_max's windows by index
    mins, maxs = A1.window_bounds_by_age(e_vel, W)  # [W, T, n]

    def window_minmax(m_max):
        L = A1.oldest_age(A1.window_length(d, m_max), k, W)
        return mins[L, k], maxs[L, k]

    xmin, xmax = jax.vmap(window_minmax)(M)  # [Cm, T, n]
    fresh = (k == 0) | d.det

    def need(lb, ub):  # [n]: (17) holds on joint i iff e_m,i >= need_i
        g = A1.need17(lb, ub)
        return g if per_joint else jnp.max(g)

    def env(a, xmn, xmx):  # eq. (16), kept per step as need17
        w, adt = A1.decay_weights(a, dt)
        return A1.envelope_log(e_vel, xmn, xmx, fresh, w, adt, emit=need)

    g = jax.vmap(lambda a: jax.vmap(lambda mn, mx: env(a, mn, mx))(xmin, xmax))(A)
    # g: [Ca, Cm, T] = max_i max(lb, -ub): (17) holds at k iff e_m >= g_k; per joint
    # [Ca, Cm, T, n], (17) holds at k iff e_m,i >= g_k,i for every i

    dev10 = A1.dev10(t, t_d)
    dev11 = A1.dev11(q, q_d)
    dev12 = A1.dev12(t, t[jnp.maximum(d.kj_prev, 0)])
    has12 = d.det & (d.kj_prev >= 0)

    def per_xi(xi):
        dec = A1.last_decided(t, d, xi)

        def per_mc(m_c):
            win = dec.win & A1.holds18(t, tj, m_c, dt)  # eq. (18)
            if per_joint:
                return jnp.max(jnp.where(win[:, None], g, -jnp.inf), axis=-2)  # [Ca, Cm, n]
            return jnp.max(jnp.where(win, g, -jnp.inf), axis=-1)  # [Ca, Cm]

        ne = jnp.moveaxis(lax.map(per_mc, MC), 0, 2)  # [Ca, Cm, Cc(, n)]; lax.map: small memory
        return (ne, *A1.instant_needs(dec, has12, dev10, dev11, dev12), dec.decided)

    ne, nz, neps, nio, dec = lax.map(per_xi, XI)
    finite = (jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(e_vel))
              & jnp.all(jnp.isfinite(t)))
    bad = ~finite | (status != STATUS_OK)  # a dt < 1 is checked before (tune's _values)
    return Needs(ne, nz, neps, nio, dec, bad)


def _needs_block(static: tuple, **b) -> Needs:
    W, t, t_d, r_b, A, M, MC, XI, per_joint = static
    t, t_d, r_b = jnp.asarray(np.asarray(t)), jnp.asarray(t_d), jnp.asarray(np.asarray(r_b))
    A, XI = jnp.asarray(np.asarray(A, float)), jnp.asarray(np.asarray(XI, float))
    M, MC = jnp.asarray(np.asarray(M, np.int32)), jnp.asarray(np.asarray(MC, np.int32))
    f = functools.partial(_needs_one, t, t_d, r_b, A=A, M=M, MC=MC, XI=XI, W=W,
                          per_joint=per_joint)
    return jax.vmap(lambda r, q, e, qd, s: f(r, q, e, qd, s))(
        b["r"], b["q"], b["e_vel"], b["q_d"], b["status"])


def _freeze(x: np.ndarray) -> tuple:
    return tuple(np.asarray(x).tolist())


def compute_needs(logs: Logs, a: Sequence[float], m_max: Sequence[int], m_c: Sequence[int],
                  xi: Sequence[float], *, block: int = BLOCK, per_joint: bool = False) -> Needs:
    """Per-scenario thresholds for every combination of the structural fields (one pass).

    Args:
        logs: from :func:`simulate_logs`.
        a, m_max, m_c, xi: the values to combine (axes Ca, Cm, Cc, Cx of :class:`Needs`).
        per_joint: need_e_m per joint (a last axis n).

    Returns:
        :class:`Needs` as host arrays.
    """
    W = int(max(m_max)) + 1
    static = (W, _freeze(logs.t), float(logs.t_d), _freeze(logs.r_b),
              tuple(float(v) for v in a), tuple(int(v) for v in m_max),
              tuple(int(v) for v in m_c), tuple(float(v) for v in xi), bool(per_joint))
    arrays = {"r": logs.r, "q": logs.q, "e_vel": logs.e_vel, "q_d": logs.q_d,
              "status": logs.status}
    out = batching.map_blocks(_needs_block, arrays, len(logs.status), block, static)
    return Needs(*out)


def _cls_block(static: tuple, **b) -> dict[str, jax.Array]:
    tunings, t, t_d, r_b, mw = static
    tu = Tuning(**{f: jnp.asarray(np.asarray(v)) for f, v in zip(
        ("m_max", "m_c", "a", "epsilon", "zeta", "xi", "e_m", "iota"), tunings, strict=True)})
    t = jnp.asarray(np.asarray(t))

    def one(tu1, r, q, e, qd):
        o = run_monitor(tu1, MonitorInput(t, r, q, e, jnp.zeros_like(e), jnp.asarray(t_d), qd,
                                          jnp.asarray(np.asarray(r_b))), max_window=mw)
        return o.verdict

    return {"verdict": jax.vmap(lambda r, q, e, qd: jax.vmap(
        lambda tu1: one(tu1, r, q, e, qd))(tu))(b["r"], b["q"], b["e_vel"], b["q_d"])}


def classify_logs(tunings: Tuning | Sequence[Tuning], logs: Logs, *,
                  block: int = BLOCK) -> np.ndarray:
    """Algorithm 1 (:func:`jaxmon.run_monitor`) over every stored log with each tuning.

    Returns:
        [N, len(tunings)] int32 :class:`jaxmon.Mode` verdict codes (non-ok scenarios included;
        mask them with ``logs.status``).
    """
    single = isinstance(tunings, Tuning)
    ts = [tunings] if single else list(tunings)
    n = logs.r.shape[-1]
    for t in ts:
        t.validate(dt=np.diff(logs.t), n=n)
    per_joint = any(t.per_joint_e_m for t in ts)

    def value(t, f):  # hashable (static); a scalar e_m repeated per joint if any is per joint
        v = t.as_dict()[f]
        if f == "e_m" and per_joint:
            return tuple(np.broadcast_to(np.asarray(v, float), (n,)).tolist())
        return v

    cols = tuple(tuple(value(t, f) for t in ts)
                 for f in ("m_max", "m_c", "a", "epsilon", "zeta", "xi", "e_m", "iota"))
    mw = max(int(t.m_max) for t in ts)
    static = (cols, _freeze(logs.t), float(logs.t_d), _freeze(logs.r_b), mw)
    arrays = {"r": logs.r, "q": logs.q, "e_vel": logs.e_vel, "q_d": logs.q_d}
    out = batching.map_blocks(_cls_block, arrays, len(logs.status), block, static)
    return out["verdict"].astype(np.int32)


def _impacts_block(static: tuple, **b) -> dict[str, jax.Array]:
    t, r_b = (jnp.asarray(np.asarray(x)) for x in static)
    return {"n": jax.vmap(lambda r: jnp.sum(A1.detect_log(t, r, r_b).det))(b["r"])}


def impacts_detected(logs: Logs, rows: np.ndarray | None = None, *,
                     block: int = BLOCK) -> np.ndarray:
    """[len(rows)] impacts detected (eq. 8-9) in each stored log of ``rows`` (default: all):
    a log with none can never be classified Expected, whatever the tuning."""
    rows = np.arange(len(logs.status)) if rows is None else np.asarray(rows, int)
    if len(rows) == 0:
        return np.zeros(0, np.int64)
    out = batching.map_blocks(_impacts_block, {"r": logs.r[rows]}, len(rows), block,
                              (_freeze(logs.t), _freeze(logs.r_b)))
    return out["n"].astype(np.int64)


# ---------------------------------------------------------------------------------------------
# memory: a request refused before anything is allocated


def check_tune_memory(n_points: int, seeds: int, config: SimConfig, *, block: int = BLOCK,
                      search: Sequence[int] = (0, 0, 0, 0), window: int = 0,
                      per_joint: bool = False, n_devices: int | None = None,
                      held_out: int = 0) -> None:
    """Refuse a tuning run whose estimated peak memory (:func:`jaxmon.runtime.tune_memory`:
    the whole logs of ``n_points`` x ``seeds`` scenarios and the thresholds of every candidate)
    exceeds the available memory.

    Args:
        search: the number of search values of (a, m_max, m_c, xi); zeros: the simulation alone.
        window: the largest m_max + 1.
        n_devices: devices the blocks are sharded over (default: the local ones).
        held_out: seeds per grid point of a second set of logs held beside the first (the
            fresh draws a robust tuning is checked on): their logs count too.

    Raises:
        TuneError: one line with the request's size and what is allowed.
    """
    n_dev = len(jax.local_devices()) if n_devices is None else int(n_devices)
    n_joints = int(np.shape(resolve(None, config).world.robot.K)[0])
    n = int(n_points) * int(seeds)
    n_a, n_m, n_c, n_x = (int(v) for v in search)
    itemsize = np.dtype(config.jdtype).itemsize
    need = tune_memory(n, config.n_steps, n_joints, block, n_dev, n_a, n_m, n_c, n_x, window,
                       per_joint, itemsize)
    n_held = int(n_points) * int(held_out)
    if n_held:  # the held-out logs beside: what a simulation of them adds to an empty one
        need += (tune_memory(n_held, config.n_steps, n_joints, block, n_dev, itemsize=itemsize)
                 - tune_memory(0, config.n_steps, n_joints, block, n_dev, itemsize=itemsize))
    n_cand = n_a * n_m * n_c * n_x
    size = (f"{n_points} grid points x {seeds} seed(s) = {n} scenarios x {config.n_steps} steps"
            + (f" (and {n_held} held-out scenarios)" if n_held else "")
            + (f", {n_a} x {n_m} x {n_c} x {n_x} (a, m_max, m_c, xi) = {n_cand} candidates"
               + (" per joint" if per_joint else "") if n_cand else "")
            + f", block {block} on {n_dev} device(s)")
    try:
        check_memory(need, "the tuning run", size,
                     "fewer grid points or seeds, fewer search values, a shorter --duration")
    except ValueError as exc:
        raise TuneError(str(exc)) from None
