"""Expected-vs-beta curves and their figures of merit (what :func:`jaxmon._src.analysis.tune` scores).

- :func:`curve`: the Expected percentage per beta of one set of verdicts over stored logs, as
  :func:`jaxmon._src.io.results.expected_vs_beta` computes it for a sweep (Fig. 7).
- :func:`band_stats`: for a band |beta| <= B (or an interval of beta), whether it is 100 %
  Expected, the contiguous always-Expected range around it and, per side, the first 0 % beta,
  the ambiguous strip and the spill (the search's score).
- :func:`widest_full_run`: the widest contiguous 100 % Expected range of a curve.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxmon._src.analysis.tune_logs import Logs
from jaxmon._src.io.results import Table, expected_vs_beta
from jaxmon._src.plant.simulate import STATUS_NAMES, STATUS_OK


def curve(expected: np.ndarray, logs: Logs) -> Table:
    """Expected percentage per beta (ok scenarios only), as :func:`jaxmon._src.io.results.expected_vs_beta`."""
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
