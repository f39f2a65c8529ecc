"""jaxmon._src.pytree: a frozen dataclass whose static fields go into the treedef and whose other
fields are leaves (traced under jit, batched by vmap, differentiated by grad); the "is this
traced?" check and ``concrete``."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmon._src.pytree import concrete, is_traced, pytree_dataclass, static_field


@pytree_dataclass
class _Point:
    x: jax.Array
    y: jax.Array
    name: str = static_field(default="p")
    n: int = static_field(default=2, metadata={"unit": "count"})


def test_flatten_keeps_static_fields_in_the_treedef():
    p = _Point(jnp.asarray(1.0), jnp.asarray([2.0, 3.0]), name="a", n=3)
    leaves, treedef = jax.tree_util.tree_flatten(p)
    assert len(leaves) == 2
    np.testing.assert_array_equal(leaves[0], 1.0)
    np.testing.assert_array_equal(leaves[1], [2.0, 3.0])
    q = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(5.0), jnp.asarray([6.0, 7.0])])
    assert (q.name, q.n, float(q.x)) == ("a", 3, 5.0)
    # the static fields are part of the treedef: another name is another structure
    other = jax.tree_util.tree_structure(_Point(jnp.asarray(1.0), jnp.zeros(2), name="b", n=3))
    assert other != treedef
    # the caller's metadata is kept next to the static mark
    meta = {f.name: dict(f.metadata) for f in dataclasses.fields(_Point)}
    assert meta["n"] == {"unit": "count", "static": True} and meta["x"] == {}


def test_frozen_and_replace():
    p = _Point(jnp.asarray(1.0), jnp.zeros(2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.x = jnp.asarray(2.0)
    q = p.replace(x=jnp.asarray(4.0), name="q")
    assert (float(p.x), p.name) == (1.0, "p")  # the original is unchanged
    assert (float(q.x), q.name, q.n) == (4.0, "q", 2) and q.y is p.y


def test_static_fields_are_python_values_under_jit_and_leaves_are_traced():
    seen = []

    @jax.jit
    def f(p):
        seen.append((type(p.n), isinstance(p.x, jax.core.Tracer)))
        return p.x * p.n if p.name == "p" else -p.x  # Python control flow on a static field

    p = _Point(jnp.asarray(1.5), jnp.zeros(2))
    assert float(f(p)) == 3.0
    assert float(f(p.replace(x=jnp.asarray(2.0)))) == 4.0  # new leaf values: no retrace
    assert len(seen) == 1 and seen[0] == (int, True)
    assert float(f(p.replace(name="other"))) == -1.5  # a new static value retraces
    assert len(seen) == 2


def test_vmap_and_grad_through_the_leaves():
    p = _Point(jnp.arange(3.0), jnp.ones((3, 2)), n=4)
    out = jax.vmap(lambda p: p.x * p.n + p.y.sum())(p)
    np.testing.assert_allclose(out, 4 * np.arange(3.0) + 2)
    g = jax.grad(lambda p: p.n * p.x**2 + jnp.sum(p.y**3))(_Point(jnp.asarray(3.0), jnp.ones(2)))
    assert isinstance(g, _Point) and g.n == 2
    np.testing.assert_allclose(g.x, 2 * 2 * 3.0)
    np.testing.assert_allclose(g.y, [3.0, 3.0])


def test_is_traced_inside_jit_vmap_grad_only():
    seen = []

    def f(p):
        seen.append(is_traced(p))
        seen.append(is_traced({"static": p.name, "none": None}))
        return p.x * 2.0

    p = _Point(jnp.asarray(1.0), jnp.zeros(2))
    f(p)
    jax.jit(f)(p)
    jax.vmap(f)(_Point(jnp.arange(2.0), jnp.zeros((2, 2))))
    jax.grad(f)(p)
    assert seen == [False, False, True, False, True, False, True, False]
    assert not is_traced(None) and not is_traced(()) and not is_traced(np.ones(3))


def test_concrete_values_and_placeholders():
    np.testing.assert_array_equal(concrete(jnp.arange(3)), [0, 1, 2])
    assert isinstance(concrete(jnp.arange(3)), np.ndarray)
    assert concrete(2.5) == 2.5 and concrete(True).dtype == bool and concrete(np.float32(1)) == 1
    assert concrete(None) is None and concrete(object()) is None and concrete("1.0") is None
    out = []
    jax.jit(lambda x: out.append(concrete(x)) or x)(jnp.ones(2))
    assert out == [None]  # traced: no value to check in Python
