"""The impact detector, eq. (8)-(9), on its own (``jm.detector_init`` / ``jm.detector_step``).

Independent references:

- ``jaxmon.reference.detect_impacts`` (NumPy, whole-signal differences): the impact flags
  EXACTLY equal, and dr equal to NumPy's (r_k - r_{k-1}) / (t_k - t_{k-1}) to 5e-16 relative
  (2 ulp: under jit on CPU the quotient is not always NumPy's correctly rounded one, measured
  at most 1 ulp apart; the detector makes no bitwise promise, unlike the envelope);
- closed-form residuals built from exactly representable numbers (dt = 0.5, unit steps), so
  that |dr| lands exactly ON the bound r_b: eq. (9)'s ">=" fires there, one ulp above r_b
  does not; one detection per rising edge; step 0 never; per-joint bounds; NaN never fires.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon import reference as ref


def _run(t, r, r_b):
    """(impact [T] bool, dr [T, n]) of the JAX detector over a whole signal."""
    t = jnp.asarray(t, jnp.float64)
    r = jnp.asarray(r, jnp.float64)

    def step(s, x):
        s, out = jm.detector_step(s, x[0], x[1], r_b)
        return s, (out.impact, out.dr)

    _, (imp, dr) = jax.lax.scan(step, jm.detector_init(r.shape[1]), (t, r))
    return np.asarray(imp), np.asarray(dr)


@pytest.mark.parametrize("r_b", [2.0, np.array([1.0, 3.0, 0.5])])
def test_matches_numpy_reference(rng, r_b):
    T = 400
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, size=T))
    r = np.cumsum(rng.normal(scale=0.8e-3, size=(T, 3)), axis=0)
    imp, dr = _run(t, r, jnp.asarray(r_b))
    hit = ref.detect_impacts(t, r, r_b)
    assert 5 < hit.sum() < T // 2  # the signal crosses the bound, often but not always
    np.testing.assert_array_equal(imp, hit)
    dr_np = np.zeros_like(r)
    dr_np[1:] = (r[1:] - r[:-1]) / (t[1:] - t[:-1])[:, None]
    np.testing.assert_allclose(dr, dr_np, rtol=5e-16, atol=0)


def test_fires_exactly_at_the_bound_once_per_rising_edge():
    """dt = 0.5, r rises by 1 per step on k = 3..5 and 9..10: |dr| = 2 there, 0 elsewhere."""
    t = 0.5 * np.arange(14)
    inc = np.zeros(14)
    inc[[3, 4, 5, 9, 10]] = 1.0
    r = np.cumsum(inc)[:, None]
    imp, dr = _run(t, r, 2.0)
    np.testing.assert_array_equal(dr[:, 0], 2.0 * inc)
    expect = np.zeros(14, bool)
    expect[[3, 9]] = True  # rising edges only, not k = 4, 5, 10
    np.testing.assert_array_equal(imp, expect)
    imp_above, _ = _run(t, r, np.nextafter(2.0, 3.0))  # bound one ulp above |dr|
    assert not imp_above.any()


def test_negative_slope_and_per_joint_bounds():
    """|dr| counts (a falling residual fires too); joint i is held to its own r_b,i."""
    t = 0.5 * np.arange(8)
    r = np.zeros((8, 2))
    r[4:, 0] = -1.0  # dr_4 = -2 on joint 0
    r[6:, 1] = 3.0  # dr_6 = 6 on joint 1
    imp, _ = _run(t, r, jnp.array([2.0, 10.0]))
    np.testing.assert_array_equal(np.flatnonzero(imp), [4])  # joint 1 is below its 10
    imp, _ = _run(t, r, jnp.array([3.0, 6.0]))
    np.testing.assert_array_equal(np.flatnonzero(imp), [6])  # joint 0 is below its 3


def test_step_zero_never_fires():
    """dr_0 = 0 whatever r_0 is: a huge first sample is no impact; the next step is measured
    from it."""
    t = 0.5 * np.arange(3)
    r = np.array([[1e9], [1e9], [1e9 + 1.0]])
    imp, dr = _run(t, r, 2.0)
    np.testing.assert_array_equal(dr[:, 0], [0.0, 0.0, 2.0])
    np.testing.assert_array_equal(imp, [False, False, True])


def test_nan_never_fires_nor_rearms():
    """A NaN residual gives NaN dr at its step and the next: neither fires, and a steep rise
    right after them (k = 4, whose dr_prev is NaN) does not either; the next rising edge does."""
    t = 0.5 * np.arange(7)
    r = np.array([[0.0], [0.0], [np.nan], [5.0], [10.0], [10.0], [15.0]])
    imp, dr = _run(t, r, 2.0)
    assert np.isnan(dr[2:4, 0]).all()
    np.testing.assert_array_equal(imp, [False, False, False, False, False, False, True])


@pytest.mark.parametrize("r_b", [2.0, np.array([1.0, 3.0, 0.5])])
def test_whole_log_detector_is_the_online_one(rng, r_b):
    """``jaxmon._src.monitor.algorithm1.detect_log`` (eq. 8-9 over a whole log, what the margin and
    the tuner read) and the online step take the same formulas
    (``jaxmon._src.monitor.detector.derivative``, ``rising_edge``): the impacts EXACTLY equal, dt
    and |dr| bitwise, NaN samples included."""
    from jaxmon._src.monitor.algorithm1 import detect_log

    T = 400
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, size=T))
    r = np.cumsum(rng.normal(scale=0.8e-3, size=(T, 3)), axis=0)
    r[[50, 51, 200], [0, 2, 1]] = np.nan
    imp, dr = _run(t, r, jnp.asarray(r_b))
    d = jax.jit(detect_log)(jnp.asarray(t), jnp.asarray(r), jnp.asarray(r_b))
    assert 5 < imp.sum() < T // 2
    np.testing.assert_array_equal(np.asarray(d.det), imp)
    dr_log = np.where(np.arange(T)[:, None] > 0, np.asarray(d.adr), 0.0)
    np.testing.assert_array_equal(dr_log, np.abs(dr))  # NaN where the step's dr is NaN
    np.testing.assert_array_equal(np.asarray(d.dt)[1:], np.diff(t))
