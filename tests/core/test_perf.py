"""jaxmon._src.perf: ``barrier`` is an identity (values and gradients), and only inside
``fusion_barriers`` does it become a conditional in the traced program. That the conditionals
survive XLA's compilation of the closed loop is checked in tests/plant/test_rfj.py and
tests/analysis/test_hlo.py."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmon._src import perf


def _n_cond(jaxpr) -> int:
    """Conditionals in a jaxpr, nested ones (a scan's body) included."""
    return len(re.findall(r"\bcond\[", str(jaxpr)))


def _physics(x):
    y = perf.barrier({"s": jnp.sin(x), "c": jnp.cos(x)})
    return y["s"] * y["c"] + x


def _looped(x):
    """The physics in a scan, marks active with the scan's time as the block's counter."""

    def body(carry, k):
        with perf.fusion_barriers(k):
            return _physics(carry), None

    return jax.lax.scan(body, x, jnp.arange(3))[0]


def _plain(x):
    for _ in range(3):
        x = _physics(x)
    return x


def test_identity_outside_the_block():
    tree = {"a": jnp.ones(2), "b": (jnp.asarray(3.0),)}
    assert perf.barrier(tree) is tree
    assert _n_cond(jax.make_jaxpr(_plain)(1.0)) == 0


def test_inside_the_block_a_conditional_with_the_same_values():
    x = jnp.linspace(-1.0, 2.0, 5)
    assert _n_cond(jax.make_jaxpr(_looped)(x)) == 1
    np.testing.assert_array_equal(jax.jit(_looped)(x), _plain(x))
    assert not perf._stack()  # the block ended with the trace


def test_vmap_keeps_the_conditional_and_the_values():
    x = jnp.linspace(-1.0, 2.0, 4)
    assert _n_cond(jax.make_jaxpr(jax.vmap(_looped))(x)) == 1  # the counter is not batched
    np.testing.assert_array_equal(jax.jit(jax.vmap(_looped))(x), _plain(x))


def test_gradients_pass_through_the_barrier():
    x0 = 0.7
    g = jax.grad(_looped)(x0)
    # the same ops, maybe fused differently
    np.testing.assert_allclose(g, jax.grad(_plain)(x0), rtol=1e-12)
    h = 1e-6  # central difference: truncation O(h^2) ~ 1e-12, roundoff eps |f| / h ~ 1e-10
    fd = (_plain(x0 + h) - _plain(x0 - h)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=0, atol=1e-9)
    assert abs(g) > 1e-4  # not a vanishing gradient


def test_the_block_ends_on_errors():
    with pytest.raises(RuntimeError, match="inside"):
        with perf.fusion_barriers(jnp.asarray(1)):
            assert len(perf._stack()) == 1
            raise RuntimeError("inside")
    assert not perf._stack()
    tree = (jnp.zeros(1),)
    assert perf.barrier(tree) is tree
