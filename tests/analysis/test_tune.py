"""jaxmon._src.analysis.tune: the search's found tuning re-classified gives the reported curve,
its thresholds are the in-band maxima, the robust arguments at their defaults leave the nominal
tuner as it is, the band statistics, and bad input as one-line TuneErrors."""

import importlib

import numpy as np
import pytest
from tune_cases import CONFIG, GRID, SEARCH

import jaxmon as jm

# `jaxmon._src.analysis.tune` the attribute is the function
tune_mod = importlib.import_module("jaxmon._src.analysis.tune")


@pytest.fixture(scope="module")
def logs(tune_logs_tiny):
    return tune_logs_tiny


@pytest.fixture(scope="module")
def result(logs):
    return tune_mod.tune(1, logs=logs, **SEARCH)


def test_found_tuning_reclassified_gives_reported_curve(logs, result):
    r = result.report
    assert r["verify_mismatches"] == 0 and r["in_band_ok"]
    v = tune_mod.classify_logs(result.tuning, logs)[:, 0]
    for b in GRID.beta_deg:
        sel = (logs.beta_deg == b) & (logs.status == 0)
        pct = 100.0 * np.mean(v[sel] == int(jm.Mode.Expected))
        (row,) = [e for e in r["expected_vs_beta"] if e["beta_deg"] == b]
        assert row["expected_percent"] == pct
        if abs(b) <= 1:
            assert pct == 100.0
    ae = r["always_expected_deg"]
    assert ae[0] <= -1 and ae[1] >= 1
    # the record holds every candidate; the chosen one is the best feasible score
    rec = [c for c in r["search"]["record"] if c["feasible"]]
    # base values already in
    assert len(r["search"]["record"]) == r["search"]["candidates"] == 2 * 2 * 3 * 2
    best = min(c["spill_neg"] + c["spill_pos"] for c in rec)
    st = result.stats
    assert st["neg"]["spill"] + st["pos"]["spill"] == best


def test_nominal_tuning_unchanged_by_the_robust_arguments(logs, result):
    """No uncertainty and quantile 1 is the nominal tuner: the same report (timings aside) and
    none of a robust tuning's keys; a quantile below 1 needs model draws."""
    again = tune_mod.tune(1, logs=logs, uncertainty=None, quantile=1.0, **SEARCH)
    a, b = dict(result.report), dict(again.report)
    a.pop("timing_s")
    b.pop("timing_s")
    assert a == b and again.tuning == result.tuning
    assert not {"uncertainty", "quantile", "fresh", "tuned_on", "statement"} & set(a)
    with pytest.raises(tune_mod.TuneError, match="only with an uncertainty"):
        tune_mod.tune(1, logs=logs, quantile=0.9, **SEARCH)
    with pytest.raises(tune_mod.TuneError, match="differs from the one the logs were simulated"):
        tune_mod.tune(1, logs=logs, uncertainty="default", **SEARCH)


def test_minimal_thresholds_are_the_in_band_maxima(logs, result):
    tu = result.tuning
    nd = tune_mod.compute_needs(logs, [float(tu.a)], [int(tu.m_max)], [int(tu.m_c)], [float(tu.xi)])
    inb = np.abs(logs.beta_deg) <= 1
    for f, need in (("e_m", nd.need_e_m[:, 0, 0, 0, 0]), ("epsilon", nd.need_epsilon[:, 0]),
                    ("zeta", nd.need_zeta[:, 0])):
        m = float(np.max(need[inb]))
        assert m <= float(getattr(tu, f)) <= m * (1 + 2e-9) + 2e-12, f


def test_band_stats():
    beta = np.arange(-4.0, 5.0)
    pct = np.array([50, 100, 100, 100, 100, 100, 30, 10, 0], float)
    st = tune_mod.band_stats(beta, pct, 1)
    assert st["in_band_ok"] and st["always_expected"] == [-3.0, 1.0]
    assert st["neg"]["first_zero_beta"] is None and st["neg"]["ambiguous_betas"] == [-4.0]
    assert st["neg"]["spill"] == 4  # 3 betas beyond the band, never 0 %
    assert st["pos"]["first_zero_beta"] == 4.0 and st["pos"]["strip_width_deg"] == 2.0
    assert st["pos"]["spill"] == 2
    assert tune_mod.widest_full_run(beta, pct) == (-3.0, 1.0)


@pytest.mark.parametrize("band", [-1, "abc", float("nan"), 3.5, True])
def test_bad_band_library(logs, band):
    with pytest.raises(tune_mod.TuneError, match="band"):
        tune_mod.tune(band, logs=logs, **SEARCH)


def test_unreachable_band(logs):
    # with xi longer than the log after the impact, nothing is ever decided
    with pytest.raises(tune_mod.TuneError, match="no tuning of the search reaches 100 %"):
        tune_mod.tune(1, logs=logs, xi=[0.3], a=[18.0], m_max=[15], m_c=[15],
                      base=jm.tuning("fig7b").replace(xi=0.3))


def test_library_refuses_a_request_too_big_for_memory(logs, monkeypatch):
    """jm.tune over stored logs: the threshold pass is refused before it is computed (here with
    the available memory made small), naming the candidates."""
    from jaxmon import runtime

    monkeypatch.setattr(runtime, "available_memory", lambda: 2.0**20)
    monkeypatch.setattr(tune_mod, "_NEEDS_CACHE", {})
    with pytest.raises(tune_mod.TuneError, match=r"the tuning run needs about .* candidates"):
        tune_mod.tune(1, logs=logs, **SEARCH)
    with pytest.raises(tune_mod.TuneError, match="the tuning run needs about"):
        tune_mod.simulate_logs(GRID, config=CONFIG)


@pytest.mark.parametrize("bad", [5.0, "5.0"])
def test_search_values_not_a_sequence(logs, bad):
    # a scalar where a list of search values belongs: one-line TuneError naming the value
    args = dict(SEARCH)
    args["a"] = bad
    with pytest.raises(tune_mod.TuneError, match=r"a search values .*not a sequence"):
        tune_mod.tune(2, logs=logs, **args)
