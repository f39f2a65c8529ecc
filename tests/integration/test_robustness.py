"""The closed loop under MODEL error: the default model-uncertainty Monte Carlo never diverges.

Independent reference: none needed for the property itself (a diverged run is one whose state
left every physical bound, ``jm.simulate``'s ``status``). The post mode's dead band, its own
orientation damping and the torque loop's derivative term are what keep these draws stable:
without them a large share of ``jaxmon sweep --grid small --seeds 9 --uncertainty default``
diverges (docs/calibration.md); this test keeps a smaller such Monte Carlo at 0.
"""

from __future__ import annotations

import numpy as np
import pytest

import jaxmon as jm

CONFIG = jm.SimConfig(duration=0.5)


@pytest.mark.slow  # a Monte Carlo sweep (~10 s); .ci/run
def test_default_uncertainty_monte_carlo_does_not_diverge(tmp_path):
    grid = jm.Grid((60.0, 90.0, 120.0), (0.2, 0.4), (-6.0, -2.0, 0.0, 3.0, 8.0), name="robust")
    res = jm.sweep(["fig7b"], grid, seeds=8, config=CONFIG, uncertainty="default",
                   out_dir=tmp_path, block=16)
    t = res.table
    assert len(t["status"]) == 30 * 8
    bad = [(r["alpha_deg"], r["x_imp"], r["beta_deg"], r["seed"], r["status"])
           for r in t.rows() if r["status"] != "ok"]
    assert not bad, bad
    # the draws do move the model the destabilising way: the true joint damping of some draw is
    # more than 25 % below the believed one (these seeds: down to x 0.53)
    d = np.asarray(t["scale_world.robot.D"])[np.asarray(t["seed"]) > 0]
    assert d.min() < 0.75
