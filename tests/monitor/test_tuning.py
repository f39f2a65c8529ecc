"""Tuning: the paper's tables by name, validation, TOML round trip, batching."""

import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.monitor.tuning import TUNING_FIELDS

GOOD = {"m_max": 10, "m_c": 10, "a": 30.0, "epsilon": 0.042, "zeta": 0.1, "xi": 0.1, "e_m": 0.033,
        "iota": 0.1}


def test_paper_tunings_match_the_toml():
    with open(jm.tuning.__globals__["_TUNINGS_TOML"], "rb") as f:
        table = tomllib.load(f)
    assert set(jm.TUNING_NAMES) == {"fig7a", "fig7b", "fig7c", "fig8a", "fig8b"}
    for name in jm.TUNING_NAMES:
        t = jm.tuning(name)
        assert t.as_dict() == table[name]
        assert isinstance(t.m_max, int) and isinstance(t.m_c, int)
    # spot checks against the paper's Tab. 1 / Tab. 2
    assert jm.tuning("fig7c").e_m == 0.236 and jm.tuning("fig8a").m_c == 5


def test_unknown_name_lists_the_allowed_ones():
    with pytest.raises(ValueError, match="fig7a, fig7b, fig7c, fig8a, fig8b"):
        jm.tuning("fig9")


@pytest.mark.parametrize(
    "field, value, allowed",
    [
        ("m_max", 0, ">= 1"),
        ("m_max", 1.5, "integer"),
        ("m_max", 10.0, "integer"),
        ("m_c", -1, ">= 0"),
        ("a", 0.0, "> 0"),
        ("epsilon", -0.1, "> 0"),
        ("zeta", 0.0, "> 0"),
        ("xi", -1.0, "> 0"),
        ("iota", 0.0, "> 0"),
        ("e_m", -0.01, ">= 0"),
        ("a", float("nan"), "> 0"),
        ("a", True, "number"),
    ],
)
def test_validation_names_field_value_and_rule(field, value, allowed):
    with pytest.raises(ValueError) as exc:
        jm.Tuning(**{**GOOD, field: value})
    msg = str(exc.value)
    assert f"Tuning.{field}" in msg and allowed in msg and repr(value).split(".")[0] in msg


def test_e_m_zero_and_m_c_zero_are_allowed():
    """The closed ends of the ranges are accepted (and kept), the values just outside refused."""
    t = jm.Tuning(**{**GOOD, "e_m": 0.0, "m_c": 0, "m_max": 1})
    assert t.validate(dt=1e-3, n=3) is t
    assert t.as_dict() == {**GOOD, "e_m": 0.0, "m_c": 0, "m_max": 1}
    for field, value in (("e_m", -1e-12), ("m_c", -1), ("m_max", 0)):
        with pytest.raises(ValueError, match=f"Tuning.{field}"):
            jm.Tuning(**{**GOOD, "e_m": 0.0, "m_c": 0, "m_max": 1, field: value})


def test_a_dt_check():
    t = jm.Tuning(**GOOD)
    t.validate(dt=1e-3)
    with pytest.raises(ValueError, match=r"a \* dt"):
        t.validate(dt=1 / 30.0)


def test_traced_construction_is_not_validated():
    @jax.jit
    def f(a):
        return jm.Tuning(**{**GOOD, "a": a}).a * 2

    assert float(f(-1.0)) == -2.0  # no error under jit: run_monitor flags it at run time


def test_toml_round_trip(tmp_path):
    p = tmp_path / "t.toml"
    jm.save_tuning(jm.tuning("fig8b"), p)
    back = jm.load_tuning(p)
    assert back == jm.tuning("fig8b")
    assert set(tomllib.loads(p.read_text())) == set(TUNING_FIELDS)


def test_toml_unknown_and_missing_keys(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("m_max = 3\nm_c = 1\na = 1.0\nepsilon = 1.0\nzeta = 1.0\nxi = 1.0\niota = 1.0\n"
                 "alpha = 3\n")
    with pytest.raises(ValueError) as exc:
        jm.load_tuning(p)
    assert "missing keys ['e_m']" in str(exc.value) and "unknown keys ['alpha']" in str(exc.value)
    p.write_text("m_max = 0\nm_c = 1\na = 1.0\nepsilon = 1.0\nzeta = 1.0\nxi = 1.0\niota = 1.0\n"
                 "e_m = 0.0\n")
    with pytest.raises(ValueError, match=r"bad.toml.*Tuning.m_max = 0"):
        jm.load_tuning(p)


def test_save_refuses_a_batch(tmp_path):
    batch = jm.stack_tunings([jm.tuning("fig7a"), jm.tuning("fig7b")])
    with pytest.raises(ValueError, match="one concrete tuning"):
        jm.save_tuning(batch, tmp_path / "x.toml")


def test_stack_and_vmap():
    names = ["fig7a", "fig7b", "fig8a"]
    batch = jm.stack_tunings([jm.tuning(n) for n in names])
    assert batch.batch_shape == (3,)
    assert jnp.issubdtype(batch.m_max.dtype, jnp.integer)
    np.testing.assert_array_equal(batch.m_max, [10, 15, 13])
    out = jax.vmap(lambda t: t.m_max * t.a + t.m_c)(batch)
    np.testing.assert_allclose(out, [10 * 30 + 10, 15 * 18 + 15, 13 * 19 + 5])
    leaves = jax.tree_util.tree_leaves(jm.tuning("fig7a"))
    assert len(leaves) == 8  # every field is a leaf, the integers included
    with pytest.raises(ValueError, match=r"Tuning.m_c"):
        jm.stack_tunings([jm.tuning("fig7a"), jm.Tuning(**{**GOOD, "m_c": 1})]).replace(
            m_c=jnp.array([1, -1])
        )
