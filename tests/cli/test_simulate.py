"""``jaxmon simulate``: verdict output, plots, the robot log, bad input -> exit 2.

Runs the CLI in-process (``jaxmon.cli.main``), so the closed loop compiles once per session and is
shared with ``plant/test_simulate.py``.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import json
import pathlib

import numpy as np
import pytest

import jaxmon as jm
from jaxmon.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _columns(n: int) -> list[str]:
    cols = ["time"]
    for prefix in ("q", "dq", "tau_J", "dtau_J", "theta", "q_d", "dq_d"):
        cols += [f"{prefix}_{i}" for i in range(1, n + 1)]
    return cols


@pytest.fixture(scope="module")
def nominal_run(tmp_path_factory):
    """One nominal run with --out and --log: (exit code, stdout, out dir, csv path)."""
    d = tmp_path_factory.mktemp("sim")
    buf = io.StringIO()  # capsys is function-scoped: capture by hand
    with contextlib.redirect_stdout(buf):
        rc = main(
            [
                "simulate",
                "--alpha",
                "90",
                "--x-imp",
                "0.3",
                "--beta",
                "0",
                "--out",
                str(d / "plots"),
                "--log",
                str(d / "run.csv"),
            ]
        )
    return rc, buf.getvalue(), d / "plots", d / "run.csv"


def test_prints_verdict_and_impacts(nominal_run):
    rc, out, _, _ = nominal_run
    assert rc == 0
    assert "verdict: Expected" in out
    log = jm.simulate(jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=0.0))
    det = np.asarray(log.t)[np.asarray(log.detected)]
    times = ", ".join(f"{x:.3f}" for x in det)
    assert f"detected impacts (eq. 9): {det.size} at [{times}] s" in out
    assert "instantaneous (eq. 10-12): Expected" in out
    assert "time window (eq. 17-18): Expected" in out


def test_writes_plots(nominal_run):
    _, _, plots, _ = nominal_run
    for name in ("fig4.png", "fig6a.png"):
        p = plots / name
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name


def test_robot_log_format(nominal_run):
    _, _, _, path = nominal_run
    cfg = jm.SimConfig()
    with open(path, newline="") as f:
        header = next(csv.reader(f))
    assert header == _columns(3)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (cfg.n_steps, len(header))
    np.testing.assert_allclose(np.diff(data[:, 0]), cfg.dt, rtol=0, atol=1e-12)
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["robot"] == "panda_planar" and meta["n_joints"] == 3
    par = jm.default_params(cfg)
    assert meta["dt"] == cfg.dt and meta["K_O"] == float(par.monitor.K_O)
    assert meta["t_d"] == float(par.task.t_d)
    assert meta["r_b"] == [float(par.monitor.r_b)] * 3 and meta["columns"] == header
    assert meta["joint_names"] == ["panda_joint2", "panda_joint4", "panda_joint6"]
    # the values are the simulated log's, to full precision
    log = jm.simulate(jm.Scenario())
    col = {name: data[:, j] for j, name in enumerate(header)}
    for prefix, field in (
        ("q", "q"),
        ("dq", "qd"),
        ("tau_J", "tau_J"),
        ("dtau_J", "dtau_J"),
        ("theta", "theta"),
        ("q_d", "q_d"),
        ("dq_d", "qd_d"),
    ):
        got = np.stack([col[f"{prefix}_{i}"] for i in (1, 2, 3)], 1)
        np.testing.assert_array_equal(got, np.asarray(getattr(log, field)), err_msg=prefix)
    np.testing.assert_array_equal(meta["q_d"], np.asarray(log.q_d_impact))


def test_robot_log_reclassifies_to_same_verdict(nominal_run):
    """The robot log's round trip, on the JAX side: r from the log's columns gives the same
    verdict."""
    _, _, _, path = nominal_run
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    meta = json.loads(path.with_suffix(".json").read_text())
    header = meta["columns"]
    cols = {name: data[:, j] for j, name in enumerate(header)}
    block = lambda p: np.stack([cols[f"{p}_{i}"] for i in (1, 2, 3)], 1)
    log = jm.simulate(jm.Scenario())
    out = jm.run_monitor(
        jm.tuning("fig7b"),
        jm.MonitorInput(
            t=cols["time"], r=np.asarray(log.r), q=block("q"), qd=block("dq"),
            qd_d=block("dq_d"), t_d=meta["t_d"], q_d=np.asarray(meta["q_d"]),
            r_b=np.asarray(meta["r_b"]),
        ),
    )
    assert int(out.verdict) == int(jm.classify(jm.tuning("fig7b"), log).verdict)


def test_tuning_file_noise_and_seed(tmp_path, capsys):
    f = tmp_path / "t.toml"
    jm.save_tuning(jm.tuning("fig7c"), f)
    rc = main(["simulate", "--beta", "10", "--tuning", str(f), "--noise", "--seed", "3"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "noise on" in out and "seed = 3" in out
    assert "verdict: Unexpected" in out


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--alpha", "0"], "--alpha"),
        (["--alpha", "180"], "--alpha"),
        (["--alpha", "-10"], "--alpha"),
        (["--alpha", "nan"], "not finite"),
        (["--x-imp", "nan"], "not finite"),
        (["--beta", "inf"], "not finite"),
        (["--x-imp", "2.0"], "not feasible"),
        (["--tuning", "fig9z"], "unknown tuning"),
        (["--tuning", "missing.toml"], "missing.toml"),
        (["--seed", "-1"], "--seed"),
        (["--log", "out.txt"], ".csv"),
        (["--alpha", "ninety"], "invalid float"),
        (["--substeps", "0"], "--substeps = 0; allowed: an integer >= 1"),
        (["--param", "world.mu=-0.1"], "Params.world.mu = -0.1; allowed: >= 0"),
        (["--param", "world.v_stick=0"], "Params.world.v_stick = 0.0; allowed: > 0"),
        (["--gamma", "3"], "--gamma = 3; allowed: 0 with --robot panda_planar"),
        (["--robot", "kuka"], "invalid choice: 'kuka'"),
        (["--robot", "panda", "--gamma", "nan"], "--gamma = nan is not finite"),
        (["--robot", "panda", "--gamma", "70"],
         "Scenario.gamma_deg = 70.0; allowed: -60 < gamma_deg < 60"),
    ],
)
def test_bad_input_one_line_exit_2(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:  # argparse errors exit, UsageError returns 2
        raise SystemExit(main(["simulate", *argv]))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert needle in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_experiment_fig4_fig6(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "fig4_fig6", ROOT / "experiments" / "fig4_fig6.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main([str(tmp_path)]) == 0
    for name in (
        "fig4_expected.png",
        "fig4_unexpected.png",
        "fig6a.png",
        "fig4_expected.csv",
        "fig6a_expected.csv",
        "fig6a_unexpected.csv",
        "summary.json",
    ):
        assert (tmp_path / name).is_file(), name
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["expected"]["verdict"] == "Expected" and s["unexpected"]["verdict"] == "Unexpected"
    d = np.genfromtxt(tmp_path / "fig6a_unexpected.csv", delimiter=",", names=True)
    assert d["fails_2"].any()  # (17) fails for beta = 8 deg: the red shade is drawn
