"""Robot log reading / writing (``jaxmon._src.io.logs``): the format, its options and checks.

No simulation here (fast): synthetic logs written by ``write_log_csv``. The CLI's exit codes on
bad logs are in ``cli/test_monitor.py``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from log_cases import sidecar_meta

from jaxmon._src.io.logs import (
    RATE_TOL,
    LogError,
    read_robot_log,
    sidecar_path,
    write_log_csv,
)

N, T = 3, 30




def _signals(rng, prefixes=("q", "dq", "tau_J", "dtau_J", "theta", "q_d", "dq_d")):
    return {p: rng.normal(size=(T, N)) for p in prefixes}


def test_round_trip_exact(tmp_path, rng):
    t = np.arange(T) * 1e-3
    sig = _signals(rng)
    p = tmp_path / "a.csv"
    write_log_csv(p, t, sig, sidecar_meta())
    lg = read_robot_log(p)
    np.testing.assert_array_equal(lg.t, t)
    for prefix in ("q", "dq", "tau_J", "dtau_J", "theta", "q_d", "dq_d"):
        np.testing.assert_array_equal(getattr(lg, prefix), sig[prefix], err_msg=prefix)
    assert lg.n == N and lg.robot == "panda_planar" and lg.n_samples == T and lg.notes == ()
    np.testing.assert_array_equal(lg.r_b, [6000.0] * N)  # a scalar r_b broadcasts
    np.testing.assert_array_equal(lg.K_O, [100.0, 90.0, 80.0])
    assert lg.dt == pytest.approx(1e-3) and lg.t_d == 0.01
    meta = json.loads(sidecar_path(p).read_text())
    assert meta["columns"][0] == "time" and len(meta["columns"]) == 1 + 7 * N


def test_column_order_free_extra_columns_ignored(tmp_path, rng):
    t = np.arange(T) * 1e-3
    sig = _signals(rng, ("q", "dq", "tau_J"))
    p = tmp_path / "b.csv"
    write_log_csv(p, t, sig, sidecar_meta())
    # shuffle the columns and add unknown ones (libfranka logs carry many more fields)
    lines = p.read_text().splitlines()
    cols = lines[0].split(",")
    perm = np.random.default_rng(1).permutation(len(cols))
    rows = [[s.split(",")[j] for j in perm] + ["1", "x"] for s in lines[1:]]
    p.write_text(
        "\n".join(
            [",".join([cols[j] for j in perm] + ["O_T_EE_1", "note"])] + [",".join(r) for r in rows]
        )
        + "\n"
    )
    lg = read_robot_log(p)
    np.testing.assert_array_equal(lg.q, sig["q"])
    np.testing.assert_array_equal(lg.tau_J, sig["tau_J"])
    assert lg.theta is None and lg.q_d is None


def test_missing_optional_columns(tmp_path, rng):
    t = np.arange(T) * 1e-3
    sig = _signals(rng, ("q", "dq", "tau_J"))
    p = tmp_path / "c.csv"
    write_log_csv(p, t, sig, sidecar_meta())
    lg = read_robot_log(p)
    want = np.zeros((T, N))
    want[1:] = np.diff(sig["tau_J"], axis=0) / np.diff(t)[:, None]  # causal backward difference
    np.testing.assert_allclose(lg.dtau_J, want, rtol=1e-12)
    np.testing.assert_array_equal(lg.dq_d, 0.0)
    assert len(lg.notes) == 2
    assert "backward differences" in lg.notes[0] and "dq_d taken as 0" in lg.notes[1]


@pytest.mark.parametrize("jitter, ok", [(0.5 * RATE_TOL, True), (2 * RATE_TOL, False)])
def test_fixed_rate_tolerance(tmp_path, rng, jitter, ok):
    t = np.arange(T) * 1e-3
    t[10] += jitter * 1e-3
    p = tmp_path / "d.csv"
    write_log_csv(p, t, _signals(rng, ("q", "dq", "tau_J")), sidecar_meta(dt=1e-3))
    if ok:
        assert read_robot_log(p).n_samples == T
    else:
        with pytest.raises(LogError, match=r"line 12 \(sample 10\), column time: step"):
            read_robot_log(p)


def test_sidecar_dt_must_match(tmp_path, rng):
    t = np.arange(T) * 2e-3  # a 500 Hz log whose sidecar says 1 kHz
    p = tmp_path / "e.csv"
    write_log_csv(p, t, _signals(rng, ("q", "dq", "tau_J")), sidecar_meta(dt=1e-3))
    with pytest.raises(LogError, match=r"sample 1\), column time: step .* dt = 0.001 s"):
        read_robot_log(p)
    # without dt in the sidecar the median step is the rate
    write_log_csv(p, t, _signals(rng, ("q", "dq", "tau_J")), sidecar_meta())
    assert read_robot_log(p).dt == pytest.approx(2e-3)


def test_duplicate_column(tmp_path, rng):
    t = np.arange(T) * 1e-3
    p = tmp_path / "f.csv"
    write_log_csv(p, t, _signals(rng, ("q", "dq", "tau_J")), sidecar_meta())
    lines = p.read_text().splitlines()
    p.write_text("\n".join([lines[0] + ",q_1"] + [s + ",0" for s in lines[1:]]) + "\n")
    with pytest.raises(LogError, match="column 'q_1' appears twice"):
        read_robot_log(p)
