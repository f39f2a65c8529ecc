"""experiments/calibrate_fig7b.py's admissibility criteria, on hand-built numbers.

Independent reference: closed-form cases (the criteria are formulas of a few numbers).
"""

from __future__ import annotations

import importlib.util
import math
import pathlib
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cal():
    spec = importlib.util.spec_from_file_location("calibrate_fig7b",
                                                  ROOT / "experiments" / "calibrate_fig7b.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("err, err0, before, ok", [
    (0.25, 0.10, 0.20, True),    # within the growth bound (0.2 above the nominal run)
    (0.33, 0.12, 0.66, True),    # above it, but decaying (0.33 <= 0.8 x 0.66)
    (0.33, 0.12, 0.35, False),   # sustained oscillation: neither
    (0.90, 0.01, 0.60, False),   # growing
    (math.inf, 0.01, math.inf, False),  # diverged (non-finite tails are mapped to inf)
])  # fmt: skip
def test_settles(cal, err, err0, before, ok):
    assert cal.settles(err, err0, before) is ok


def _log(qd_mean, ref_mean, qd_minus):
    t = jnp.arange(601) * 1e-3
    ones = jnp.ones((601, 3))
    return SimpleNamespace(t=t, t_d=jnp.asarray(0.25), qd=ones * jnp.asarray(qd_mean),
                           qd_d=ones * jnp.asarray(ref_mean),
                           plan=SimpleNamespace(qd_minus=jnp.asarray(qd_minus)))


def test_item3_error_relative_to_the_prediction(cal):
    # |error| 0.003 against |prediction| 0.1 (>= 10 % of |qd^-| = 0.05): 3 %
    e = cal._post_velocity_error(_log([0.103, 0.0, 0.0], [0.1, 0.0, 0.0], [0.5, 0.0, 0.0]))
    np.testing.assert_allclose(float(e), 0.03, rtol=1e-12)


def test_item3_error_floored_where_eq4_predicts_nearly_nothing(cal):
    # prediction 0.004 (< 10 % of |qd^-| = 0.1): the error 0.002 is taken against 0.1 -> 2 %,
    # where against the prediction itself it would be 50 %
    e = cal._post_velocity_error(_log([0.0, 0.006, 0.0], [0.0, 0.004, 0.0], [0.0, 0.0, 1.0]))
    np.testing.assert_allclose(float(e), 0.02, rtol=1e-12)
    assert cal.ITEM3_FLOOR == 0.1
