"""jaxmon._src.model.scenario: Scenario's validation messages, SimConfig's defaults against
models/closed_loop.toml (read here with tomllib), the dtypes of as_arrays, and the default noise
levels of scenario_with_noise."""

import dataclasses
import math
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon import models
from jaxmon import reference as ref
from jaxmon._src.model.params import scenario_with_noise
from jaxmon._src.model.scenario import Scenario, SimConfig

with open(models.path("closed_loop.toml"), "rb") as _f:
    TOML = tomllib.load(_f)


def test_sim_config_defaults_are_the_model_files():
    cfg = SimConfig()
    assert cfg.duration == TOML["task"]["duration"]
    assert cfg.dt == TOML["timing"]["dt"] and cfg.substeps == TOML["timing"]["substeps"]
    assert (cfg.robot, cfg.dtype, cfg.sensor_noise, cfg.checkpoint) == (
        "panda_planar", "float64", True, False,
    )  # fmt: skip
    assert cfg.plant_dt == pytest.approx(cfg.dt / cfg.substeps, rel=1e-15)
    assert cfg.n_steps == round(cfg.duration / cfg.dt) + 1
    assert SimConfig(duration=0.0099, dt=0.001).n_steps == 11  # rounds, does not truncate
    assert cfg.jdtype == jnp.float64 and SimConfig(dtype="float32").jdtype == jnp.float32
    assert jm.SimConfig is SimConfig and jm.Scenario is Scenario


def test_sim_config_is_static_and_hashable():
    a, b = SimConfig(duration=0.2), SimConfig().replace(duration=0.2)
    assert a == b and hash(a) == hash(b) and a != SimConfig()
    f = jax.jit(lambda x, cfg: x * cfg.n_steps, static_argnums=1)
    assert float(f(jnp.asarray(2.0), a)) == 2.0 * 201


def test_scenario_defaults_are_the_references():
    # the NumPy reference declares its Scenario on its own: the same fields, the same defaults
    mine = {f.name: f.default for f in dataclasses.fields(Scenario)}
    theirs = {f.name: f.default for f in dataclasses.fields(ref.Scenario)}
    assert mine == theirs
    assert Scenario().validate() == Scenario()


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"alpha_deg": 0.0}, r"^Scenario.alpha_deg = 0.0; allowed: 0 < alpha_deg < 180$"),
        ({"alpha_deg": 180.0}, r"^Scenario.alpha_deg = 180.0; allowed"),
        ({"beta_deg": -60.0}, r"^Scenario.beta_deg = -60.0; allowed: -60 < beta_deg < 60$"),
        ({"noise_q": -1e-3}, r"^Scenario.noise_q = -0.001; allowed: >= 0$"),
        ({"noise_tau": -1.0}, r"^Scenario.noise_tau = -1.0; allowed: >= 0$"),
        ({"K_scale": 0.0}, r"^Scenario.K_scale = 0.0; allowed: > 0$"),
        ({"k_contact_scale": -2.0}, r"^Scenario.k_contact_scale = -2.0; allowed: > 0$"),
        ({"seed": 1.5}, r"^Scenario.seed = 1.5; allowed: an integer >= 0$"),
        ({"seed": -1}, r"^Scenario.seed = -1; allowed: an integer >= 0$"),
        ({"x_imp": math.nan}, r"^Scenario.x_imp = nan is not finite$"),
        ({"z_offset": math.inf}, r"^Scenario.z_offset = inf is not finite$"),
        ({"x_imp": [0.2, 0.3]}, r"^Scenario.x_imp must be a scalar \(vmap for batches\), got"),
    ],
)
def test_validate_names_the_bad_field(kw, match):
    with pytest.raises(ValueError, match=match):
        Scenario(**kw).validate()


def test_validate_accepts_the_edges_inside():
    Scenario(alpha_deg=0.01, beta_deg=59.9, noise_q=0.0, seed=3.0, K_scale=1e-3).validate()
    Scenario(alpha_deg=jnp.asarray(179.0), x_imp=np.float32(0.2)).validate()


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"robot": "kuka"}, r"^SimConfig.robot = 'kuka'; allowed: 'panda_planar' \(the "),
        ({"dtype": "float16"}, r"^SimConfig.dtype = 'float16'; allowed: 'float64', 'float32'$"),
        ({"duration": 0.0}, r"^SimConfig.duration = 0.0; allowed: > 0$"),
        ({"duration": math.nan}, r"^SimConfig.duration = nan; allowed: > 0$"),
        ({"dt": 0.0}, r"^SimConfig: need dt > 0 and substeps >= 1$"),
        ({"substeps": 0}, r"^SimConfig: need dt > 0 and substeps >= 1$"),
    ],
)
def test_bad_sim_config(kw, match):
    with pytest.raises(ValueError, match=match):
        SimConfig(**kw)


def test_as_arrays_dtypes_and_values():
    sc = Scenario(alpha_deg=75, x_imp=0.25, beta_deg=-3.5, seed=7, noise_qd=1e-3)
    for dtype in (jnp.float64, jnp.float32):
        a = sc.as_arrays(dtype)
        assert a.seed.dtype == jnp.uint32 and int(a.seed) == 7
        for f in dataclasses.fields(Scenario):
            if f.name != "seed":
                v = getattr(a, f.name)
                assert v.dtype == dtype and v.shape == ()
                np.testing.assert_allclose(v, float(getattr(sc, f.name)), rtol=1e-7)


def test_scenario_with_noise_uses_the_noise_table():
    z = TOML["noise"]
    sc = Scenario(alpha_deg=80.0, seed=2)
    on = scenario_with_noise(sc, SimConfig())
    assert (float(on.noise_q), float(on.noise_qd), float(on.noise_tau)) == pytest.approx(
        (z["q"], z["qd"], z["tau_J"]), rel=1e-15
    )
    assert on.alpha_deg == 80.0 and on.seed == 2  # the rest is the scenario's
    off = scenario_with_noise(sc, SimConfig(), on=False)
    assert (off.noise_q, off.noise_qd, off.noise_tau) == (0.0, 0.0, 0.0)
    # traced switch (a sweep's per-seed flag), vmapped: each row scales the levels
    flags = jnp.asarray([0.0, 1.0, 0.5])
    rows = jax.vmap(lambda s: scenario_with_noise(sc, SimConfig(), on=s))(flags)
    np.testing.assert_allclose(rows.noise_tau, flags * z["tau_J"], rtol=1e-15)
    # own params: their noise levels, not the file's
    p = jm.default_params()
    p = p.replace(noise=p.noise.replace(qd=jnp.asarray(0.125)))
    assert float(scenario_with_noise(sc, params=p).noise_qd) == 0.125
