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
the per-scenario thresholds of :class:`jaxmon._src.analysis.margin.MarginParts` (``need_*``), here computed for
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
is allocated (:func:`check_tune_memory`). The passes are :func:`jaxmon._src.analysis.batching.map_blocks`'s.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import pathlib
import sys
import time
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np

from jaxmon._src.analysis.bands import band_stats, curve, widest_full_run
from jaxmon._src.analysis.grids import GRID_NAMES, Grid, get_grid
from jaxmon._src.analysis.sweep import SweepInputError, resolve_tunings
from jaxmon._src.analysis.tune_logs import (
    Logs,
    TuneError,
    check_tune_memory,
    classify_logs,
    compute_needs,
    simulate_logs,
)
from jaxmon._src.io.plots import joint_labels
from jaxmon._src.io.results import Table, plot_expected_vs_beta, write_atomic
from jaxmon._src.model.scenario import SimConfig
from jaxmon._src.monitor.tuning import Tuning
from jaxmon._src.plant.simulate import STATUS_OK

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
_YET, _EXP = 0, 1
_NEEDS_CACHE: dict[str, Any] = {}  # the last threshold pass (tune() over the same logs)

#: Public names of the tuning passes (:mod:`jaxmon._src.analysis.tune_logs`) and of the curves
#: (:mod:`jaxmon._src.analysis.bands`), importable from here as ``jaxmon._src.analysis.tune.X``.
__all__ = [
    "DEFAULT_A", "DEFAULT_M_C", "DEFAULT_M_MAX", "DEFAULT_XI", "FLOOR", "Logs", "PAD_ABS",
    "PAD_REL", "TuneError", "TuneResult", "band_stats", "check_band", "check_tune_memory",
    "classify_logs", "compute_needs", "curve", "simulate_logs", "tune", "widest_full_run",
    "write_outputs",
]


# ---------------------------------------------------------------------------------------------
# memory: a request refused before anything is allocated (check_tune_memory: tune_logs)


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


def check_request(grid: Grid, seeds: Any, config: SimConfig, base_t: Tuning, a: Any,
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
        evb: its expected-vs-beta table (columns of :data:`jaxmon._src.io.results.EVB_COLUMNS`),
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
            f"band {b:g} deg cannot be reached on grid {grid_name(grid)}: its |beta| goes up to "
            f"{top:g} deg only (allowed: 0 .. {top:g})"
        )
    if not np.any(np.abs(betas) <= b * (1 + 1e-9)):
        raise TuneError(f"band {b:g} deg holds no beta of grid {grid_name(grid)} "
                        f"(betas {', '.join(f'{x:g}' for x in betas)})")
    return b


def grid_name(grid: Grid) -> str:
    return grid.name if grid.name in GRID_NAMES else pathlib.Path(grid.name).name


def resolve_base(base: str | os.PathLike | Tuning) -> tuple[str, Tuning]:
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
        seeds: seeds per grid point (as :func:`jaxmon._src.analysis.sweep`).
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
    base_name, base_t = resolve_base(base)
    if logs is None:
        config = config or SimConfig()
        try:
            g = get_grid(grid)
        except ValueError as exc:
            raise TuneError(str(exc)) from None
        band = check_band(band, g)
        # the whole run (logs and thresholds) refused before anything is allocated
        check_request(g, seeds, config, base_t, a, m_max, m_c, xi, per_joint_e_m)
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
            f"{grid_name(logs.grid)}: at least {worst} in-band scenario(s) never reach a verdict "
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