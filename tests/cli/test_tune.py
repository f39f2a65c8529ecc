"""``jaxmon tune``: the tuning it writes loads and ``jaxmon sweep --tuning FILE`` reproduces its
curve exactly; each bad argument (nominal and ``--uncertainty``) is one line on stderr and exit
2; a request too large for memory is refused before anything is simulated."""

import importlib
import json

import numpy as np
import pytest
from _cli import run_cli
from tune_cases import DURATION, GRID_TOML

import jaxmon as jm
from jaxmon.cli import main

tune_mod = importlib.import_module("jaxmon._src.analysis.tune")
tune_logs = importlib.import_module("jaxmon._src.analysis.tune_logs")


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


@pytest.mark.slow  # a tune and a sweep through the CLI (~7 s); .ci/run
def test_cli_writes_loadable_tuning_that_sweep_runs(tmp_path, capsys):
    grid = tmp_path / "g.toml"
    grid.write_text(GRID_TOML)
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
    assert len(err.splitlines()) == 1 and err.startswith(
        "jaxmon tune: error: the tuning run needs about")
    assert "7161 grid points x 100000000 seed(s) = 716100000000 scenarios" in err
    assert "available; allowed: fewer grid points or seeds" in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--uncertainty", "default", "--quantile", "0"], "--quantile '0'; allowed: 0 < Q <= 1"),
        (["--uncertainty", "default", "--quantile", "1.5"], "--quantile '1.5'; allowed"),
        (["--uncertainty", "default", "--quantile", "nan"], "--quantile 'nan'; allowed"),
        (["--uncertainty", "default", "--quantile", "half"], "--quantile 'half': must be a"),
        (["--quantile", "0.5"], "only with --uncertainty default|FILE.toml"),
        (["--uncertainty", "nope.toml"], "uncertainty file 'nope.toml' not found"),
        (["--uncertainty", "default", "--seeds", "0"], "--seeds 0; allowed: an integer >= 1"),
    ],
)
def test_cli_robust_bad_input_exits_2(tmp_path, args, match):
    out = tmp_path / "o"
    rc, stdout, err = run_cli(["tune", "--band", "2", "--grid", "small", "--out", str(out),
                               "--no-progress", "--no-cache", *args])
    err = err.strip()
    assert rc == 2 and not stdout and not out.exists()
    assert len(err.splitlines()) == 1 and err.startswith("jaxmon tune: error:"), err
    assert match in err, err


def test_cli_bad_uncertainty_file(tmp_path):
    bad = tmp_path / "u.toml"
    bad.write_text('["world.robot.K"]\ndist = "gauss"\nspread = 0.1\n')
    rc, _, err = run_cli(["tune", "--band", "2", "--grid", "small", "--uncertainty", str(bad),
                          "--out", str(tmp_path / "o"), "--no-progress", "--no-cache"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "dist = 'gauss'" in err


def test_cli_refuses_a_robust_request_too_big_for_memory(tmp_path, monkeypatch):
    """The tuned-on logs, the fresh draws' logs and the thresholds: refused in one line, exit 2,
    before anything is simulated or the output folder is created."""
    def no_sim(*args, **kwargs):
        raise AssertionError("simulated")

    monkeypatch.setattr(tune_mod, "simulate_logs", no_sim)
    out = tmp_path / "o"
    rc, stdout, err = run_cli(["tune", "--band", "2", "--seeds", "100000000", "--uncertainty",
                               "default", "--out", str(out), "--no-progress", "--no-cache"])
    err = err.strip()
    assert rc == 2 and not stdout and not out.exists()
    assert len(err.splitlines()) == 1 and err.startswith("jaxmon tune: error: the tuning run needs")
    assert "716100000000 scenarios x" in err and "(and 716100000000 held-out scenarios)" in err
