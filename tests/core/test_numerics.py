"""jaxmon._src.numerics.sin_cos against NumPy's sin / cos (the C library's, correctly rounded
to within 1 ulp), and its derivative against the exact pair (cos, -sin)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmon._src.numerics import sin_cos


@pytest.mark.parametrize("half_width", [1e-8, 0.8, 4.0, 60.0, 1e4])
def test_sin_cos_within_two_ulp_of_numpy(half_width):
    """Absolute error <= 2 ulp of 1 (4.4e-16) on |x| <= half_width (the chain's angles are a few
    rad), relative error <= 2 ulp where |sin| or |cos| >= 1e-3; exact at 0."""
    x = np.random.default_rng(7).uniform(-half_width, half_width, 100_000)
    s, c = (np.asarray(v) for v in jax.jit(sin_cos)(jnp.asarray(x)))
    for got, want in ((s, np.sin(x)), (c, np.cos(x))):
        assert np.max(np.abs(got - want)) <= 2 * np.finfo(float).eps, half_width
        big = np.abs(want) >= 1e-3
        if big.any():
            ulps = np.abs(got - want)[big] / np.spacing(np.abs(want[big]))
            assert ulps.max() <= 2.0, (half_width, ulps.max())
    s0, c0 = sin_cos(jnp.zeros(()))
    assert float(s0) == 0.0 and float(c0) == 1.0


def test_sin_cos_quadrants_and_symmetry():
    """The quadrant selects at multiples of pi/2 and sin(-x) = -sin(x), cos(-x) = cos(x)."""
    x = jnp.asarray(np.arange(-8, 9) * np.pi / 4)
    s, c = sin_cos(x)
    np.testing.assert_allclose(np.asarray(s), np.sin(np.asarray(x)), atol=5e-16)
    np.testing.assert_allclose(np.asarray(c), np.cos(np.asarray(x)), atol=5e-16)
    sn, cn = sin_cos(-x)
    np.testing.assert_array_equal(np.asarray(sn), -np.asarray(s))
    np.testing.assert_array_equal(np.asarray(cn), np.asarray(c))


def test_sin_cos_derivative_is_the_exact_pair():
    x = jnp.asarray(np.linspace(-7.0, 7.0, 101))
    ds = jax.vmap(jax.grad(lambda v: sin_cos(v)[0]))(x)
    dc = jax.vmap(jax.grad(lambda v: sin_cos(v)[1]))(x)
    s, c = sin_cos(x)
    np.testing.assert_array_equal(np.asarray(ds), np.asarray(c))
    np.testing.assert_array_equal(np.asarray(dc), -np.asarray(s))
    # and it agrees with the true derivative (central differences of NumPy's sin)
    h = 1e-6
    np.testing.assert_allclose(np.asarray(ds), (np.sin(x + h) - np.sin(x - h)) / (2 * h), atol=1e-9)


def test_sin_cos_float32_falls_back_to_jnp():
    x = jnp.linspace(-3.0, 3.0, 7, dtype=jnp.float32)
    s, c = sin_cos(x)
    assert s.dtype == jnp.float32 and c.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(s), np.asarray(jnp.sin(x)))
    np.testing.assert_array_equal(np.asarray(c), np.asarray(jnp.cos(x)))
