"""The tiny grid the tuner's tests simulate (shared by tests/analysis/test_tune.py,
test_tune_logs.py, tests/cli/test_tune.py and tests/integration/test_per_joint_e_m.py; the
session fixture ``tune_logs_tiny`` in conftest.py simulates it once), and a log built from
arrays for the monitor."""

from typing import NamedTuple

import jaxmon as jm

#: Log length [s]: the impact at ~0.25 s and xi <= 0.1 s after it fit.
DURATION = 0.45
CONFIG = jm.SimConfig(duration=DURATION)
#: 2 alpha x 1 x_imp x 7 beta = 14 scenarios, 1 deg apart around 0.
GRID = jm.Grid((80.0, 100.0), (0.3,), (-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0), name="tiny")
#: the same grid as a grid file (for the CLI)
GRID_TOML = "alpha_deg = [80, 100]\nx_imp = 0.3\nbeta_deg = {start = -3, stop = 3, step = 1}\n"
#: A small structural search (24 candidates with the base tuning's values).
SEARCH = {"a": [18.0, 100.0], "m_max": [5, 15], "m_c": [0, 15, 30], "xi": [0.075, 0.1]}


class SyntheticLog(NamedTuple):
    """A log from arrays, with what ``jm.run_monitor`` / ``margin_parts`` read of a ``jm.Log``."""

    t: object
    r: object
    q: object
    qd: object
    qd_d: object
    t_d: object
    q_d_impact: object
    r_b: object
    status: object

    def monitor_input(self):
        return jm.MonitorInput(self.t, self.r, self.q, self.qd, self.qd_d, self.t_d,
                               self.q_d_impact, self.r_b)
