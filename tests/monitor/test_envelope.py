"""The envelope filter, eq. (15)-(16), on its own (``jm.envelope``, ``jm.envelope_step``).

Independent references:

- ``jaxmon.reference.envelope`` (NumPy; sliding-window min / max and the recursion written with
  no code shared with the JAX side): BITWISE equal, as ``jaxmon/_src/monitor/envelope.py``
  promises (its ``_rounded`` keeps XLA from fusing a * b + c into one FMA, so the last bit
  matches NumPy).
- closed forms of a constant, a step, a ramp and a single spike (hand-derived below), to 1e-13
  absolute (the recursions are a few hundred roundings of numbers of order 1);
- ``jax.grad`` of the (piecewise linear) envelope against central finite differences at a
  generic input (no ties), to 1e-7 absolute.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon import reference as ref

DT = 1e-3
A = 40.0  # decay [1/s]: a dt = 0.04
CLOSED = 1e-13


@pytest.mark.parametrize("window", [0, 1, 3, 10])
def test_matches_numpy_reference_bitwise(rng, window):
    x = rng.normal(size=(120, 3)).cumsum(axis=0) * 0.1
    lb, ub = jm.envelope(jnp.asarray(x), window=window, decay=A, dt=DT)
    lb_r, ub_r = ref.envelope(x, window, A, DT)
    np.testing.assert_array_equal(np.asarray(lb), lb_r)
    np.testing.assert_array_equal(np.asarray(ub), ub_r)


def test_matches_numpy_reference_nonuniform_dt(rng):
    x = rng.normal(size=(80, 2))
    dt = rng.uniform(0.5e-3, 2e-3, size=80)
    lb, ub = jm.envelope(jnp.asarray(x), window=4, decay=A, dt=jnp.asarray(dt))
    lb_r, ub_r = ref.envelope(x, 4, A, dt)
    np.testing.assert_array_equal(np.asarray(lb), lb_r)
    np.testing.assert_array_equal(np.asarray(ub), ub_r)


def test_constant_signal_is_its_own_envelope():
    x = np.full((50, 2), [0.7, -1.3])
    lb, ub = jm.envelope(jnp.asarray(x), window=5, decay=A, dt=DT)
    np.testing.assert_allclose(np.asarray(lb), x, rtol=0, atol=CLOSED)
    np.testing.assert_allclose(np.asarray(ub), x, rtol=0, atol=CLOSED)


def test_step_closed_form():
    """x = 0 before k0, 1 from k0 on, window m.

    ub jumps to 1 at k0 (x_max = 1). lb stays 0 while the window still holds a 0 (k < k0 + m);
    from k = k0 + m on x_min = 1 > lb, so lb_k = (1 - a dt) lb_{k-1} + a dt: a first-order lag,
    lb_{k0+m+j} = 1 - (1 - a dt)^(j+1).
    """
    T, k0, m = 100, 20, 6
    x = np.zeros(T)
    x[k0:] = 1.0
    lb, ub = map(np.asarray, jm.envelope(jnp.asarray(x), window=m, decay=A, dt=DT))
    ub_cf = x.copy()
    lb_cf = np.zeros(T)
    j = np.arange(T - (k0 + m))
    lb_cf[k0 + m:] = 1.0 - (1.0 - A * DT) ** (j + 1)
    np.testing.assert_allclose(ub, ub_cf, rtol=0, atol=CLOSED)
    np.testing.assert_allclose(lb, lb_cf, rtol=0, atol=CLOSED)


def test_ramp_closed_form():
    """x_k = c k, window m: ub_k = x_k; lb is the lag b = a dt of the delayed ramp.

    For k <= m, x_min = x_0 = 0 and lb = 0. From there, with j = k - m, x_min = c j and (since
    lb < x_min) lb_j = (1 - b) lb_{j-1} + b c j, lb_0 = 0, whose solution is
    lb_j = c (j - (1 - b) / b (1 - (1 - b)^j)).
    """
    T, m, c = 150, 8, 0.01
    k = np.arange(T)
    x = c * k
    lb, ub = map(np.asarray, jm.envelope(jnp.asarray(x), window=m, decay=A, dt=DT))
    b = A * DT
    j = np.maximum(k - m, 0)
    lb_cf = c * (j - (1 - b) / b * (1 - (1 - b) ** j))
    np.testing.assert_allclose(ub, x, rtol=0, atol=CLOSED)
    np.testing.assert_allclose(lb, lb_cf, rtol=0, atol=CLOSED)
    assert np.all(lb[m + 1:] < x[1:T - m])  # lags the window's minimum


def test_spike_held_for_window_then_decays():
    """One spike +1 at k0 in zeros: ub = 1 for k0 .. k0 + m (m + 1 samples, eq. 15), then
    decays as (1 - a dt)^j; lb = 0 throughout (x_min = 0 once the window holds a zero)."""
    T, k0, m = 80, 10, 4
    x = np.zeros(T)
    x[k0] = 1.0
    lb, ub = map(np.asarray, jm.envelope(jnp.asarray(x), window=m, decay=A, dt=DT))
    ub_cf = np.zeros(T)
    ub_cf[k0:k0 + m + 1] = 1.0
    j = np.arange(1, T - (k0 + m))
    ub_cf[k0 + m + 1:] = (1.0 - A * DT) ** j
    np.testing.assert_allclose(ub, ub_cf, rtol=0, atol=CLOSED)
    np.testing.assert_allclose(lb, 0.0, rtol=0, atol=CLOSED)


def test_step_reset_and_traced_window_clipped():
    """envelope_step: ``reset`` restarts at lb = ub = x_k; a window above max_window acts as
    max_window (the shift register's capacity), exactly as the fixed-window envelope of that
    size."""
    x = np.array([[0.0], [5.0], [1.0], [2.0], [-3.0], [0.5], [0.25]])
    step = jax.jit(jm.envelope_step)
    s = jm.envelope_init(1, 2)
    lbs, ubs = [], []
    for k, xk in enumerate(x):
        s, (lb, ub) = step(s, jnp.asarray(xk), 99, A, DT, k == 3)
        lbs.append(float(lb[0]))
        ubs.append(float(ub[0]))
    # before the reset: the fixed window m = 2
    lb2, ub2 = map(np.asarray, jm.envelope(jnp.asarray(x[:3]), window=2, decay=A, dt=DT))
    np.testing.assert_array_equal(lbs[:3], lb2[:, 0])
    np.testing.assert_array_equal(ubs[:3], ub2[:, 0])
    assert lbs[3] == ubs[3] == 2.0  # reset at k = 3
    # k = 4: window samples 2..4 = (1, 2, -3), from lb_3 = ub_3 = 2
    b = A * DT
    assert lbs[4] == pytest.approx(-3.0, abs=CLOSED)
    assert ubs[4] == pytest.approx(2.0, abs=CLOSED)
    # k = 5: samples 3..5 = (2, -3, 0.5): x_min = -3 = lb_4 -> lb stays; x_max = 2 = ub_4
    assert lbs[5] == pytest.approx(-3.0, abs=CLOSED)
    assert ubs[5] == pytest.approx(2.0, abs=CLOSED)
    # k = 6: samples 4..6 = (-3, 0.5, 0.25): x_max = 0.5 < ub_5 -> ub decays towards 0.5
    assert ubs[6] == pytest.approx((1 - b) * 2.0 + b * 0.5, abs=CLOSED)


def test_gradient_matches_finite_differences(rng):
    """Away from ties the envelope is linear in x; grad of a weighted sum against central FD."""
    x0 = rng.normal(size=(40, 2))
    w = rng.normal(size=(40, 2))

    def f(x):
        lb, ub = jm.envelope(x, window=3, decay=A, dt=DT)
        return jnp.sum(w * ub) + 0.5 * jnp.sum(w * lb)

    g = np.asarray(jax.grad(f)(jnp.asarray(x0)))
    assert np.any(np.abs(g) > 0.1)
    f_np = jax.jit(f)
    h = 1e-6
    fd = np.zeros_like(x0)
    for idx in np.ndindex(*x0.shape):
        e = np.zeros_like(x0)
        e[idx] = h
        fd[idx] = (float(f_np(x0 + e)) - float(f_np(x0 - e))) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=0, atol=1e-7)
