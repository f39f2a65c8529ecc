"""Logs as libfranka writes them: ``jaxmon._src.io.franka_log``, the gap policy, auto-detection.

A test helper turns a ``jaxmon simulate --log`` log into the CSV of libfranka's ``logToCSV``
(header of ``src/logging/robot_state_log.cpp``: ``time`` in integer ms on the robot clock,
``state.q[0..6]`` ..., 6 significant digits as a default ``std::ostream`` writes them; the
planar model's joints in Panda columns [1], [3], [5], the other four joints constant). Read back,
it must give the same verdict as the jaxmon log; written with all 17 digits, the very same
impact times and margin as the jaxmon log with its dtau_J dropped (libfranka logs no dtau_J).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from _cli import run_cli as _run

from jaxmon._src.io.franka_log import FRANKA_FORMAT, franka_header, read_franka_log
from jaxmon._src.io.logs import (
    LogError,
    detect_format,
    read_log,
    read_robot_log,
    sidecar_path,
    write_log_csv,
)

PLANAR = (2, 4, 6)
T0_MS = 1_234_567  # the robot clock at the log's first sample [ms]




def to_libfranka(src, dst, *, drop=(), digits=6, dq_d=True, legacy=False):
    """Write the jaxmon log ``src`` as libfranka's logToCSV would have logged it (+ sidecar).

    Args:
        drop: sample indices left out (dropped packets).
        digits: significant digits (libfranka: 6, a default ostream).
        dq_d: write the log's dq_d into state.dq_d and say so in the sidecar.
        legacy: the header of libfranka < 0.10 ("duration, success rate, q[0], ...").
    """
    lg = read_robot_log(src)
    cols = franka_header()
    c = {name: j for j, name in enumerate(cols)}
    data = np.zeros((lg.n_samples, len(cols)))
    data[:, c["time"]] = T0_MS + np.rint(lg.t * 1e3)
    data[:, c["success_rate"]] = 1.0
    rest = [j for j in range(1, 8) if j not in PLANAR]  # locked joints: constant
    for j in rest:
        data[:, c[f"state.q[{j - 1}]"]] = 0.1 * j
        data[:, c[f"state.tau_J[{j - 1}]"]] = -0.5 * j
    for i, j in enumerate(PLANAR):
        data[:, c[f"state.q[{j - 1}]"]] = lg.q[:, i]
        data[:, c[f"state.q_d[{j - 1}]"]] = lg.q[:, i]
        data[:, c[f"state.dq[{j - 1}]"]] = lg.dq[:, i]
        data[:, c[f"state.dq_d[{j - 1}]"]] = lg.dq_d[:, i]
        data[:, c[f"state.tau_J[{j - 1}]"]] = lg.tau_J[:, i]
        data[:, c[f"cmd.tau_J_d[{j - 1}]"]] = lg.tau_J[:, i]
    keep = [k for k in range(lg.n_samples) if k not in set(drop)]
    sep = ", " if legacy else ","
    if legacy:
        state = [x for x in cols if not x.startswith("cmd.")]
        header = [
            {"time": "duration", "success_rate": "success rate"}.get(x, x.replace("state.", ""))
            for x in state
        ] + ["sent commands"] + [x.replace("cmd.", "") for x in cols if x.startswith("cmd.")]
    else:
        header = cols
    lines = [sep.join(header)]
    for k in keep:
        vals = [f"{int(data[k, 0])}"] + [f"{v:.{digits}g}" for v in data[k, 1:]]
        if legacy:
            vals.insert(len(state), "")
        lines.append(",".join(vals))
    dst.write_text("\n".join(lines) + "\n")
    meta = json.loads(sidecar_path(src).read_text())
    side = {k: meta[k] for k in ("robot", "t_d", "q_d", "r_b", "K_O")}
    side["format"] = FRANKA_FORMAT
    if dq_d:
        side["dq_d_source"] = "state.dq_d"
    sidecar_path(dst).write_text(json.dumps(side))
    return dst


@pytest.fixture(scope="module")
def sims(tmp_path_factory):
    """{name: jaxmon log path} written by ``jaxmon simulate --log`` (noise-free b0, b8)."""
    d = tmp_path_factory.mktemp("franka")
    out = {}
    for name, beta in (("b0", "0"), ("b8", "8")):
        path = d / f"{name}.csv"
        rc, _, err = _run(["simulate", "--beta", beta, "--log", str(path)])
        assert rc == 0, err
        out[name] = path
    return out


def _report(path, *extra):
    rc, out, err = _run(["monitor", str(path), "--json", *extra])
    assert rc == 0, err
    return json.loads(out)


def _without_dtau(src, dst):
    """The jaxmon log without its dtau_J columns (as libfranka logs none)."""
    lg = read_robot_log(src)
    sig = {"q": lg.q, "dq": lg.dq, "tau_J": lg.tau_J, "dq_d": lg.dq_d}
    write_log_csv(dst, lg.t, sig, json.loads(sidecar_path(src).read_text()))
    return dst


@pytest.mark.parametrize("name, want", [("b0", "Expected"), ("b8", "Unexpected")])
def test_same_verdict_as_jaxmon_log(sims, tmp_path, name, want):
    fr = to_libfranka(sims[name], tmp_path / "franka.csv")
    assert detect_format(fr) == "libfranka" and detect_format(sims[name]) == "jaxmon"
    ref = _report(sims[name])
    rep = _report(fr)  # auto-detected
    assert rep["verdict"] == ref["verdict"] == want
    # 6 significant digits and dtau_J by backward differences (libfranka logs none) can add a
    # detection while the contact settles (measured: one at +11 ms at beta 0) or move a later one
    # by a sample (measured: 0.278 -> 0.277 s at beta 8), not lose one
    assert rep["impact_times"][0] == pytest.approx(ref["impact_times"][0], abs=1e-12)
    got = np.asarray(rep["impact_times"])
    for t_j in ref["impact_times"]:
        assert np.min(np.abs(got - t_j)) <= 1e-3 + 1e-9, (t_j, got)
    assert (rep["margin"] >= 0) == (ref["margin"] >= 0) == (want == "Expected")
    if len(rep["impact_times"]) == len(ref["impact_times"]):
        # (17) alone to the CSV's 6 digits; the verdict margin also moves with a detection
        # moved by a sample (the deciding window starts 1 ms later; measured 5.6e-5 at beta 8)
        assert rep["margin17"] == pytest.approx(ref["margin17"], abs=1e-5)
        assert rep["margin"] == pytest.approx(ref["margin"], abs=1e-3)
    assert any("Panda joints 2, 4, 6" in s for s in rep["notes"])
    assert any("dtau_J estimated" in s for s in rep["notes"])
    # exactly written: the same numbers as the jaxmon log read the same way (no dtau_J)
    exact = to_libfranka(sims[name], tmp_path / "exact.csv", digits=17)
    slim = _report(_without_dtau(sims[name], tmp_path / "slim.csv"))
    rep = _report(exact, "--format", "libfranka")
    assert rep["impact_times"] == slim["impact_times"] and rep["margin"] == slim["margin"]


def test_read_franka_log_fields(sims, tmp_path):
    src = read_robot_log(sims["b8"])
    lg = read_franka_log(to_libfranka(sims["b8"], tmp_path / "f.csv", digits=17))
    np.testing.assert_array_equal(lg.t, src.t)  # ms -> s, from the first sample
    for f in ("q", "dq", "tau_J", "dq_d"):
        np.testing.assert_array_equal(getattr(lg, f), getattr(src, f), err_msg=f)
    assert lg.joint_names == ("panda_joint2", "panda_joint4", "panda_joint6")
    assert lg.theta is None and lg.q_d is None and lg.dt == pytest.approx(1e-3)
    # without dq_d_source: zeros and a note pointing at --reference
    lg = read_franka_log(to_libfranka(sims["b8"], tmp_path / "g.csv", dq_d=False))
    assert not lg.dq_d.any() and any("--reference" in s for s in lg.notes)
    # the sidecar's t0 sets the time origin on the robot clock
    meta = json.loads(sidecar_path(tmp_path / "g.csv").read_text())
    sidecar_path(tmp_path / "g.csv").write_text(json.dumps(dict(meta, t0=T0_MS * 1e-3 - 0.5)))
    assert read_franka_log(tmp_path / "g.csv").t[0] == pytest.approx(0.5)


def test_legacy_header(sims, tmp_path):
    """libfranka < 0.10: "duration, success rate, q[0], ..., sent commands, q_d[0], ..."."""
    new = read_franka_log(to_libfranka(sims["b0"], tmp_path / "new.csv"))
    old = to_libfranka(sims["b0"], tmp_path / "old.csv", legacy=True)
    assert detect_format(old) == "libfranka"
    lg = read_log(old)
    for f in ("t", "q", "dq", "tau_J", "dq_d"):
        np.testing.assert_array_equal(getattr(lg, f), getattr(new, f), err_msg=f)


def test_gaps_bridged_and_reported(sims, tmp_path):
    drop = [100, 101, 300, 420, 421, 422]  # 2, 1 and 3 dropped packets
    src = read_robot_log(sims["b8"])
    fr = to_libfranka(sims["b8"], tmp_path / "gap.csv", drop=drop, digits=17)
    lg = read_franka_log(fr)
    np.testing.assert_allclose(lg.t, src.t, rtol=0, atol=1e-12)  # the grid restored
    gaps = [s for s in lg.notes if s.startswith("gap:")]
    assert len(gaps) == 3
    assert gaps[0] == (
        "gap: 2 sample(s) missing between t = 0.099 and 0.102 s (lines 101-102), "
        "bridged by linear interpolation"
    )
    # a bridged sample is the linear interpolation of its neighbours
    k = 101
    w = (src.t[k] - src.t[99]) / (src.t[102] - src.t[99])
    np.testing.assert_allclose(lg.q[k], (1 - w) * src.q[99] + w * src.q[102], rtol=1e-12)
    np.testing.assert_array_equal(lg.q[:100], src.q[:100])
    rep = _report(fr)
    assert rep["verdict"] == "Unexpected" and rep["n_samples"] == src.n_samples
    assert sum(s.startswith("gap:") for s in rep["notes"]) == 3
    # the same policy for a jaxmon log with rows missing
    lines = sims["b8"].read_text().splitlines()
    jx = tmp_path / "jx.csv"
    jx.write_text("\n".join(s for i, s in enumerate(lines) if i - 1 not in drop) + "\n")
    sidecar_path(jx).write_text(sidecar_path(sims["b8"]).read_text())
    rep = _report(jx)
    assert rep["verdict"] == "Unexpected" and sum(s.startswith("gap:") for s in rep["notes"]) == 3
    rc, _, err = _run(["monitor", str(jx), "--max-gap", "0"])
    assert rc == 2 and "not the fixed rate" in err and len(err.strip().splitlines()) == 1


def test_long_gap_refused(sims, tmp_path):
    fr = to_libfranka(sims["b0"], tmp_path / "long.csv", drop=range(200, 206))
    rc, out, err = _run(["monitor", str(fr)])
    assert rc == 2 and out == "" and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert "line 202 (sample 200), column time" in err
    assert "6 sample(s) missing between t = 0.199 and 0.206 s; at most max_gap = 5" in err
    # a longer --max-gap bridges it
    assert _report(fr, "--max-gap", "6")["verdict"] == "Expected"
    # 1 sample in 10 missing: refused, whatever max_gap (the rate is likely not dt)
    with pytest.raises(LogError, match=r"60 of 601 samples missing in 60 gaps \(more than 5%"):
        read_franka_log(to_libfranka(sims["b0"], tmp_path / "tenth.csv", drop=range(5, 600, 10)))


BAD = {
    "missing joint column": (
        lambda p: p.write_text(p.read_text().replace("state.dq[3]", "state.dqx[3]", 1)),
        "missing column(s) state.dq[3]",
    ),
    "not a number": (
        lambda p: _edit_line(p, 5, lambda f: f[:31] + ["x"] + f[32:]),
        "line 5 (sample 3), column state.tau_J[1]: 'x' is not a number",
    ),
    "time backwards": (
        lambda p: _edit_line(p, 9, lambda f: [str(int(f[0]) - 5)] + f[1:]),
        "line 9 (sample 7), column time",
    ),
    "bad joints": (lambda p: _sidecar(p, joints=[2, 4, 9]), "key 'joints'"),
    "bad dq_d_source": (lambda p: _sidecar(p, dq_d_source="dq"), "key 'dq_d_source'"),
    "sidecar format": (lambda p: _sidecar(p, format="rosbag/1"), "key 'format'"),
}


def _edit_line(p, line_no, fn):
    lines = p.read_text().splitlines()
    lines[line_no - 1] = ",".join(fn(lines[line_no - 1].split(",")))
    p.write_text("\n".join(lines) + "\n")


def _sidecar(p, **over):
    sc = sidecar_path(p)
    sc.write_text(json.dumps(dict(json.loads(sc.read_text()), **over)))


@pytest.mark.parametrize("case", list(BAD))
def test_bad_libfranka_log_exit_2_one_line(sims, tmp_path, case):
    fr = to_libfranka(sims["b0"], tmp_path / "bad.csv")
    edit, needle = BAD[case]
    edit(fr)
    rc, out, err = _run(["monitor", str(fr)])
    assert rc == 2 and out == "", (out, err)
    assert len(err.strip().splitlines()) == 1 and needle in err, err
