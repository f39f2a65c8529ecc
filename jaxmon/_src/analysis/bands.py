"""Expected-vs-beta curves and their figures of merit (what :func:`jaxmon._src.analysis.tune`
scores).

- :func:`curve`: the Expected percentage per beta of one set of verdicts over stored logs, as
  :func:`jaxmon._src.io.results.expected_vs_beta` computes it for a sweep (Fig. 7).
- :func:`band_stats`: for a band |beta| <= B (or an interval of beta), whether it is 100 %
  Expected, the contiguous always-Expected range around it and, per side, the first 0 % beta,
  the ambiguous strip and the spill (the search's score).
- :func:`widest_full_run`: the widest contiguous 100 % Expected range of a curve.
- :func:`outer_edges`: per side, the beta from which a curve stays at 0 % Expected.
- :func:`draw_stats`: a set of verdicts over logs of several model draws (seeds), pooled and
  per draw: the curve with its per-draw min / max, the in-band and out-of-band percentages and
  how many draws hold the band (what a robust tuning reports on its draws and on fresh ones).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jaxmon._src.analysis.tune_logs import Logs
from jaxmon._src.io.results import Table, expected_vs_beta
from jaxmon._src.plant.simulate import STATUS_NAMES, STATUS_OK


def curve(expected: np.ndarray, logs: Logs, per_seed: bool = False) -> Table:
    """Expected percentage per beta (ok scenarios only), as
    :func:`jaxmon._src.io.results.expected_vs_beta` (``per_seed``: its ``seed_*`` columns over the
    logs' seeds; else one seed)."""
    ok = logs.status == STATUS_OK
    table = Table({
        "tuning": np.full(len(ok), "t"),
        "beta_deg": logs.beta_deg,
        "status": np.asarray(STATUS_NAMES)[logs.status],
        "verdict": np.where(ok, np.where(expected, "Expected", "Unexpected"), ""),
        **({"seed": logs.seed} if per_seed else {}),
    })
    return expected_vs_beta(table, ["t"])


def band_stats(beta: np.ndarray, pct: np.ndarray,
               band: float | tuple[float, float]) -> dict[str, Any]:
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


def outer_edges(beta: np.ndarray, pct: np.ndarray, band: float) -> dict[str, dict[str, Any]]:
    """Per side (``neg`` / ``pos``: betas below -band / above +band), where the curve stays at 0 %.

    Returns:
        per side: ``zero_from`` (the beta nearest the band from which every beta further out is
        at 0 % Expected; None if the outermost one is not), ``distance_deg`` (|zero_from| - band;
        if never 0 %: the outermost beta's distance + one beta step), ``spill`` (betas beyond the
        band before ``zero_from``; their number + 1 if never). Betas without an ok scenario (NaN)
        count as 0 %.
    """
    beta = np.asarray(beta, float)
    pct = np.asarray(pct, float)
    b0 = float(band)
    tol = 1e-9 * max(1.0, abs(b0))
    ub = np.unique(beta)
    step = float(np.min(np.diff(ub))) if len(ub) > 1 else 1.0
    out = {}
    for side, sel in (("neg", beta < -b0 - tol), ("pos", beta > b0 + tol)):
        d = np.abs(beta[sel]) - b0
        order = np.argsort(d)
        b, p, d = beta[sel][order], pct[sel][order], d[order]
        nonzero = np.flatnonzero(p > 0)  # NaN > 0 is False
        last = int(nonzero[-1]) if len(nonzero) else -1
        if last + 1 < len(b):
            out[side] = {"zero_from": float(b[last + 1]), "distance_deg": float(d[last + 1]),
                         "spill": last + 1}
        else:
            out[side] = {"zero_from": None,
                         "distance_deg": (float(d[-1]) if len(d) else 0.0) + step,
                         "spill": len(b) + 1}
    return out


def draw_stats(expected: np.ndarray, logs: Logs, band: float, outer: float) -> dict[str, Any]:
    """Verdicts over the logs of several draws, pooled and per draw (one draw = one seed).

    Args:
        expected: [N] bool, Expected per scenario of ``logs`` (non-ok scenarios are ignored).
        logs: the logs (seed-major: every seed holds the grid's points in the same order).
        band: B, the band |beta| <= B that must be 100 % Expected.
        outer: the |beta| from which the curve must be 0 % Expected (B + 3 for a tuning).

    Returns:
        dict with ``seeds`` ([first, last]), ``draws``, per beta ``beta_deg``, ``percent``
        (pooled), ``min_percent`` / ``max_percent`` (over the draws with an ok scenario there),
        ``n_ok``; ``in_band`` and ``out_of_band`` (|beta| >= outer), each with ``percent``
        (pooled), ``min_percent`` / ``max_percent`` (per draw) and ``draws_held`` (draws at
        100 % / at 0 % over the whole region); ``draws_held`` (both at once), ``seeds_not_held``;
        ``strip`` (:func:`band_stats` of the pooled curve, per side, with its :func:`outer_edges`).
    """
    ok = logs.status == STATUS_OK
    exp = np.asarray(expected, bool) & ok
    n_d = int(logs.seeds)
    n_p = len(ok) // n_d
    beta = logs.beta_deg
    betas = np.unique(beta)
    bi = np.searchsorted(betas, beta).reshape(n_d, n_p)
    ok2, exp2 = ok.reshape(n_d, n_p), exp.reshape(n_d, n_p)
    n_b = len(betas)
    per_ok = np.stack([np.bincount(bi[s][ok2[s]], minlength=n_b) for s in range(n_d)])
    per_exp = np.stack([np.bincount(bi[s][exp2[s]], minlength=n_b) for s in range(n_d)])
    with np.errstate(invalid="ignore", divide="ignore"):
        per_pct = np.where(per_ok > 0, 100.0 * per_exp / np.maximum(per_ok, 1), np.nan)
        pooled = np.where(per_ok.sum(0) > 0,
                          100.0 * per_exp.sum(0) / np.maximum(per_ok.sum(0), 1), np.nan)
    have = per_ok > 0
    lo = np.array([np.min(per_pct[have[:, j], j]) if have[:, j].any() else np.nan
                   for j in range(n_b)])
    hi = np.array([np.max(per_pct[have[:, j], j]) if have[:, j].any() else np.nan
                   for j in range(n_b)])
    tol = 1e-9 * max(1.0, abs(band), abs(outer))

    def region(sel_b: np.ndarray, full: bool) -> dict[str, Any]:
        m = ok2 & sel_b[bi]
        n_ok_s, n_exp_s = m.sum(1), (m & exp2).sum(1)
        with np.errstate(invalid="ignore", divide="ignore"):
            per = np.where(n_ok_s > 0, 100.0 * n_exp_s / np.maximum(n_ok_s, 1), np.nan)
        held = (n_exp_s == n_ok_s) if full else (n_exp_s == 0)  # no ok scenario: held
        tot = int(n_ok_s.sum())
        return {
            "percent": 100.0 * float(n_exp_s.sum()) / tot if tot else None,
            "min_percent": float(np.nanmin(per)) if np.any(n_ok_s > 0) else None,
            "max_percent": float(np.nanmax(per)) if np.any(n_ok_s > 0) else None,
            "n_ok": tot,
            "draws_held": int(held.sum()),
            "_held": held,
        }

    inb = region(np.abs(betas) <= band + tol, True)
    outb = region(np.abs(betas) >= outer - tol, False)
    both = inb.pop("_held") & outb.pop("_held")
    seeds = logs.seed.reshape(n_d, n_p)[:, 0]
    st = band_stats(betas, pooled, band)
    edges = outer_edges(betas, pooled, band)
    return {
        "seeds": [int(seeds[0]), int(seeds[-1])],
        "draws": n_d,
        "beta_deg": [float(b) for b in betas],
        "percent": [_num(x) for x in pooled],
        "min_percent": [_num(x) for x in lo],
        "max_percent": [_num(x) for x in hi],
        "n_ok": [int(x) for x in per_ok.sum(0)],
        "in_band": inb,
        "out_of_band": {"from_deg": float(outer), **outb},
        "draws_held": int(both.sum()),
        "seeds_not_held": [int(x) for x in seeds[~both]],
        "strip": {side: {**st[side], **{f"outer_{k}": v for k, v in edges[side].items()}}
                  for side in ("neg", "pos")},
        "always_expected_deg": st["always_expected"],
    }


def _num(x: float) -> float | None:
    """A float for JSON (None for NaN)."""
    return None if math.isnan(x) else float(x)
