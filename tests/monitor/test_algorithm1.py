"""The shared Algorithm 1 functions (:mod:`jaxmon._src.monitor.algorithm1`) agree across their
three users.

- eq. (15): the online shift register (:func:`jaxmon._src.monitor.envelope.envelope_window_minmax`),
  the margin's running min over shifts (:func:`window_bounds_log`, exact; its windows gathered and
  reduced with :func:`window_bounds`, the smooth reading's path) and the tuner's running min by age
  (:func:`window_bounds_by_age`) give bitwise the same x_min / x_max for Algorithm 1's growing,
  resetting window (a min / max of the same samples: no rounding);
- eq. (16): the whole-log scan (:func:`envelope_log`) is bitwise :func:`jaxmon.envelope_step`;
- eq. (17): ``holds17`` iff both ``sides17`` are >= 0 iff e_m >= ``need17`` on every joint,
  exactly (ties included);
- :class:`Reading`: the smooth min lies within T log N below the exact one and tends to it.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmon._src.monitor import algorithm1 as A1
from jaxmon._src.monitor.envelope import envelope_init, envelope_step, envelope_window_minmax

W = 8


@pytest.fixture
def log(rng):
    """A [T, n] signal with a step time grid, detections at a few steps, and m_max = 5."""
    nT, n = 60, 3
    x = rng.normal(size=(nT, n)).round(1)  # ties between samples
    det = np.zeros(nT, bool)
    det[[7, 8, 30, 51]] = True
    kj = np.maximum.accumulate(np.where(det, np.arange(nT), -1))
    d = A1.Detection(
        k=jnp.arange(nT), t_prev=None, dt=None, adr=None, adr_prev=None, cross=None,
        det=jnp.asarray(det), kj=jnp.asarray(kj), kj_prev=None,
    )
    return jnp.asarray(x), d


def test_three_window_formulations_of_eq15_agree(log):
    x, d = log
    m = A1.window_length(d, 5)
    oldest = A1.oldest_age(m, d.k, W)
    lo_g, hi_g = A1.window_bounds_log(x, oldest, W)
    mins, maxs = A1.window_bounds_by_age(x, W)
    lo_a, hi_a = mins[oldest, d.k], maxs[oldest, d.k]

    def step(s, inp):
        xk, mk = inp
        s, lo, hi = envelope_window_minmax(s, xk, mk)
        return s, (lo, hi)

    _, (lo_o, hi_o) = jax.lax.scan(step, envelope_init(x.shape[1], W - 1, x.dtype), (x, m))
    idx = np.clip(np.arange(x.shape[0])[:, None] - np.arange(W)[None, :], 0, None)
    win = jnp.asarray(x)[idx]  # [T, W, n], gathered
    mask = jnp.broadcast_to((np.arange(W)[None, :] <= np.asarray(oldest)[:, None])[:, :, None],
                            win.shape)
    lo_w, hi_w = A1.window_bounds(win, mask, 1)
    for a, b in ((lo_g, lo_a), (hi_g, hi_a), (lo_g, lo_o), (hi_g, hi_o), (lo_g, lo_w),
                 (hi_g, hi_w)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the window is Algorithm 1's: m = 1 at an impact (the sample and the one before it)
    k = 30
    np.testing.assert_array_equal(np.asarray(lo_g[k]), np.asarray(jnp.min(x[k - 1 : k + 1], 0)))


def test_envelope_log_is_envelope_step(log):
    x, d = log
    nT = x.shape[0]
    dt = jnp.full((nT,), 1e-3).at[17].set(2.5e-3)
    a = 37.0
    m = A1.window_length(d, 5)
    fresh = (d.k == 0) | d.det
    lo, hi = A1.window_bounds_log(x, A1.oldest_age(m, d.k, W), W)
    w, adt = A1.decay_weights(a, dt)
    lb, ub = A1.envelope_log(x, lo, hi, fresh, w, adt)

    def step(s, inp):
        xk, mk, dk, rk = inp
        return envelope_step(s, xk, mk, a, dk, reset=rk)

    _, (lb_o, ub_o) = jax.lax.scan(step, envelope_init(x.shape[1], W - 1, x.dtype),
                                   (x, m, dt, d.det))
    np.testing.assert_array_equal(np.asarray(lb), np.asarray(lb_o))
    np.testing.assert_array_equal(np.asarray(ub), np.asarray(ub_o))


def test_eq17_three_readings_agree(rng):
    lb = rng.normal(size=(500, 3)).round(1)
    ub = lb + np.abs(rng.normal(size=(500, 3))).round(1)
    for e_m in (0.0, 0.3, np.array([0.1, 0.5, 0.2])):
        e = jnp.asarray(e_m)
        holds = np.asarray(A1.holds17(jnp.asarray(lb), jnp.asarray(ub), e))
        hi, lo = A1.sides17(jnp.asarray(lb), jnp.asarray(ub), e)
        by_sides = np.all((np.asarray(hi) >= 0) & (np.asarray(lo) >= 0), axis=-1)
        by_need = np.all(np.asarray(e) >= np.asarray(A1.need17(jnp.asarray(lb), jnp.asarray(ub))),
                         axis=-1)
        np.testing.assert_array_equal(holds, by_sides)
        np.testing.assert_array_equal(holds, by_need)
        assert holds.any() and not holds.all()


def test_reading_soft_tends_to_exact(rng):
    x = jnp.asarray(rng.normal(size=(4, 9)))
    where = jnp.asarray(rng.random((4, 9)) > 0.3)
    exact = A1.EXACT.min(x, axis=1, where=where)
    np.testing.assert_array_equal(np.asarray(A1.EXACT.max(x, axis=1, where=where)),
                                  np.asarray(jnp.max(jnp.where(where, x, -jnp.inf), axis=1)))
    for T in (0.3, 0.03, 0.003):
        soft = A1.Reading(T).min(x, axis=1, where=where)
        gap = np.asarray(exact - soft)
        assert np.all(gap >= 0) and np.all(gap <= T * np.log(9) + 1e-15)
    # nothing left: +inf, with a finite gradient
    none = jnp.zeros((9,), bool)
    assert A1.Reading(0.1).min(x[0], where=none) == jnp.inf
    g = jax.grad(lambda y: jnp.where(jnp.isinf(v := A1.Reading(0.1).min(y, where=none)), 0.0, v))(
        x[0])
    assert np.all(np.isfinite(np.asarray(g)))
    np.testing.assert_array_equal(np.asarray(A1.Reading(0.0).max2(x[0], x[1])),
                                  np.asarray(jnp.maximum(x[0], x[1])))
