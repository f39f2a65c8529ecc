"""jaxmon.reference.online, the 1 kHz online monitor with reasons, on exact rigid motions of the
planar Panda (tau_J from the reference's inverse dynamics, an external torque step per planted
impact): it decides as the observer-included Monitor does sample by sample, its backward
difference for a missing dtau_J is the explicit one, each of (10), (11), (12), (17) is reported
with its value and bound when it is the one that fails, (9) and xi while undecided, and
classify_log runs it over a log."""

from __future__ import annotations

import functools
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

import jaxmon.reference as ref
from jaxmon.reference import Mode
from jaxmon.reference.online import MODE_NAMES, Failure, OnlineMonitor, Sample, classify_log

DT, K_O, R_B, STEP = 1e-3, 200.0, 2000.0, 30.0  # a step of 30 Nm: |dr/dt| ~ K_O 30 > r_b
ROBOT = ref.load_robot("panda_planar")


@functools.cache
def _motion(T=300, steps=(80,)):
    """Exact samples of a smooth motion with an external torque step of STEP on every joint at
    each of ``steps``: M qdd + C qd + g = tau_J + D K^-1 dtau_J + tau_ext at every sample."""
    t = np.arange(T) * DT
    n = ROBOT.n
    w = np.linspace(2.0, 4.0, n)
    q = 0.3 * np.sin(w * t[:, None]) + np.array([0.3, -2.0, 2.2])
    qd = 0.3 * w * np.cos(w * t[:, None])
    qdd = -0.3 * w**2 * np.sin(w * t[:, None])
    dtau = 5.0 * np.cos(7 * t[:, None]) * np.ones(n)
    tau_ext = sum(STEP * (np.arange(T) >= k)[:, None] * np.ones(n) for k in steps)
    tau = np.array([ref.inverse_dynamics(ROBOT, q[k], qd[k], qdd[k]) for k in range(T)])
    tau_J = tau - ROBOT.D / ROBOT.K * dtau - tau_ext
    out = (t, q, qd, tau_J, dtau)
    for a in out:
        a.flags.writeable = False  # shared between the tests (cached)
    return out


def _run(tuning="fig7a", T=300, steps=(80,), t_d=None, dq=0.0, dqd=None):
    t, q, qd, tau_J, dtau = _motion(T, steps)
    ks = steps[0] if steps else T // 2
    mon = OnlineMonitor(tuning, t[ks] if t_d is None else t_d, q[ks] + dq, R_B, ROBOT, K_O)
    qd_d = qd.copy() if dqd is None else qd - dqd
    verdicts = [mon.update(Sample(t[k], q[k], qd[k], tau_J[k], dtau[k], qd_d[k]))
                for k in range(T)]  # fmt: skip
    return mon, verdicts


def test_decides_as_the_monitor_with_its_observer():
    t, q, qd, tau_J, dtau = _motion()
    mon = ref.Monitor(ref.load_tuning("fig7a"), t[80], q[80], R_B, robot=ROBOT, K_O=K_O)
    online, verdicts = _run()
    assert verdicts == [mon.update_raw(t[k], q[k], qd[k], tau_J[k], dtau[k], qd[k])
                        for k in range(len(t))]  # fmt: skip
    assert online.verdict is Mode.Expected and online.impact_times == [t[80]]
    assert online.failures == [] and online.open_conditions() == []
    assert online.margin == mon.margin and online.margin17 == mon.margin17
    assert online.margin >= 0 and online.n_samples == 300
    assert (online.inst, online.post) == (mon.inst, mon.post)


def test_missing_dtau_is_the_backward_difference():
    t, q, qd, tau_J, _ = _motion(T=150)
    back = np.zeros_like(tau_J)
    back[1:] = np.diff(tau_J, axis=0) / np.diff(t)[:, None]
    a = OnlineMonitor("fig7a", t[80], q[80], R_B, ROBOT, K_O)
    b = OnlineMonitor("fig7a", t[80], q[80], R_B, ROBOT, K_O)
    for k in range(len(t)):
        va = a.update(Sample(t[k], q[k], qd[k], tau_J[k]))  # dtau_J and dq_d None
        vb = b.update(Sample(t[k], q[k], qd[k], tau_J[k], back[k], np.zeros(3)))
        assert va == vb
        assert a.monitor.observer.r == b.monitor.observer.r


@pytest.mark.parametrize(
    ("kw", "condition", "value", "bound"),
    [
        ({"t_d": 0.08 + 0.2}, "(10)", 0.2, 0.1),  # zeta = 0.1 s
        ({"dq": 0.1}, "(11)", 0.1 * math.sqrt(3), 0.042),  # epsilon = 0.042 rad
        ({"T": 400, "steps": (80, 230)}, "(12)", 0.15, 0.1),  # iota = 0.1 s
    ],
)
def test_each_instantaneous_condition_reported(kw, condition, value, bound):
    mon, _ = _run(**kw)
    assert mon.verdict is Mode.Unexpected
    (f,) = [f for f in mon.failures if f.condition == condition]
    assert f.value == pytest.approx(value, abs=1e-9) and f.bound == bound
    assert f.impact == (2 if condition == "(12)" else 1) and f.joint is None
    assert f.message.startswith(condition)
    assert any(line.startswith(condition) for line in mon.why())


def test_envelope_condition_names_the_joint():
    """e_vel = +0.2 rad/s on joint 2 from the impact on: (17) fails there (lb - e_m > 0) once
    the envelope has left 0 behind, and on no other joint."""
    T = 300
    e_vel = np.zeros((T, 3))
    e_vel[80:, 1] = 0.2
    mon, _ = _run(T=T, dqd=e_vel)
    assert mon.verdict is Mode.Unexpected
    fails = [f for f in mon.failures if f.condition == "(17)"]
    assert fails and {f.joint for f in fails} == {2} and fails[0].impact == 1
    assert fails[0].value > 0 and fails[0].bound == 0.0 and "joint 2: lb - e_m" in fails[0].message
    assert 0.08 + 0.010 - 1e-9 <= fails[0].t <= 0.08 + 0.1  # after m_c = 10 samples, within xi
    assert not mon.superseded(fails[0])


def test_undecided_reasons():
    mon, verdicts = _run(steps=(), T=200)
    assert mon.verdict is Mode.YetUnknown and set(verdicts) == {Mode.YetUnknown}
    (f,) = mon.open_conditions()
    assert f.condition == "(9)" and f.impact == 0 and math.isnan(f.value)
    assert f.as_dict()["value"] is None and f.as_dict()["bound"] is None
    mon, _ = _run(T=130)  # 50 ms after the impact, xi = 100 ms
    (f,) = mon.open_conditions()
    assert f.condition == "xi" and f.bound == 0.1 and f.value == pytest.approx(0.049, abs=1e-12)
    assert mon.why() == [f.message]


def test_report_is_json():
    mon, _ = _run(t_d=0.28)
    rep = mon.report()
    json.dumps(rep, allow_nan=False)
    assert rep["verdict"] == "Unexpected" == MODE_NAMES[Mode.Unexpected]
    assert rep["n_impacts"] == 1 and rep["n_samples"] == 300 and rep["t_d"] == 0.28
    assert [d["condition"] for d in rep["failed_conditions"]][0] == "(10)"
    assert isinstance(mon.failures[0], Failure)
    mon.reset()
    assert mon.n_samples == 0 and mon.failures == [] and mon.verdict is Mode.YetUnknown


def test_classify_log_and_bad_samples():
    t, q, qd, tau_J, dtau = _motion(T=250)
    log = SimpleNamespace(
        meta={"joint_names": ["panda_joint2", "panda_joint4", "panda_joint6"]}, n=3, t_d=t[80],
        q_d_impact=q[80], r_b=R_B, robot=ROBOT, K_O=K_O, t=t, q=q, dq=qd, tau_J=tau_J,
        dtau_J=dtau, dq_d=qd.copy(),
    )  # fmt: skip
    mon, trace = classify_log(log, "fig7a", record=True)
    online, verdicts = _run(T=250)
    assert mon.verdict == online.verdict == verdicts[-1] and mon.impact_times == [t[80]]
    assert mon.joint_names == ["joint 1 (panda_joint2)", "joint 2 (panda_joint4)",
                               "joint 3 (panda_joint6)"]  # fmt: skip
    assert trace["lb"].shape == (250, 3) and np.flatnonzero(trace["detected"]).tolist() == [80]
    assert classify_log(log, "fig7a")[1] is None
    log.dq = qd.copy()
    log.dq[17, 2] = np.nan
    with pytest.raises(ValueError, match=r"^sample 17: qd\[2\] = nan; allowed: finite values"):
        classify_log(log, "fig7a")
    with pytest.raises(ValueError, match="joint_names has 2 entries; n = 3"):
        OnlineMonitor("fig7a", 0.0, np.zeros(3), R_B, ROBOT, K_O, joint_names=["a", "b"])
