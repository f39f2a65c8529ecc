"""A valid jaxmon robot-log sidecar for the log readers' tests (tests/io/test_logs.py,
tests/io/test_robot_log.py), with keys overridden per test."""

from jaxmon._src.io.robot_log import LOG_FORMAT


def sidecar_meta(**over):
    """The sidecar of a 3-joint planar log (t_d 0.01 s), ``over`` replacing or adding keys."""
    m = {
        "format": LOG_FORMAT,
        "robot": "panda_planar",
        "t_d": 0.01,
        "q_d": [0.3, -2.0, 2.4],
        "r_b": 6000.0,
        "K_O": [100.0, 90.0, 80.0],
    }
    m.update(over)
    return m
