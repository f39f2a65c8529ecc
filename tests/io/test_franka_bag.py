"""franka_ros bags: FrankaState messages in a ROS 1 bag, read with ``rosbags``.

A test helper writes a jaxmon simulated log as the messages franka_state_controller publishes
(a subset of ``franka_msgs/FrankaState``'s fields; the reader takes the definition from the bag),
at 1 kHz, ``time`` the robot clock in s. Skipped where ``rosbags`` is not installed.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rosbags")

from _cli import run_cli as _run  # noqa: E402

from jaxmon._src.io.franka_bag import MSGTYPE, read_franka_bag  # noqa: E402
from jaxmon._src.io.logs import LogError, detect_format, read_robot_log, sidecar_path  # noqa: E402

#: the fields of franka_msgs/FrankaState the monitor reads, plus a few it does not
STATE_MSG = """std_msgs/Header header
float64[7] q
float64[7] q_d
float64[7] dq
float64[7] dq_d
float64[7] theta
float64[7] tau_J
float64[7] dtau_J
float64 time
float64 control_command_success_rate
"""
TOPIC = "/franka_state_controller/franka_states"
T0 = 4321.0  # robot clock at the first message [s]




def to_bag(src, dst, *, drop=(), topics=(TOPIC,)):
    """Write the jaxmon log ``src`` as FrankaState messages of a ROS 1 bag (+ sidecar)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg(STATE_MSG, MSGTYPE))
    State = ts.types[MSGTYPE]
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    lg = read_robot_log(src)

    def seven(x):
        out = np.zeros(7)
        out[[1, 3, 5]] = x
        return out

    with Writer(dst) as w:
        conns = [w.add_connection(tp, MSGTYPE, typestore=ts) for tp in topics]
        for k in range(lg.n_samples):
            if k in drop:
                continue
            t = T0 + lg.t[k]
            ns = int(round(t * 1e9))
            msg = State(
                header=Header(seq=k, stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                q=seven(lg.q[k]), q_d=seven(lg.q[k]), dq=seven(lg.dq[k]), dq_d=seven(lg.dq_d[k]),
                theta=seven(lg.theta[k]), tau_J=seven(lg.tau_J[k]), dtau_J=seven(lg.dtau_J[k]),
                time=round(t * 1e3) / 1e3, control_command_success_rate=1.0,
            )  # fmt: skip
            for c in conns:
                w.write(c, ns, ts.serialize_ros1(msg, MSGTYPE))
    meta = json.loads(sidecar_path(src).read_text())
    side = {k: meta[k] for k in ("robot", "t_d", "q_d", "r_b", "K_O")}
    side.update(format="libfranka-csv/1", dq_d_source="state.dq_d")
    sidecar_path(dst).write_text(json.dumps(side))
    return dst


@pytest.fixture(scope="module")
def sims(tmp_path_factory):
    d = tmp_path_factory.mktemp("bag")
    out = {}
    for name, beta in (("b0", "0"), ("b8", "8")):
        path = d / f"{name}.csv"
        rc, _, err = _run(["simulate", "--beta", beta, "--log", str(path)])
        assert rc == 0, err
        out[name] = path
    return out


@pytest.mark.parametrize("name", ["b0", "b8"])
def test_bag_same_as_jaxmon_log(sims, tmp_path, name):
    bag = to_bag(sims[name], tmp_path / "run.bag")
    assert detect_format(bag) == "franka_ros"
    src, lg = read_robot_log(sims[name]), read_franka_bag(bag)
    np.testing.assert_allclose(lg.t, src.t, rtol=0, atol=1e-12)
    for f in ("q", "dq", "tau_J", "dtau_J", "theta", "dq_d"):
        np.testing.assert_array_equal(getattr(lg, f), getattr(src, f), err_msg=f)
    rc, out, err = _run(["monitor", str(bag), "--json"])
    assert rc == 0, err
    rep = json.loads(out)
    rc, out, _ = _run(["monitor", str(sims[name]), "--json"])
    ref = json.loads(out)
    assert rep["verdict"] == ref["verdict"] and rep["margin"] == ref["margin"]
    assert rep["impact_times"] == pytest.approx(ref["impact_times"], abs=1e-12)


def test_bag_gaps_and_topics(sims, tmp_path):
    bag = to_bag(sims["b8"], tmp_path / "gap.bag", drop={50, 51, 52})
    lg = read_franka_bag(bag)
    assert lg.n_samples == read_robot_log(sims["b8"]).n_samples
    assert [s for s in lg.notes if s.startswith("gap:")] == [
        "gap: 3 sample(s) missing between t = 0.049 and 0.053 s (messages 49-50), bridged by "
        "linear interpolation"
    ]
    with pytest.raises(LogError, match=r"message 50 \(sample 50\), column time: .* 3 sample"):
        read_franka_bag(bag, max_gap=2)
    two = to_bag(sims["b0"], tmp_path / "two.bag", topics=(TOPIC, "/other/franka_states"))
    rc, out, err = _run(["monitor", str(two)])
    assert rc == 2 and "several FrankaState topics" in err and len(err.strip().splitlines()) == 1
    meta = json.loads(sidecar_path(two).read_text())
    sidecar_path(two).write_text(json.dumps(dict(meta, topic=TOPIC)))
    assert read_franka_bag(two).n_samples == 601
    broken = tmp_path / "broken.bag"
    broken.write_bytes(b"#ROSBAG V2.0\nnot a bag")
    sidecar_path(broken).write_text(sidecar_path(two).read_text())
    rc, _, err = _run(["monitor", str(broken)])
    assert rc == 2 and "cannot read as a ROS bag" in err and len(err.strip().splitlines()) == 1
