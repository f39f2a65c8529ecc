"""The plant and model terms as the closed loop runs them (constants folded, fusion barriers on)
equal their array API (traced constants), the NumPy reference plant and the 3-D robot functions."""

import re

import jax
import jax.numpy as jnp
import numpy as np

import jaxmon as jm
import jaxmon.reference as ref
from jaxmon._src import perf
from jaxmon._src.model import planar as planar_mod  # the module (``planar`` is the robot fixture)
from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.plant import rfj
from jaxmon._src.plant.simulate import initial_state, plant_params
from jaxmon._src.plant.trajectory import plan, planar_chain, planar_fk, planar_ik
from jaxmon.reference import plant as ref_plant

TOL = 1e-12


def _setup(planar_robot, beta):
    cfg = SimConfig()
    sc = Scenario(beta_deg=beta)
    p = plant_params(planar_robot, sc, cfg)
    q0 = planar_ik(planar_chain(planar_robot), plan(planar_robot, sc, cfg).P_imp) + 1e-4
    s = initial_state(planar_robot, p, q0)._replace(qd=jnp.array([0.1, -0.4, 0.3]))
    return p, s


def _integrate_in_loop(cc, p, s, tau, h, substeps):
    """``rfj.integrate`` as the closed loop runs it: jitted, barriers on (a runtime counter)."""

    def f(s, p, k):
        with perf.fusion_barriers(k):
            return rfj.integrate(cc, p, s, tau, h, substeps)

    return jax.jit(f)(s, p, jnp.int32(0))


def test_integrate_matches_array_step_and_reference(planar):
    cc = planar_mod.chain_consts(planar.pp)
    ch = ref_plant.planar_chain(ref.load_robot("panda_planar"))
    tau = jnp.array([3.0, -1.0, 0.5])
    for beta, mu in ((0.0, 0.0), (4.0, 0.0), (4.0, 0.5)):  # frictionless, then with friction
        p, s = _setup(planar, beta)  # the corners start 1e-4 rad off the surface: contact forces
        p = p._replace(mu=jnp.asarray(mu))
        F0, _ = rfj.contact(p, s.q, s.qd, planar_mod.kinematics(p.pp, s.q))
        arr = s
        for _ in range(30):
            arr = rfj.step(p, arr, tau, 1e-4)
        fast, F = _integrate_in_loop(cc, p, s, tau, 1e-4, 30)
        for a, b in zip(fast, arr):
            np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL)
        np.testing.assert_allclose(F, F0, rtol=TOL, atol=1e-9)
        # the independent NumPy reference (its own planar model, Hunt-Crossley law and solve)
        f = lambda v: tuple(np.asarray(v, float).tolist())  # noqa: E731
        rp = ref_plant.PlantParams(f(p.B), f(p.K), f(p.D), f(p.surf_point), f(p.normal),
                                   float(p.k_c), float(p.c_hc), float(p.delta0), float(p.mu),
                                   float(p.v_stick))  # fmt: skip
        x = tuple(list(f(v)) for v in s)
        np.testing.assert_allclose(F, ref_plant.contact_forces(ch, rp, x[0], x[1]), rtol=1e-10,
                                   atol=1e-9)  # fmt: skip
        out = ref_plant.integrate(ch, rp, x, list(f(tau)), 1e-4, 30)
        for a, b in zip(fast, out):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)


def test_model_terms_match_robot_functions(planar, rng):
    cc = planar_mod.chain_consts(planar.pp)
    chain = planar_chain(planar)
    fk = lambda x: planar_fk(chain, x)  # noqa: E731
    for _ in range(5):
        q = jnp.asarray(rng.uniform([-1.0, -2.8, 0.2], [1.0, -0.5, 3.0]))
        qd = jnp.asarray(rng.normal(size=3))
        t = planar_mod.model_terms(cc, q, qd, chain.phi0)
        np.testing.assert_allclose(t.M, jm.mass_matrix(planar, q), atol=TOL)
        np.testing.assert_allclose(t.h, jm.bias_forces(planar, q, qd), atol=1e-11)
        CTg = jm.coriolis_matrix(planar, q, qd).T @ qd - jm.gravity(planar, q)
        np.testing.assert_allclose(t.CTqd_minus_g, CTg, atol=1e-11)
        np.testing.assert_allclose(t.x, fk(q), atol=TOL)
        np.testing.assert_allclose(t.J, jax.jacfwd(fk)(q), atol=TOL)
        Jdq = jax.jvp(lambda x, v=qd: jax.jvp(fk, (x,), (v,))[1], (q,), (qd,))[1]
        np.testing.assert_allclose(t.Jdot_qd, Jdq, atol=TOL)


def test_fusion_barrier_survives_compilation(planar):
    """Every fusion barrier of the plant stays in the optimised HLO, and does its job.

    As the closed loop calls it: vmapped over a block, inside ``perf.fusion_barriers`` with an
    unbatched, traced counter. Each substep has two barriers (the chain's cos / sin, the
    kinematics; none before the linear solve, where one costs ~10 % of the plant): the first
    substep's and the fori_loop body's give 4 conditionals. The control is the same function outside
    ``perf.fusion_barriers`` (``perf.barrier`` an identity): no conditional at all (so the 4 are the
    barriers), and XLA duplicates the chain's sin / cos (``numerics.sin_cos``, counted by its range
    reductions, ``round-nearest-even``) into the consumer fusions; with the barriers each substep
    reduces the chain's 3 angles once: 6 in all. At least twice as many without them is required
    (XLA's own ``sine`` / ``cosine`` in place of ``numerics.sin_cos``, jax 0.10.2: 78 against 6).
    """
    cc = planar_mod.chain_consts(planar.pp)
    p, s = _setup(planar, 0.0)

    def counts(on):
        def one(b, k):
            if not on:
                return rfj.integrate(cc, p, s, jnp.zeros(3) + b, 1e-4, 4)
            with perf.fusion_barriers(k):
                return rfj.integrate(cc, p, s, jnp.zeros(3) + b, 1e-4, 4)

        f = jax.jit(jax.vmap(one, in_axes=(0, None)))
        hlo = f.lower(jnp.zeros((8, 3)), jnp.int32(0)).compile().as_text()
        return hlo.count("conditional("), len(re.findall(r"\bround-nearest-even\(", hlo))

    n_cond, n_trig = counts(True)
    n_cond0, n_trig0 = counts(False)
    assert n_cond0 == 0, n_cond0
    assert n_cond == 4, n_cond
    assert n_trig == 6 and 2 * n_trig <= n_trig0, (n_trig, n_trig0)
    assert not perf._stack()  # the block ended with the trace
