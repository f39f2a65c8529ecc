"""jaxmon tune --uncertainty: thresholds that hold a band on every model draw (or a quantile of
them), checked on fresh draws the search never saw.

Fast tests run the robust search over hand-made per-scenario thresholds (no simulation; the
stored logs' verdicts come from the same thresholds); the slow ones tune on simulated draws of
the default uncertainty and check the claims with ``jm.sweep``, which simulates and classifies
every draw on its own."""

import importlib
import json

import numpy as np
import pytest
from _cli import run_cli

import jaxmon as jm
from jaxmon._src.analysis.tune_logs import Logs, Needs
from jaxmon._src.model.uncertainty import load_uncertainty

tune_mod = importlib.import_module("jaxmon._src.analysis.tune")
tune_logs = importlib.import_module("jaxmon._src.analysis.tune_logs")

# ---------------------------------------------------------------------------------------------
# the search over hand-made thresholds: one candidate, need_epsilon = 0.01 |beta| (+ 0.015 on
# draw 2, the outlier), every other threshold passed


HAND_BETAS = tuple(float(b) for b in np.arange(-6.0, 7.0))
ONE = {"a": [18.0], "m_max": [5], "m_c": [0], "xi": [0.1]}
BASE = jm.Tuning(m_max=5, m_c=0, a=18.0, epsilon=0.1, zeta=0.1, xi=0.1, e_m=0.1, iota=0.1)


def _hand(n_d=3, undecided=()):
    grid = jm.Grid((80.0, 100.0), (0.3,), HAND_BETAS, name="hand")
    pts = grid.points()
    n_p = len(pts["beta_deg"])
    n = n_d * n_p
    beta = np.tile(pts["beta_deg"], n_d)
    draw = np.repeat(np.arange(n_d), n_p)
    eps = 0.01 * np.abs(beta) + np.where(draw == 2, 0.015, 0.0)
    decided = np.ones((n, 1), bool)
    for d, b in undecided:  # (draw, beta): never reaches a verdict
        decided[(draw == d) & (beta == b), 0] = False
    needs = Needs(need_e_m=np.full((n, 1, 1, 1, 1), -np.inf), need_zeta=np.zeros((n, 1)),
                  need_epsilon=eps[:, None], need_iota=np.zeros((n, 1)), decided=decided,
                  bad=np.zeros(n, bool))
    logs = Logs(t=np.arange(451) * 1e-3, r=np.zeros((n, 451, 1)), q=None, e_vel=None, q_d=None,
                t_d=np.asarray(0.3), r_b=np.ones(1), status=np.zeros(n, np.int32),
                alpha_deg=np.tile(pts["alpha_deg"], n_d), x_imp=np.tile(pts["x_imp"], n_d),
                beta_deg=beta, seed=draw.astype(np.int64), grid=grid, seeds=n_d,
                config=jm.SimConfig(duration=0.45), simulate_s=0.0,
                uncertainty=load_uncertainty("default"), first_seed=0)
    fresh = logs._replace(seed=draw + n_d, first_seed=n_d)  # the same verdicts, seeds 3 .. 5
    return logs, fresh, needs


@pytest.fixture
def hand(monkeypatch):
    """tune() over _hand's logs: compute_needs gives the hand-made thresholds, classify_logs
    reads a tuning's verdicts off them (Expected iff every threshold passes)."""
    def setup(**kw):
        logs, fresh, needs = _hand(**kw)
        monkeypatch.setattr(tune_mod, "_NEEDS_CACHE", {})
        monkeypatch.setattr(tune_mod, "compute_needs", lambda *a, **k: needs)

        def classify(tu, lg):
            ok = (needs.decided[:, 0] & (needs.need_epsilon[:, 0] <= float(tu.epsilon))
                  & (needs.need_zeta[:, 0] <= float(tu.zeta)))
            return np.where(ok, int(jm.Mode.Expected), int(jm.Mode.Unexpected))[:, None]

        monkeypatch.setattr(tune_mod, "classify_logs", classify)
        return logs, fresh
    return setup


def test_every_draw_holds_the_band(hand):
    logs, fresh = hand()
    r = tune_mod.tune(1, logs=logs, heldout=fresh, base=BASE, **ONE)
    rep = r.report
    # the smallest epsilon keeping |beta| <= 1 on all 3 draws: draw 2's 0.01 + 0.015
    assert 0.025 <= r.tuning.epsilon <= 0.025 * (1 + 2e-9)
    assert rep["draws"]["held_by_search"] == [0, 1, 2] and rep["draws"]["dropped_seeds"] == []
    assert rep["tuned_on"]["in_band"]["percent"] == 100.0
    # |beta| = 2 stays Expected on draws 0 and 1 (0.02 <= 0.025), 0 % from |beta| 3 on
    i2 = rep["tuned_on"]["beta_deg"].index(2.0)
    assert rep["tuned_on"]["min_percent"][i2] == 0.0 and rep["tuned_on"]["max_percent"][i2] == 100
    assert rep["held"] == {"inner": True, "outer": {"neg": True, "pos": True},
                           "outer_zero_from_deg": {"neg": -3.0, "pos": 3.0}}
    assert rep["statement"][0].startswith("held: 100 % Expected for |beta| <= 1 deg and 0 % for "
                                          "|beta| >= 4 deg on 3 of the 3 tuned-on draws")
    assert rep["fresh"]["seeds"] == [3, 5] and rep["fresh"]["draws_held"] == 3


def test_quantile_leaves_out_the_worst_draw(hand):
    logs, fresh = hand()
    r = tune_mod.tune(1, logs=logs, heldout=fresh, base=BASE, quantile=0.6, **ONE)
    rep = r.report
    assert rep["quantile"] == 0.6 and rep["draws"]["kept"] == 2
    assert rep["draws"]["dropped_seeds"] == [2] and rep["draws"]["held_by_search"] == [0, 1]
    assert 0.01 <= r.tuning.epsilon <= 0.01 * (1 + 2e-9)  # draws 0 and 1 alone
    assert rep["tuned_on"]["draws_held"] == 2 and rep["tuned_on"]["seeds_not_held"] == [2]
    assert "quantile 0.6: at least 2 asked; the search left out seeds 2" in rep["statement"][0]


def test_a_draw_never_decided_in_band_narrows_the_band(hand):
    logs, fresh = hand(undecided=[(1, 1.0)])
    rep = tune_mod.tune(1, logs=logs, heldout=fresh, base=BASE, **ONE).report
    assert rep["band_deg"] == 1 and rep["band_held_deg"] == 0.0 and not rep["held"]["inner"]
    # the two scenarios at beta 1 of draw 1, named with the impacts their logs detect (none)
    assert rep["in_band_never_decided"] == [
        {"seed": 1, "alpha_deg": a, "x_imp": 0.3, "beta_deg": 1.0, "impacts_detected": 0}
        for a in (80.0, 100.0)]
    assert rep["statement"][0].startswith(
        "not held: 2 in-band scenario(s) on draw(s) 1 never reach a verdict (2 detect no impact "
        "at all, eq. 9), so no thresholds of the search keep 100 % Expected for |beta| <= 1 deg "
        "on 3 of the 3 tuned-on draws; the widest band they keep is |beta| <= 0 deg")
    assert rep["statement"][0].endswith("--quantile 0.666 would leave those draws out")
    # with one draw allowed out, that draw goes and the band holds on the other two
    rep = tune_mod.tune(1, logs=logs, heldout=fresh, base=BASE, quantile=2 / 3, **ONE).report
    assert rep["band_held_deg"] == 1 and rep["draws"]["dropped_seeds"] == [1]


def test_no_band_at_all(hand):
    logs, fresh = hand(undecided=[(d, 0.0) for d in range(3)])
    with pytest.raises(tune_mod.TuneError, match=r"nor for any band down to \|beta\| <= 0"):
        tune_mod.tune(1, logs=logs, heldout=fresh, base=BASE, **ONE)


def test_heldout_must_be_unseen_draws(hand):
    logs, _ = hand()
    with pytest.raises(tune_mod.TuneError, match=r"heldout: seeds \[0, 1, 2\] were tuned on"):
        tune_mod.tune(1, logs=logs, heldout=logs, base=BASE, **ONE)


def test_outputs_side_by_side(hand, tmp_path):
    logs, fresh = hand()
    r = tune_mod.tune(2, logs=logs, heldout=fresh, base=BASE, **ONE)
    tune_mod.write_outputs(r, tmp_path)
    for f in ("tuning.toml", "fig7.png", "expected_vs_beta.csv", "tune_report.csv", "tune.json"):
        assert (tmp_path / f).is_file(), f
    assert jm.load_tuning(tmp_path / "tuning.toml") == r.tuning
    head = (tmp_path / "tuning.toml").read_text().splitlines()[:3]
    assert head[0].startswith("# jaxmon tune --band 2 --uncertainty default --seeds 3")
    assert head[1] == "# " + r.report["statement"][0]
    rep = json.loads((tmp_path / "tune.json").read_text())
    tab = jm.read_csv(tmp_path / "tune_report.csv")
    assert tab.columns == tune_mod.REPORT_COLUMNS
    rows = {g: i for i, g in enumerate(tab["region"].tolist()) if g.endswith("_all")}
    for name, key in (("tuned", "tuned_on"), ("fresh", "fresh")):
        for reg, k in (("in_band_all", "in_band"), ("out_of_band_all", "out_of_band")):
            assert tab[f"{name}_percent"][rows[reg]] == rep[key][k]["percent"]
            assert tab[f"{name}_draws_held"][rows[reg]] == rep[key][k]["draws_held"]
    beta_rows = tab.where(np.isin(tab["region"], ["in_band", "strip", "out_of_band"]))
    assert beta_rows["beta_deg"].tolist() == list(HAND_BETAS)
    assert beta_rows["tuned_percent"].tolist() == rep["tuned_on"]["percent"]
    assert set(beta_rows["region"][np.abs(beta_rows["beta_deg"]) <= 2]) == {"in_band"}
    assert set(beta_rows["region"][np.abs(beta_rows["beta_deg"]) >= 5]) == {"out_of_band"}
    text = tune_mod.heldout_text(r.report)
    assert "tuned on, seeds 0..2" in text and "fresh, seeds 3..5" in text
    assert "|beta| >= 5" in text and "band held on" in text


@pytest.mark.parametrize("q", [0, -0.5, 1.5, float("nan"), "abc", True])
def test_bad_quantile_library(q):
    with pytest.raises(tune_mod.TuneError, match="quantile"):
        tune_mod.check_quantile(q)


# ---------------------------------------------------------------------------------------------
# the command line's input checks (no simulation)


# ---------------------------------------------------------------------------------------------
# on simulated draws of the default uncertainty, checked by jm.sweep (slow: the closed loop with
# drawn parameters and the sweep's block are compiled once each, ~1-2 min on 2 busy cores)

DURATION = 0.45
CONFIG = jm.SimConfig(duration=DURATION)
GRID = jm.Grid((80.0, 100.0), (0.3,), tuple(float(b) for b in range(-4, 5)), name="tiny")
SEARCH = {"a": [18.0, 100.0], "m_max": [5, 15], "m_c": [0, 15, 30], "xi": [0.075, 0.1]}
N = 2  # draws tuned on (seeds 0, 1) and fresh ones (seeds 2, 3)


@pytest.fixture(scope="module")
def drawn():
    logs = tune_mod.simulate_logs(GRID, N, config=CONFIG, uncertainty="default")
    return logs, tune_mod.simulate_heldout(logs)


@pytest.fixture(scope="module")
def tuned(drawn):
    logs, fresh = drawn
    return {q: tune_mod.tune(1, logs=logs, heldout=fresh, quantile=q, **SEARCH)
            for q in (1.0, 0.5)}


@pytest.fixture(scope="module")
def swept(tuned):
    """Both tunings through jm.sweep on seeds 0 .. 2N - 1: its own simulation of every draw."""
    res = jm.sweep({"all": tuned[1.0].tuning, "half": tuned[0.5].tuning}, GRID, 2 * N,
                   config=CONFIG, uncertainty="default")
    return res.table


def _percent(tab, name, seeds, beta):
    sel = ((tab["tuning"] == name) & np.isin(tab["seed"], seeds) & (tab["beta_deg"] == beta)
           & (tab["status"] == "ok"))
    return 100.0 * float(np.mean(tab["verdict"][sel] == "Expected"))


@pytest.mark.slow
def test_fresh_draws_are_disjoint_from_the_tuned_on_ones(drawn, tuned):
    logs, fresh = drawn
    assert sorted(set(logs.seed.tolist())) == [0, 1]
    assert sorted(set(fresh.seed.tolist())) == [2, 3]
    d = tuned[1.0].report["draws"]
    assert d["tuned_on_seeds"] == [0, 1] and d["fresh_seeds"] == [2, 3]
    # the draws differ from seed to seed (seed 0 nominal), as jaxmon sweep draws them
    u = logs.uncertainty
    assert np.all(np.asarray(u.draw(0)) == [1, 1, 1, 1, 1, 1, 0])
    assert len({tuple(np.asarray(u.draw(s)).tolist()) for s in range(4)}) == 4


@pytest.mark.slow
def test_robust_tuning_holds_the_band_on_every_draw_by_sweep(tuned, swept):
    rep = tuned[1.0].report
    assert rep["verify_mismatches"] == 0 and rep["held"]["inner"]
    tab = swept
    ok = tab["status"] == "ok"
    inb = (tab["tuning"] == "all") & (np.abs(tab["beta_deg"]) <= 1) & ok
    seen = inb & (tab["seed"] < N)
    assert seen.sum() == 2 * 3 * N and np.all(tab["verdict"][seen] == "Expected")
    # the report's tuned-on and fresh curves are the sweep's, beta by beta
    for key, seeds in (("tuned_on", [0, 1]), ("fresh", [2, 3])):
        s = rep[key]
        for b, p in zip(s["beta_deg"], s["percent"], strict=True):
            assert _percent(tab, "all", seeds, b) == p, (key, b)
    out = (tab["tuning"] == "all") & (np.abs(tab["beta_deg"]) >= 4) & ok & (tab["seed"] < N)
    n_out = int(np.sum(tab["verdict"][out] == "Expected"))
    assert 100.0 * n_out / out.sum() == rep["tuned_on"]["out_of_band"]["percent"]
    assert (n_out == 0) == all(rep["held"]["outer"].values())


@pytest.mark.slow
def test_quantile_relaxes_to_the_kept_draws(drawn, tuned, swept):
    logs, _ = drawn
    rep = tuned[0.5].report
    assert rep["draws"]["kept"] == 1 and len(rep["draws"]["held_by_search"]) == 1
    (kept,) = rep["draws"]["held_by_search"]
    assert rep["draws"]["dropped_seeds"] == [1 - kept]
    tab = swept
    sel = ((tab["tuning"] == "half") & (np.abs(tab["beta_deg"]) <= 1) & (tab["seed"] == kept)
           & (tab["status"] == "ok"))
    assert sel.sum() == 6 and np.all(tab["verdict"][sel] == "Expected")
    # its thresholds are the in-band maxima of the kept draw alone (for its structural fields),
    # at most those over both draws
    tu = tuned[0.5].tuning
    nd = tune_mod.compute_needs(logs, [float(tu.a)], [int(tu.m_max)], [int(tu.m_c)],
                                [float(tu.xi)])
    inb = (np.abs(logs.beta_deg) <= 1) & (logs.status == 0)
    for f, need in (("e_m", nd.need_e_m[:, 0, 0, 0, 0]), ("epsilon", nd.need_epsilon[:, 0]),
                    ("zeta", nd.need_zeta[:, 0])):
        m = float(np.max(need[inb & (logs.seed == kept)]))
        assert max(m, 0.0) <= float(getattr(tu, f)) <= max(m, 1e-9) * (1 + 2e-9) + 2e-12, f
        assert float(getattr(tu, f)) <= max(float(np.max(need[inb])), 1e-9) * (1 + 2e-9) + 2e-12


@pytest.mark.slow
def test_cli_robust_run(tmp_path, tuned):
    grid = tmp_path / "g.toml"
    grid.write_text("alpha_deg = [80, 100]\nx_imp = 0.3\n"
                    "beta_deg = {start = -4, stop = 4, step = 1}\n")
    out = tmp_path / "robust"
    rc, stdout, err = run_cli(["tune", "--band", "1", "--grid", str(grid), "--out", str(out),
                               "--uncertainty", "default", "--seeds", str(N), "--duration",
                               str(DURATION), "--a", "18,100", "--m-max", "5,15", "--m-c",
                               "0,15,30", "--xi", "0.075,0.1", "--no-progress", "--no-cache"])
    assert rc == 0, err
    for f in ("tuning.toml", "fig7.png", "expected_vs_beta.csv", "tune_report.csv", "tune.json"):
        assert (out / f).is_file(), f
    rep = json.loads((out / "tune.json").read_text())
    # the same draws as the library's: the same tuning and curves
    lib = tuned[1.0].report
    assert rep["tuning"] == lib["tuning"]
    assert rep["tuned_on"]["percent"] == lib["tuned_on"]["percent"]
    assert rep["fresh"]["percent"] == lib["fresh"]["percent"]
    assert rep["statement"][0] in stdout and "tuned on, seeds 0..1" in stdout
    assert "fresh, seeds 2..3" in stdout and "|beta| <= 1" in stdout
