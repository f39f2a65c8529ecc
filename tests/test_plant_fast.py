"""The fast scalar (structure-of-arrays) plant and model terms equal the array formulation."""

import re

import jax
import jax.numpy as jnp
import numpy as np

import jaxmon as jm
from jaxmon import planar, rfj
from jaxmon.scenario import Scenario, SimConfig
from jaxmon.simulate import initial_state, plant_params
from jaxmon.trajectory import plan, planar_chain, planar_fk, planar_ik

TOL = 1e-12


def _setup(planar_robot, beta):
    cfg = SimConfig()
    sc = Scenario(beta_deg=beta)
    p = plant_params(planar_robot, sc, cfg)
    q0 = planar_ik(planar_chain(planar_robot), plan(planar_robot, sc, cfg).P_imp) + 1e-4
    s = initial_state(planar_robot, p, q0)._replace(qd=jnp.array([0.1, -0.4, 0.3]))
    return p, s


def test_integrate_matches_array_step(planar):
    cc = rfj.chain_consts(planar.pp)
    tau = jnp.array([3.0, -1.0, 0.5])
    for beta in (0.0, 4.0):
        p, s = _setup(planar, beta)  # the corners start 1e-4 rad off the surface: contact forces
        ref, F0 = s, None
        for k in range(30):
            if k == 0:
                F0, _ = rfj.contact(p, s.q, s.qd, planar_mod_kin(p, s.q))
            ref = rfj.step(p, ref, tau, 1e-4)
        fast, F = jax.jit(lambda s, p: rfj.integrate(cc, p, s, tau, 1e-4, 30, jnp.asarray(True)))(s, p)
        for a, b in zip(fast, ref):
            np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL)
        np.testing.assert_allclose(F, F0, rtol=TOL, atol=1e-9)


def planar_mod_kin(p, q):
    return planar.kinematics(p.pp, q)


def test_model_terms_match_robot_functions(planar, rng):
    cc = rfj.chain_consts(planar.pp)
    chain = planar_chain(planar)
    fk = lambda x: planar_fk(chain, x)  # noqa: E731
    for _ in range(5):
        q = jnp.asarray(rng.uniform([-1.0, -2.8, 0.2], [1.0, -0.5, 3.0]))
        qd = jnp.asarray(rng.normal(size=3))
        t = rfj.model_terms(cc, q, qd, chain.phi0)
        np.testing.assert_allclose(t.M, jm.mass_matrix(planar, q), atol=TOL)
        np.testing.assert_allclose(t.h, jm.bias_forces(planar, q, qd), atol=1e-11)
        CTg = jm.coriolis_matrix(planar, q, qd).T @ qd - jm.gravity(planar, q)
        np.testing.assert_allclose(t.CTqd_minus_g, CTg, atol=1e-11)
        np.testing.assert_allclose(t.x, fk(q), atol=TOL)
        np.testing.assert_allclose(t.J, jax.jacfwd(fk)(q), atol=TOL)
        Jdq = jax.jvp(lambda x, v=qd: jax.jvp(fk, (x,), (v,))[1], (q,), (qd,))[1]
        np.testing.assert_allclose(t.Jdot_qd, Jdq, atol=TOL)


def test_fusion_barrier_survives_compilation(planar, monkeypatch):
    """Every fusion barrier of the plant stays in the optimised HLO, and does its job.

    As the closed loop calls it: vmapped over a block, the predicate unbatched and traced (a
    loop counter). Each substep has two barriers (after the kinematics, before the solve): the
    first substep's and the fori_loop body's give 4 conditionals. The control is the same
    function with ``fusion_barrier`` an identity: no conditional at all (so the 4 are the
    barriers), and XLA duplicates sin / cos into the consumer fusions (here 78 against 22 with
    the barriers, jax 0.10.2); at least twice as many is required.
    """
    cc = rfj.chain_consts(planar.pp)
    p, s = _setup(planar, 0.0)

    def counts():
        f = jax.jit(jax.vmap(lambda b, k: rfj.integrate(cc, p, s, jnp.zeros(3) + b, 1e-4, 4, k >= 0),
                             in_axes=(0, None)))
        hlo = f.lower(jnp.zeros((8, 3)), jnp.int32(0)).compile().as_text()
        return hlo.count("conditional("), len(re.findall(r"\b(?:sine|cosine)\(", hlo))

    n_cond, n_trig = counts()
    monkeypatch.setattr(rfj, "fusion_barrier", lambda tree, pred: tree)
    n_cond0, n_trig0 = counts()
    assert n_cond0 == 0, n_cond0
    assert n_cond == 4, n_cond
    assert 2 * n_trig <= n_trig0, (n_trig, n_trig0)
