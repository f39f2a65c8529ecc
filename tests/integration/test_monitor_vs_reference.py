"""JAX monitor == the independent NumPy reference, on random synthetic logs with planted impacts.

Integer outputs (impact, inst, post, detected, counts) must agree exactly, lb / ub to 1e-12.
The logs use a non-dyadic time grid (t0 + k * 1e-3, some with jitter), so the ties of (18)
t_k >= m_c dt + t_j and of t_k - t_j > xi are exercised in floating point.
"""

import numpy as np
import pytest
from monitor_cases import case, compare

import jaxmon as jm


@pytest.mark.parametrize("n, count", [(3, 240), (7, 60)])
def test_jax_equals_reference_on_random_logs(n, count):
    rng = np.random.default_rng(1000 + n)
    cases = [case(rng, n) for _ in range(count)]
    verdicts = compare(cases)
    seen = {(k, v) for k, v in verdicts}
    E, U = int(jm.Mode.Expected), int(jm.Mode.Unexpected)
    # the generator covers expected and unexpected outcomes for the impact kinds
    for kind in ("one", "two_close"):
        assert (kind, E) in seen and (kind, U) in seen, seen
    assert ("two_far", U) in seen and ("none", int(jm.Mode.YetUnknown)) in seen, seen
