"""Batch tuning of the classifier's thresholds to a wanted sensitivity band.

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

(``lb - e_m <= 0`` iff ``lb <= e_m`` exactly in IEEE arithmetic, likewise ``0 <= ub + e_m``), the
per-scenario thresholds of :class:`jaxmon._src.analysis.margin.MarginParts` (``need_*``), here
computed for many structural fields at once. Each verdict is monotone in the four thresholds, so for
a band the SMALLEST thresholds that make every in-band scenario Expected (the maxima of ``need_*``
over the band) give the smallest set of Expected scenarios outside the band that any choice of those
four can give (set inclusion): nothing else can be sharper for that (a, m_max, m_c, xi). The
structural fields are grid-searched over a small set of values (one envelope pass per (a, m_max)
covers every m_c and xi), and the best candidate is the one whose curve reaches 0 % Expected soonest
beyond the band on both sides (fewest grid betas beyond the band before the first 0 % one, summed
over the two sides; then fewest Expected scenarios outside the band). The result is verified by
classifying every stored log with the found tuning (:func:`jaxmon.run_monitor`), which must give
exactly the predicted verdicts.

Per-joint e_m (``per_joint_e_m=True``, ``jaxmon tune --per-joint-e-m``): (17) holds at k iff
``e_m,i >= max(lb_k,i, -ub_k,i)`` for EVERY joint i, so the verdict is monotone in each e_m,i
and the same argument gives one threshold per joint, ``need_e_m,i`` = the maximum over j*'s
window of ``max(lb_k,i, -ub_k,i)``; e_m,i = its in-band maximum. The per-joint Expected set is
then contained in the scalar one of the same (a, m_max, m_c, xi) (whose e_m is the largest of
the e_m,i), so the curve can only get sharper; the search and score are otherwise unchanged.

Robust tuning (``uncertainty=``, ``jaxmon tune --uncertainty default|FILE.toml --seeds N``): the
logs come from N model draws per grid point, drawn exactly as ``jaxmon sweep --uncertainty`` draws
them (seed 0 nominal, seed s >= 1 its own draw of the spec'd Params leaves, and sensor noise).
For fixed structural fields and a set S of draws, the smallest thresholds that keep the band
100 % Expected on every draw of S are the maxima of ``need_*`` over S's in-band scenarios, and
(set inclusion again) nothing smaller in the four thresholds keeps it. With ``quantile`` Q < 1, S
holds K = ceil(Q N) draws: starting from every draw whose in-band scenarios all reach a verdict,
the draw whose removal scores best is dropped until K are left (greedy; exact for K = N). The
score asks for 0 % Expected from |beta| >= band + 3 deg on S: first how far beyond the first grid
beta there the curve of S still leaves 0 % (deg, both sides summed), then the grid betas beyond
the band before its 0 % edge (sum, then max), then S's Expected scenarios outside the band.
Where no candidate keeps the band (an in-band scenario of more than N - K draws never reaches a
verdict, e.g. no impact detected), the widest smaller grid band that can be kept is tuned and
the report says so, naming those scenarios. The found tuning is then classified
(:func:`classify_logs`) on the draws it was tuned on and on N fresh draws, seeds N .. 2N - 1,
that the search never saw (:func:`simulate_heldout`): ``tune.json``'s ``tuned_on`` / ``fresh``,
``tune_report.csv`` and the figure give both, pooled and per draw (min / max).

Thresholds are set a hair above the in-band maxima (relative 1e-9, absolute 1e-12; zeta,
epsilon, iota at least 1e-9 as Tuning requires them > 0), so that last-bit differences between
the feature pass and the classifier, or between two compilations of the simulation, cannot
flip an in-band scenario.

Memory: only the classification inputs are kept per scenario (r, q, e_vel = qd - qd_d at 1 kHz,
q_d(t_d), status): 9 floats per sample, ~0.3 GB in float64 for the paper grid. A request whose
logs and thresholds would not fit (:func:`jaxmon.runtime.tune_memory`) is refused before anything
is allocated (:func:`check_tune_memory`). The passes are
:func:`jaxmon._src.analysis.batching.map_blocks`'s.
"""

from __future__ import annotations

import dataclasses
import io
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
import numpy as np

from jaxmon._src.analysis.bands import band_stats, curve, draw_stats, outer_edges, widest_full_run
from jaxmon._src.analysis.grids import GRID_NAMES, Grid, get_grid
from jaxmon._src.analysis.sweep import SweepInputError, resolve_tunings
from jaxmon._src.analysis.tune_logs import (
    Logs,
    TuneError,
    check_tune_memory,
    classify_logs,
    compute_needs,
    impacts_detected,
    load_spec,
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
#: A robust tuning wants 0 % Expected from |beta| >= band + OUTER_DEG on every draw.
OUTER_DEG = 3.0
#: Columns of ``tune_report.csv`` (:func:`report_table`).
REPORT_COLUMNS = ("region", "beta_deg", "tuned_percent", "tuned_min_percent",
                  "tuned_max_percent", "tuned_n_ok", "fresh_percent", "fresh_min_percent",
                  "fresh_max_percent", "fresh_n_ok", "tuned_draws_held", "fresh_draws_held")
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
                   m_max: Any, m_c: Any, xi: Any, per_joint: bool, held_out: int = 0) -> None:
    """:func:`check_tune_memory` of a whole :func:`tune` run before it simulates (bad seeds are
    left to :func:`simulate_logs`'s message); ``held_out``: seeds of fresh draws simulated beside
    (a robust tuning's check)."""
    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
        return
    n_a, _ = _n_values(a, DEFAULT_A, base_t.a)
    n_m, top = _n_values(m_max, DEFAULT_M_MAX, base_t.m_max)
    n_c, _ = _n_values(m_c, DEFAULT_M_C, base_t.m_c)
    n_x, _ = _n_values(xi, DEFAULT_XI, base_t.xi)
    window = int(min(max(top, 1.0), 200.0)) + 1  # m_max is refused beyond 1 .. 200
    check_tune_memory(len(grid), int(seeds), config, search=(n_a, n_m, n_c, n_x),
                      window=window, per_joint=bool(per_joint), held_out=int(held_out))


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
    uncertainty: Any = None,
    quantile: float = 1.0,
    heldout: Logs | None = None,
) -> TuneResult:
    """Find a tuning that is 100 % Expected for |beta| <= ``band`` and 0 % as soon as possible
    beyond.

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
        uncertainty: a model-uncertainty spec (``"default"``, a TOML path, an
            :class:`jaxmon._src.model.uncertainty.Uncertainty`; None / ``"none"``: the nominal
            model): tune on ``seeds`` model draws (seed 0 nominal, seeds >= 1 drawn, as
            ``jaxmon sweep --uncertainty``) and check the result on ``seeds`` fresh draws
            (see "Robust tuning" in the module docstring). With ``logs``, theirs.
        quantile: Q in (0, 1]: the band must hold on at least ceil(Q x seeds) of the draws
            (1: every draw); only with an uncertainty.
        heldout: the fresh draws' logs (:func:`simulate_logs` with ``first_seed`` after the
            tuned-on seeds), e.g. to tune several bands with one simulation; default: simulated.

    Returns:
        :class:`TuneResult`.

    Raises:
        TuneError: bad band / grid / search values / uncertainty / quantile, or no candidate of
            the search reaches 100 % Expected over the band (e.g. an in-band scenario that never
            reaches a verdict; with an uncertainty: not even over |beta| <= 0).
    """
    base_name, base_t = resolve_base(base)
    q = check_quantile(quantile)
    if logs is None:
        config = config or SimConfig()
        try:
            g = get_grid(grid)
        except ValueError as exc:
            raise TuneError(str(exc)) from None
        band = check_band(band, g)
        unc = load_spec(uncertainty)
        _check_robust(q, unc)
        # the whole run (logs and thresholds) refused before anything is allocated
        check_request(g, seeds, config, base_t, a, m_max, m_c, xi, per_joint_e_m,
                      held_out=seeds if unc is not None and heldout is None else 0)
        logs = simulate_logs(g, seeds, config=config, progress=progress, uncertainty=unc)
    else:
        band = check_band(band, logs.grid)
        if uncertainty is not None and load_spec(uncertainty) != logs.uncertainty:
            raise TuneError("uncertainty: differs from the one the logs were simulated with; "
                            "allowed: None (the logs' own) or the same spec")
        _check_robust(q, logs.uncertainty)
    robust = logs.uncertainty is not None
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
                          per_joint=per_joint,
                          held_out=logs.seeds if robust and heldout is None else 0)
        needs = compute_needs(logs, A, M, MC, XI, per_joint=per_joint)
        _NEEDS_CACHE.update(key=key, needs=needs, logs=logs)  # logs held: id stays unique
    needs_s = time.perf_counter() - t0
    if robust:
        return _tune_robust(band, logs, needs, needs_s, (A, M, MC, XI), per_joint, q, heldout,
                            base_name, progress)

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
                             for b, p in zip(evb["beta_deg"], evb["expected_percent"],
                                             strict=True)],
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
# robust tuning: the band held on model draws, checked on fresh ones


def check_quantile(quantile: Any) -> float:
    """``quantile`` as a float in (0, 1].

    Raises:
        TuneError: non-numeric, NaN or outside (0, 1].
    """
    try:
        if isinstance(quantile, bool):
            raise TypeError
        q = float(quantile)
    except (TypeError, ValueError):
        raise TuneError(f"quantile {quantile!r}: must be a number in (0, 1]") from None
    if not 0.0 < q <= 1.0:
        raise TuneError(f"quantile {quantile!r}; allowed: 0 < Q <= 1 (the fraction of the model "
                        "draws that must hold the band)")
    return q


def _check_robust(q: float, unc: Any) -> None:
    if q != 1.0 and unc is None:
        raise TuneError(f"quantile {q:g}: a fraction of the model draws, so only with an "
                        "uncertainty (--uncertainty default|FILE.toml); allowed without: 1")


class _Eval(NamedTuple):
    """One candidate's thresholds over a set of draws and what they give there."""

    score: tuple
    thr: dict[str, Any]
    exp: np.ndarray
    kept: np.ndarray
    edges: dict[str, dict[str, Any]]
    n_out: int


def _robust_search(band: float, outer: float, logs: Logs, needs: Any, values: tuple,
                   per_joint: bool, keep: int) -> tuple[_Eval | None, tuple | None, list]:
    """The best candidate that keeps |beta| <= ``band`` 100 % Expected on ``keep`` of the draws.

    For fixed structural fields and a set S of draws, the smallest thresholds that keep the band
    on every draw of S are the maxima of ``need_*`` over S's in-band scenarios (the argument of
    the module docstring, over S's scenarios). S is every draw whose in-band scenarios all reach
    a verdict, then (``keep`` below that) peeled greedily: the draw whose removal scores best
    goes first. Score: how far beyond ``outer`` the 0 % edges lie on S (in deg, summed over the
    two sides), then the grid betas beyond the band before them (sum, then max), then the
    Expected scenarios outside the band on S.
    """
    A, M, MC, XI = values
    n_d = logs.seeds
    n_p = len(logs.status) // n_d
    ok = logs.status == STATUS_OK
    beta = logs.beta_deg
    betas = np.unique(beta)
    tol = 1e-9 * max(1.0, band)
    tol_o = 1e-9 * max(1.0, outer)
    inb = ok & (np.abs(beta) <= band + tol)
    inb2 = inb.reshape(n_d, n_p)
    draw_of = np.repeat(np.arange(n_d), n_p)

    def draw_max(x: np.ndarray) -> np.ndarray:  # [n_d] (or [n_d, n]): in-band maximum per draw
        x2 = x.reshape(n_d, n_p, *x.shape[1:])
        m = inb2 if x.ndim == 1 else inb2[..., None]
        return np.max(np.where(m, x2, -np.inf), axis=1)

    def evaluate(kept, dmax, ne, nz, neps, nio, can) -> _Eval:
        top = {f: np.max(v[kept], axis=0) for f, v in dmax.items()}
        thr = {
            "e_m": ([_pad(float(x), 0.0) for x in top["e_m"]] if per_joint
                    else _pad(float(top["e_m"]), 0.0)),
            "epsilon": _pad(float(top["epsilon"]), FLOOR),
            "zeta": _pad(float(top["zeta"]), FLOOR),
            "iota": _pad(float(top["iota"]), FLOOR),
        }
        ok17 = np.all(ne <= np.asarray(thr["e_m"]), axis=-1) if per_joint else ne <= thr["e_m"]
        exp = (can & ok & ok17 & (neps <= thr["epsilon"]) & (nz <= thr["zeta"])
               & (nio <= thr["iota"]))
        sel = ok & kept[draw_of]
        pct = _pct(exp, sel, beta, betas)
        edges = outer_edges(betas, pct, band)
        excess = 0.0
        for s, far in (("neg", betas <= -outer + tol_o), ("pos", betas >= outer - tol_o)):
            e = edges[s]
            e["held"] = not np.any(pct[far] > 0)  # 0 % at every grid beta from outer on
            if not e["held"]:  # how far beyond the first grid beta of the outer region
                excess += band + e["distance_deg"] - float(np.min(np.abs(betas[far])))
        spills = (edges["neg"]["spill"], edges["pos"]["spill"])
        n_out = int(np.sum(exp & sel & ~inb))
        return _Eval((round(excess, 9), sum(spills), max(spills), n_out), thr, exp, kept, edges,
                     n_out)

    record, best, best_cand = [], None, None
    for ix, ia, im, ic in itertools.product(range(len(XI)), range(len(A)), range(len(M)),
                                           range(len(MC))):
        ne = needs.need_e_m[:, ix, ia, im, ic]
        nz, neps, nio = (x[:, ix] for x in (needs.need_zeta, needs.need_epsilon, needs.need_iota))
        can = needs.decided[:, ix] & ~needs.bad
        cand = {"a": A[ia], "m_max": M[im], "m_c": MC[ic], "xi": XI[ix]}
        never = (inb & ~can).reshape(n_d, n_p)
        usable = ~never.any(axis=1)
        if usable.sum() < keep:
            record.append({**cand, "feasible": False, "in_band_never_decided": int(never.sum()),
                           "draws_never_decided": int((~usable).sum())})
            continue
        dmax = {"e_m": draw_max(ne), "epsilon": draw_max(neps), "zeta": draw_max(nz),
                "iota": draw_max(nio)}
        cur = evaluate(usable, dmax, ne, nz, neps, nio, can)
        while int(cur.kept.sum()) > keep:  # drop the draw whose removal scores best
            trials = []
            for d in np.flatnonzero(cur.kept):
                k2 = cur.kept.copy()
                k2[d] = False
                trials.append(evaluate(k2, dmax, ne, nz, neps, nio, can))
            cur = min(trials, key=lambda e: e.score)
        record.append({**cand, **cur.thr, "feasible": True, "excess_deg": cur.score[0],
                       "spill_neg": cur.edges["neg"]["spill"],
                       "spill_pos": cur.edges["pos"]["spill"],
                       "n_expected_outside_band": cur.n_out,
                       "dropped_seeds": [int(logs.first_seed + d)
                                         for d in np.flatnonzero(~cur.kept)]})
        if best is None or cur.score < best.score:
            best, best_cand = cur, cand
    return best, best_cand, record


def _never_decided(band: float, logs: Logs, needs: Any) -> list[dict[str, Any]]:
    """The in-band scenarios that no xi of the search lets reach a verdict, with the impacts
    their logs detect (none: eq. 9 never fires, so no tuning can call them Expected)."""
    ok = logs.status == STATUS_OK
    inb = ok & (np.abs(logs.beta_deg) <= band + 1e-9 * max(1.0, band))
    rows = np.flatnonzero(inb & ~np.any(needs.decided & ~needs.bad[:, None], axis=1))
    n_imp = impacts_detected(logs, rows)
    return [{"seed": int(logs.seed[i]), "alpha_deg": float(logs.alpha_deg[i]),
             "x_imp": float(logs.x_imp[i]), "beta_deg": float(logs.beta_deg[i]),
             "impacts_detected": int(k)} for i, k in zip(rows, n_imp, strict=True)]


def simulate_heldout(logs: Logs, progress: bool = False) -> Logs:
    """The fresh draws of ``logs``: the same grid, closed loop and uncertainty, the next
    ``logs.seeds`` seeds (``logs.first_seed + logs.seeds`` ..), which a tuning on ``logs`` never
    saw."""
    return simulate_logs(logs.grid, logs.seeds, config=logs.config, progress=progress,
                         uncertainty=logs.uncertainty, first_seed=logs.first_seed + logs.seeds)


def _check_heldout(logs: Logs, fresh: Logs) -> None:
    seen = set(range(logs.first_seed, logs.first_seed + logs.seeds))
    if (fresh.grid.as_dict() != logs.grid.as_dict() or fresh.config != logs.config
            or fresh.uncertainty != logs.uncertainty or fresh.r.shape[1:] != logs.r.shape[1:]):
        raise TuneError("heldout: not the same grid, closed loop and uncertainty as the logs; "
                        "allowed: simulate_heldout(logs)")
    both = sorted(seen & set(np.unique(fresh.seed).tolist()))
    if both:
        raise TuneError(f"heldout: seeds {both} were tuned on too; allowed: seeds the tuning "
                        f"never saw (from {logs.first_seed + logs.seeds}: simulate_heldout(logs))")


_HELDOUT_CACHE: dict[str, Any] = {}  # the last fresh draws (several bands over the same logs)


def _tune_robust(band: float, logs: Logs, needs: Any, needs_s: float, values: tuple,
                 per_joint: bool, q: float, heldout: Logs | None, base_name: str,
                 progress: bool) -> TuneResult:
    """:func:`tune` over the logs of model draws (the module docstring's "Robust tuning")."""
    A, M, MC, XI = values
    n_d = logs.seeds
    keep = max(1, math.ceil(q * n_d - 1e-9))
    outer = band + OUTER_DEG
    t0 = time.perf_counter()
    best, cand, record = _robust_search(band, outer, logs, needs, values, per_joint, keep)
    held_band = band
    if best is None:  # the widest band below that some thresholds keep
        tol = 1e-9 * max(1.0, band)
        for b in sorted({abs(float(x)) for x in logs.grid.beta_deg if abs(x) < band - tol},
                        reverse=True):
            best, cand, record_b = _robust_search(b, outer, logs, needs, values, per_joint, keep)
            if best is not None:
                held_band, record = b, record_b
                break
    if best is None:
        worst = min(r["draws_never_decided"] for r in record)
        raise TuneError(
            f"no tuning of the search keeps 100 % Expected for |beta| <= {band:g} deg on "
            f"{keep} of {n_d} model draws on grid {grid_name(logs.grid)}, nor for any band "
            f"down to |beta| <= 0: at least {worst} draw(s) have in-band scenarios that never "
            "reach a verdict (no impact detected, or the log ends less than xi after it)"
        )
    search_s = time.perf_counter() - t0
    thr = best.thr
    found = Tuning(m_max=int(cand["m_max"]), m_c=int(cand["m_c"]), a=float(cand["a"]),
                   epsilon=thr["epsilon"], zeta=thr["zeta"], xi=float(cand["xi"]),
                   e_m=thr["e_m"], iota=thr["iota"])

    # verify on the draws tuned on, then the held-out check on fresh draws: Algorithm 1 itself
    ok = logs.status == STATUS_OK
    t1 = time.perf_counter()
    exp = (classify_logs(found, logs)[:, 0] == _EXP) & ok
    mismatch = int(np.sum(exp != (best.exp & ok)))
    verify_s = time.perf_counter() - t1
    if heldout is None and _HELDOUT_CACHE.get("logs") is logs:
        heldout = _HELDOUT_CACHE["fresh"]
    elif heldout is None:
        heldout = simulate_heldout(logs, progress=progress)
        _HELDOUT_CACHE.update(logs=logs, fresh=heldout)  # logs held: the identity stays unique
    _check_heldout(logs, heldout)
    t2 = time.perf_counter()
    exp_f = (classify_logs(found, heldout)[:, 0] == _EXP) & (heldout.status == STATUS_OK)
    fresh_s = time.perf_counter() - t2

    tuned = draw_stats(exp, logs, band, outer)
    fresh = draw_stats(exp_f, heldout, band, outer)
    evb = curve(exp, logs, per_seed=True)
    stats = band_stats(evb["beta_deg"], evb["expected_percent"], held_band)
    evb_named = Table({k: (np.full(len(evb), f"tuned |beta| <= {held_band:g}, {n_d} draws")
                           if k == "tuning" else evb[k]) for k in evb.columns})
    kept = [int(logs.first_seed + d) for d in np.flatnonzero(best.kept)]
    dropped = [int(logs.first_seed + d) for d in np.flatnonzero(~best.kept)]
    edges = {s: best.edges[s]["zero_from"] for s in ("neg", "pos")}
    held = {
        "inner": held_band == band,
        "outer": {s: bool(best.edges[s]["held"]) for s in ("neg", "pos")},
        "outer_zero_from_deg": edges,
    }
    never = _never_decided(band, logs, needs) if held_band != band else []
    report = {
        "band_deg": band,
        "band_held_deg": held_band,
        "outer_target_deg": outer,
        "grid": logs.grid.name,
        "grid_shape": list(logs.grid.shape),
        "seeds": n_d,
        "scenarios": int(len(ok)),
        "scenarios_ok": int(ok.sum()),
        "base": base_name,
        "per_joint_e_m": per_joint,
        "uncertainty": logs.uncertainty.as_dict(),
        "quantile": q,
        "draws": {"tuned_on_seeds": tuned["seeds"], "kept": keep, "held_by_search": kept,
                  "dropped_seeds": dropped, "fresh_seeds": fresh["seeds"]},
        "tuning": found.as_dict(),
        "held": held,
        **({"in_band_never_decided": never} if held_band != band else {}),
        "statement": None,
        "in_band_ok": stats["in_band_ok"],
        "always_expected_deg": stats["always_expected"],
        "strip": {s: stats[s] for s in ("neg", "pos")},
        "tuned_on": tuned,
        "fresh": fresh,
        "expected_vs_beta": [{"beta_deg": float(b), "expected_percent": float(p)}
                             for b, p in zip(evb["beta_deg"], evb["expected_percent"],
                                             strict=True)],
        "verify_mismatches": mismatch,
        **({"e_m_per_joint": _e_m_rows(found)} if per_joint else {}),
        "search": {"a": A, "m_max": M, "m_c": MC, "xi": XI, "candidates": len(record),
                   "feasible": sum(r["feasible"] for r in record),
                   "score": "excess of the 0 % edges beyond band + 3 deg (sum), then "
                            "spill_neg + spill_pos, then max, then n_expected_outside_band, "
                            "on the draws kept",
                   "record": record},
        "timing_s": {"simulate": logs.simulate_s, "thresholds": needs_s, "search": search_s,
                     "verify": verify_s, "simulate_fresh": heldout.simulate_s,
                     "classify_fresh": fresh_s},
        "jax_version": jax.__version__,
    }
    report["statement"] = statement(report)
    if mismatch:
        print(f"jaxmon tune: warning: {mismatch} verdict(s) differ from the threshold prediction",
              file=sys.stderr)
    return TuneResult(found, band, evb_named, stats, report)


def _pct_txt(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g} %"


def statement(report: dict[str, Any]) -> list[str]:
    """What a robust tuning holds, in plain words with the numbers (the lines ``jaxmon tune``
    prints first, ``tune.json``'s ``statement``)."""
    r = report
    b, b_held, outer = r["band_deg"], r["band_held_deg"], r["outer_target_deg"]
    d, t, f = r["draws"], r["tuned_on"], r["fresh"]
    n = r["seeds"]
    ask = ""
    if r["quantile"] != 1.0:
        left = ", ".join(map(str, d["dropped_seeds"]))
        ask = (f" (quantile {r['quantile']:g}: at least {d['kept']} asked"
               + (f"; the search left out seeds {left}" if left else "") + ")")
    z = r["held"]["outer_zero_from_deg"]

    def edge(side: str) -> str:
        sign = "<=" if side == "neg" else ">="
        return (f"beta {sign} {z[side]:g}" if z[side] is not None
                else f"nowhere on the {'negative' if side == 'neg' else 'positive'} side")

    outer_kept = f"the narrowest outer band kept is 0 % for {edge('neg')} and {edge('pos')}"
    if not r["held"]["inner"]:
        nd = r.get("in_band_never_decided", [])
        seeds = sorted({x["seed"] for x in nd})
        no_imp = sum(x["impacts_detected"] == 0 for x in nd)
        why = (f"{len(nd)} in-band scenario(s) on draw(s) {', '.join(map(str, seeds))} never "
               f"reach a verdict ({no_imp} detect no impact at all, eq. 9)" if nd else
               "in-band scenarios that never reach a verdict")
        q_out = math.floor(1000 * (n - len(seeds)) / n) / 1000  # ceil(q_out n) = n - len(seeds)
        hint = (f"; --quantile {q_out:g} would leave those draws out"
                if nd and len(seeds) < n and d["kept"] > n - len(seeds) else "")
        first = (f"not held: {why}, so no thresholds of the search keep 100 % Expected for "
                 f"|beta| <= {b:g} deg on {d['kept']} of the {n} tuned-on draws; the widest band "
                 f"they keep is |beta| <= {b_held:g} deg{ask}, and {outer_kept}{hint}")
    elif all(r["held"]["outer"].values()):
        first = (f"held: 100 % Expected for |beta| <= {b:g} deg and 0 % for |beta| >= "
                 f"{outer:g} deg on {t['draws_held']} of the {n} tuned-on draws{ask}")
    else:
        first = (f"held in part: 100 % Expected for |beta| <= {b:g} deg on "
                 f"{t['in_band']['draws_held']} of the {n} tuned-on draws{ask}, but no thresholds "
                 f"of the search give 0 % for |beta| >= {outer:g} deg on them: {outer_kept}")
    return [first, (
        f"on {f['draws']} fresh draws (seeds {f['seeds'][0]} .. {f['seeds'][1]}, never seen by "
        f"the search): {_pct_txt(f['in_band']['percent'])} Expected for |beta| <= {b:g} "
        f"(worst draw {_pct_txt(f['in_band']['min_percent'])}), "
        f"{_pct_txt(f['out_of_band']['percent'])} for |beta| >= {outer:g} (worst draw "
        f"{_pct_txt(f['out_of_band']['max_percent'])}); the band held on {f['draws_held']} of "
        f"{f['draws']} fresh draws (tuned-on: {t['draws_held']} of {n})")]


def report_table(report: dict[str, Any]) -> Table:
    """``tune_report.csv`` of a robust tuning: per beta and for the two regions (in band,
    |beta| >= band + 3), the Expected percentage on the tuned-on and on the fresh draws side by
    side, pooled and per draw (min / max), with the draws that hold the region."""
    b, outer = report["band_deg"], report["outer_target_deg"]
    t, f = report["tuned_on"], report["fresh"]
    tol = 1e-9 * max(1.0, outer)
    rows: dict[str, list] = {c: [] for c in REPORT_COLUMNS}

    def nan(x):
        return math.nan if x is None else float(x)

    for i, beta in enumerate(t["beta_deg"]):
        reg = ("in_band" if abs(beta) <= b + tol else
               "out_of_band" if abs(beta) >= outer - tol else "strip")
        rows["region"].append(reg)
        rows["beta_deg"].append(beta)
        for name, s in (("tuned", t), ("fresh", f)):
            j = s["beta_deg"].index(beta)
            rows[f"{name}_percent"].append(nan(s["percent"][j]))
            rows[f"{name}_min_percent"].append(nan(s["min_percent"][j]))
            rows[f"{name}_max_percent"].append(nan(s["max_percent"][j]))
            rows[f"{name}_n_ok"].append(s["n_ok"][j])
            rows[f"{name}_draws_held"].append(math.nan)
    for reg, key in (("in_band_all", "in_band"), ("out_of_band_all", "out_of_band")):
        rows["region"].append(reg)
        rows["beta_deg"].append(math.nan)
        for name, s in (("tuned", t), ("fresh", f)):
            rows[f"{name}_percent"].append(nan(s[key]["percent"]))
            rows[f"{name}_min_percent"].append(nan(s[key]["min_percent"]))
            rows[f"{name}_max_percent"].append(nan(s[key]["max_percent"]))
            rows[f"{name}_n_ok"].append(s[key]["n_ok"])
            rows[f"{name}_draws_held"].append(float(s[key]["draws_held"]))
    return Table({k: np.asarray(v, dtype=str if k == "region" else
                                int if k.endswith("_n_ok") else float)
                  for k, v in rows.items()})


def heldout_text(report: dict[str, Any]) -> str:
    """The tuned-on vs fresh table of a robust tuning as text (what ``jaxmon tune`` prints)."""
    tab = report_table(report)
    t, f = report["tuned_on"], report["fresh"]
    head_t = f"tuned on, seeds {t['seeds'][0]}..{t['seeds'][1]}"
    head_f = f"fresh, seeds {f['seeds'][0]}..{f['seeds'][1]}"
    lines = [f"  {'beta [deg]':<16} {head_t:>30} {head_f:>30}",
             f"  {'':<16} {'% (min .. max over draws)':>30} {'% (min .. max over draws)':>30}"]

    def cell(row, name):
        p = tab[f"{name}_percent"][row]
        if math.isnan(p):
            return "-"
        lo, hi = tab[f"{name}_min_percent"][row], tab[f"{name}_max_percent"][row]
        return f"{p:6.1f} ({lo:5.1f} .. {hi:5.1f})"

    labels = {"in_band_all": f"|beta| <= {report['band_deg']:g}",
              "out_of_band_all": f"|beta| >= {report['outer_target_deg']:g}"}
    for i, reg in enumerate(tab["region"].tolist()):
        label = labels.get(reg, f"{tab['beta_deg'][i]:g}" + (" (band)" if reg == "in_band" else ""))
        if reg in labels:
            held_t = f"{int(tab['tuned_draws_held'][i])}/{t['draws']} draws"
            held_f = f"{int(tab['fresh_draws_held'][i])}/{f['draws']} draws"
            lines.append(f"  {label:<16} {cell(i, 'tuned') + ' ' + held_t:>30} "
                         f"{cell(i, 'fresh') + ' ' + held_f:>30}")
        else:
            lines.append(f"  {label:<16} {cell(i, 'tuned'):>30} {cell(i, 'fresh'):>30}")
    held_t = f"{t['draws_held']} of {t['draws']} draws"
    held_f = f"{f['draws_held']} of {f['draws']} draws"
    lines.append(f"  {'band held on':<16} {held_t:>30} {held_f:>30}")
    return "\n".join(lines)


def heldout_figure(report: dict[str, Any]):
    """The Fig. 7-style curve of a robust tuning (a ``matplotlib.figure.Figure``, no pyplot):
    Expected percentage against beta on the tuned-on and on the fresh draws, each with its
    per-draw min / max as a band, the requested band and band + 3 deg marked."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.4, 3.6))
    ax = fig.subplots()
    b, outer = report["band_deg"], report["outer_target_deg"]
    ax.axvspan(-b - 0.05, b + 0.05, color="#c7e9c0", alpha=0.6, lw=0,
               label=f"band |beta| <= {b:g}")
    for x in (-outer, outer):
        ax.axvline(x, color="#636363", lw=0.8, ls="--",
                   label=f"|beta| = {outer:g} (0 % wanted beyond)" if x > 0 else None)
    for key, color, name in (("tuned_on", "#08519c", "tuned on"), ("fresh", "#cb181d", "fresh")):
        s = report[key]
        beta = np.asarray(s["beta_deg"])

        def arr(v):
            return np.asarray([np.nan if x is None else x for x in v], float)

        ax.fill_between(beta, arr(s["min_percent"]), arr(s["max_percent"]), color=color,
                        alpha=0.18, lw=0, label=f"{name}: min / max over {s['draws']} draws")
        ax.plot(beta, arr(s["percent"]), "o-", color=color, ms=3.5, lw=1.2,
                label=f"{name} (seeds {s['seeds'][0]}..{s['seeds'][1]})")
    ax.set_xlabel(r"$\beta$ [deg]")
    ax.set_ylabel("classified expected [%]")
    ax.set_ylim(-3, 103)
    ax.grid(True, lw=0.3, alpha=0.6)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    u = report["uncertainty"]["name"]
    q = f" --quantile {report['quantile']:.4g}" if report["quantile"] != 1.0 else ""
    ax.set_title(f"jaxmon tune --band {b:g} --uncertainty {pathlib.Path(u).name} --seeds "
                 f"{report['seeds']}{q}: grid {pathlib.Path(report['grid']).name}", fontsize=8)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
# output files


def write_outputs(result: TuneResult, out_dir: str | os.PathLike) -> pathlib.Path:
    """Write ``tuning.toml``, ``fig7.png``, ``expected_vs_beta.csv`` and ``tune.json`` into
    ``out_dir`` (and ``e_m_per_joint.csv``, joint / e_m [rad/s], for a per-joint e_m; for a
    robust tuning ``tune_report.csv``, and ``fig7.png`` shows the tuned-on and fresh draws)."""
    import tomli_w

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r = result.report
    if "uncertainty" in r:
        return _write_robust(result, out, tomli_w)
    ae = r["always_expected_deg"]
    head = (f"# jaxmon tune --band {result.band:g} on grid {pathlib.Path(r['grid']).name}: "
            f"always Expected for beta {ae[0]:g} .. {ae[1]:g} deg\n" if ae else "")
    write_atomic(out / "tuning.toml", (head + tomli_w.dumps(result.tuning.as_dict())).encode())
    result.evb.to_csv(out / "expected_vs_beta.csv")
    plot_expected_vs_beta(result.evb, out / "fig7.png",
                          title=f"jaxmon tune --band {result.band:g}: "
                                f"grid {pathlib.Path(r['grid']).name}, "
                                f"strip {r['strip']['neg']['strip_width_deg']:g} / "
                                f"{r['strip']['pos']['strip_width_deg']:g} deg")
    write_atomic(out / "tune.json", (json.dumps(r, indent=1) + "\n").encode())
    if "e_m_per_joint" in r:
        rows = r["e_m_per_joint"]
        write_atomic(out / "e_m_per_joint.csv", ("joint,e_m\n" + "".join(
            f"{row['joint']},{row['e_m']!r}\n" for row in rows)).encode())
    return out


def _write_robust(result: TuneResult, out: pathlib.Path, tomli_w: Any) -> pathlib.Path:
    r = result.report
    head = "".join(f"# {line}\n" for line in [
        f"jaxmon tune --band {result.band:g} --uncertainty "
        f"{pathlib.Path(r['uncertainty']['name']).name} --seeds {r['seeds']} --quantile "
        f"{r['quantile']:g} on grid {pathlib.Path(r['grid']).name}:", *r["statement"]])
    write_atomic(out / "tuning.toml", (head + tomli_w.dumps(result.tuning.as_dict())).encode())
    result.evb.to_csv(out / "expected_vs_beta.csv")
    report_table(r).to_csv(out / "tune_report.csv")
    buf = io.BytesIO()
    heldout_figure(r).savefig(buf, format="png", dpi=150)
    write_atomic(out / "fig7.png", buf.getvalue())
    write_atomic(out / "tune.json", (json.dumps(r, indent=1) + "\n").encode())
    if "e_m_per_joint" in r:
        rows = r["e_m_per_joint"]
        write_atomic(out / "e_m_per_joint.csv", ("joint,e_m\n" + "".join(
            f"{row['joint']},{row['e_m']!r}\n" for row in rows)).encode())
    return out
