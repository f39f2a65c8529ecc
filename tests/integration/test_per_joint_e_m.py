"""Per-joint e_m: a tuning's e_m as n values, through the JAX monitor, the margin,
the sweep, the tuner and the NumPy reference.

- [e, e, e] gives exactly the scalar e's verdicts, codes, envelopes and margins (JAX, margin
  hard and soft, NumPy reference, sweep);
- a constructed log where only joint 2's velocity error leaves the band: only e_m,2 matters,
  and the margins are the closed-form ones;
- JAX == NumPy reference with random per-joint e_m on random logs;
- d mu / d e_m,i of the soft margin vs central differences;
- wrong length / negative entry: one clear line (library ValueError, CLI exit 2);
- ``jaxmon tune --per-joint-e-m`` on a tiny grid: n values, a table, verified, never less
  sharp than the scalar tuner with the same structural fields.
"""

import importlib
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tune_cases import CONFIG, DURATION, GRID, GRID_TOML, SyntheticLog

import jaxmon as jm
from jaxmon._src.analysis.margin import margin_parts
from jaxmon._src.monitor.monitor import run_monitor
from jaxmon.cli import main

reference = importlib.import_module("jaxmon.reference")
tune_mod = importlib.import_module("jaxmon._src.analysis.tune")

N = 3
E, U, Y = int(jm.Mode.Expected), int(jm.Mode.Unexpected), int(jm.Mode.YetUnknown)


def _tuning(e_m, **kw):
    base = {"m_max": 10, "m_c": 5, "a": 20.0, "epsilon": 0.5, "zeta": 0.1, "xi": 0.05,
            "e_m": e_m, "iota": 0.1}
    return jm.Tuning(**{**base, **kw})


def _constructed(c=(0.05, -0.2, 0.1), T=200, k_imp=60):
    """A log with one impact at sample k_imp (a residual step on joint 1) and a CONSTANT velocity
    error e_vel = c (so lb = ub = c up to rounding of eq. 16: a (1 - a dt) c + a dt c)."""
    t = 0.1 + 1e-3 * np.arange(T)
    r = np.zeros((T, N))
    r[k_imp:, 0] = 1.0  # |dr| = 1000 >= r_b at k_imp only (eq. 9)
    qd_d = 0.2 * np.sin(np.linspace(0.0, 2.0, T))[:, None] * np.array([1.0, -0.5, 0.3])
    qd = qd_d + np.asarray(c)
    q_d = np.array([0.1, -0.2, 0.3])
    q = np.broadcast_to(q_d, (T, N)).copy()
    return SyntheticLog(t, r, q, qd, qd_d, float(t[k_imp]), q_d, np.full(N, 100.0), 0)


def _run(tu, lg, **kw):
    return run_monitor(tu, lg.monitor_input(), **kw)


def _ref(tu, lg):
    return reference.run_monitor(tu, lg.t, lg.r, lg.q, lg.qd, lg.qd_d, lg.t_d, lg.q_d_impact,
                                 lg.r_b)


# ------------------------------------------------------------------------------------------
# the tuning: TOML lists, validation


def test_toml_list_round_trip_and_reference_load(tmp_path):
    tu = jm.tuning("fig7b").replace(e_m=[0.1, 0.2, 0.3])
    assert tu.per_joint_e_m and isinstance(tu.e_m, np.ndarray) and tu.e_m.shape == (3,)
    p = tmp_path / "pj.toml"
    jm.save_tuning(tu, p)
    assert "e_m = [" in p.read_text()
    back = jm.load_tuning(p)
    assert back.as_dict() == tu.as_dict() and back.as_dict()["e_m"] == [0.1, 0.2, 0.3]
    assert reference.load_tuning(p).e_m == (0.1, 0.2, 0.3)
    # a scalar still means every joint, and as_dict keeps it a float
    assert jm.tuning("fig7b").as_dict()["e_m"] == 0.1 and not jm.tuning("fig7b").per_joint_e_m


@pytest.mark.parametrize(
    ("e_m", "match"),
    [
        ([0.1, -0.2, 0.1], r"Tuning.e_m = \[0.1, -0.2, 0.1\]: joint 2's value -0.2 is not allowed; "
                           r"each entry must be a number >= 0"),
        ([0.1, float("nan"), 0.1], "joint 2's value nan is not allowed"),
        ([], r"Tuning.e_m = \[\]: must be one number >= 0 \[rad/s\] for every joint, or a list"),
        ([0.1, True], "must be one number >= 0"),
        ([[0.1, 0.2]], "must be one number >= 0"),
    ],
)
def test_bad_per_joint_values(e_m, match):
    with pytest.raises(ValueError, match=match):
        jm.tuning("fig7b").replace(e_m=e_m)


def test_wrong_length_is_one_line_naming_value_and_allowed():
    lg = _constructed()
    tu = _tuning([0.3, 0.3])
    want = (r"run_monitor: tuning.e_m = \[0.3, 0.3\]: 2 values for 3 joints; allowed: one number "
            r">= 0 \[rad/s\] \(every joint\) or a list of 3 numbers >= 0, one per joint")
    with pytest.raises(ValueError, match=want) as exc:
        _run(tu, lg)
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="margin_parts: tuning.e_m = .*2 values for 3 joints"):
        margin_parts(tu, lg)
    with pytest.raises(ValueError, match=r"Tuning.e_m = \[0.3, 0.3\]: 2 values for 3 joints"):
        tu.validate(n=3)
    with pytest.raises(ValueError, match=r"tuning.e_m = \[0.3, 0.3\]: 2 values for 3 joints"):
        _ref(tu, lg)
    with pytest.raises(ValueError,
                       match="entry 2 \\(joint 2\\) = -0.1; allowed: finite values >= 0"):
        reference.as_tuning({**jm.tuning("fig7b").as_dict(), "e_m": [0.1, -0.1, 0.1]})
    with pytest.raises(ValueError, match="different lengths"):
        jm.stack_tunings([_tuning([0.1, 0.2]), _tuning([0.1, 0.2, 0.3])])


@pytest.mark.parametrize(
    ("e_m", "match"),
    [("[0.1, -0.2, 0.1]", "joint 2's value -0.2 is not allowed"),
     ("[0.1, 0.2]", r"e_m = \[0.1, 0.2\]: 2 values for 3 joints")],
)
def test_cli_bad_e_m_exits_2(tmp_path, capsys, e_m, match):
    d = jm.tuning("fig7b").as_dict()
    p = tmp_path / "bad.toml"
    p.write_text("".join(f"{k} = {e_m if k == 'e_m' else v}\n" for k, v in d.items()))
    assert main(["sweep", "--grid", "small", "--tuning", str(p), "--out", str(tmp_path / "o"),
                 "--no-progress", "--no-cache"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("jaxmon sweep: error:"), err
    assert str(p) in err or "bad" in err
    assert __import__("re").search(match, err), err


# ------------------------------------------------------------------------------------------
# a constructed case: only joint 2 violates


def test_constructed_only_the_violating_joint_matters():
    lg = _constructed(c=(0.05, -0.2, 0.1))
    cases = {  # e_m -> expected verdict
        0.15: U,  # scalar: joint 2's ub + e_m = -0.05 < 0
        (0.15, 0.25, 0.15): E,  # joint 2 widened: Expected
        (0.06, 0.25, 0.11): E,  # joints 1, 3 narrowed but still above |c_i|
        (0.25, 0.15, 0.25): U,  # joints 1, 3 widened, joint 2 not: still Unexpected
        (0.04, 0.25, 0.15): U,  # now joint 1 violates instead (|c_1| = 0.05)
        0.25: E,
    }
    for e_m, want in cases.items():
        tu = _tuning(list(e_m) if isinstance(e_m, tuple) else e_m)
        out = _run(tu, lg)
        assert int(out.n_impacts) == 1 and int(out.verdict) == want, e_m
        assert int(_ref(tu, lg).verdict) == want, e_m
        em = np.broadcast_to(np.asarray(e_m, float), (N,))
        # the smallest (17) slack: min_i (e_m,i - |c_i|), the envelope being c up to rounding
        np.testing.assert_allclose(float(out.margin17), np.min(em - np.abs([0.05, -0.2, 0.1])),
                                   rtol=0, atol=1e-12)
        p = margin_parts(tu, lg)
        assert bool(p.decided) and (float(p.mu) >= 0) == (want == E), e_m
        np.testing.assert_allclose(float(p.post), np.min((em - np.abs([0.05, 0.2, 0.1])) / em),
                                   rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.asarray(p.need_e_m_joint), [0.05, 0.2, 0.1], rtol=0,
                                   atol=1e-12)
        assert float(p.need_e_m) == float(np.max(p.need_e_m_joint))
    # the online monitor names joint 2, and only joint 2
    from jaxmon.reference.online import OnlineMonitor

    mon = OnlineMonitor(
        _tuning([0.25, 0.15, 0.25]), lg.t_d, lg.q_d_impact, lg.r_b, "panda_planar", 1.0)
    mon.monitor.reset()
    fails = []
    for k in range(len(lg.t)):
        mon.monitor.update(lg.t[k], lg.r[k], lg.q[k], lg.qd[k], lg.qd_d[k])
        if mon.monitor.post is reference.Mode.UNEXPECTED and not fails:
            mon.impact_times.append(mon.monitor.t_j)
            mon._on_envelope(lg.t[k])
            fails = mon.failures
    assert [f.joint for f in fails] == [2] and "ub + e_m = -0.05" in fails[0].message


def test_equal_per_joint_is_exactly_the_scalar_on_a_constructed_log():
    lg = _constructed()
    for e in (0.0, 0.15, 0.2, 0.3):
        a, b = _run(_tuning(e), lg), _run(_tuning([e] * N), lg)
        for f in a._fields:
            np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)), f)
        pa, pb = margin_parts(_tuning(e), lg), margin_parts(_tuning([e] * N), lg)
        for f in pa._fields:  # the hard margin: bit for bit
            np.testing.assert_array_equal(np.asarray(getattr(pa, f)), np.asarray(getattr(pb, f)),
                                          f)
        # the soft one to the last bits (XLA rounds x / T differently for a scalar and an [n] T)
        sa, sb = margin_parts(_tuning(e), lg, 0.05), margin_parts(_tuning([e] * N), lg, 0.05)
        np.testing.assert_allclose(float(sa.mu), float(sb.mu), rtol=1e-14, atol=0)


# ------------------------------------------------------------------------------------------
# JAX == NumPy reference, random logs


def _random_cases(n, count, seed):
    from monitor_cases import case as _case

    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(count):
        tu, args, kind = _case(rng, n)
        e_vel = args[3] - args[4]
        # per-joint e_m around each joint's own error scale, some 0
        scale = np.abs(e_vel).max(axis=0)
        e_m = rng.uniform(0.0, 1.2, n) * scale * (rng.random(n) > 0.1)
        cases.append((tu.replace(e_m=[float(x) for x in e_m]), args, kind))
    return cases


@pytest.mark.parametrize(("n", "count"), [(3, 160), (7, 40)])
def test_jax_equals_reference_with_per_joint_e_m(n, count):
    from monitor_cases import compare as _compare

    cases = _random_cases(n, count, 2000 + n)
    verdicts = _compare(cases)
    seen = {v for _, v in verdicts}
    assert E in seen and U in seen, seen
    # and the hard margin's sign is the verdict (jaxmon._src.analysis.margin, decided logs)
    for tu, a, _ in cases[:40]:
        lg = SyntheticLog(*a, status=0)
        p = margin_parts(tu, lg, max_window=16)
        v = int(_run(tu, lg, max_window=16).verdict)
        assert (float(p.mu) >= 0) == (v == E)
        if bool(p.decided):  # (17) over the window holds iff e_m,i >= need_i on every joint
            holds = bool(np.all(np.asarray(tu.e_m) >= np.asarray(p.need_e_m_joint)))
            assert holds == (float(p.post) >= 0)


def test_equal_per_joint_is_exactly_the_scalar_on_random_logs():
    from monitor_cases import case as _case

    rng = np.random.default_rng(77)
    cases = [_case(rng, N) for _ in range(60)]
    batch_s = jm.stack_tunings([c[0] for c in cases])
    batch_p = jm.stack_tunings([c[0].replace(e_m=[float(c[0].e_m)] * N) for c in cases])
    assert batch_p.e_m.shape == (60, N)
    args = [jnp.stack([jnp.asarray(c[1][i], float) for c in cases]) for i in range(8)]
    run = jax.vmap(lambda tu, *a: run_monitor(tu, jm.MonitorInput(*a), max_window=16))
    a, b = run(batch_s, *args), run(batch_p, *args)
    for f in a._fields:
        np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)), f)
    for tu, arg, _ in cases:
        ra = reference.run_monitor(tu, *arg)
        rb = reference.run_monitor(tu.replace(e_m=[float(tu.e_m)] * N), *arg)
        assert ra.margin17 == rb.margin17 and ra.margin == rb.margin
        assert np.array_equal(ra.impact, rb.impact)
        assert np.array_equal(ra.post, rb.post)


# ------------------------------------------------------------------------------------------
# gradient of the soft margin w.r.t. the per-joint e_m


def test_soft_margin_gradient_wrt_per_joint_e_m_vs_finite_differences():
    lg = _constructed(c=(0.05, -0.2, 0.1))
    T = 0.05
    base = _tuning([0.12, 0.3, 0.18])

    def mu(e_m):
        return margin_parts(base.replace(e_m=e_m), lg, T, max_window=10).mu

    e0 = jnp.asarray([0.12, 0.3, 0.18])
    g = np.asarray(jax.grad(mu)(e0))
    assert np.all(np.isfinite(g)) and np.all(g > 0)  # more margin on any joint: larger mu
    h = 1e-6
    fd = np.array([(float(mu(e0.at[i].add(h))) - float(mu(e0.at[i].add(-h)))) / (2 * h)
                   for i in range(N)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7)
    # joint 4 is the tightest ((e_m - |c|) / e_m = 1/3 against 0.58 and 0.44), so it dominates
    # the softmin
    assert g[1] > g[0] and g[1] > g[2]


# ------------------------------------------------------------------------------------------
# simulated logs: sweep and tuner

SEARCH = {"a": [18.0, 100.0], "m_max": [5, 15], "m_c": [0, 15], "xi": [0.075, 0.1]}


@pytest.fixture
def logs(tune_logs_tiny):
    return tune_logs_tiny


@pytest.mark.slow  # two sweeps (~6 s); .ci/run
def test_sweep_per_joint_equal_is_scalar_and_manifest_lists_it(tmp_path):
    tu = jm.tuning("fig7b")
    res = jm.sweep({"scalar": tu, "pj": tu.replace(e_m=[float(tu.e_m)] * N),
                    "pj2": tu.replace(e_m=[0.1, 0.5, 0.1])},
                   GRID, config=CONFIG, out_dir=tmp_path / "sw")
    t = res.table
    s, p, p2 = (t.where(t["tuning"] == k) for k in ("scalar", "pj", "pj2"))
    for c in ("verdict", "inst", "post", "n_impacts", "first_impact_t", "margin", "margin17"):
        a, b = s[c], p[c]
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), c
    # widening joint 4 alone can only turn Unexpected into Expected
    assert np.all((s["verdict"] != "Expected") | (p2["verdict"] == "Expected"))
    man = json.loads((tmp_path / "sw" / "manifest.json").read_text())
    em = {d["name"]: d["e_m"] for d in man["tunings"]}
    assert em == {"scalar": 0.1, "pj": [0.1, 0.1, 0.1], "pj2": [0.1, 0.5, 0.1]}


def test_tune_per_joint_vs_scalar(logs):
    sc = tune_mod.tune(1, logs=logs, **SEARCH)
    pj = tune_mod.tune(1, logs=logs, per_joint_e_m=True, **SEARCH)
    assert pj.tuning.per_joint_e_m and np.shape(pj.tuning.e_m) == (N,)
    assert pj.report["verify_mismatches"] == 0 and pj.report["in_band_ok"]
    assert pj.report["per_joint_e_m"] and not sc.report["per_joint_e_m"]
    # candidate by candidate: the scalar threshold is the largest per-joint one, and the
    # per-joint tuning never has more Expected scenarios outside the band
    key = ("a", "m_max", "m_c", "xi")
    rs = {tuple(c[k] for k in key): c for c in sc.report["search"]["record"] if c["feasible"]}
    rp = {tuple(c[k] for k in key): c for c in pj.report["search"]["record"] if c["feasible"]}
    assert rs.keys() == rp.keys() and rs
    for k, c in rs.items():
        assert max(rp[k]["e_m"]) == c["e_m"]
        for f in ("epsilon", "zeta", "iota"):
            assert rp[k][f] == c[f]
        assert rp[k]["n_expected_outside_band"] <= c["n_expected_outside_band"]
    assert (pj.stats["neg"]["spill"] + pj.stats["pos"]["spill"]
            <= sc.stats["neg"]["spill"] + sc.stats["pos"]["spill"])
    # the per-joint thresholds are the in-band maxima of need_e_m_joint
    # (jaxmon._src.analysis.margin)
    tu = pj.tuning
    inb = np.abs(logs.beta_deg) <= 1
    need = []
    for s in np.flatnonzero(inb):
        e = logs.e_vel[s]
        lg = SyntheticLog(logs.t, logs.r[s], logs.q[s], e, np.zeros_like(e), logs.t_d, logs.q_d[s],
                  logs.r_b, logs.status[s])
        need.append(np.asarray(margin_parts(tu, lg).need_e_m_joint))
    m = np.max(need, axis=0)
    assert np.all(m <= tu.e_m) and np.all(tu.e_m <= np.maximum(m, 0) * (1 + 2e-9) + 2e-12)


def test_cli_tune_per_joint_writes_n_values_and_a_table(tmp_path, capsys):
    grid = tmp_path / "g.toml"
    grid.write_text(GRID_TOML)
    out = tmp_path / "tuned"
    rc = main(["tune", "--band", "1", "--grid", str(grid), "--out", str(out), "--duration",
               str(DURATION), "--a", "18,100", "--m-max", "5,15", "--m-c", "0,15", "--xi",
               "0.075,0.1", "--per-joint-e-m", "--no-progress", "--no-cache",
               "--cpu-devices", "1"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "per-joint e_m (eq. 17):" in captured.out and "joint 4" in captured.out
    tu = jm.load_tuning(out / "tuning.toml")
    assert np.shape(tu.e_m) == (N,) and tu.per_joint_e_m
    rep = json.loads((out / "tune.json").read_text())
    assert rep["tuning"] == tu.as_dict() and rep["per_joint_e_m"] is True
    assert [r["joint"] for r in rep["e_m_per_joint"]] == ["joint 2", "joint 4", "joint 6"]
    rows = (out / "e_m_per_joint.csv").read_text().splitlines()
    assert rows[0] == "joint,e_m" and len(rows) == 1 + N
    assert [float(r.split(",")[1]) for r in rows[1:]] == rep["tuning"]["e_m"]
    assert (out / "expected_vs_beta.csv").is_file() and (out / "fig7.png").is_file()


# ------------------------------------------------------------------------------------------
# jaxmon monitor (the NumPy online monitor) with a per-joint tuning file


def _write_tuning(path, **over):
    d = {**jm.tuning("fig7b").as_dict(), **over}
    path.write_text("".join(f"{k} = {v!r}\n" for k, v in d.items()))
    return path


def test_cli_monitor_per_joint(tmp_path, capsys):
    log = tmp_path / "b1.csv"
    assert main(["simulate", "--alpha", "90", "--x-imp", "0.3", "--beta", "1", "--log",
                 str(log)]) == 0, capsys.readouterr().err
    capsys.readouterr()

    def monitor(tuning, *extra):
        rc = main(["monitor", str(log), "--tuning", str(tuning), "--json", *extra])
        cap = capsys.readouterr()
        return rc, (json.loads(cap.out) if rc == 0 else None), cap.err

    e = float(jm.tuning("fig7b").e_m)
    _, scalar, _ = monitor(_write_tuning(tmp_path / "s.toml"))
    rc, same, err = monitor(_write_tuning(tmp_path / "p.toml", e_m=[e] * N),
                            "--plot", str(tmp_path / "p.png"))
    assert rc == 0, err
    assert (tmp_path / "p.png").is_file()
    for k in ("verdict", "inst", "post", "margin", "impact_times", "why"):
        assert same[k] == scalar[k], k
    # wider e_m on joints 4 and 6: an Expected verdict stays Expected, its (17) margin does
    # not shrink (the same steps are evaluated, each joint's slack only grows)
    _, w, _ = monitor(_write_tuning(tmp_path / "w.toml", e_m=[e, 10.0, 10.0]))
    if scalar["verdict"] == "Expected":
        assert w["verdict"] == "Expected" and w["margin"] >= scalar["margin"]
    rc, _, err = monitor(_write_tuning(tmp_path / "bad.toml", e_m=[e, e]))
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "tuning.e_m = [0.1, 0.1]: 2 values for 3 joints" in err
    rc, _, err = monitor(_write_tuning(tmp_path / "neg.toml", e_m=[e, -1.0, e]))
    assert rc == 2 and "entry 2 (joint 2) = -1.0; allowed: finite values >= 0" in err
