"""The tiny grid the tuner's tests simulate (shared by tests/analysis/test_tune.py,
test_tune_logs.py and tests/cli/test_tune.py; the session fixture ``tune_logs_tiny`` in
conftest.py simulates it once)."""

import jaxmon as jm

#: Log length [s]: the impact at ~0.25 s and xi <= 0.1 s after it fit.
DURATION = 0.45
CONFIG = jm.SimConfig(duration=DURATION)
#: 2 alpha x 1 x_imp x 7 beta = 14 scenarios, 1 deg apart around 0.
GRID = jm.Grid((80.0, 100.0), (0.3,), (-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0), name="tiny")
#: A small structural search (24 candidates with the base tuning's values).
SEARCH = {"a": [18.0, 100.0], "m_max": [5, 15], "m_c": [0, 15, 30], "xi": [0.075, 0.1]}
