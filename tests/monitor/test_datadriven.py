"""Data-driven post-impact reference (paper Sec. IV-B): ``jaxmon._src.monitor.datadriven`` and
``jaxmon reference`` / ``jaxmon monitor --reference``.

Simulated logs (``jaxmon simulate --log``, in-process): a noise-free nominal run, three noisy
nominal runs (the "training" runs), a noisy nominal run of another seed and a beta = 8 run.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from _cli import run_cli as _run

import jaxmon as jm
from jaxmon._src.io.logs import read_robot_log, sidecar_path
from jaxmon._src.monitor.datadriven import (
    apply_reference,
    biased,
    first_impact_index,
    load_reference,
    reference_from_logs,
    save_reference,
)

RUNS = {  # name: (beta, noise seed or None)
    "b0": (0.0, None),
    "n1": (0.0, 1),
    "n2": (0.0, 2),
    "n3": (0.0, 3),
    "n6": (0.0, 6),
    "b8": (8.0, None),
}




@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("datadriven")
    out = {}
    for name, (beta, seed) in RUNS.items():
        path = d / f"{name}.csv"
        argv = ["simulate", "--beta", str(beta), "--log", str(path)]
        if seed is not None:
            argv += ["--noise", "--seed", str(seed)]
        rc, _, err = _run(argv)
        assert rc == 0, err
        out[name] = path
    return out


def test_one_noise_free_run_reproduces_its_qd(logs, tmp_path):
    lg = read_robot_log(logs["b0"])
    k = first_impact_index(lg)
    sim = jm.simulate(jm.Scenario(beta_deg=0.0))
    assert lg.t[k] == np.asarray(sim.t)[np.argmax(np.asarray(sim.detected))]  # = the JAX loop's
    ref = reference_from_logs([lg])
    assert ref.window == pytest.approx(lg.t[-1] - lg.t[k])
    np.testing.assert_array_equal(ref.dq, lg.dq[k:])
    np.testing.assert_array_equal(ref.dq_std, 0.0)
    np.testing.assert_array_equal(ref.dq_minus, lg.dq[k - 1])
    save_reference(ref, tmp_path / "ref.json")
    back = load_reference(tmp_path / "ref.json")
    for f in ("tau", "dq", "dq_std", "dq_minus", "q_d"):
        np.testing.assert_array_equal(getattr(back, f), getattr(ref, f), err_msg=f)
    # applied to its own run: e_vel = 0 from the first detected impact on, dq_d kept before
    ap = apply_reference(back, lg)
    np.testing.assert_array_equal(ap.dq_d[k:], lg.dq[k:])
    np.testing.assert_array_equal(ap.dq_d[:k], lg.dq_d[:k])
    assert "first detected impact" in ap.notes[-1]


def test_aligned_at_the_first_detected_impact(logs):
    """A run recorded from 7 ms later (its impact 7 samples earlier in the log) aligns to the
    same reference; averaging two copies gives the run itself."""
    lg = read_robot_log(logs["b0"])
    cut = dataclasses.replace(
        lg, **{f: getattr(lg, f)[7:] for f in ("t", "q", "dq", "tau_J", "dtau_J", "dq_d")}
    )
    assert first_impact_index(cut) == first_impact_index(lg) - 7
    ref = reference_from_logs([lg, cut])
    np.testing.assert_array_equal(ref.dq, reference_from_logs([lg]).dq)
    assert ref.impact_times[0] == ref.impact_times[1]


def test_mean_spread_window_and_bias(logs):
    runs = [read_robot_log(logs[n]) for n in ("n1", "n2", "n3")]
    ks = [first_impact_index(lg) for lg in runs]
    ref = reference_from_logs(runs, window=0.2)
    assert ref.tau[-1] == pytest.approx(0.2) and ref.n_runs == 3
    post = np.stack([lg.dq[k : k + ref.tau.size] for lg, k in zip(runs, ks)])
    np.testing.assert_allclose(ref.dq, post.mean(0), rtol=1e-14)
    np.testing.assert_allclose(ref.dq_std, post.std(0), rtol=1e-12, atol=1e-15)
    assert 0 < ref.dq_std.max() < 0.05  # sensor noise only
    b = biased(ref, 0.05)
    np.testing.assert_allclose(b.dq - b.dq_minus, 1.05 * (ref.dq - ref.dq_minus), rtol=1e-12)
    assert b.bias == 0.05


def test_cli_reference_then_monitor(logs, tmp_path):
    ref = tmp_path / "ref.json"
    rc, out, err = _run(
        ["reference", "--from", str(logs["n1"]), str(logs["n2"]), str(logs["n3"]),
         "--out", str(ref)]
    )
    assert rc == 0, err
    assert "reference: 3 run(s)" in out and f"wrote {ref}" in out
    for name, want, code in (("n6", "Expected", 0), ("b0", "Expected", 0), ("b8", "Unexpected", 1)):
        rc, out, err = _run(["monitor", str(logs[name]), "--reference", str(ref), "--json"])
        assert rc == 0, err
        rep = json.loads(out)
        assert rep["verdict"] == want, (name, rep["why"])
        assert (rep["reference"] == str(ref)
                and "data-driven reference of 3 run(s)" in rep["notes"][-1])
        rc, _, _ = _run(["monitor", str(logs[name]), "--reference", str(ref), "--exit-code"])
        assert rc == code
    rc, out, _ = _run(["reference", "--from", str(logs["n1"]), "--out", str(ref), "--json"])
    assert rc == 0 and json.loads(out)["n_runs"] == 1


def _edited_sidecar(src, dst, **over):
    dst.write_text(src.read_text())
    meta = json.loads(sidecar_path(src).read_text())
    sidecar_path(dst).write_text(json.dumps(dict(meta, **over)))
    return dst


def test_bad_input_exit_2_one_line(logs, tmp_path):
    never = _edited_sidecar(logs["n1"], tmp_path / "never.csv", r_b=1e12)
    late = _edited_sidecar(logs["n1"], tmp_path / "late.csv", t_d=0.3)
    badref = tmp_path / "bad.json"
    badref.write_text('{"format": "jaxmon-reference/1", "robot": "panda_planar"}')
    cases = [
        (["reference", "--from", str(never), "--out", str(tmp_path / "r.json")],
         "no impact detected"),
        (["reference", "--from", str(logs["n1"]), str(late), "--out", str(tmp_path / "r.json")],
         "t_d = 0.3 s, but"),
        (["reference", "--from", str(logs["n1"]), "--out", str(tmp_path / "r.txt")], ".json"),
        (["reference", "--from", str(tmp_path / "none.csv"), "--out", str(tmp_path / "r.json")],
         "no such file"),
        (["reference", "--from", str(logs["n1"]), "--out", str(tmp_path / "r.json"),
          "--window", "5"], "window = 5 s; allowed"),
        (["monitor", str(logs["b0"]), "--reference", str(tmp_path / "none.json")], "not found"),
        (["monitor", str(logs["b0"]), "--reference", str(badref)], "missing key(s) dt"),
        (["monitor", str(logs["b0"]), "--reference", str(badref), "--exit-code"], "missing key"),
    ]  # fmt: skip
    for argv, needle in cases:
        rc, out, err = _run(argv)
        assert rc == 2 and out == "", (argv, out, err)
        assert len(err.strip().splitlines()) == 1 and needle in err, (argv, err)
