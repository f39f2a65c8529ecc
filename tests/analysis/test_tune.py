"""jaxmon._src.analysis.tune: exact per-scenario thresholds, the found tuning re-classified gives the reported
curve, the TOML runs with ``jaxmon sweep --tuning FILE``, bad input exits 2."""

import importlib
import json
from typing import NamedTuple

import numpy as np
import pytest
from _cli import run_cli

import jaxmon as jm
from jaxmon._src.analysis.margin import margin_parts
from jaxmon._src.monitor.monitor import run_monitor
from jaxmon.cli import main

tune_mod = importlib.import_module("jaxmon._src.analysis.tune")  # `jaxmon._src.analysis.tune` the attribute is the function

DURATION = 0.45
CONFIG = jm.SimConfig(duration=DURATION)
# 2 alpha x 1 x_imp x 7 beta = 14 scenarios, 1 deg apart around 0
GRID = jm.Grid((80.0, 100.0), (0.3,), (-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0), name="tiny")
SEARCH = {"a": [18.0, 100.0], "m_max": [5, 15], "m_c": [0, 15, 30], "xi": [0.075, 0.1]}


@pytest.fixture(scope="module")
def logs():
    return tune_mod.simulate_logs(GRID, config=CONFIG)


@pytest.fixture(scope="module")
def result(logs):
    return tune_mod.tune(1, logs=logs, **SEARCH)


class _Log(NamedTuple):
    t: object
    r: object
    q: object
    qd: object
    qd_d: object
    t_d: object
    q_d_impact: object
    r_b: object
    status: object


def _log(logs, s):
    e = logs.e_vel[s]
    return _Log(logs.t, logs.r[s], logs.q[s], e, np.zeros_like(e), logs.t_d, logs.q_d[s],
                logs.r_b, logs.status[s])


def _verdict(logs, s, tu):
    e = logs.e_vel[s]
    return int(run_monitor(tu, logs.t, logs.r[s], logs.q[s], e, np.zeros_like(e), logs.t_d,
                           logs.q_d[s], logs.r_b).verdict)


def test_thresholds_equal_margin_parts(logs):
    """The batched thresholds are jaxmon._src.analysis.margin's need_* (e_m bit-exact, the norm of (11) to the
    last bit or two: XLA sums its 3 squares in an order of its own)."""
    A, M, MC, XI = [30.0, 18.0], [5, 15], [0, 15], [0.1]
    nd = tune_mod.compute_needs(logs, A, M, MC, XI)
    for s in range(0, len(logs.status), 3):
        for ia, a in enumerate(A):
            for im, m in enumerate(M):
                for ic, mc in enumerate(MC):
                    tu = jm.Tuning(m_max=m, m_c=mc, a=a, epsilon=0.1, zeta=0.1, xi=0.1, e_m=0.1,
                                   iota=0.1)
                    p = margin_parts(tu, _log(logs, s), max_window=15)
                    assert float(p.need_e_m) == nd.need_e_m[s, 0, ia, im, ic]
                    assert bool(p.decided) == nd.decided[s, 0]
        np.testing.assert_allclose(nd.need_epsilon[s, 0], float(p.need_epsilon), rtol=1e-15)
        assert nd.need_zeta[s, 0] == float(p.need_zeta)
        assert nd.need_iota[s, 0] == float(p.need_iota)


def test_verdict_flips_at_thresholds(logs):
    """Just above a scenario's threshold -> Expected, just below -> Unexpected (the others loose)."""
    nd = tune_mod.compute_needs(logs, [18.0], [15], [15], [0.1])
    loose = {"m_max": 15, "m_c": 15, "a": 18.0, "xi": 0.1, "epsilon": 10.0, "zeta": 10.0,
             "e_m": 100.0, "iota": 10.0}
    checked = {"e_m": 0, "epsilon": 0, "zeta": 0, "iota": 0}
    for s in range(len(logs.status)):
        assert nd.decided[s, 0] and not nd.bad[s]
        needs = {"e_m": nd.need_e_m[s, 0, 0, 0, 0], "epsilon": nd.need_epsilon[s, 0],
                 "zeta": nd.need_zeta[s, 0], "iota": nd.need_iota[s, 0]}
        for f, v in needs.items():
            if not v > 1e-6:  # e.g. a single impact: (12) cannot fail
                continue
            above = jm.Tuning(**{**loose, f: float(v) * (1 + 1e-12)})
            below = jm.Tuning(**{**loose, f: float(v) * (1 - 1e-12)})
            assert _verdict(logs, s, above) == int(jm.Mode.Expected), (s, f)
            assert _verdict(logs, s, below) == int(jm.Mode.Unexpected), (s, f)
            checked[f] += 1
        # e_m is bit-exact: at the threshold Expected, one ulp below Unexpected
        v = float(needs["e_m"])
        if v > 0:
            assert _verdict(logs, s, jm.Tuning(**{**loose, "e_m": v})) == int(jm.Mode.Expected)
            assert _verdict(logs, s, jm.Tuning(**{**loose, "e_m": float(np.nextafter(v, 0))})) \
                == int(jm.Mode.Unexpected)
    # with the calibrated physics the envelope holds 0 strictly (need_e_m <= 0, nothing to flip)
    # in most of the tiny grid; 4 of 14 scenarios need e_m > 0 (measured)
    assert checked["e_m"] >= 3 and checked["epsilon"] >= 10 and checked["zeta"] >= 10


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
    assert len(r["search"]["record"]) == r["search"]["candidates"] == 2 * 2 * 3 * 2  # base values already in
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


def test_first_seed_and_held_out_seeds(logs):
    later = tune_mod.simulate_logs(GRID, 2, config=CONFIG, first_seed=3)
    assert later.first_seed == 3 and later.seed.tolist() == [3] * 14 + [4] * 14
    assert not np.array_equal(later.r[:14], logs.r)  # seed 3's sensor noise
    fresh = tune_mod.simulate_heldout(logs)  # the next seeds: 1 here
    assert fresh.first_seed == 1 and set(fresh.seed.tolist()) == {1}
    with pytest.raises(tune_mod.TuneError, match="first_seed = -1"):
        tune_mod.simulate_logs(GRID, 1, config=CONFIG, first_seed=-1)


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


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--band", "-2"], "must be a finite number of degrees >= 0"),
        (["--band", "two"], "must be a number"),
        (["--band", "11"], "cannot be reached on grid paper"),
        (["--band", "2", "--grid", "nope"], "unknown grid 'nope'"),
        (["--band", "2", "--base", "fig9"], "unknown tuning 'fig9'"),
    ],
)
def test_cli_bad_input_exits_2(capsys, args, match):
    assert main(["tune", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err and err.startswith("jaxmon tune: error:")


def test_cli_writes_loadable_tuning_that_sweep_runs(tmp_path, capsys):
    grid = tmp_path / "g.toml"
    grid.write_text("alpha_deg = [80, 100]\nx_imp = 0.3\nbeta_deg = {start = -3, stop = 3, step = 1}\n")
    out = tmp_path / "tuned"
    rc = main(["tune", "--band", "1", "--grid", str(grid), "--out", str(out), "--duration",
               str(DURATION), "--a", "18,100", "--m-max", "5,15", "--m-c", "0,15,30", "--xi",
               "0.075,0.1", "--no-progress", "--no-cache", "--cpu-devices", "1"])
    assert rc == 0, capsys.readouterr().err
    assert "always Expected for beta" in capsys.readouterr().out
    for f in ("tuning.toml", "fig7.png", "tune.json", "expected_vs_beta.csv"):
        assert (out / f).is_file()
    assert not (out / "tune_report.csv").exists()  # a robust tuning's file only
    tu = jm.load_tuning(out / "tuning.toml")
    rep = json.loads((out / "tune.json").read_text())
    assert rep["tuning"] == tu.as_dict() and rep["band_deg"] == 1.0
    assert {"neg", "pos"} <= set(rep["strip"]) and rep["search"]["record"]
    sw = tmp_path / "sweep"
    rc = main(["sweep", "--grid", str(grid), "--tuning", str(out / "tuning.toml"), "--out", str(sw),
               "--duration", str(DURATION), "--no-progress", "--no-cache"])
    assert rc == 0, capsys.readouterr().err
    evb = jm.read_csv(sw / "expected_vs_beta.csv")
    got = dict(zip(evb["beta_deg"].tolist(), evb["expected_percent"].tolist(), strict=True))
    want = {e["beta_deg"]: e["expected_percent"] for e in rep["expected_vs_beta"]}
    assert got == want  # the sweep reproduces the tuned curve exactly
    res = jm.read_csv(sw / "results.csv")
    ok = res["status"] == "ok"
    assert np.array_equal(res["margin"][ok] >= 0, res["verdict"][ok] == "Expected")


def test_cli_refuses_a_request_too_big_for_memory(tmp_path, monkeypatch):
    """A huge --seeds: the whole logs (scenarios x steps x r, q, e_vel, t) and the thresholds
    cannot fit; refused in one line with its size, exit 2, before anything is simulated or the
    output folder is created (jaxmon.runtime.tune_memory)."""
    def no_sim(*args, **kwargs):
        raise AssertionError("simulated")

    monkeypatch.setattr(tune_mod, "simulate_logs", no_sim)
    out = tmp_path / "o"
    rc, stdout, err = run_cli(["tune", "--band", "2", "--seeds", "100000000", "--out", str(out),
                               "--no-progress", "--no-cache"])
    assert rc == 2 and not stdout
    err = err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("jaxmon tune: error: the tuning run needs about")
    assert "7161 grid points x 100000000 seed(s) = 716100000000 scenarios" in err
    assert "available; allowed: fewer grid points or seeds" in err
    assert not out.exists()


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
