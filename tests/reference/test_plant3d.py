"""The reference's 3-D plant (``jaxmon.reference.plant3d``) against the JAX one
(``jaxmon._src.plant.rfj3d``): two implementations that share no code (CRBA and spatial
Newton-Euler vs Jacobian sums and a body recursion; their own contact laws and surfaces).

Agreement: the surface normal to 1e-15; contact forces, friction forces and torques at a state to
1e-10 relative; a 30 ms landing of the four-corner plate on a plane tilted by beta 4 and rolled by
gamma 6 deg with friction mu 0.4, 300 plant steps, q to 1e-10 rad and qd to 1e-8 rad/s.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
import jaxmon.reference as ref
from jaxmon._src.plant import rfj3d
from jaxmon.reference import plant3d

H = 1e-4
Q0 = np.array([0.1, -0.5, 0.2, -2.2, 0.1, 1.8, 0.8])
_W = jm.default_params().world
MU, VS = 0.4, 0.01


@pytest.fixture(scope="module")
def models():
    return jm.load_robot("panda"), ref.load_robot("panda")


def _setup(robot):
    n = np.asarray(rfj3d.surface_normal(4.0 * math.pi / 180, 6.0 * math.pi / 180))
    P = np.asarray(jm.corner_positions(robot, jnp.asarray(Q0)))
    point = P[int(np.argmin(P @ n))] - 1e-3 * n
    J = np.asarray(jm.ee_jacobian(robot, jnp.asarray(Q0)))[:3]
    qd0 = np.linalg.lstsq(J, np.array([0.08, 0.05, -0.3]), rcond=None)[0]
    return n, point, qd0


@pytest.mark.parametrize("beta, gamma", [(0.0, 0.0), (0.07, 0.0), (0.07, 0.1), (-0.05, -0.2)])
def test_surface_normal(beta, gamma):
    np.testing.assert_allclose(plant3d.surface_normal(beta, gamma),
                               np.asarray(rfj3d.surface_normal(beta, gamma)), rtol=0, atol=1e-15)


@pytest.mark.slow  # a 7-joint scan compiled and 300 NumPy steps (~6 s); .ci/run
def test_landing_with_friction_agrees(models):
    robot, rmodel = models
    n, point, qd0 = _setup(robot)
    pj = rfj3d.PlantParams(robot.B, robot.K, robot.D, jnp.asarray(point), jnp.asarray(n), _W.k_c,
                           _W.c_hc, _W.delta0, jnp.asarray(MU), jnp.asarray(VS))  # fmt: skip
    pr = plant3d.PlantParams3D(np.asarray(rmodel.B), np.asarray(rmodel.K), np.asarray(rmodel.D),
                               point, n, float(_W.k_c), float(_W.c_hc), float(_W.delta0), MU, VS)
    s0 = rfj3d.rest_state(robot, pj, jnp.asarray(Q0))._replace(qd=jnp.asarray(qd0),
                                                               theta_d=jnp.asarray(qd0))
    tau = rfj3d.gravity_3d(robot, jnp.asarray(Q0))
    # one state, mid-contact: forces and torques
    x_mid = jax.tree_util.tree_map(np.asarray, jax.jit(lambda s: jax.lax.fori_loop(
        0, 120, lambda i, x: rfj3d.step(robot, pj, x, tau, H), s))(s0))
    Fj, Ftj, tj = (np.asarray(v) for v in rfj3d.contact(robot, pj, jnp.asarray(x_mid.q),
                                                        jnp.asarray(x_mid.qd)))
    Fr, Ftr, tr = plant3d.contact(rmodel, pr, x_mid.q, x_mid.qd)
    assert Fj.max() > 20.0 and np.abs(Ftj).max() > 2.0  # loaded and sliding at that state
    np.testing.assert_allclose(Fr, Fj, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(Ftr, Ftj, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(tr, tj, rtol=1e-10, atol=1e-9)

    @jax.jit
    def run(s):
        def body(x, _):
            x = rfj3d.step(robot, pj, x, tau, H)
            return x, (x.q, x.qd)

        return jax.lax.scan(body, s, None, length=300)[1]

    qj, qdj = (np.asarray(v) for v in run(s0))
    x = tuple(np.asarray(v) for v in s0)
    qr, qdr = [], []
    for _ in range(300):
        x = plant3d.step(rmodel, pr, x, np.asarray(tau), H)
        qr.append(x[0])
        qdr.append(x[1])
    np.testing.assert_allclose(np.array(qr), qj, rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.array(qdr), qdj, rtol=0, atol=1e-8)
