"""jm.Params: the physical numbers as a traced pytree.

Checks: the defaults reproduce the robot model; the plate's inertia composition against the
NumPy reference robot's (independent 3-D build); a changed value does not recompile; vmap over
params equals separate runs; a world-vs-believed model error equals the scenario's own model
error field; the NumPy reference agrees with the JAX path to 1e-8 on non-default params (model
errors included); jax.grad of the margin against central differences for every float leaf.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.model.params import (
    get_leaf,
    leaf_names,
    leaves,
    parse_name,
    planar_params,
    set_leaf,
    validate,
)
from jaxmon._src.plant.simulate import closed_loop

CFG = jm.SimConfig(sensor_noise=False)


def test_defaults_and_names():
    p = jm.default_params()
    names = leaf_names(p)
    assert names[:2] == ["believed.B", "believed.K"] and "world.k_c" in names
    assert "control.f_press" in names and "monitor.r_b" in names and "task.t_d" in names
    # no model error by default: the world IS what the robot believes
    for a, b in zip(jax.tree_util.tree_leaves(p.believed),
                    jax.tree_util.tree_leaves(p.world.robot)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    robot = jm.load_robot("panda_planar")
    np.testing.assert_array_equal(np.asarray(p.believed.K), np.asarray(robot.K))
    # the composed last body (arm rest + plate) is the merged body of jm.load_robot
    pp = planar_params(robot.pp, p.believed)
    for f in ("mass", "d", "I"):
        np.testing.assert_allclose(np.asarray(getattr(pp, f)), np.asarray(getattr(robot.pp, f)),
                                   rtol=1e-13, atol=1e-16)
    assert float(p.world.robot.plate_mass) == 0.25


def test_plate_composition_matches_reference_robot():
    """A 1 kg payload and a stiffer plate inertia: the JAX composition (parallel axes in the
    plane) vs the reference's 3-D rigid-body sum projected on the joint axis."""
    from jaxmon.reference import plant
    from jaxmon.reference.robot import load_robot as ref_robot

    robot = jm.load_robot("panda_planar")
    p = jm.default_params()
    body = p.believed.replace(plate_mass=jnp.asarray(1.25), plate_inertia=jnp.asarray(2.0e-3))
    pp = planar_params(robot.pp, body)
    ch = plant.planar_chain(ref_robot("panda_planar", "flat", plate_mass=1.25,
                                      plate_inertia=2.0e-3))
    np.testing.assert_allclose(np.asarray(pp.mass), ch.mass, rtol=1e-13)
    np.testing.assert_allclose(np.asarray(pp.d), np.asarray(ch.d), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.asarray(pp.I), ch.inertia, rtol=1e-12)


def test_leaf_access_and_errors():
    p = jm.default_params()
    q = set_leaf(p, "world.robot.K[1]", 7000.0)
    assert float(get_leaf(q, "world.robot.K[1]")) == 7000.0
    assert float(get_leaf(q, "believed.K[1]")) == float(get_leaf(p, "believed.K[1]"))
    assert float(q.replace_leaf("control.f_press", 30.0).control.f_press) == 30.0
    assert parse_name("world.k_c") == ("world.k_c", None)
    with pytest.raises(ValueError, match="unknown parameter 'world.kc'.*allowed: believed.B"):
        parse_name("world.kc")
    with pytest.raises(ValueError, match="allowed indices: 0 .. 2"):
        parse_name("world.robot.K[3]")
    with pytest.raises(ValueError, match="a scalar"):
        parse_name("world.k_c[0]")
    with pytest.raises(ValueError, match=r"Params.world.robot.K = .*allowed: > 0"):
        validate(set_leaf(p, "world.robot.K[0]", -1.0))
    with pytest.raises(ValueError, match="not finite"):
        validate(set_leaf(p, "control.f_press", np.nan))
    with pytest.raises(ValueError, match="t_d"):
        jm.simulate(jm.Scenario(), CFG, set_leaf(p, "task.t_d", 0.7))


@pytest.mark.slow  # closed loops compiled and vmapped over Params (~6 s); .ci/run
def test_changed_value_no_recompile_and_vmap():
    sc = jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=2.0).as_arrays()
    cfg = CFG.replace(duration=0.35)
    p0 = jm.default_params(cfg)
    f = jax.jit(lambda p: closed_loop(sc, cfg, p).contact_force[-1])
    a = f(p0)
    n = f._cache_size()
    ps = [set_leaf(p0, "world.robot.K", p0.world.robot.K * s) for s in (0.8, 1.25)]
    ps.append(set_leaf(p0, "control.f_press", 25.0))
    outs = [f(p) for p in ps]
    assert f._cache_size() == n  # new values, same program
    assert not np.allclose(np.asarray(a), np.asarray(outs[0]))
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *ps)
    vm = jax.jit(jax.vmap(lambda p: closed_loop(sc, cfg, p).contact_force[-1]))(batch)
    # 1e-6: the loop amplifies round-off (vmap and jit order some sums differently) while the
    # post mode drives the rate limit back and forth (measured 7e-8 relative)
    np.testing.assert_allclose(np.asarray(vm), np.stack([np.asarray(o) for o in outs]),
                               rtol=1e-6, atol=1e-6)


def test_world_model_error_equals_scenario_field():
    """world.robot.K * 1.2 (a params model error) and Scenario.K_scale = 1.2 are the same plant;
    world.k_c * 2 likewise k_contact_scale = 2; world.surface_dz = z_offset."""
    cfg = CFG.replace(duration=0.4)
    p0 = jm.default_params(cfg)
    sc = jm.Scenario(alpha_deg=80.0, x_imp=0.26, beta_deg=-3.0)
    p = set_leaf(set_leaf(p0, "world.robot.K", p0.world.robot.K * 1.2), "world.k_c",
                 p0.world.k_c * 2.0)
    p = set_leaf(p, "world.surface_dz", 0.002)
    a = jm.simulate(sc, cfg, p)
    b = jm.simulate(sc.replace(K_scale=1.2, k_contact_scale=2.0, z_offset=0.002), cfg, p0)
    for f in ("q", "r", "contact_force"):
        np.testing.assert_allclose(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)),
                                   rtol=1e-9, atol=1e-9 * float(np.abs(getattr(b, f)).max()))
    # the believed model is untouched: the plan (planner's impact map) is identical
    np.testing.assert_array_equal(np.asarray(a.plan.qd_plus), np.asarray(b.plan.qd_plus))
    # a believed-model error changes the plan (the impact map uses the believed inertia)
    c = jm.simulate(sc, cfg, set_leaf(p0, "believed.plate_mass", 1.25))
    assert not np.allclose(np.asarray(c.plan.qd_plus), np.asarray(a.plan.qd_plus))


def _model_error_params(cfg):
    p = jm.default_params(cfg)
    changes = {
        "world.robot.K[1]": 0.9 * float(p.world.robot.K[1]),
        "world.robot.D[0]": 1.3 * float(p.world.robot.D[0]),
        "world.robot.plate_mass": 0.75,
        "world.robot.plate_inertia": 1.5e-3,
        "world.k_c": 3.0e6,
        "world.surface_dz": 0.0015,
        "believed.B[2]": 1.1 * float(p.believed.B[2]),
        "believed.plate_mass": 0.3,
        "control.f_press": 30.0,
        "control.K_x[0]": 2500.0,
        "control.k_S": 0.02,
        "control.D_t_post": 200.0,
        "control.interim_tangential": 0.7,
        "control.k_m": 1.5,
        "control.D_phi_free": 1.2,
        "monitor.K_O": 80.0,
        "task.speed": 0.25,
    }
    for k, v in changes.items():
        p = set_leaf(p, k, v)
    return p


def test_reference_takes_the_same_params():
    """The NumPy reference (its own robot build, plant, controller, observer) reads the same
    Params as plain numbers and agrees with the JAX path to 1e-8 (the module metric of
    tests/reference/test_simulate.py), model errors in plant, plate, contact, surface,
    believed model, controller, observer and task included."""
    import jaxmon.reference as ref

    cfg = CFG.replace(duration=0.45)
    p = _model_error_params(cfg)
    sc = jm.Scenario(alpha_deg=100.0, x_imp=0.3, beta_deg=3.0)
    lj = jax.tree_util.tree_map(np.asarray, jm.simulate(sc, cfg, p))
    lr = ref.simulate(sc, cfg, p)
    assert lj.status == lr.status == 0
    for f in ("q", "qd", "theta", "tau_J", "r", "contact_force", "q_d", "qd_d"):
        a, b = np.asarray(getattr(lr, f)), np.asarray(getattr(lj, f))
        err = np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1.0)
        assert err <= 1e-8, (f, err)
    np.testing.assert_array_equal(lr.detected, lj.detected)
    np.testing.assert_array_equal(lr.phase, lj.phase)
    assert lj.detected.any() and float(lj.contact_force.max()) > 1.0
    # and the params matter: the default-params run is far from this one
    l0 = jm.simulate(sc, cfg)
    assert np.max(np.abs(np.asarray(l0.q) - lj.q)) > 1e-4


@pytest.mark.slow  # a reverse pass and a closed loop per leaf (~30 s); .ci/run
def test_grad_every_leaf_matches_finite_differences():
    """jax.grad of the soft margin w.r.t. every float leaf of Params vs central differences
    (directional, along a fixed pattern for array leaves). noise.* only sets the levels of a
    sweep's noisy seeds (a scenario carries its own): its derivative is exactly 0."""
    tu = jm.tuning("fig7b")
    cfg = jm.SimConfig(checkpoint=True, duration=0.4)
    sc = jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=-1.0).as_arrays()
    T = 0.02
    # t_d and t_f off the 1 kHz grid: on a sample the references' clip / switch at t = t_d
    # is a kink of mu in t_d (a central difference straddles it)
    p0 = set_leaf(set_leaf(jm.default_params(cfg), "task.t_d", 0.2503), "task.t_f", 0.6003)
    f = jax.jit(lambda p: jm.margin(tu, sc, T, cfg, params=p, max_window=15))
    g = leaves(jax.jit(jax.grad(lambda p: jm.margin(tu, sc, T, cfg, params=p, max_window=15)))(p0))
    nonzero = 0
    for name, v in leaves(p0).items():
        gv = np.asarray(g[name])
        assert np.all(np.isfinite(gv)), name
        if name.startswith("noise."):
            assert np.all(gv == 0.0), name
            continue
        v = np.asarray(v)
        d = np.ones_like(v) if v.ndim == 0 else np.array([1.0, -0.6, 0.8])[: v.size]
        scale = max(float(np.max(np.abs(v))), 1e-3)
        h = 1e-6 * scale
        fp = f(set_leaf(p0, name, jnp.asarray(v + h * d)))
        fm = f(set_leaf(p0, name, jnp.asarray(v - h * d)))
        fd = float(fp - fm) / (2 * h)
        ad = float(np.sum(gv * d))
        # in units of mu per relative change of the leaf
        np.testing.assert_allclose(ad * scale, fd * scale, rtol=2e-3, atol=2e-6, err_msg=name)
        nonzero += abs(ad * scale) > 1e-6
    assert nonzero >= 15  # the margin does depend on most physical numbers




@pytest.mark.slow  # a reverse pass and 4 closed loops (~25 s); .ci/run
def test_grad_wrt_friction_matches_finite_differences():
    """d mu / d world.mu and d world.v_stick with friction acting (mu = 0.2): jax.grad of the
    soft margin vs central differences; the margin does depend on both."""
    tu = jm.tuning("fig7b")
    cfg = jm.SimConfig(checkpoint=True, duration=0.4)
    sc = jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=-1.0).as_arrays()
    T = 0.02
    p0 = set_leaf(set_leaf(jm.default_params(cfg), "task.t_d", 0.2503), "task.t_f", 0.6003)
    p0 = set_leaf(p0, "world.mu", 0.2)
    f = jax.jit(lambda p: jm.margin(tu, sc, T, cfg, params=p, max_window=15))
    g = leaves(jax.jit(jax.grad(lambda p: jm.margin(tu, sc, T, cfg, params=p, max_window=15)))(p0))
    for name in ("world.mu", "world.v_stick"):
        v = float(np.asarray(leaves(p0)[name]))
        h = 1e-6 * v
        fd = float(f(set_leaf(p0, name, v + h)) - f(set_leaf(p0, name, v - h))) / (2 * h)
        ad = float(g[name])
        np.testing.assert_allclose(ad * v, fd * v, rtol=2e-3, atol=2e-6, err_msg=name)
        assert abs(ad * v) > 1e-3, (name, ad)


def test_leaf_lower_bound_is_validates_range():
    from jaxmon._src.model.params import leaf_lower_bound

    assert leaf_lower_bound("world.mu") == (0.0, False)
    assert leaf_lower_bound("world.v_stick") == (0.0, True)
    assert leaf_lower_bound("world.k_c") == (0.0, True)
    assert leaf_lower_bound("world.surface_dz") is None
    for name, bad in (("world.mu", -1e-9), ("world.v_stick", 0.0)):
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            validate(set_leaf(jm.default_params(), name, bad), n=3)
