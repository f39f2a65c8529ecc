"""The NumPy reference of the 7-joint closed loop (``jaxmon.reference.simulate3d``) against
``jm.simulate`` with ``SimConfig(robot="panda")``: two implementations that share no code.

Agreement metric, per log field: max_k,i |ref - jax| / max(max_k,i |jax|, 1) <= 1e-8 over the
whole 0.6 s run (float64, 10 plant substeps in both loops); the boolean fields (detected,
saturated, post) and the mode are compared exactly. Measured: q and theta below 1e-13; qd,
tau_J, dtau_J, r, tau_cmd and the corner forces below ~1e-11; the plan and the references below
1e-13. The scenarios cover gamma = 0 and gamma != 0, mu = 0 and mu > 0; each run is checked to
contain the impact, the interim and at least 0.1 s of the post mode, and the friction cases to
slide under friction. The JAX loop compiles once per config (~15-20 s on 2 cores); the
reference takes ~4.5 s per scenario.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
import jaxmon.reference as ref
from jaxmon._src.model import so3
from jaxmon._src.model.params import set_leaf
from jaxmon._src.plant import control3d
from jaxmon.reference import plant3d
from jaxmon.reference import simulate3d as rs

RTOL = 1e-8
FIELDS = ("q", "qd", "theta", "tau_J", "dtau_J", "r", "q_d", "qd_d", "contact_force", "tau_cmd")
EXACT = ("detected", "saturated", "post", "phase")
PLAN_FIELDS = ("q_imp", "qd_minus", "qd_plus", "impulses", "planar_qd_plus", "p_imp", "R_imp",
               "V_plus", "null_plus", "post_c")  # fmt: skip
# (alpha_deg, x_imp, beta_deg, gamma_deg, mu)
CASES = [
    (90.0, 0.30, 0.0, 0.0, 0.0),
    (70.0, 0.25, -3.0, 4.0, 0.3),
    (110.0, 0.35, 2.0, -2.0, 0.1),
]
CFG = jm.SimConfig(robot="panda", substeps=10)  # the planar step: half the run time


def rel_err(a, b) -> float:
    """max |a - b| / max(max |b|, 1) (the module's metric)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1.0))


def _params(cfg: jm.SimConfig, mu: float):
    return set_leaf(jm.default_params(cfg), "world.mu", mu)


def _compare(lr, lj) -> dict:
    """Each field's error (the module's metric); asserts the exact fields and the status."""
    assert int(lj.status) == 0 and lr.status == 0
    for f in EXACT:
        assert np.array_equal(getattr(lr, f), np.asarray(getattr(lj, f))), f
    errs = {f: rel_err(getattr(lr, f), getattr(lj, f)) for f in FIELDS}
    errs.update({f"plan.{f}": rel_err(getattr(lr.plan, f), getattr(lj.plan, f))
                 for f in PLAN_FIELDS})
    return errs


def _check_meaningful(lr) -> None:
    """The run holds the impact, the interim and >= 0.1 s of the post mode, with all four
    corners loaded in the post mode."""
    ph = lr.phase
    assert lr.detected.any()
    k_int, k_post = int(np.argmax(ph == 1)), int(np.argmax(ph == 2))
    assert 0 < k_int < k_post and len(ph) - k_post >= 100
    assert (lr.contact_force[k_post + 50:] > 1.0).all()


def _max_friction(lr, mu: float, beta_deg: float, gamma_deg: float) -> float:
    """The largest corner friction force [N] over the log, mu F |v_t| / sqrt(|v_t|^2 + v_s^2)
    at the logged (noise-free, true) states."""
    robot = ref.load_robot("panda")
    n = plant3d.surface_normal(beta_deg * math.pi / 180, gamma_deg * math.pi / 180)
    vs = float(jm.default_params(CFG).world.v_stick)
    out = 0.0
    for k in np.flatnonzero(lr.phase == 2)[::10]:
        v = ref.corner_jacobians(robot, lr.q[k]) @ lr.qd[k]  # [4, 3]
        vt = v - np.outer(v @ n, n)
        s = np.linalg.norm(vt, axis=1)
        out = max(out, float(np.max(mu * lr.contact_force[k] * s / np.sqrt(s * s + vs * vs))))
    return out


@pytest.mark.slow  # the 7-joint loop's compilation (~15-20 s) and ~4.5 s per NumPy run
@pytest.mark.parametrize("alpha, x_imp, beta, gamma, mu", CASES)
def test_closed_loop_agrees(alpha, x_imp, beta, gamma, mu):
    sc = jm.Scenario(alpha_deg=alpha, x_imp=x_imp, beta_deg=beta, gamma_deg=gamma)
    params = _params(CFG, mu)
    lj = jm.simulate(sc, CFG, params)
    lr = rs.simulate3d(sc, CFG, params)
    errs = _compare(lr, lj)
    assert max(errs.values()) <= RTOL, errs
    _check_meaningful(lr)
    if mu > 0:
        assert _max_friction(lr, mu, beta, gamma) > 1.0  # the corners slide under friction


@pytest.mark.slow  # another compile of the 7-joint loop (arm limits, noise) and a NumPy run
def test_arm_limits_and_noise_agree():
    """The arm's limits acting (rate limit and saturation) and sensor noise given as JAX's
    draws, on the rolled surface with friction."""
    cfg = CFG.replace(arm_limits=True)
    params = _params(cfg, 0.3)
    nz = params.noise
    seed = 3
    sc = jm.Scenario(alpha_deg=70.0, x_imp=0.25, beta_deg=-3.0, gamma_deg=4.0, seed=seed,
                     noise_q=float(nz.q), noise_qd=float(nz.qd), noise_tau=float(nz.tau_J))
    lj = jm.simulate(sc, cfg, params)
    z = np.asarray(jax.random.normal(jax.random.PRNGKey(jnp.asarray(seed, jnp.uint32)),
                                     (cfg.n_steps, 4, 7), jnp.float64))
    lr = rs.simulate3d(sc, cfg, params, noise=z)
    errs = _compare(lr, lj)
    assert max(errs.values()) <= RTOL, errs
    _check_meaningful(lr)
    assert lr.saturated.sum() > 50  # the limits act (around the impact and the mode switches)
    # the logged command is the limited one: its steps stay within dtau_max dt
    dtau = float(np.max(params.world.robot.dtau_max)) * cfg.dt
    assert np.max(np.abs(np.diff(lr.tau_cmd, axis=0))) <= dtau * (1 + 1e-12)


@pytest.mark.slow  # the JAX model terms' compilation (~5 s)
def test_model_terms_agree():
    """M, C qd + g, J, dJ/dt qd (analytic here, forward-mode along qd there), the pose, the
    twist and the wrench estimate at random states."""
    rj, rr = jm.load_robot("panda"), ref.load_robot("panda")
    f = jax.jit(lambda q, qd: control3d.model_terms_3d(rj, q, qd))
    rng = np.random.default_rng(1)
    for _ in range(4):
        q = np.array([0.1, -0.5, 0.2, -2.2, 0.1, 1.8, 0.8]) + 0.3 * rng.standard_normal(7)
        qd, r = rng.standard_normal(7), 10.0 * rng.standard_normal(7)
        tj, tr = f(jnp.asarray(q), jnp.asarray(qd)), rs.model_terms(rr, q, qd)
        for nm in ("M", "h", "J", "Jdot_qd", "p", "R", "v", "w"):
            assert rel_err(getattr(tr, nm), getattr(tj, nm)) < 1e-13, nm
        fj, mj = control3d.contact_wrench_3d(tj, jnp.asarray(r))
        fr, mr = rs.contact_wrench(tr, r)
        assert abs(fr - float(fj)) < 1e-12 * max(abs(float(fj)), 1.0)
        assert rel_err(mr, mj) < 1e-12


def test_jdot_qd_is_the_derivative_of_j():
    """The analytic dJ/dt qd against a central difference of the reference's own J along qd."""
    robot = ref.load_robot("panda")
    rng = np.random.default_rng(2)
    q = np.array([0.1, -0.5, 0.2, -2.2, 0.1, 1.8, 0.8]) + 0.3 * rng.standard_normal(7)
    qd = rng.standard_normal(7)
    eps = 1e-5
    Jdot = (ref.ee_jacobian(robot, q + eps * qd) - ref.ee_jacobian(robot, q - eps * qd)) / (2 * eps)
    np.testing.assert_allclose(rs.model_terms(robot, q, qd).Jdot_qd, Jdot @ qd, rtol=0,
                               atol=1e-8)


@pytest.mark.parametrize("theta", [
    np.zeros(3), np.array([1e-9, -2e-9, 3e-9]), np.array([2e-5, -1e-5, 3e-5]),
    np.array([0.3, -0.2, 0.5]), np.array([0.1, 2.9, -0.2]), np.array([-2.0, 0.5, 1.5]),
])  # fmt: skip
def test_so3_agrees(theta):
    R = rs.so3_exp(theta)
    np.testing.assert_allclose(R, np.asarray(so3.exp(jnp.asarray(theta))), rtol=0, atol=1e-15)
    np.testing.assert_allclose(R @ R.T, np.eye(3), rtol=0, atol=1e-15)
    np.testing.assert_allclose(rs.so3_log(R), theta, rtol=0, atol=1e-14)
    np.testing.assert_allclose(rs.so3_log(R), np.asarray(so3.log(jnp.asarray(R))), rtol=0,
                               atol=1e-14)


def test_impact_map_is_the_constrained_projection():
    """Eq. (4) with four coplanar corners (rank 3): the corners stop along the normal, the
    velocity change is M_r^-1 J_N^T lambda, and the energy does not grow."""
    robot = ref.load_robot("panda")
    prm = rs.as_params3d(None)
    pl = rs.plan3d(robot, rs.Scenario3D(alpha_deg=80.0, x_imp=0.3), prm)
    J_N = ref.corner_jacobians(robot, pl.q_imp)[:, 2, :]
    assert np.linalg.matrix_rank(J_N) == 3
    np.testing.assert_allclose(J_N @ pl.qd_plus, 0.0, atol=1e-14)
    Mr = ref.mass_matrix(robot, pl.q_imp) + np.diag(robot.B / (1 + prm.control["k_T"]))
    np.testing.assert_allclose(Mr @ (pl.qd_plus - pl.qd_minus), J_N.T @ pl.impulses, atol=1e-13)
    assert pl.qd_plus @ Mr @ pl.qd_plus < pl.qd_minus @ Mr @ pl.qd_minus
    assert (pl.impulses > 0).all()


@pytest.mark.parametrize("field, value", [("gamma_deg", 60.0), ("alpha_deg", 0.0),
                                          ("K_scale", 0.0), ("noise_q", -1.0),
                                          ("beta_deg", math.nan)])  # fmt: skip
def test_invalid_scenarios(field, value):
    sc = rs.Scenario3D(**{field: value})
    with pytest.raises(ValueError, match=field):
        rs.simulate3d(sc, {"duration": 0.01})
    log = rs.simulate3d(sc, {"duration": 0.01}, strict=False)
    assert log.status == 2 and np.isnan(log.q).all()


def test_config_checks():
    with pytest.raises(ValueError, match="panda"):
        rs.as_config3d(jm.SimConfig())  # the planar robot
    with pytest.raises(ValueError, match="noise"):
        rs.simulate3d(rs.Scenario3D(noise_q=1e-4), {"duration": 0.01}, noise=np.zeros((3, 4, 7)))
