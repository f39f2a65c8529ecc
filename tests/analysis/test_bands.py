"""jaxmon._src.analysis.bands: the 0 % edges of a curve and the per-draw statistics a robust
tuning reports, on hand-made verdicts (no simulation)."""

import math

import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.analysis.bands import draw_stats, outer_edges
from jaxmon._src.analysis.tune_logs import Logs

BETAS = np.arange(-5.0, 6.0)


def test_outer_edges_need_every_beta_beyond_at_zero():
    # 0 % at +3 but 10 % at +4: the positive side is at 0 % only from +5 on
    pct = np.array([0, 0, 0, 20, 100, 100, 100, 0, 0, 10, 0], float)
    e = outer_edges(BETAS, pct, 1)
    assert e["pos"] == {"zero_from": 5.0, "distance_deg": 4.0, "spill": 3}
    assert e["neg"] == {"zero_from": -3.0, "distance_deg": 2.0, "spill": 1}


def test_outer_edges_never_zero_and_nan():
    pct = np.array([np.nan, 0, 5, 50, 100, 100, 100, 50, 30, 20, 10], float)
    e = outer_edges(BETAS, pct, 1)
    # never 0 % on the positive side: one step past the outermost beta, spill = betas + 1
    assert e["pos"] == {"zero_from": None, "distance_deg": 5.0, "spill": 5}
    # a beta without an ok scenario (NaN) counts as 0 %
    assert e["neg"]["zero_from"] == -4.0 and e["neg"]["spill"] == 2
    assert outer_edges(BETAS, np.zeros(11), 0)["neg"] == {"zero_from": -1.0, "distance_deg": 1.0,
                                                         "spill": 0}


def _logs(expected_per_draw, status=None):
    """Logs of len(expected_per_draw) draws over a grid of 2 alphas x BETAS (seed-major), with
    only what draw_stats reads filled in."""
    grid = jm.Grid((80.0, 100.0), (0.3,), tuple(BETAS), name="hand")
    pts = grid.points()
    n_d = len(expected_per_draw)
    n_p = len(pts["beta_deg"])
    exp = np.concatenate([np.asarray(e, bool) for e in expected_per_draw])
    st = np.zeros(n_d * n_p, np.int32) if status is None else np.asarray(status, np.int32)
    logs = Logs(t=None, r=None, q=None, e_vel=None, q_d=None, t_d=None, r_b=None, status=st,
                alpha_deg=np.tile(pts["alpha_deg"], n_d), x_imp=np.tile(pts["x_imp"], n_d),
                beta_deg=np.tile(pts["beta_deg"], n_d), seed=np.repeat(np.arange(3, 3 + n_d), n_p),
                grid=grid, seeds=n_d, config=jm.SimConfig(), simulate_s=0.0, first_seed=3)
    return exp, logs, pts["beta_deg"]


def test_draw_stats_pooled_and_per_draw():
    _, _, beta = _logs([np.zeros(22)])
    held = np.abs(beta) <= 1  # Expected exactly on the band
    leaky = held | ((beta == 2) & (np.arange(22) % 2 == 0)) | (beta == -5)  # one alpha at +2
    exp, logs, _ = _logs([held, leaky])
    s = draw_stats(exp, logs, band=1, outer=4)
    assert s["seeds"] == [3, 4] and s["draws"] == 2
    i2, i5 = s["beta_deg"].index(2.0), s["beta_deg"].index(-5.0)
    assert s["percent"][i2] == 25.0 and s["min_percent"][i2] == 0.0
    assert s["max_percent"][i2] == 50.0
    assert s["percent"][i5] == 50.0 and s["max_percent"][i5] == 100.0
    assert s["in_band"] == {"percent": 100.0, "min_percent": 100.0, "max_percent": 100.0,
                            "n_ok": 12, "draws_held": 2}
    # |beta| >= 4: 4 betas x 2 alphas per draw; the second draw is Expected at -5 (2 of 8)
    assert s["out_of_band"]["from_deg"] == 4.0
    assert s["out_of_band"]["percent"] == 100.0 * 2 / 16
    assert s["out_of_band"]["min_percent"] == 0.0 and s["out_of_band"]["max_percent"] == 25.0
    assert s["out_of_band"]["draws_held"] == 1
    assert s["draws_held"] == 1 and s["seeds_not_held"] == [4]
    assert s["always_expected_deg"] == [-1.0, 1.0]
    assert s["strip"]["pos"]["outer_zero_from"] == 3.0
    assert s["strip"]["neg"]["outer_zero_from"] is None  # 50 % at the outermost beta


def test_draw_stats_skips_failed_runs():
    _, _, beta = _logs([np.zeros(22)])
    exp, logs, _ = _logs([np.abs(beta) <= 1] * 2,
                         status=np.r_[np.where(beta == 0, 1, 0), np.zeros(22)])
    s = draw_stats(exp, logs, band=1, outer=4)
    i0 = s["beta_deg"].index(0.0)
    assert s["n_ok"][i0] == 2 and s["percent"][i0] == 100.0
    assert s["in_band"]["n_ok"] == 10 and s["in_band"]["draws_held"] == 2


@pytest.mark.parametrize("band", [0, 2])
def test_draw_stats_regions_partition_consistently(band):
    rng = np.random.default_rng(band)
    exp, logs, _ = _logs([rng.random(22) < 0.5 for _ in range(3)])
    s = draw_stats(exp, logs, band=band, outer=band + 3)
    b = np.asarray(s["beta_deg"])
    pct, n = np.asarray(s["percent"]), np.asarray(s["n_ok"])
    inb = np.abs(b) <= band
    assert math.isclose(s["in_band"]["percent"], np.sum(pct[inb] * n[inb]) / np.sum(n[inb]))
    out = np.abs(b) >= band + 3
    assert math.isclose(s["out_of_band"]["percent"], np.sum(pct[out] * n[out]) / np.sum(n[out]))
    assert all(lo <= p <= hi for lo, p, hi in zip(s["min_percent"], s["percent"],
                                                  s["max_percent"], strict=True))
