"""Robot logs as franka_ros records them: ``franka_msgs/FrankaState`` messages in a ROS 1 bag.

franka_ros's ``franka_state_controller`` publishes the libfranka ``RobotState`` as
``franka_msgs/FrankaState`` (topic ``/franka_state_controller/franka_states``): arrays ``q``,
``dq``, ``tau_J``, ``dtau_J``, ``theta``, ``dq_d`` ... of 7 entries, indexed 0..6 (the Panda's joint
j is entry j - 1), in rad, rad/s, Nm, Nm/s, and ``time``, the robot clock
``RobotState::time.toSec()`` in SECONDS (whole milliseconds; read here as integer ms, as the
libfranka CSV's, then converted to s from the sidecar's ``t0``, default the first message).
Unlike libfranka's CSV, the message carries the measured ``dtau_J`` and the motor position
``theta``, which are used.

The controller publishes at its ``publish_rate`` parameter (30 Hz by default): for the monitor,
record at 1 kHz (``publish_rate: 1000``). Its realtime publisher skips a message when the
previous one is still being sent; those show as gaps, handled by the gap policy of
:func:`jaxmon._src.io.robot_log.bridge_gaps` (up to ``max_gap`` consecutive messages bridged, a note
each).

The sidecar (FILE.bag -> FILE.json) has the keys of :mod:`jaxmon._src.io.franka_log` (``t_d``,
``q_d``, ``r_b``, ``K_O``, ``robot``; optional ``joints``, ``t0``, ``dt``, ``dq_d_source`` =
``"state.dq_d"`` for the message's dq_d) and ``topic`` when the bag holds several FrankaState
topics. Messages are read in the bag's order.

Needs the pure-Python ``rosbags`` package (``pip install rosbags``), imported only here; its
``AnyReader`` takes the message definitions from the bag itself. Errors are
:class:`jaxmon._src.io.robot_log.LogError`, one line naming the file, the message and the field.
"""

from __future__ import annotations

import pathlib

import numpy as np

from jaxmon._src.io.franka_log import assemble, read_sidecar_franka
from jaxmon._src.io.robot_log import DEFAULT_MAX_GAP, RATE_TOL, LogError, RobotLog

__all__ = ["MSGTYPE", "read_franka_bag"]

#: the message type read
MSGTYPE = "franka_msgs/msg/FrankaState"
FIELDS = {"q": "q", "dq": "dq", "tau_J": "tau_J", "dtau_J": "dtau_J", "theta": "theta"}


def read_franka_bag(
    path: str | pathlib.Path,
    sidecar: str | pathlib.Path | None = None,
    *,
    max_gap: int = DEFAULT_MAX_GAP,
    rate_tol: float = RATE_TOL,
) -> RobotLog:
    """Read the FrankaState messages of a ROS 1 bag as a :class:`RobotLog` (module docstring).

    Args:
        path: the ``.bag`` file.
        sidecar: its JSON sidecar (default FILE.json beside FILE.bag).
        max_gap: the longest gap bridged, in consecutive missing messages (0: none).
        rate_tol: relative tolerance of a step.

    Raises:
        LogError: rosbags missing, an unreadable bag, no / several FrankaState topics, a message
            with a missing or too short field (one line).
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file (a ROS 1 bag of franka_msgs/FrankaState)")
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise LogError(
            f"{path}: reading ROS bags needs the rosbags package (pip install rosbags)"
        ) from None
    meta, joints, src = read_sidecar_franka(path, sidecar)
    if src not in (None, "state.dq_d"):
        raise LogError(f"{path}: dq_d_source = {src!r}; a FrankaState bag has only 'state.dq_d'")
    fields = dict(FIELDS)
    if src is not None:
        fields["dq_d"] = "dq_d"
    try:
        with AnyReader([path]) as reader:
            conns = [c for c in reader.connections if c.msgtype == MSGTYPE]
            topics = sorted({c.topic for c in conns})
            want_topic = meta.get("topic")
            if want_topic is not None:
                conns = [c for c in conns if c.topic == want_topic]
            if not conns:
                raise LogError(
                    f"{path}: no {MSGTYPE} messages"
                    + (f" on topic {want_topic!r} (sidecar)" if want_topic else "")
                    + (f"; FrankaState topics: {', '.join(topics)}" if topics else "")
                )
            if len({c.topic for c in conns}) > 1:
                raise LogError(
                    f"{path}: several FrankaState topics ({', '.join(topics)}); name one as the "
                    "sidecar's 'topic'"
                )
            rows, have = [], None
            for k, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
                msg = reader.deserialize(raw, conn.msgtype)
                if have is None:  # which optional fields the message type has
                    have = [f for f in fields if hasattr(msg, fields[f])]
                    for f in ("q", "dq", "tau_J", "time"):
                        if not hasattr(msg, FIELDS.get(f, f)):
                            raise LogError(f"{path}: {MSGTYPE} has no field {f!r}")
                row = [float(msg.time) * 1e3]
                for f in have:
                    arr = np.asarray(getattr(msg, fields[f]), float)
                    if arr.shape[0] < max(joints):
                        raise LogError(
                            f"{path}: message {k} (sample {k}), field {fields[f]}: {arr.shape[0]} "
                            f"entries; joint {max(joints)} needs {max(joints)}"
                        )
                    row += [arr[j - 1] for j in joints]
                rows.append(row)
    except LogError:
        raise
    except Exception as exc:  # rosbags' own errors: a bad or truncated bag
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise LogError(f"{path}: cannot read as a ROS bag: {why}") from None
    if len(rows) < 2:
        raise LogError(f"{path}: {len(rows)} FrankaState message(s); at least 2 needed")
    data = np.asarray(rows)
    data[:, 0] = np.rint(data[:, 0])  # toSec() of whole milliseconds
    used = ["time"] + [f"state.{fields[f]}[{j - 1}]" for f in have for j in joints]
    group = {f: [f"state.{fields[f]}[{j - 1}]" for j in joints] for f in have}
    bad = ~np.isfinite(data)
    if bad.any():
        k, jj = (int(v) for v in np.argwhere(bad)[0])
        raise LogError(f"{path}: message {k} (sample {k}), field {used[jj]}: not finite")
    want = {f: group[f] for f in ("q", "dq", "tau_J")}
    groups = {f: group[f] for f in have if f not in want}
    return assemble(
        path, meta, joints, src, data, used, want, groups, list(range(len(rows))),
        max_gap=max_gap, rate_tol=rate_tol, source="franka_ros bag", row="message",
    )  # fmt: skip
