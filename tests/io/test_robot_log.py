"""jaxmon._src.io.robot_log, what the log readers share: the sidecar's checks, the gap policy
(bridge_gaps: fixed rate, short gaps filled by linear interpolation, long ones refused), the
causal backward difference, the CSV rows' checks, each error one line naming the place."""

from __future__ import annotations

import json

import numpy as np
import pytest
from log_cases import sidecar_meta

from jaxmon._src.io.robot_log import (
    MAX_MISSING_FRACTION,
    LogError,
    backward_difference,
    bridge_gaps,
    is_number,
    parse_rows,
    read_csv_rows,
    read_sidecar,
    sidecar_path,
)


def test_sidecar_infinity_r_b_and_full_panda(tmp_path, rng):
    p = tmp_path / "s.json"
    p.write_text(
        '{"robot": "panda", "t_d": 0.3, "q_d": [0, 0, 0, -1.5, 0, 1.5, 0.8],'
        ' "r_b": [Infinity, 1, 1, 1, 1, 1, 1], "K_O": 50}'
    )
    m = read_sidecar(p)
    assert m["n"] == 7 and np.isinf(m["r_b"][0]) and m["K_O"].tolist() == [50.0] * 7


@pytest.mark.parametrize(
    "over, needle",
    [
        ({"format": "other/2"}, "key 'format'"),
        ({"format": "jaxmon-robot-log/9"}, "not supported"),
        ({"t_d": "soon"}, "key 't_d'"),
        ({"t_d": True}, "key 't_d'"),
        ({"q_d": [0.1, None, 0.2]}, "key 'q_d'"),
        ({"K_O": 0.0}, "key 'K_O'[0] = 0.0"),
        ({"dt": -1}, "key 'dt'"),
        ({"joint_names": ["a"]}, "key 'joint_names'"),
    ],
)
def test_sidecar_values_checked(tmp_path, over, needle):
    p = tmp_path / "s.json"
    p.write_text(json.dumps(sidecar_meta(**over)))
    with pytest.raises(LogError) as exc:
        read_sidecar(p)
    msg = str(exc.value)
    assert needle in msg and "\n" not in msg


def test_sidecar_defaults_and_path(tmp_path):
    p = tmp_path / "run.json"
    p.write_text(json.dumps(sidecar_meta()))
    m = read_sidecar(p)
    assert m["n"] == 3 and m["r_b"].tolist() == [6000.0] * 3 and m["K_O"].tolist() == [100, 90, 80]
    assert sidecar_path(tmp_path / "run.csv") == p and sidecar_path("a/b.c.csv").name == "b.c.json"
    with pytest.raises(LogError, match=r"key 'q_d' has 2 entries; the robot has n = 3 joints$"):
        p.write_text(json.dumps(sidecar_meta(q_d=[0.1, 0.2])))
        read_sidecar(p)


def test_backward_difference():
    t = np.array([0.0, 1e-3, 3e-3, 4e-3])
    x = np.stack([t**2, -2 * t], axis=1)
    dx = backward_difference(t, x)
    assert (dx[0] == 0).all()  # causal: nothing before the first sample
    np.testing.assert_allclose(dx[1:, 0], t[1:] + t[:-1], rtol=1e-12)  # (t_k^2 - t_k-1^2) / dt
    np.testing.assert_allclose(dx[1:, 1], -2.0, rtol=1e-12)


def _grid(T=200, dt=1e-3, drop=()):
    k = np.array([i for i in range(T) if i not in drop])
    t = k * dt
    data = np.stack([t, np.sin(50 * t), 3.0 * k], axis=1)  # the time column is a column too
    return k, t, data


def test_short_gaps_bridged_by_linear_interpolation():
    _, t, data = _grid(drop=(50, 51, 120))
    bt, bx, notes = bridge_gaps(t, data, 1e-3, max_gap=2, where="x.csv")
    np.testing.assert_allclose(bt, np.arange(200) * 1e-3, rtol=0, atol=1e-15)
    np.testing.assert_allclose(bx[:, 0], bt, atol=1e-15)
    np.testing.assert_allclose(bx[:, 2], 3.0 * np.arange(200), rtol=1e-13)  # linear: exact
    # the sine between samples 49 and 52: the chord, not the sine
    chord = data[49, 1] + (np.array([1, 2]) / 3) * (data[50, 1] - data[49, 1])
    np.testing.assert_allclose(bx[50:52, 1], chord, rtol=1e-13)
    assert notes == [
        "gap: 2 sample(s) missing between t = 0.049 and 0.052 s (lines 51-52), bridged by "
        "linear interpolation",
        "gap: 1 sample(s) missing between t = 0.119 and 0.121 s (lines 119-120), bridged by "
        "linear interpolation",
    ]
    same = bridge_gaps(*_grid()[1:], 1e-3, max_gap=2)
    assert same[2] == [] and same[0].shape == (200,)


@pytest.mark.parametrize(
    ("drop", "max_gap", "match"),
    [
        ((50, 51, 52), 2,
         r"^x.csv: line 52 \(sample 50\), column time: step t_k - t_\(k-1\) = 0.004 s, "
         r"a gap longer than max_gap at the rate dt = 0.001 s: 3 sample\(s\) missing"),
        ((50,), 0, r"step t_k - t_\(k-1\) = 0.002 s, not the fixed rate dt = 0.001 s: 1 sample"),
        (tuple(range(10, 40, 2)), 2,
         r"^x.csv: 15 of 200 samples missing in 15 gaps \(more than 5%; "
         r"first after line 11\): is dt = 0.001 s the log's rate\?$"),
    ],
)
def test_gaps_refused(drop, max_gap, match):
    _, t, data = _grid(drop=drop)
    with pytest.raises(LogError, match=match):
        bridge_gaps(t, data, 1e-3, max_gap=max_gap, where="x.csv")
    assert MAX_MISSING_FRACTION == 0.05


def test_off_rate_step_refused():
    _, t, data = _grid()
    t = t.copy()
    t[100:] += 0.4e-3  # a step of 1.4 dt: no multiple of dt
    with pytest.raises(LogError, match=r"^log: message 100 \(sample 100\), column stamp: step t_k "
                                       r"- t_\(k-1\) = 0.0014 s, not the fixed rate dt = 0.001 s "
                                       r"\(tolerance 0.01 \* dt\)$"):  # fmt: skip
        bridge_gaps(t, data, 1e-3, max_gap=5, lines=range(200), column="stamp", row="message")


def test_rows_checked(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("time,q_1\n\n0.0,1.0\n0.001,2.5\n")
    header, lines, rows = read_csv_rows(p)
    assert header == ["time", "q_1"] and lines == [3, 4]
    np.testing.assert_array_equal(parse_rows(p, 2, lines, rows, ["time", "q_1"], [0, 1]),
                                  [[0.0, 1.0], [0.001, 2.5]])  # fmt: skip
    for text, match in (("time,q_1\n0,1\n0.001\n",
                         r"line 3 \(sample 1\) has 1 fields; the header has 2"),
                        ("time,q_1\n0,1\n0.001,x\n",
                         r"line 3 \(sample 1\), column q_1: 'x' is not a number"),
                        ("time,q_1\n0,inf\n",
                         r"line 2 \(sample 0\), column q_1: value inf is not finite")):
        p.write_text(text)
        with pytest.raises(LogError, match=match):
            parse_rows(p, 2, *read_csv_rows(p)[1:], ["time", "q_1"], [0, 1])
    p.write_text("")
    with pytest.raises(LogError, match=r"empty file \(no header row, no samples\)$"):
        read_csv_rows(p)
    with pytest.raises(LogError, match=r"nope.csv: no such file$"):
        read_csv_rows(tmp_path / "nope.csv")
    with pytest.raises(LogError, match=r"is a directory, not a CSV file$"):
        read_csv_rows(tmp_path)


def test_is_number():
    assert is_number(1) and is_number(2.5) and is_number(float("inf"))
    assert not (is_number(True) or is_number("1") or is_number([1]) or is_number(None))
