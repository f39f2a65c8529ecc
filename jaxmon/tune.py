"""Batch tuning of the classifier's thresholds to a wanted sensitivity band (issue 6).

The paper tunes Algorithm 1 by hand ("there is no systematic approach to tune the classifier").
:func:`tune` finds a tuning under which a scenario grid is 100 % Expected for |beta| <= band and
0 % Expected as close beyond it as the simulator allows, by simulating every scenario ONCE and
classifying the stored logs many times.

Why this is exact for e_m, epsilon, zeta and iota. Fix the "structural" fields
(a, m_max, m_c, xi). The detected impacts (eq. 9) do not depend on the tuning, the envelope
(15)-(16) depends on (a, m_max) only, the deciding impact j* and its window (18) on (m_c, xi)
only. Algorithm 1 then says Expected iff the last decided impact j* exists and

- (10) ``zeta >= need_zeta = max_{j <= j*} |t_j - t_d|``,
- (11) ``epsilon >= need_epsilon = max_{j <= j*} ||q(t_j) - q_d||``,
- (12) ``iota >= need_iota = max_{2 <= j <= j*} |t_j - t_{j-1}|``,
- (17) ``e_m >= need_e_m = max_{k in j*'s window} max_i max(lb_k,i, -ub_k,i)``

(``lb - e_m <= 0`` iff ``lb <= e_m`` exactly in IEEE arithmetic, likewise ``0 <= ub + e_m``),
the per-scenario thresholds of :class:`jaxmon.margin.MarginParts` (``need_*``), here computed for
many structural fields at once. Each verdict is monotone in the four thresholds, so for a band
the SMALLEST thresholds that make every in-band scenario Expected (the maxima of ``need_*`` over
the band) give the smallest set of Expected scenarios outside the band that any choice of those
four can give (set inclusion): nothing else can be sharper for that (a, m_max, m_c, xi). The
structural fields are grid-searched over a small set of values (one envelope pass per
(a, m_max) covers every m_c and xi), and the best candidate is the one whose curve reaches 0 %
Expected soonest beyond the band on both sides (fewest grid betas beyond the band before the
first 0 % one, summed over the two sides; then fewest Expected scenarios outside the band).
The result is verified by classifying every stored log with the found tuning
(:func:`jaxmon.run_monitor`), which must give exactly the predicted verdicts.

Per-joint e_m (``per_joint_e_m=True``, ``jaxmon tune --per-joint-e-m``): (17) holds at k iff
``e_m,i >= max(lb_k,i, -ub_k,i)`` for EVERY joint i, so the verdict is monotone in each e_m,i
and the same argument gives one threshold per joint, ``need_e_m,i`` = the maximum over j*'s
window of ``max(lb_k,i, -ub_k,i)``; e_m,i = its in-band maximum. The per-joint Expected set is
then contained in the scalar one of the same (a, m_max, m_c, xi) (whose e_m is the largest of
the e_m,i), so the curve can only get sharper; the search and score are otherwise unchanged.

Thresholds are set a hair above the in-band maxima (relative 1e-9, absolute 1e-12; zeta,
epsilon, iota at least 1e-9 as Tuning requires them > 0), so that last-bit differences between
the feature pass and the classifier, or between two compilations of the simulation, cannot
flip an in-band scenario.

Memory: only the classification inputs are kept per scenario (r, q, e_vel = qd - qd_d at 1 kHz,
q_d(t_d), status): 9 floats per sample, ~0.3 GB in float64 for the paper grid. A request whose
logs and thresholds would not fit (:func:`jaxmon.runtime.tune_memory`) is refused before anything
is allocated (:func:`check_tune_memory`). The passes are :func:`jaxmon.batching.map_blocks`'s.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import math
import os
import pathlib
import sys
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxmon import algorithm1 as A1
from jaxmon import batching
from jaxmon.grids import GRID_NAMES, Grid, get_grid
from jaxmon.results import Table, expected_vs_beta, plot_expected_vs_beta, write_atomic
from jaxmon.scenario import Scenario, SimConfig
from jaxmon.simulate import STATUS_NAMES, STATUS_OK, _simulate
from jaxmon.tuning import Tuning

#: Default search values of the structural fields (the base tuning's own values are added).
DEFAULT_A = (1.0, 5.0, 10.0, 18.0, 30.0, 50.0, 100.0, 200.0, 400.0, 800.0)
DEFAULT_M_MAX = (1, 3, 5, 10, 15, 20, 30)
DEFAULT_M_C = (0, 2, 5, 10, 15, 20, 30, 40, 60, 80)
#: Default xi values (the base's xi is added); xi and m_c cost almost nothing (masks over one
#: envelope pass per (a, m_max)).
DEFAULT_XI = (0.05, 0.075, 0.1, 0.15, 0.2)
#: Relative / absolute pad of the thresholds above the in-band maxima, and the floor of zeta,
#: epsilon, iota (which must be > 0).
PAD_REL, PAD_ABS, FLOOR = 1e-9, 1e-12, 1e-9
#: Scenarios per block of the simulation / feature passes (vmapped together on one device).
BLOCK = 128
_YET, _EXP = 0, 1
_NEEDS_CACHE: dict[str, Any] = {}  # the last threshold pass (tune() over the same logs)


class TuneError(ValueError):
    """Bad input to :func:`tune`, or a band that no tuning of the search reaches."""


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


# ---------------------------------------------------------------------------------------------
# simulate once


def _sim_block(static: tuple, **cols) -> dict[str, jax.Array]:
    (config,) = static

    def one(cols):
        sc = Scenario(**cols)
        log = _simulate(sc, config)
        return {"t": log.t, "r": log.r, "q": log.q, "e_vel": log.qd - log.qd_d,
                "q_d": log.q_d_impact, "t_d": log.t_d, "r_b": log.r_b, "status": log.status}

    return jax.vmap(one)(cols)


def simulate_logs(grid: str | os.PathLike | Grid = "small", seeds: int = 1, *,
                  config: SimConfig | None = None, block: int = BLOCK,
                  progress: bool = False) -> Logs:
    """Simulate every (grid point, seed) scenario once; keep what classification needs.

    Scenarios are built as in :func:`jaxmon.sweep` (seed 0 noise-free, seeds > 0 with the
    config's sensor noise), so the logs are those a sweep classifies.

    Raises:
        TuneError: bad grid, seeds or dtype.
    """
    from jaxmon.sweep import _scenario_arrays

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
    n = len(grid) * seeds
    check_tune_memory(len(grid), seeds, config, block=block)  # before anything is allocated
    t0 = time.perf_counter()
    if progress:
        print(f"jaxmon tune: simulating {n} scenarios once ...", file=sys.stderr, flush=True)
    host = _scenario_arrays(grid.points(), seeds, np.arange(n), config)
    out = batching.map_blocks(_sim_block, host, n, block, (config,))
    return Logs(
        t=out["t"][0], r=out["r"], q=out["q"], e_vel=out["e_vel"], q_d=out["q_d"],
        t_d=out["t_d"][0], r_b=out["r_b"][0], status=out["status"].astype(np.int32),
        alpha_deg=host["alpha_deg"].astype(np.float64), x_imp=host["x_imp"].astype(np.float64),
        beta_deg=host["beta_deg"].astype(np.float64), seed=host["seed"].astype(np.int64),
        grid=grid, seeds=seeds, config=config, simulate_s=time.perf_counter() - t0,
    )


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
    (:mod:`jaxmon.algorithm1`, as :mod:`jaxmon.margin` reads it at temperature 0), with eq. (15)
    taken once for every window length; ``per_joint``: need_e_m per joint."""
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
    from jaxmon.monitor import run_monitor

    tunings, t, t_d, r_b, mw = static
    tu = Tuning(**{f: jnp.asarray(np.asarray(v)) for f, v in zip(
        ("m_max", "m_c", "a", "epsilon", "zeta", "xi", "e_m", "iota"), tunings, strict=True)})
    t = jnp.asarray(np.asarray(t))

    def one(tu1, r, q, e, qd):
        o = run_monitor(tu1, t, r, q, e, jnp.zeros_like(e), jnp.asarray(t_d), qd,
                        jnp.asarray(np.asarray(r_b)), max_window=mw)
        return o.verdict

    return {"verdict": jax.vmap(lambda r, q, e, qd: jax.vmap(
        lambda tu1: one(tu1, r, q, e, qd))(tu))(b["r"], b["q"], b["e_vel"], b["q_d"])}


def classify_logs(tunings: Tuning | Sequence[Tuning], logs: Logs, *, block: int = BLOCK) -> np.ndarray:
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


# ---------------------------------------------------------------------------------------------
# curves and their figures of merit


def curve(expected: np.ndarray, logs: Logs) -> Table:
    """Expected percentage per beta (ok scenarios only), as :func:`jaxmon.results.expected_vs_beta`."""
    ok = logs.status == STATUS_OK
    table = Table({
        "tuning": np.full(len(ok), "t"),
        "beta_deg": logs.beta_deg,
        "status": np.asarray(STATUS_NAMES)[logs.status],
        "verdict": np.where(ok, np.where(expected, "Expected", "Unexpected"), ""),
    })
    return expected_vs_beta(table, ["t"])


def band_stats(beta: np.ndarray, pct: np.ndarray, band: float | tuple[float, float]) -> dict[str, Any]:
    """Figures of merit of an expected-vs-beta curve for a band.

    Args:
        beta, pct: the curve (expected percentage per beta; NaN where no scenario is ok).
        band: B (the band |beta| <= B) or an interval (lo, hi) of beta [deg].

    Returns:
        dict with ``in_band_ok`` (100 % at every beta of the band), ``always_expected``
        ([lo, hi], the contiguous 100 % run around the band, or None), and per side ``neg`` /
        ``pos`` (betas below / above the band): ``first_zero_beta`` (the first beta beyond the
        band at 0 %, None if never), ``ambiguous_betas`` (betas beyond the always-expected
        range, before the first 0 %), ``strip_width_deg`` (their number x the beta step; 0 = a
        sharp edge), ``spill`` (grid betas beyond the band before the first 0 % one; their
        number + 1 if never 0 %).
    """
    beta = np.asarray(beta, float)
    pct = np.asarray(pct, float)
    lo_b, hi_b = (-float(band), float(band)) if np.ndim(band) == 0 else map(float, band)
    tol = 1e-9 * max(1.0, abs(lo_b), abs(hi_b))
    inside = (beta >= lo_b - tol) & (beta <= hi_b + tol)
    valid = ~np.isnan(pct)
    in_ok = bool(np.all(pct[inside & valid] >= 100.0)) and bool(np.any(inside & valid))
    ub = np.unique(beta)
    step = float(np.min(np.diff(ub))) if len(ub) > 1 else 1.0
    out: dict[str, Any] = {"in_band_ok": in_ok}
    lo = hi = None
    if in_ok:
        order = np.argsort(beta)
        b, p = beta[order], pct[order]
        full = (p >= 100.0) | np.isnan(p)
        ins = np.flatnonzero((b >= lo_b - tol) & (b <= hi_b + tol))
        i0, i1 = int(ins[0]), int(ins[-1])
        while i0 > 0 and full[i0 - 1]:
            i0 -= 1
        while i1 < len(b) - 1 and full[i1 + 1]:
            i1 += 1
        lo, hi = float(b[i0]), float(b[i1])
    out["always_expected"] = None if lo is None else [lo, hi]
    for side, sel in (("neg", beta < lo_b - tol), ("pos", beta > hi_b + tol)):
        order = np.argsort(np.abs(beta[sel] - (lo_b if side == "neg" else hi_b)))
        b, p = beta[sel][order], pct[sel][order]
        zero = np.flatnonzero(p == 0.0)
        first = int(zero[0]) if len(zero) else None
        lim = lo if side == "neg" else hi
        if lim is None:
            amb = []
        else:
            before = b[: first if first is not None else len(b)]
            amb = [float(x) for x in before if (x < lim if side == "neg" else x > lim)]
        out[side] = {
            "first_zero_beta": None if first is None else float(b[first]),
            "ambiguous_betas": amb,
            "strip_width_deg": len(amb) * step,
            "spill": first if first is not None else len(b) + 1,
            "betas_beyond_band": len(b),
        }
    return out


def widest_full_run(beta: np.ndarray, pct: np.ndarray) -> tuple[float, float] | None:
    """The widest contiguous beta range at 100 % Expected (None if there is none)."""
    order = np.argsort(beta)
    b, p = np.asarray(beta, float)[order], np.asarray(pct, float)[order]
    best, start = None, None
    for i in range(len(b) + 1):
        if i < len(b) and p[i] >= 100.0:
            start = i if start is None else start
        elif start is not None:
            if best is None or i - start > best[1] - best[0] + 1:
                best = (start, i - 1)
            start = None
    return None if best is None else (float(b[best[0]]), float(b[best[1]]))


# ---------------------------------------------------------------------------------------------
# memory: a request refused before anything is allocated


def check_tune_memory(n_points: int, seeds: int, config: SimConfig, *, block: int = BLOCK,
                      search: Sequence[int] = (0, 0, 0, 0), window: int = 0,
                      per_joint: bool = False, n_devices: int | None = None) -> None:
    """Refuse a tuning run whose estimated peak memory (:func:`jaxmon.runtime.tune_memory`:
    the whole logs of ``n_points`` x ``seeds`` scenarios and the thresholds of every candidate)
    exceeds the available memory.

    Args:
        search: the number of search values of (a, m_max, m_c, xi); zeros: the simulation alone.
        window: the largest m_max + 1.
        n_devices: devices the blocks are sharded over (default: the local ones).

    Raises:
        TuneError: one line with the request's size and what is allowed.
    """
    from jaxmon.params import resolve
    from jaxmon.runtime import check_memory, tune_memory

    n_dev = len(jax.local_devices()) if n_devices is None else int(n_devices)
    n_joints = int(np.shape(resolve(None, config).world.robot.K)[0])
    n = int(n_points) * int(seeds)
    n_a, n_m, n_c, n_x = (int(v) for v in search)
    need = tune_memory(n, config.n_steps, n_joints, block, n_dev, n_a, n_m, n_c, n_x, window,
                       per_joint, np.dtype(config.jdtype).itemsize)
    n_cand = n_a * n_m * n_c * n_x
    size = (f"{n_points} grid points x {seeds} seed(s) = {n} scenarios x {config.n_steps} steps"
            + (f", {n_a} x {n_m} x {n_c} x {n_x} (a, m_max, m_c, xi) = {n_cand} candidates"
               + (" per joint" if per_joint else "") if n_cand else "")
            + f", block {block} on {n_dev} device(s)")
    try:
        check_memory(need, "the tuning run", size,
                     "fewer grid points or seeds, fewer search values, a shorter --duration")
    except ValueError as exc:
        raise TuneError(str(exc)) from None


def _n_values(values: Any, default: Sequence, extra: Any) -> tuple[int, float]:
    """(how many distinct search values, the largest) of ``values`` (None: ``default``) and the
    base's ``extra``, before they are checked (the count of unreadable values: an upper bound)."""
    try:
        vals = list(default if values is None else values) + [np.asarray(extra).item()]
    except TypeError:  # not a sequence: refused by tune's own check of the values
        return 1, 0.0
    try:
        f = [float(v) for v in vals]
    except (TypeError, ValueError):
        return len(vals), 0.0
    top = max(f)
    return len(set(f)), top if math.isfinite(top) else 0.0


def _check_request(grid: Grid, seeds: Any, config: SimConfig, base_t: Tuning, a: Any,
                   m_max: Any, m_c: Any, xi: Any, per_joint: bool) -> None:
    """:func:`check_tune_memory` of a whole :func:`tune` run before it simulates (bad seeds are
    left to :func:`simulate_logs`'s message)."""
    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
        return
    n_a, _ = _n_values(a, DEFAULT_A, base_t.a)
    n_m, top = _n_values(m_max, DEFAULT_M_MAX, base_t.m_max)
    n_c, _ = _n_values(m_c, DEFAULT_M_C, base_t.m_c)
    n_x, _ = _n_values(xi, DEFAULT_XI, base_t.xi)
    window = int(min(max(top, 1.0), 200.0)) + 1  # m_max is refused beyond 1 .. 200
    check_tune_memory(len(grid), int(seeds), config, search=(n_a, n_m, n_c, n_x),
                      window=window, per_joint=bool(per_joint))


# ---------------------------------------------------------------------------------------------
# the search


@dataclasses.dataclass
class TuneResult:
    """What :func:`tune` returns.

    Attributes:
        tuning: the found :class:`jaxmon.Tuning`.
        band: the requested band [deg].
        evb: its expected-vs-beta table (columns of :data:`jaxmon.results.EVB_COLUMNS`),
            from re-classifying every stored log with ``tuning``.
        stats: :func:`band_stats` of that curve.
        report: everything ``tune.json`` holds (band, tuning, stats, search record, timings).
    """

    tuning: Tuning
    band: float
    evb: Table
    stats: dict[str, Any]
    report: dict[str, Any]


def _pad(x: float, floor: float = 0.0) -> float:
    if not math.isfinite(x):
        return floor
    return max(floor, x + max(PAD_REL * abs(x), PAD_ABS))


def check_band(band: Any, grid: Grid) -> float:
    """``band`` as a float after checking it against the grid.

    Raises:
        TuneError: non-numeric, NaN, negative, beyond the grid's |beta| range, or no grid beta
            inside it.
    """
    try:
        if isinstance(band, bool):
            raise TypeError
        b = float(band)
    except (TypeError, ValueError):
        raise TuneError(f"band {band!r}: must be a number of degrees >= 0") from None
    if not math.isfinite(b) or b < 0:
        raise TuneError(f"band {band!r}: must be a finite number of degrees >= 0")
    betas = np.asarray(grid.beta_deg)
    top = float(np.max(np.abs(betas)))
    if b > top:
        raise TuneError(
            f"band {b:g} deg cannot be reached on grid {_gname(grid)}: its |beta| goes up to "
            f"{top:g} deg only (allowed: 0 .. {top:g})"
        )
    if not np.any(np.abs(betas) <= b * (1 + 1e-9)):
        raise TuneError(f"band {b:g} deg holds no beta of grid {_gname(grid)} "
                        f"(betas {', '.join(f'{x:g}' for x in betas)})")
    return b


def _gname(grid: Grid) -> str:
    return grid.name if grid.name in GRID_NAMES else pathlib.Path(grid.name).name


def _resolve_base(base: str | os.PathLike | Tuning) -> tuple[str, Tuning]:
    from jaxmon.sweep import SweepInputError, resolve_tunings

    try:
        ((name, t),) = resolve_tunings([base] if not isinstance(base, Tuning) else {"base": base})
    except SweepInputError as exc:
        raise TuneError(str(exc)) from None
    return name, t


def tune(
    band: float,
    grid: str | os.PathLike | Grid = "paper",
    seeds: int = 1,
    *,
    config: SimConfig | None = None,
    base: str | os.PathLike | Tuning = "fig7b",
    a: Sequence[float] | None = None,
    m_max: Sequence[int] | None = None,
    m_c: Sequence[int] | None = None,
    xi: Sequence[float] | None = None,
    logs: Logs | None = None,
    progress: bool = False,
    per_joint_e_m: bool = False,
) -> TuneResult:
    """Find a tuning that is 100 % Expected for |beta| <= ``band`` and 0 % as soon as possible beyond.

    Simulates the grid once (or uses ``logs``), computes every scenario's exact thresholds of
    e_m, epsilon, zeta, iota for each combination of the structural fields (a, m_max, m_c, xi),
    sets the four thresholds to their in-band maxima and keeps the best combination (see the
    module docstring); then re-classifies every log with the found tuning.

    Args:
        band: B [deg] >= 0; the band is |beta| <= B.
        grid: "paper", "small", a grid TOML path or a :class:`jaxmon.Grid`.
        seeds: seeds per grid point (as :func:`jaxmon.sweep`).
        config: closed-loop settings (float64).
        base: a paper tuning name, a TOML path or a Tuning: its a, m_max, m_c, xi join the
            search values.
        a, m_max, m_c, xi: search values (defaults :data:`DEFAULT_A`, :data:`DEFAULT_M_MAX`,
            :data:`DEFAULT_M_C`, :data:`DEFAULT_XI`; the base's values are always added).
        logs: stored logs from :func:`simulate_logs` (the grid / seeds / config arguments are
            then taken from them), e.g. to tune several bands with one simulation.
        progress: print progress to stderr.
        per_joint_e_m: find one e_m per joint (``[n]``, each the in-band maximum of that
            joint's threshold) instead of one for every joint (see the module docstring).

    Returns:
        :class:`TuneResult`.

    Raises:
        TuneError: bad band / grid / search values, or no candidate of the search reaches 100 %
            Expected over the band (e.g. an in-band scenario that never reaches a verdict).
    """
    base_name, base_t = _resolve_base(base)
    if logs is None:
        config = config or SimConfig()
        try:
            g = get_grid(grid)
        except ValueError as exc:
            raise TuneError(str(exc)) from None
        band = check_band(band, g)
        # the whole run (logs and thresholds) refused before anything is allocated
        _check_request(g, seeds, config, base_t, a, m_max, m_c, xi, per_joint_e_m)
        logs = simulate_logs(g, seeds, config=config, progress=progress)
    else:
        band = check_band(band, logs.grid)
    dtmax = float(np.max(np.diff(logs.t)))
    A = _values("a", a if a is not None else DEFAULT_A, float, base_t.a,
                lambda v: 0 < v and v * dtmax < 1, f"0 < a < {1 / dtmax:g} (a dt < 1)")
    M = _values("m_max", m_max if m_max is not None else DEFAULT_M_MAX, int, base_t.m_max,
                lambda v: 1 <= v <= 200, "integers 1 .. 200")
    MC = _values("m_c", m_c if m_c is not None else DEFAULT_M_C, int, base_t.m_c,
                 lambda v: 0 <= v, "integers >= 0")
    XI = _values("xi", xi if xi is not None else DEFAULT_XI, float, base_t.xi,
                 lambda v: v > 0, "numbers > 0 [s]")

    t0 = time.perf_counter()
    if progress:
        n_c = len(A) * len(M) * len(MC) * len(XI)
        print(f"jaxmon tune: thresholds of {len(logs.status)} scenarios x {n_c} candidates ...",
              file=sys.stderr, flush=True)
    per_joint = bool(per_joint_e_m)
    key = (id(logs), tuple(A), tuple(M), tuple(MC), tuple(XI), per_joint)
    if _NEEDS_CACHE.get("key") == key:  # several bands over the same logs: one pass
        needs = _NEEDS_CACHE["needs"]
    else:
        check_tune_memory(len(logs.grid), logs.seeds, logs.config,
                          search=(len(A), len(M), len(MC), len(XI)), window=max(M) + 1,
                          per_joint=per_joint)
        needs = compute_needs(logs, A, M, MC, XI, per_joint=per_joint)
        _NEEDS_CACHE.update(key=key, needs=needs, logs=logs)  # logs held: id stays unique
    needs_s = time.perf_counter() - t0

    ok = logs.status == STATUS_OK
    beta = logs.beta_deg
    tol = 1e-9 * max(1.0, band)
    inb = ok & (np.abs(beta) <= band + tol)
    if not np.any(inb):
        raise TuneError(f"band {band:g} deg: no scenario inside it simulated cleanly")
    betas = np.unique(beta)
    record = []
    best = None
    for ix, ia, im, ic in itertools.product(range(len(XI)), range(len(A)), range(len(M)),
                                           range(len(MC))):
        ne = needs.need_e_m[:, ix, ia, im, ic]  # [N] or [N, n] (per joint)
        nz, neps, nio = (x[:, ix] for x in (needs.need_zeta, needs.need_epsilon, needs.need_iota))
        can = needs.decided[:, ix] & ~needs.bad
        cand = {"a": A[ia], "m_max": M[im], "m_c": MC[ic], "xi": XI[ix]}
        n_never = int(np.sum(inb & ~can))
        if n_never:
            record.append({**cand, "feasible": False, "in_band_never_decided": n_never})
            continue
        thr = {
            "e_m": ([_pad(float(x), 0.0) for x in np.max(ne[inb], axis=0)] if per_joint
                    else _pad(float(np.max(ne[inb])), 0.0)),
            "epsilon": _pad(float(np.max(neps[inb])), FLOOR),
            "zeta": _pad(float(np.max(nz[inb])), FLOOR),
            "iota": _pad(float(np.max(nio[inb])), FLOOR),
        }
        ok17 = np.all(ne <= np.asarray(thr["e_m"]), axis=-1) if per_joint else ne <= thr["e_m"]
        exp = (can & ok & ok17 & (neps <= thr["epsilon"]) & (nz <= thr["zeta"])
               & (nio <= thr["iota"]))
        pct = _pct(exp, ok, beta, betas)
        st = band_stats(betas, pct, band)
        n_out = int(np.sum(exp & ok & ~inb))
        score = (st["neg"]["spill"] + st["pos"]["spill"],
                 max(st["neg"]["spill"], st["pos"]["spill"]), n_out)
        record.append({**cand, **thr, "feasible": True, "spill_neg": st["neg"]["spill"],
                       "spill_pos": st["pos"]["spill"], "n_expected_outside_band": n_out,
                       "always_expected": st["always_expected"]})
        if best is None or score < best[0]:
            best = (score, cand, thr, exp)
    if best is None:
        worst = min(r["in_band_never_decided"] for r in record)
        raise TuneError(
            f"no tuning of the search reaches 100 % Expected for |beta| <= {band:g} deg on grid "
            f"{_gname(logs.grid)}: at least {worst} in-band scenario(s) never reach a verdict "
            "(no impact detected, or the log ends less than xi after it)"
        )
    _, cand, thr, exp_pred = best
    found = Tuning(m_max=int(cand["m_max"]), m_c=int(cand["m_c"]), a=float(cand["a"]),
                   epsilon=thr["epsilon"], zeta=thr["zeta"], xi=float(cand["xi"]),
                   e_m=thr["e_m"], iota=thr["iota"])

    # verify: Algorithm 1 over every stored log with the found tuning
    t1 = time.perf_counter()
    verdict = classify_logs(found, logs)[:, 0]
    exp = (verdict == _EXP) & ok
    mismatch = int(np.sum(exp != (exp_pred & ok)))
    verify_s = time.perf_counter() - t1
    evb = curve(exp, logs)
    stats = band_stats(evb["beta_deg"], evb["expected_percent"], band)
    evb_named = Table({k: (np.full(len(evb), f"tuned |beta| <= {band:g}") if k == "tuning"
                           else evb[k]) for k in evb.columns})
    report = {
        "band_deg": band,
        "grid": logs.grid.name,
        "grid_shape": list(logs.grid.shape),
        "seeds": logs.seeds,
        "scenarios": int(len(ok)),
        "scenarios_ok": int(ok.sum()),
        "base": base_name,
        "per_joint_e_m": per_joint,
        "tuning": found.as_dict(),
        "in_band_ok": stats["in_band_ok"],
        "always_expected_deg": stats["always_expected"],
        "strip": {s: stats[s] for s in ("neg", "pos")},
        "expected_vs_beta": [{"beta_deg": float(b), "expected_percent": float(p)}
                             for b, p in zip(evb["beta_deg"], evb["expected_percent"], strict=True)],
        "verify_mismatches": mismatch,
        **({"e_m_per_joint": _e_m_rows(found)} if per_joint else {}),
        "search": {"a": A, "m_max": M, "m_c": MC, "xi": XI, "candidates": len(record),
                   "feasible": sum(r["feasible"] for r in record),
                   "score": "spill_neg + spill_pos, then max, then n_expected_outside_band",
                   "record": record},
        "timing_s": {"simulate": logs.simulate_s, "thresholds": needs_s, "verify": verify_s},
        "jax_version": jax.__version__,
    }
    if mismatch:
        print(f"jaxmon tune: warning: {mismatch} verdict(s) differ from the threshold prediction",
              file=sys.stderr)
    return TuneResult(found, band, evb_named, stats, report)


def _e_m_rows(t: Tuning) -> list[dict[str, Any]]:
    from jaxmon.plots import joint_labels

    e_m = [float(x) for x in np.atleast_1d(np.asarray(t.e_m, float))]
    return [{"joint": name, "e_m": v} for name, v in zip(joint_labels(len(e_m)), e_m, strict=True)]


def _pct(exp: np.ndarray, ok: np.ndarray, beta: np.ndarray, betas: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(betas, beta)
    n_ok = np.bincount(idx[ok], minlength=len(betas))
    n_exp = np.bincount(idx[ok & exp], minlength=len(betas))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n_ok > 0, 100.0 * n_exp / np.maximum(n_ok, 1), np.nan)


def _values(name, values, kind, extra, pred, allowed) -> list:
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise TuneError(f"{name} search values {values!r}: not a sequence of numbers "
                        f"(e.g. [{values!r}]); allowed: {allowed}")
    values = list(values)
    try:
        vals = [kind(v) for v in values]
        if kind is int and any(float(v) != int(float(v)) for v in values):
            raise ValueError
    except (TypeError, ValueError):
        raise TuneError(f"{name} search values {values!r}; allowed: {allowed}") from None
    if extra is not None:
        vals.append(kind(np.asarray(extra).item()))
    if not vals or not all(pred(v) for v in vals):
        raise TuneError(f"{name} search values {vals}; allowed: {allowed}")
    return sorted(set(vals))


# ---------------------------------------------------------------------------------------------
# output files


def write_outputs(result: TuneResult, out_dir: str | os.PathLike) -> pathlib.Path:
    """Write ``tuning.toml``, ``fig7.png``, ``expected_vs_beta.csv`` and ``tune.json`` into
    ``out_dir`` (and ``e_m_per_joint.csv``, joint / e_m [rad/s], for a per-joint e_m)."""
    import tomli_w

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r = result.report
    ae = r["always_expected_deg"]
    head = (f"# jaxmon tune --band {result.band:g} on grid {pathlib.Path(r['grid']).name}: "
            f"always Expected for beta {ae[0]:g} .. {ae[1]:g} deg\n" if ae else "")
    write_atomic(out / "tuning.toml", (head + tomli_w.dumps(result.tuning.as_dict())).encode())
    result.evb.to_csv(out / "expected_vs_beta.csv")
    plot_expected_vs_beta(result.evb, out / "fig7.png",
                          title=f"jaxmon tune --band {result.band:g}: grid {pathlib.Path(r['grid']).name}, "
                                f"strip {r['strip']['neg']['strip_width_deg']:g} / "
                                f"{r['strip']['pos']['strip_width_deg']:g} deg")
    write_atomic(out / "tune.json", (json.dumps(r, indent=1) + "\n").encode())
    if "e_m_per_joint" in r:
        rows = r["e_m_per_joint"]
        write_atomic(out / "e_m_per_joint.csv", ("joint,e_m\n" + "".join(
            f"{row['joint']},{row['e_m']!r}\n" for row in rows)).encode())
    return out
