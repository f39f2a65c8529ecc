"""jaxmon._src.model.uncertainty: seed 0 is the nominal model, a seed's draws are reproducible,
many seeds' draws follow the spec's distributions (statistical checks with stated tolerances),
and ``apply`` scales / offsets exactly the named leaves. The bad-file messages are in
tests/core/test_models.py (BAD_UNCERTAINTY)."""

import math
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.model.params import default_params, get_leaf
from jaxmon._src.model.uncertainty import DEFAULT_FILE, STREAM, Spread, load_uncertainty

N = 4000  # seeds per statistical check: the standard error of a mean is sigma / 63
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}

#: every distribution once, an entry leaf, ``uniform`` from a spread, and a ``normal`` wide
#: enough that its clip at 0.01 is hit (P(1 + 2 z < 0.01) = P(z < -0.495) ~ 31 %)
SPEC = {
    "world.robot.K[1]": {"dist": "lognormal", "spread": 0.3},
    "world.surface_dz": {"dist": "uniform_abs", "low": -0.01, "high": 0.01},
    "world.c_hc": {"dist": "uniform", "low": 0.5, "high": 1.5},
    "world.k_c": {"dist": "uniform", "spread": 0.25},
    "world.robot.D": {"dist": "normal", "spread": 0.25},
    "world.robot.B": {"dist": "normal", "spread": 2.0},
    "task.z_imp": {"dist": "normal_abs", "spread": 0.002},
}


@pytest.fixture(scope="module")
def spec():
    return load_uncertainty(SPEC)


@pytest.fixture(scope="module")
def batch(spec):
    """The compiled, vmapped draw of N + 1 seeds and its [N + 1, n_spreads] draws of seeds
    0 .. N (XLA's optimisation level 0: half the compile time of the PRNG; round-off only)."""
    seeds = jnp.arange(N + 1, dtype=jnp.uint32)
    f = jax.jit(jax.vmap(spec.draw)).lower(seeds).compile(FAST_COMPILE)
    return f, np.asarray(f(seeds))


def test_default_spec_is_the_file():
    default = load_uncertainty("default")
    with open(DEFAULT_FILE, "rb") as f:
        data = tomllib.load(f)
    assert [s.leaf for s in default.spreads] == list(data)
    for s in default.spreads:
        body = data[s.leaf]
        assert s.dist == body["dist"]
        for k in ("spread", "low", "high"):
            if k in body:
                assert getattr(s, k) == body[k]
    assert default.name == "default" and jm.load_uncertainty is load_uncertainty
    assert default.columns == tuple(
        ("offset_" if data[k]["dist"].endswith("_abs") else "scale_") + k for k in data
    )
    assert hash(default) == hash(load_uncertainty("default"))  # a static jit argument


def test_seed_0_is_nominal_exactly(spec, batch):
    want = [0.0 if s.dist.endswith("_abs") else 1.0 for s in spec.spreads]
    assert batch[1][0].tolist() == want
    p = default_params()
    q = spec.apply(p, jnp.asarray(batch[1][0]))
    for a, b in zip(jax.tree_util.tree_leaves(p), jax.tree_util.tree_leaves(q), strict=True):
        np.testing.assert_array_equal(a, b)


def test_draws_are_reproducible_per_seed(spec, batch):
    f, d = batch
    # the same seeds in the reverse order: each seed's row, wherever it sits in the batch
    np.testing.assert_array_equal(np.asarray(f(jnp.arange(N, -1, -1, dtype=jnp.uint32))), d[::-1])
    assert len({tuple(r) for r in d[1:51]}) == 50  # every seed its own draw
    # the documented stream: fold_in(PRNGKey(s), STREAM), split into the normal and uniform
    # keys; not the sensor noise's stream (PRNGKey(s) itself)
    n = len(spec.spreads)

    def normals(s):
        key = jax.random.PRNGKey(s)
        kz = jax.random.split(jax.random.fold_in(key, STREAM))[0]
        return jax.random.normal(kz, (n,)), jax.random.normal(jax.random.split(key)[0], (n,))

    five = jnp.uint32(5)
    z, z_noise = (np.asarray(v) for v in jax.jit(normals).lower(five).compile(FAST_COMPILE)(five))
    i = [s.dist for s in spec.spreads].index("normal_abs")
    assert d[5, i] == pytest.approx(spec.spreads[i].spread * z[i], rel=1e-12)
    assert not np.allclose(z, z_noise)


def test_draws_follow_the_spec(spec, batch):
    """Each column of seeds 1 .. N against its distribution: means within 5 standard errors,
    standard deviations within 5 % (the sample std's standard error is sigma / sqrt(2 N) = 1.1 %
    here), uniform draws inside [low, high] and filling it, columns uncorrelated (|rho| <
    5 / sqrt(N))."""
    draws = batch[1][1:]
    se = 5 / math.sqrt(N)
    assert (spec.spreads[3].low, spec.spreads[3].high) == (0.75, 1.25)  # uniform from spread
    for j, s in enumerate(spec.spreads):
        x = draws[:, j]
        if s.dist == "normal" and s.spread > 1:  # the clip: max(1 + spread z, 0.01)
            assert x.min() == 0.01
            frac = (x == 0.01).mean()
            p = 0.5 * math.erfc(0.99 / s.spread / math.sqrt(2))
            assert abs(frac - p) < 5 * math.sqrt(p * (1 - p) / N), frac
            # the clip leaves the median at 1 (standard error sd sqrt(pi / 2) / sqrt(N))
            assert abs(np.median(x) - 1) < se * s.spread * math.sqrt(math.pi / 2)
            continue
        if s.dist == "normal":  # 1 + 0.25 z < 0.01 needs z < -3.96: no clip expected
            mu, sd = 1.0, s.spread
        elif s.dist == "lognormal":
            x, mu, sd = np.log(x), 0.0, s.spread
        elif s.dist == "normal_abs":
            mu, sd = 0.0, s.spread
        else:
            assert s.low <= x.min() and x.max() <= s.high, s.leaf
            w = s.high - s.low  # filling it: no gap wider than 1 % of the range at N = 4000
            assert np.diff(np.sort(np.r_[s.low, x, s.high])).max() < 0.01 * w
            mu, sd = (s.low + s.high) / 2, w / math.sqrt(12)
        assert abs(x.mean() - mu) < se * sd, (s.leaf, x.mean())
        assert abs(x.std() / sd - 1) < 0.05, (s.leaf, x.std())
    rho = np.corrcoef(draws.T)
    assert np.abs(rho - np.eye(len(rho))).max() < se


def test_apply_scales_and_offsets_only_the_named_leaves(spec):
    p = default_params()
    assert spec.columns[:3] == (
        "scale_world.robot.K[1]", "offset_world.surface_dz", "scale_world.c_hc",
    )  # fmt: skip
    d = jnp.asarray([1.5, 0.004, 0.8, 1.1, 0.9, 1.2, -0.001])
    q = spec.apply(p, d)
    K0, K1 = np.asarray(get_leaf(p, "world.robot.K")), np.asarray(get_leaf(q, "world.robot.K"))
    np.testing.assert_array_equal(K1, K0 * [1.0, 1.5, 1.0])
    assert float(get_leaf(q, "world.surface_dz")) == float(get_leaf(p, "world.surface_dz")) + 0.004
    assert float(get_leaf(q, "world.c_hc")) == pytest.approx(0.8 * float(get_leaf(p, "world.c_hc")))
    np.testing.assert_allclose(get_leaf(q, "world.robot.D"), 0.9 * get_leaf(p, "world.robot.D"))
    # every other leaf is untouched, the believed model's K included
    np.testing.assert_array_equal(get_leaf(q, "believed.K"), get_leaf(p, "believed.K"))
    np.testing.assert_array_equal(get_leaf(q, "world.robot.K")[0], K0[0])
    # vmapped over draws: one Params batch with the leaves' batch dimension in front
    qs = jax.vmap(spec.apply, in_axes=(None, 0))(p, jnp.stack([d, 2 * d]))
    assert get_leaf(qs, "world.robot.K").shape == (2, *K0.shape)
    np.testing.assert_array_equal(get_leaf(qs, "world.robot.K")[1], K0 * [1.0, 3.0, 1.0])


def test_no_draws_and_other_specs(tmp_path):
    assert load_uncertainty(None) is None and load_uncertainty("none") is None
    u = load_uncertainty("default")
    assert load_uncertainty(u) is u
    f = tmp_path / "u.toml"
    f.write_text('["world.robot.D"]\ndist = "normal"\nspread = 0.2\n')
    v = load_uncertainty(f)
    assert v.name == str(f) and v.spreads == (Spread("world.robot.D", "normal", spread=0.2),)
    assert v.as_dict() == {"name": str(f), "spreads": [
        {"leaf": "world.robot.D", "dist": "normal", "spread": 0.2, "low": 0.0, "high": 0.0}]}


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ({"world.surface_dz": {"dist": "normal", "spread": 0.1}},
         r"^uncertainty: \[world.surface_dz\] has nominal value 0, which a relative dist cannot"),
        ({"world.robot.K": {"dist": "normal", "spread": 0.1},
          "world.robot.K[0]": {"dist": "normal", "spread": 0.1}},
         r"^uncertainty: both world.robot.K and world.robot.K\[0\] are drawn; allowed: one"),
        ({"world.k_c": {"dist": "uniform", "low": 0.0, "high": 2.0}},
         r"^uncertainty: \[world.k_c\] low = 0.0; allowed: > 0 \(a relative scale\)$"),
        ({"world.k_c": {"dist": "uniform", "spread": 1.0}},
         r"needs low < high \(or 0 < spread < 1\)$"),
        ({"world.k_c": {"dist": "lognormal", "spread": 0.0}},
         r"dist = 'lognormal' needs spread > 0"),
        ({"world.k_c": {"dist": "uniform", "low": 1.2, "high": 0.8}}, r"allowed: both given, low"),
        # an additive draw must keep a leaf where Params allows it
        ({"world.mu": {"dist": "normal_abs", "spread": 0.1}},
         r"^uncertainty: \[world.mu\] dist = 'normal_abs' can draw it below 0; it must stay >= 0"),
        ({"world.robot.D[2]": {"dist": "uniform_abs", "low": -100.0, "high": 1.0}},
         r"low = -100 draws -\d.*; allowed: nominal \+ low >= 0$"),
        ({"world.v_stick": {"dist": "uniform_abs", "low": -0.01, "high": 0.01}},
         r"draws 0 \(nominal 0.01 \+ low\); allowed: nominal \+ low > 0$"),
    ],
)
def test_bad_specs_name_the_value(spec, match):
    with pytest.raises(ValueError, match=match):
        load_uncertainty(spec)


def test_missing_file():
    with pytest.raises(ValueError, match=r"^uncertainty file 'nope.toml' not found; allowed: "
                                         r"default, none or a TOML file$"):  # fmt: skip
        load_uncertainty("nope.toml")


def test_friction_drawn_from_zero():
    """world.mu, nominal 0: uniform_abs from 0 draws coefficients inside [0, 0.3], seed 0 nominal,
    and the drawn value reaches the plant's params."""
    u = load_uncertainty({"world.mu": {"dist": "uniform_abs", "low": 0.0, "high": 0.3}})
    p0 = jm.default_params()
    mus = []
    for seed in range(6):
        d = u.draw(seed)
        mus.append(float(u.apply(p0, d).world.mu))
    assert mus[0] == 0.0 and all(0.0 <= m <= 0.3 for m in mus) and len(set(mus[1:])) == 5
