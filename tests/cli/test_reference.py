"""``jaxmon reference`` on constructed nominal logs (no simulation): two exact rigid motions of the
planar Panda with an external torque step planted at different samples, written as jaxmon CSV
logs; the command's JSON summary (impact times, ante-impact velocity, the jump 50 ms after
impact, the window) against the values computed from the constructed arrays, the reference
file it writes, and its one-line errors (exit 2). The round trip through ``jaxmon monitor
--reference`` on simulated runs is in tests/monitor/test_datadriven.py."""

import json

import numpy as np
import pytest
from _cli import run_cli

import jaxmon.reference as ref
from jaxmon._src.io.logs import write_log_csv
from jaxmon._src.io.robot_log import LOG_FORMAT

DT, K_O, R_B, T = 1e-3, 200.0, 2000.0, 260
ROBOT = ref.load_robot("panda_planar")
T_D, Q_D = 0.085, [0.3, -2.0, 2.2]


def _motion(ks, phase):
    """Exact samples (tau_J from the reference's inverse dynamics) of a smooth motion with a
    30 Nm external torque step on every joint from sample ``ks`` (|dr/dt| ~ K_O 30 > r_b)."""
    t = np.arange(T) * DT
    w = np.linspace(2.0, 4.0, 3)
    q = 0.3 * np.sin(w * t[:, None] + phase) + np.array(Q_D)
    qd = 0.3 * w * np.cos(w * t[:, None] + phase)
    qdd = -0.3 * w**2 * np.sin(w * t[:, None] + phase)
    tau = np.array([ref.inverse_dynamics(ROBOT, q[k], qd[k], qdd[k]) for k in range(T)])
    tau_J = tau - 30.0 * (np.arange(T) >= ks)[:, None]
    return t, {"q": q, "dq": qd, "tau_J": tau_J, "dtau_J": np.zeros((T, 3))}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("reference")
    meta = {"format": LOG_FORMAT, "robot": "panda_planar", "n_joints": 3, "dt": DT, "t_d": T_D,
            "q_d": Q_D, "r_b": [R_B] * 3, "K_O": K_O,
            "joint_names": ["panda_joint2", "panda_joint4", "panda_joint6"]}  # fmt: skip
    out = []
    for name, ks, phase in (("a", 80, 0.0), ("b", 90, 0.1)):
        t, sig = _motion(ks, phase)
        write_log_csv(d / f"{name}.csv", t, sig, meta)
        out.append((d / f"{name}.csv", ks, sig["dq"]))
    return d, out


def test_summary_from_the_constructed_runs(runs, tmp_path):
    d, logs = runs
    out = tmp_path / "ref.json"
    rc, stdout, err = run_cli(["reference", "--from", *(str(p) for p, _, _ in logs),
                               "--out", str(out), "--json"])  # fmt: skip
    assert rc == 0, err
    s = json.loads(stdout)
    ks = [k for _, k, _ in logs]
    dqs = [dq for _, _, dq in logs]
    assert s["n_runs"] == 2 and s["robot"] == "panda_planar" and s["dt"] == DT
    np.testing.assert_allclose(s["impact_times"], [k * DT for k in ks], rtol=1e-12)
    minus = np.mean([dq[k - 1] for dq, k in zip(dqs, ks)], axis=0)  # the sample before impact
    np.testing.assert_allclose(s["dq_minus"], minus, rtol=1e-12)
    post50 = np.mean([dq[k + 50] for dq, k in zip(dqs, ks)], axis=0)
    np.testing.assert_allclose(s["jump_50ms"], post50 - minus, rtol=1e-9, atol=1e-12)
    assert s["window"] == pytest.approx((T - max(ks) - 1) * DT)  # the shortest run's end
    assert s["bias"] == 0.0 and s["out"] == str(out)
    saved = json.loads(out.read_text())
    assert saved["robot"] == "panda_planar" and saved["t_d"] == T_D


def test_bias_and_window(runs, tmp_path):
    d, logs = runs
    base = ["reference", "--from", *(str(p) for p, _, _ in logs), "--json"]
    rc, o0, _ = run_cli([*base, "--out", str(tmp_path / "r0.json"), "--window", "0.1"])
    rc1, o1, _ = run_cli([*base, "--out", str(tmp_path / "r1.json"), "--window", "0.1",
                          "--bias", "0.5"])  # fmt: skip
    assert rc == rc1 == 0
    s0, s1 = json.loads(o0), json.loads(o1)
    assert s0["window"] == pytest.approx(0.1) and s1["bias"] == 0.5
    np.testing.assert_allclose(s1["jump_50ms"], 1.5 * np.asarray(s0["jump_50ms"]), rtol=1e-12)
    rc, text, _ = run_cli([*base[:-1], "--out", str(tmp_path / "r2.json")])
    assert rc == 0 and text.startswith("reference: 2 run(s) of robot panda_planar, aligned at")
    assert "[0.080, 0.090] s" in text and text.rstrip().endswith(f"wrote {tmp_path / 'r2.json'}")


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--out", "r.txt"], "--out 'r.txt': the file name must end in .json"),
        (["--out", "r.json", "--window", "nan"], "--window = nan is not finite"),
        (["--out", "r.json", "--window", "-0.1"], "--window = -0.1; allowed: >= 0 [s]"),
        (["--out", "r.json", "--bias", "-1"], "--bias = -1; allowed: > -1"),
        (["--out", "r.json", "--window", "5"], "window = 5 s; allowed: 0 .. 0.169 s"),
        (["--out", "r.json", "--max-gap", "-1"], "--max-gap = -1; allowed: an integer >= 0"),
    ],
)
def test_bad_input_one_line(runs, tmp_path, monkeypatch, extra, match):
    monkeypatch.chdir(tmp_path)
    _, logs = runs
    rc, out, err = run_cli(["reference", "--from", *(str(p) for p, _, _ in logs), *extra])
    assert rc == 2 and out == "" and err.count("\n") == 1 and match in err, err
    assert not (tmp_path / "r.json").exists()


def test_missing_from_is_an_argparse_error():
    rc, _, err = run_cli(["reference", "--out", "r.json"])
    assert rc == 2 and "the following arguments are required: --from" in err
