"""``jaxmon monitor`` on simulated logs, bad logs, and the online API's reasons.

The simulated logs are written by ``jaxmon simulate --log`` (in-process, so the closed loop
compiles once per session); ``jaxmon monitor`` then reruns the momentum observer from the logged
torques with the NumPy reference robot model and Algorithm 1, sample by sample. Its verdict,
impact times and margin must equal ``jm.classify`` on the same simulated scenario.
"""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from _cli import run_cli as _run

import jaxmon as jm
from jaxmon._src.io.logs import read_robot_log, sidecar_path, write_log_csv
from jaxmon.reference.monitor import Mode
from jaxmon.reference.observer import momentum_observer
from jaxmon.reference.online import MODE_NAMES, OnlineMonitor, Sample
from jaxmon.reference.robot import gravity, load_robot
from jaxmon.reference.tuning import load_tuning

#: (alpha_deg, x_imp, beta_deg, noise seed or None)
SCENARIOS = {
    "b0": (90.0, 0.3, 0.0, None),
    "b8": (90.0, 0.3, 8.0, None),
    "a80": (80.0, 0.25, -6.0, None),
    "noisy": (90.0, 0.3, 2.0, 3),
}
TUNINGS = ("fig7a", "fig7b", "fig7c")
#: the reference observer on the logged (%.17g, i.e. exact) samples vs the JAX closed loop's r
R_ATOL = 1e-8  # Nm; observed ~1e-13 with |r| up to ~120 Nm




@pytest.fixture(scope="module")
def sims(tmp_path_factory):
    """{name: (csv path, jm.Log)}: each scenario written by ``jaxmon simulate --log``."""
    from jaxmon._src.model.params import scenario_with_noise

    d = tmp_path_factory.mktemp("monitor")
    cfg = jm.SimConfig()
    out = {}
    for name, (alpha, x, beta, seed) in SCENARIOS.items():
        path = d / f"{name}.csv"
        argv = ["simulate", "--alpha", str(alpha), "--x-imp", str(x), "--beta", str(beta)]
        if seed is not None:
            argv += ["--noise", "--seed", str(seed)]
        rc, _, err = _run([*argv, "--log", str(path)])
        assert rc == 0, err
        sc = jm.Scenario(alpha_deg=alpha, x_imp=x, beta_deg=beta, seed=seed or 0)
        if seed is not None:
            sc = scenario_with_noise(sc, cfg)
        out[name] = (path, jm.simulate(sc, cfg))
    return out


@pytest.mark.parametrize("tuning", TUNINGS)
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_verdict_equals_jax_classify(sims, name, tuning):
    path, log = sims[name]
    rc, out, err = _run(["monitor", str(path), "--tuning", tuning, "--json"])
    assert rc == 0, err
    rep = json.loads(out)
    ref = jm.classify(jm.tuning(tuning), log)
    t = np.asarray(log.t)
    assert rep["verdict"] == MODE_NAMES[int(ref.verdict)]
    assert rep["inst"] == MODE_NAMES[int(ref.inst[-1])]
    assert rep["post"] == MODE_NAMES[int(ref.post[-1])]
    np.testing.assert_array_equal(rep["impact_times"], t[np.asarray(ref.detected)])
    assert rep["n_samples"] == t.size and rep["notes"] == []
    mg = float(ref.margin)
    assert (rep["margin"] is None) == (not math.isfinite(mg))
    if rep["margin"] is not None:
        assert rep["margin"] == pytest.approx(mg, abs=1e-9)
    # the reasons agree with the verdict
    fails = [f for f in rep["failed_conditions"] if not f["superseded"]]
    if rep["verdict"] == "Expected":
        assert fails == []
    elif rep["verdict"] == "Unexpected":
        assert fails and all(f["condition"] in ("(10)", "(11)", "(12)", "(17)") for f in fails)
        if rep["inst"] == "Expected":  # then (17) decided
            assert {f["condition"] for f in fails} == {"(17)"}
            assert min(f["value"] if f["value"] < 0 else -f["value"] for f in fails) <= 0


def test_paper_cases(sims):
    """beta 0 is Expected and beta 8 Unexpected under fig7b (the paper's Fig. 6a)."""
    for name, want in (("b0", "Expected"), ("b8", "Unexpected")):
        rc, out, _ = _run(["monitor", str(sims[name][0])])
        assert rc == 0
        assert f"verdict: {want}" in out
    # with the plate turned flat onto the 8 deg surface, the configuration at the landing
    # impact is ~0.17 rad from q_d(t_d): eq. (11) rejects it (epsilon = 0.067 rad)
    assert "why: (11) ||q(t_j) - q_d|| = " in out and "> epsilon = 0.067 rad" in out


@pytest.mark.parametrize("name", ["b8", "noisy"])
def test_observer_reproduces_logged_r(sims, name):
    path, log = sims[name]
    lg = read_robot_log(path)
    r = momentum_observer(lg.robot, lg.K_O, lg.t, lg.q, lg.dq, lg.tau_J, lg.dtau_J)
    np.testing.assert_allclose(r, np.asarray(log.r), rtol=0, atol=R_ATOL)


def test_text_json_and_plot(sims, tmp_path):
    path, log = sims["b8"]
    png = tmp_path / "sub" / "fig6a.png"
    rc, out, err = _run(["monitor", str(path), "--plot", str(png)])
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0].startswith(f"log: {path}: 601 samples, dt = 1 ms")
    assert lines[1] == "verdict: Unexpected"
    det = np.asarray(log.t)[np.asarray(log.detected)]
    times = ", ".join(f"{x:.3f}" for x in det)
    assert f"detected impacts (eq. 9): {det.size} at [{times}] s (t_d = 0.250 s)" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rc, out, _ = _run(["monitor", str(path), "--json"])
    rep = json.loads(out)  # one JSON object, nothing else on stdout
    for key in ("verdict", "impact_times", "failed_conditions", "inst", "post", "margin"):
        assert key in rep


def test_log_without_optional_columns(sims, tmp_path):
    """No dtau_J_* (backward differences) and no theta / q_d: a verdict, with a note; the online
    API given dtau_J = None computes the very same estimate."""
    path = sims["b8"][0]
    lg = read_robot_log(path)
    sig = {"tau_J": lg.tau_J, "dq": lg.dq, "q": lg.q, "dq_d": lg.dq_d}  # column order free
    p2 = tmp_path / "slim.csv"
    write_log_csv(p2, lg.t, sig, json.loads(sidecar_path(path).read_text()))
    rc, out, err = _run(["monitor", str(p2), "--json"])
    assert rc == 0, err
    rep = json.loads(out)
    assert any("dtau_J estimated by backward differences" in s for s in rep["notes"])
    assert rep["verdict"] == "Unexpected"
    mon = OnlineMonitor("fig7b", lg.t_d, lg.q_d_impact, lg.r_b, lg.robot, lg.K_O)
    for k in range(lg.n_samples):
        mon.update(Sample(lg.t[k], lg.q[k], lg.dq[k], lg.tau_J[k], None, lg.dq_d[k]))
    assert mon.margin == rep["margin"] and mon.impact_times == rep["impact_times"]


# ------------------------------------------------------------------------------------------
# Bad logs: exit 2, one line on stderr naming the row / column
# ------------------------------------------------------------------------------------------

N = 3
T = 40


def _good(tmp_path, **meta_over):
    """A small valid planar log at 1 kHz (no simulation needed)."""
    rng = np.random.default_rng(0)
    t = np.arange(T) * 1e-3
    sig = {
        p: rng.normal(size=(T, N)) for p in ("q", "dq", "tau_J", "dtau_J", "theta", "q_d", "dq_d")
    }
    meta = {
        "format": "jaxmon-robot-log/1",
        "robot": "panda_planar",
        "n_joints": N,
        "dt": 1e-3,
        "t_d": 0.02,
        "q_d": [0.3, -2.0, 2.4],
        "r_b": [6000.0] * N,
        "K_O": 100.0,
    }
    meta.update(meta_over)
    path = tmp_path / "log.csv"
    write_log_csv(path, t, sig, meta)
    return path


def _edit(path, fn):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


def _set(path, line_no, col, value):
    """Set one field (line_no 1-based, the header is line 1)."""

    def fn(lines):
        j = lines[0].split(",").index(col)
        f = lines[line_no - 1].split(",")
        f[j] = value
        lines[line_no - 1] = ",".join(f)
        return lines

    _edit(path, fn)


def _drop_column(path, col):
    def fn(lines):
        j = lines[0].split(",").index(col)
        return [",".join(f for i, f in enumerate(s.split(",")) if i != j) for s in lines]

    _edit(path, fn)


def _bad_sidecar(path, **changes):
    sc = sidecar_path(path)
    meta = json.loads(sc.read_text())
    for k, v in changes.items():
        if v is None:
            meta.pop(k)
        else:
            meta[k] = v
    sc.write_text(json.dumps(meta))


def _add_joint(path):
    def fn(lines):
        return [lines[0] + ",q_4,dq_4,tau_J_4"] + [s + ",0,0,0" for s in lines[1:]]

    _edit(path, fn)


BAD = {
    "missing column": (lambda p: _drop_column(p, "dq_2"), "missing column(s) dq_2"),
    "missing time": (lambda p: _drop_column(p, "time"), "missing column(s) time"),
    "NaN": (lambda p: _set(p, 7, "tau_J_3", "nan"), "line 7 (sample 5), column tau_J_3"),
    "inf": (lambda p: _set(p, 12, "q_1", "-inf"), "line 12 (sample 10), column q_1"),
    "not a number": (lambda p: _set(p, 4, "dq_1", "abc"), "line 4 (sample 2), column dq_1"),
    "non-increasing time": (
        lambda p: _set(p, 9, "time", "0.006"),
        "line 9 (sample 7), column time",
    ),
    "irregular time": (
        lambda p: _set(p, 9, "time", "0.00703"),
        "line 9 (sample 7), column time: step",
    ),
    "wrong joint count (more)": (_add_joint, "column q_4 found, but robot 'panda_planar'"),
    "wrong joint count (fewer)": (
        lambda p: [_drop_column(p, f"{c}_3") for c in ("q", "dq", "tau_J")],
        "missing column(s) q_3, dq_3, tau_J_3",
    ),
    "partial optional group": (lambda p: _drop_column(p, "theta_2"), "theta_2"),
    "short row": (
        lambda p: _edit(p, lambda s: [*s[:5], s[5].rsplit(",", 1)[0], *s[6:]]),
        "line 6 (sample 4) has 21 fields; the header has 22",
    ),
    "empty file": (lambda p: p.write_text(""), "empty file"),
    "header only": (lambda p: _edit(p, lambda s: s[:1]), "no samples"),
    "missing sidecar": (lambda p: sidecar_path(p).unlink(), "log.json not found"),
    "invalid sidecar JSON": (lambda p: sidecar_path(p).write_text("{"), "invalid JSON"),
    "sidecar key missing": (
        lambda p: _bad_sidecar(p, t_d=None, K_O=None),
        "missing key(s) t_d, K_O",
    ),
    "sidecar q_d length": (lambda p: _bad_sidecar(p, q_d=[0.1, 0.2]), "'q_d' has 2 entries"),
    "sidecar robot": (lambda p: _bad_sidecar(p, robot="ur5"), "key 'robot' = 'ur5'"),
    "sidecar r_b": (lambda p: _bad_sidecar(p, r_b=-1.0), "key 'r_b'[0] = -1.0"),
    "sidecar n_joints": (lambda p: _bad_sidecar(p, n_joints=7), "key 'n_joints' = 7"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_log_exit_2_one_line(case, tmp_path):
    path = _good(tmp_path)
    rc, _, _ = _run(["monitor", str(path), "--json"])
    assert rc == 0  # the unedited log is fine
    edit, needle = BAD[case]
    edit(path)
    rc, out, err = _run(["monitor", str(path)])
    assert rc == 2, (out, err)
    assert len(err.strip().splitlines()) == 1, err
    assert needle in err, err
    assert "Traceback" not in err and out == ""


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--tuning", "fig9z"], "unknown tuning"),
        (["--plot", "x.pdf"], ".png"),
        (["--sidecar", "nope.json"], "nope.json not found"),
        (["--robot", "panda"], "is a log of 'panda_planar' (3 joints, its sidecar's robot); "
                               "allowed: a log of panda's 7 joints"),
        (["--robot", "ur5"], "invalid choice: 'ur5'"),
    ],
)
def test_bad_arguments(argv, needle, tmp_path):
    path = _good(tmp_path)
    rc, _, err = _run(["monitor", str(path), *argv])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


def test_robot_flag_accepts_the_logs_own_arm(tmp_path):
    path = _good(tmp_path)
    rc, out, err = _run(["monitor", str(path), "--robot", "panda_planar", "--json"])
    assert rc == 0 and '"verdict"' in out, err
    # a log of all seven joints (the arm at rest at a pose, no impact): --robot panda reads it,
    # --robot panda_planar refuses it
    q = np.array([0.0, -0.5, 0.0, -2.2, 0.0, 1.8, 0.8])
    seven = tmp_path / "seven.csv"
    cols = ["time"] + [f"{c}_{i}" for c in ("q", "dq", "tau_J") for i in range(1, 8)]
    rows = [[k * 1e-3, *q, *np.zeros(7), *np.zeros(7)] for k in range(300)]
    seven.write_text(",".join(cols) + "\n" + "\n".join(",".join(f"{v:.9g}" for v in r)
                                                      for r in rows) + "\n")
    seven.with_suffix(".json").write_text(json.dumps(
        {"robot": "panda", "t_d": 0.1, "q_d": q.tolist(), "r_b": 5740.0, "K_O": 100.0}))
    rc, out, err = _run(["monitor", str(seven), "--robot", "panda", "--json"])
    assert rc == 0 and json.loads(out)["verdict"] == "YetUnknown", (out, err)
    rc, _, err = _run(["monitor", str(seven), "--robot", "panda_planar"])
    assert rc == 2 and "is a log of 'panda' (7 joints" in err and err.count("\n") == 1, err


def test_no_such_log(tmp_path):
    rc, _, err = _run(
        [
            "monitor",
            str(tmp_path / "none.csv"),
            "--sidecar",
            str(_good(tmp_path).with_suffix(".json")),
        ]
    )
    assert rc == 2 and "no such file" in err


# ------------------------------------------------------------------------------------------
# The online API: one hand-built case per reason
# ------------------------------------------------------------------------------------------

ROBOT = load_robot("panda_planar")
Q0 = np.array([0.33, -2.07, 2.40])
G0 = gravity(ROBOT, Q0)
R_B = 200.0  # a 20 Nm torque step gives |dr/dt| ~ 1e3 Nm/s (K_O = 100): detected


def _static(steps, T=400, dq_d=None, dt=1e-3):
    """Samples of a robot at rest at Q0 whose tau_J steps by 20 Nm on joint 1 at `steps` [s]."""
    t = np.arange(T) * dt
    tau = np.tile(G0, (T, 1))
    for s in steps:
        tau[t >= s - 1e-9, 0] += 20.0
    z = np.zeros(N)
    dqd = z if dq_d is None else np.asarray(dq_d, float)
    return [Sample(float(t[k]), Q0, z, tau[k], z, dqd) for k in range(T)]


def _online(samples, q_d=Q0, t_d=0.1, tuning="fig7b"):
    mon = OnlineMonitor(tuning, t_d, q_d, R_B, ROBOT, 100.0)
    for s in samples:
        v = mon.update(s)
    return mon, v


def test_online_expected():
    mon, v = _online(_static([0.1]))
    assert v is Mode.Expected and mon.impact_times == [0.1]
    assert mon.failures == [] and mon.why()[0].startswith("all 1 impact(s) met")


def test_online_10_11_12():
    tp = load_tuning("fig7b")
    mon, v = _online(_static([0.3], T=500), t_d=0.1)  # |t_j - t_d| = 0.2 s > zeta = 0.1 s
    assert v == 2 and [f.condition for f in mon.failures] == ["(10)"]
    assert mon.failures[0].value == pytest.approx(0.2) and mon.failures[0].bound == tp.zeta
    mon, v = _online(_static([0.1]), q_d=Q0 + [0.1, 0.0, 0.0])  # 0.1 rad > epsilon 0.067
    assert v == 2 and [f.condition for f in mon.failures] == ["(11)"]
    assert "||q(t_j) - q_d|| = 0.1 rad > epsilon = 0.067 rad at impact 1" in mon.why()[0]
    mon, v = _online(_static([0.1, 0.25], T=500), t_d=0.17)  # 0.15 s > iota 0.1 s
    assert mon.impact_times == [0.1, 0.25]
    assert v == 2 and [(f.condition, f.impact) for f in mon.failures] == [("(12)", 2)]


def test_online_17_and_open_reasons():
    mon, v = _online(_static([0.1], dq_d=[0.0, 0.5, 0.0]))  # e_vel = -0.5 on joint 2
    assert v == 2 and mon.inst == 1 and mon.post == 2
    (f,) = mon.failures
    assert (f.condition, f.joint, f.impact) == ("(17)", 2, 1)
    assert 0.115 - 1e-12 <= f.t <= 0.116 + 1e-12  # (18): m_c = 15 samples (+ rounding) after
    mon, v = _online(_static([0.1], T=150))  # log ends 49 ms after the impact, xi = 100 ms
    assert v == 0 and mon.report()["failed_conditions"][0]["condition"] == "xi"
    assert "xi = 100 ms not yet elapsed after impact 1" in mon.why()[0]
    mon, v = _online(_static([]))
    assert v == 0 and mon.why() == ["no impact detected (9): |dr/dt| never crossed r_b from below"]


def test_online_bad_sample_leaves_state():
    mon, _ = _online(_static([0.1], T=50))
    k = mon.n_samples
    bad = Sample(0.0485, Q0, np.zeros(N), G0, None, np.zeros(N))  # t not after the last sample
    with pytest.raises(ValueError, match="allowed: finite and >"):
        mon.update(bad)
    with pytest.raises(ValueError, match=r"tau_J\[1\] = nan"):
        mon.update(Sample(0.05, Q0, np.zeros(N), [1.0, math.nan, 0.0]))
    assert mon.n_samples == k


def test_online_and_logs_run_without_jax(tmp_path):
    """A robot PC needs only NumPy: jaxmon._src.io.logs and the online monitor never load jax."""
    root = pathlib.Path(__file__).resolve().parents[2]
    path = _good(tmp_path)
    code = f"""
import sys, types
pkg = types.ModuleType("jaxmon"); pkg.__path__ = [{str(root / "jaxmon")!r}]
sys.modules["jaxmon"] = pkg
from jaxmon._src.io.logs import read_robot_log
from jaxmon.reference.online import OnlineMonitor, Sample
lg = read_robot_log({str(path)!r})
mon = OnlineMonitor("fig7b", lg.t_d, lg.q_d_impact, lg.r_b, lg.robot, lg.K_O)
for k in range(lg.n_samples):
    mon.update(Sample(lg.t[k], lg.q[k], lg.dq[k], lg.tau_J[k], None, lg.dq_d[k]))
bad = [m for m in sys.modules if m.split(".")[0] in ("jax", "jaxlib")]
assert not bad, bad
print("ok", mon.report()["verdict"])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0 and out.stdout.startswith("ok "), out.stderr


# slow: the 7-joint closed loop's compilation (~20 s) and a 0.45 s run; .ci/run
@pytest.mark.slow
def test_seven_joint_simulated_log_reclassifies_to_the_same_verdict(tmp_path):
    """A 7-joint run of the JAX loop written as a robot log and read back by ``jaxmon monitor
    --robot panda`` (the NumPy online monitor, all seven joints) gets the JAX classifier's
    verdict and impact times."""
    from jaxmon._src.io.logs import write_robot_log

    cfg = jm.SimConfig(robot="panda", duration=0.45, substeps=10, sensor_noise=False)
    sc = jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=1.0, gamma_deg=1.0)
    log = jm.simulate(sc, cfg)
    assert int(log.status) == 0 and log.q.shape[1] == 7
    tun = jm.tuning("fig7c")
    out = jm.classify(tun, log)
    path = tmp_path / "run7.csv"
    write_robot_log(path, jax_to_numpy(log), cfg, sc)
    rc, stdout, err = _run(["monitor", str(path), "--robot", "panda", "--tuning", "fig7c",
                            "--json"])
    assert rc == 0, err
    rep = json.loads(stdout)
    assert rep["verdict"] == jm.Mode(int(out.verdict)).name
    det = np.asarray(log.t)[np.asarray(out.detected)]
    np.testing.assert_allclose(rep["impact_times"], det, atol=1e-9)


def jax_to_numpy(tree):
    import jax

    return jax.tree_util.tree_map(np.asarray, tree)
