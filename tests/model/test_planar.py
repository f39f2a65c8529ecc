"""jaxmon._src.model.planar, the closed-form planar chain, against two independent references on
random states inside the joint limits: the general 3-D path of jaxmon._src.model.robot (the same
robot with ``pp = None``: corners, their Jacobians, the pose and the task Jacobian) and Pinocchio
(crba, rnea, the Coriolis matrix, gravity, frame Jacobians). The
static (``chain_consts``) and traced (``PlanarParams``) constants give the same numbers, and
``solve3`` is NumPy's solve."""

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from rigid_references import pinocchio_model, pinocchio_terms, random_states

import jaxmon as jm
from jaxmon._src.model import planar as pl
from jaxmon._src.plant.trajectory import planar_chain

N = 4
#: relative tolerance against the references (max |a - b| / max |b|): round-off of two float64
#: computations by different routes
RTOL = 1e-11
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def _rel(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max()) / max(float(np.abs(b).max()), 1e-300)


@pytest.fixture(scope="module")
def states():
    q, qd = random_states("panda_planar", np.random.default_rng(11), N)
    qdd = np.random.default_rng(12).normal(size=q.shape)
    return q, qd, qdd


@pytest.fixture(scope="module")
def closed(planar, states):
    """The closed form's array API, one jitted vmap over the states (``model_terms`` is checked
    against the robot functions in tests/plant/test_rfj.py)."""
    pp, cc, phi0 = planar.pp, pl.chain_consts(planar.pp), planar_chain(planar).phi0

    def one(q, qd, qdd):
        tk = pl.task_kinematics(pp, q, qd, phi0)
        return {
            "M": pl.mass_matrix(pp, q), "g": pl.gravity(pp, q), "h": pl.bias_forces(pp, q, qd),
            "tau": pl.inverse_dynamics(pp, q, qd, qdd), "corners": pl.corners(pp, q),
            "corner_J": pl.corner_jacobians(pp, q), "CTqd": pl.coriolis_transpose_qd(pp, q, qd),
            "pose": pl.pose(pp, q, phi0), "pose_cc": pl.pose(cc, q, phi0), "x": tk.x,
            "xd": tk.xd, "J": tk.J, "Jdot_qd": tk.Jdot_qd,
            "Jdot_qd_ad": jax.jvp(lambda x: pl.task_kinematics(pp, x, qd, phi0).J, (q,),
                                 (qd,))[1] @ qd,
        }  # fmt: skip

    args = tuple(map(jnp.asarray, states))
    f = jax.jit(jax.vmap(one)).lower(*args).compile(FAST_COMPILE)
    return jax.tree_util.tree_map(np.asarray, f(*args))


@pytest.fixture(scope="module")
def general(planar, states):
    """The kinematics by the general 3-D path (the 3x3 rotations of every body; what
    jm.corner_positions / corner_jacobians / planar_pose / ee_jacobian always use), compiled at
    XLA's optimisation level 0 (half the compile time; round-off unchanged). M, g and the inverse
    dynamics of the closed form are checked against Pinocchio below and MuJoCo C in
    tests/model/test_robot.py."""
    robot = planar.replace(pp=None)

    def one(q, qd, qdd):
        return {
            "corners": jm.corner_positions(robot, q)[:, [0, 2]],
            "corner_J": jm.corner_jacobians(robot, q)[:, [0, 2], :],
            "pose": jm.planar_pose(robot, q), "J": jm.ee_jacobian(robot, q),
        }  # fmt: skip

    args = tuple(map(jnp.asarray, states))
    f = jax.jit(jax.vmap(one)).lower(*args).compile(FAST_COMPILE)
    return jax.tree_util.tree_map(np.asarray, f(*args))


def test_robot_uses_the_closed_form(planar):
    assert planar.planar and planar.pp is not None and not planar.replace(pp=None).pp


def test_closed_form_vs_general_3d_path(closed, general):
    for key in ("corners", "corner_J"):
        assert _rel(closed[key], general[key]) <= RTOL, (key, _rel(closed[key], general[key]))
    # pose: (x, z) of the plate centre and the plate angle (wrapped)
    assert _rel(closed["pose"][:, :2], general["pose"][:, :2]) <= RTOL
    dphi = np.angle(np.exp(1j * (closed["pose"][:, 2] - general["pose"][:, 2])))
    np.testing.assert_allclose(dphi, 0.0, atol=1e-12)
    np.testing.assert_array_equal(closed["x"], closed["pose"])
    # task Jacobian: rows linear x, z and the angular rate about -y (phi turns about -y)
    J3 = general["J"]
    assert _rel(closed["J"], np.concatenate([J3[:, [0, 2]], -J3[:, 4:5]], axis=1)) <= RTOL


def test_closed_form_vs_pinocchio(planar, states, closed):
    model = pinocchio_model("panda_planar", "flat")
    data = model.createData()
    for k in range(N):
        q, qd, qdd = (x[k] for x in states)
        ref = pinocchio_terms("panda_planar", "flat", q, qd)
        assert _rel(closed["M"][k], ref["M"]) <= RTOL
        assert _rel(closed["g"][k], ref["g"]) <= RTOL
        assert _rel(closed["CTqd"][k], ref["C"].T @ qd) <= RTOL
        assert _rel(closed["h"][k], ref["C"] @ qd + ref["g"]) <= RTOL
        assert _rel(closed["tau"][k], pin.rnea(model, data, q, qd, qdd)) <= RTOL
        assert _rel(closed["corner_J"][k], ref["corner_J"][:, [0, 2], :]) <= RTOL
        ee = ref["ee_J"]
        assert _rel(closed["J"][k], np.stack([ee[0], ee[2], -ee[4]])) <= RTOL


def test_task_rates(states, closed):
    q, qd, _ = states
    np.testing.assert_allclose(closed["xd"], np.einsum("kij,kj->ki", closed["J"], qd), rtol=1e-13)
    # Jdot qd of the closed form (qdd = 0 acceleration of the frame) against forward-mode AD of J
    assert _rel(closed["Jdot_qd"], closed["Jdot_qd_ad"]) <= RTOL
    # the bias forces are the inverse dynamics at qdd = 0 (Newton-Euler without the M qdd part)
    assert _rel(closed["h"],
                closed["tau"] - np.einsum("kij,kj->ki", closed["M"], states[2])) <= RTOL
    # folded Python-float constants and traced arrays: the same chain
    np.testing.assert_allclose(closed["pose_cc"], closed["pose"], rtol=1e-14, atol=1e-15)


def test_chain_consts_and_with_last_body(planar, states, closed):
    pp = planar.pp
    cc = pl.chain_consts(pp)
    assert all(isinstance(v, float) for v in cc.mass) and isinstance(cc.links[0][1], float)
    np.testing.assert_array_equal(np.asarray(cc.links), np.asarray(pp.links))
    # a heavier plate through the traced last body: M changes exactly as the PlanarParams' does
    heavy = pp._replace(mass=pp.mass.at[-1].add(0.5), I=pp.I.at[-1].mul(1.3))
    mixed = pl.with_last_body(cc, heavy)
    assert mixed.mass[:-1] == cc.mass[:-1] and mixed.links == cc.links

    def masses(q, heavy):
        c = pl.with_last_body(cc, heavy)  # the traced plate, every other constant folded
        kin = pl.chain(c, [q[i] for i in range(3)])
        M_mixed = jnp.stack([jnp.stack(row) for row in pl.mass(c, kin.o, kin.com)])
        return M_mixed, pl.mass_matrix(heavy, q)

    q = jnp.asarray(states[0][0])
    M_mixed, M_heavy = jax.jit(masses).lower(q, heavy).compile(FAST_COMPILE)(q, heavy)
    np.testing.assert_allclose(M_mixed, M_heavy, rtol=1e-14)
    assert not np.allclose(M_heavy, closed["M"][0])  # the plate's mass shows


def test_solve3_is_linear_solve(rng):
    A = rng.normal(size=(5, 3, 3)) + 3 * np.eye(3)
    b = rng.normal(size=(5, 3))
    x = jax.jit(jax.vmap(pl.solve3))(jnp.asarray(A), jnp.asarray(b))
    np.testing.assert_allclose(x, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-12)


def test_no_corners_without_a_plate(planar):
    bare = planar.pp._replace(corners=np.zeros((0, 2)))  # as load_robot(..., end_effector=None)
    q = jnp.zeros(3)
    assert jax.eval_shape(pl.corners, bare, q).shape == (0, 2)
    assert jax.eval_shape(pl.corner_jacobians, bare, q).shape == (0, 2, 3)
