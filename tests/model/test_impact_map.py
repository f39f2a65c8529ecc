"""The impact map eq. (4) (M_r = M + diag(B)): properties, and Pinocchio's impulseDynamics.

Contact set-up: the surface is parallel to the plate's contact face (normal n = -z of the plate,
pointing towards the robot), all listed corners touching: the 2 corners of the planar model, 3
of the 4 corners of the full one (4 coplanar corners constrain only 3 directions: dependent rows,
whose M_r-orthogonal projection is tested separately against Pinocchio on three independent
corners and against a closed form). Ante-impact velocity: the plate translating along -n at 0.3 m/s
(no rotation), plus, for the 7-DoF arm, a random self-motion that leaves the plate's velocity alone.

Pinocchio has two impulse APIs. ``impulseDynamics(model, data, q, v, J, r, damping)`` takes an
arbitrary constraint Jacobian, so J = J_N gives exactly the frictionless normal-only problem of
eq. (4): compared to 1e-9. Its contact-model API (``RigidConstraintModel``) only knows 3-D and
6-D contacts (``ContactType``: CONTACT_3D, CONTACT_6D), i.e. sticking contacts, not normal-only
ones; it is compared with ``impact_map`` given the full 3-row Jacobian of one corner.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from rigid_references import pinocchio_model, random_states

import jaxmon as jm

RTOL = 1e-9
N_STATES = 4
N_CORNERS = {"panda_planar": 2, "panda": 3}
APPROACH_SPEED = 0.3  # m/s
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def _normal_jacobian(robot, q, n_c):
    """J_N [n_c, n] for a surface parallel to the plate face, and that normal [3] (world)."""
    _, R = jm.ee_pose(robot, q)
    nrm = -R[:, 2]
    return jnp.einsum("d,cdn->cn", nrm, jm.corner_jacobians(robot, q)[:n_c]), nrm


def _one(robot, q, w, n_c):
    J_N, nrm = _normal_jacobian(robot, q, n_c)
    J_ee = jm.ee_jacobian(robot, q)
    v = jnp.concatenate([-APPROACH_SPEED * nrm, jnp.zeros(3, q.dtype)])
    pinv = jnp.linalg.pinv(J_ee)
    qd_minus = pinv @ v + (jnp.eye(robot.n) - pinv @ J_ee) @ w  # w: self-motion (7-DoF)
    qd_plus, impulses = jm.impact_map(robot, q, qd_minus, J_N)
    out = {
        "J_N": J_N,
        "qd_minus": qd_minus,
        "qd_plus": qd_plus,
        "impulses": impulses,
        "T_minus": jm.kinetic_energy(robot, q, qd_minus),
        "T_plus": jm.kinetic_energy(robot, q, qd_plus),
    }
    if robot.n == 7:  # a sticking contact of corner 1 (3 rows), for Pinocchio's CONTACT_3D
        out["qd_plus_3d"], out["impulses_3d"] = jm.impact_map(
            robot, q, qd_minus, jm.corner_jacobians(robot, q)[1]
        )
    return out


@functools.cache
def _batched(n_c):
    return jax.jit(
        jax.vmap(functools.partial(_one, n_c=n_c), in_axes=(None, 0, 0)),
        compiler_options=FAST_COMPILE,
    )


@functools.cache
def _case(name):
    robot = jm.load_robot(name)
    q, w = random_states(name, np.random.default_rng(7), N_STATES)
    out = _batched(N_CORNERS[name])(robot, jnp.asarray(q), jnp.asarray(w))
    return robot, q, jax.tree_util.tree_map(np.asarray, out)


@functools.cache
def _impact_batch(name):
    """jit(vmap(impact_map)) for robot ``name``, compiled once."""
    robot = jm.load_robot(name)
    f = jax.vmap(lambda q, qd, J: jm.impact_map(robot, q, qd, J))
    return jax.jit(f, compiler_options=FAST_COMPILE)


names = pytest.mark.parametrize("name", ["panda_planar", "panda"])


def _pin_with_armature(name, robot):
    model = pinocchio_model(name, "flat").copy()
    model.armature = np.asarray(robot.B)
    return model


@names
def test_approaching_and_normal_velocity_vanishes(name):
    _, _, out = _case(name)
    approach = np.einsum("kcn,kn->kc", out["J_N"], out["qd_minus"])
    np.testing.assert_allclose(approach, -APPROACH_SPEED, rtol=1e-12)
    after = np.einsum("kcn,kn->kc", out["J_N"], out["qd_plus"])
    np.testing.assert_allclose(after, 0.0, atol=1e-12)  # eq. (3) with e = 0


@names
def test_kinetic_energy_not_increased(name):
    _, _, out = _case(name)
    assert np.all(out["T_plus"] <= out["T_minus"] * (1 + 1e-12))
    assert np.all(out["T_plus"] < out["T_minus"])  # an inelastic impact dissipates


@names
def test_agrees_with_pinocchio_impulse_dynamics(name):
    """impulseDynamics with the constraint Jacobian J_N, restitution 0, armature = B."""
    robot, q, out = _case(name)
    model = _pin_with_armature(name, robot)
    data = model.createData()
    for k in range(N_STATES):
        v_after = pin.impulseDynamics(
            model, data, q[k], out["qd_minus"][k], out["J_N"][k], 0.0, 0.0
        )
        scale = np.abs(out["qd_minus"][k]).max()
        assert np.abs(out["qd_plus"][k] - v_after).max() <= RTOL * scale
        # Same sign convention: M_r (v+ - v-) = J_N^T impulse.
        lam = np.asarray(data.impulse_c)
        assert np.abs(out["impulses"][k] - lam).max() <= RTOL * np.abs(lam).max()


def test_agrees_with_pinocchio_contact_3d():
    """Pinocchio's contact-model API (one CONTACT_3D corner, sticking) vs impact_map(J_corner)."""
    robot, q, out = _case("panda")
    model = _pin_with_armature("panda", robot)
    data = model.createData()
    frame = model.frames[model.getFrameId("corner1")]
    models = pin.StdVec_RigidConstraintModel()
    models.append(
        pin.RigidConstraintModel(
            pin.ContactType.CONTACT_3D,
            model,
            frame.parentJoint,
            frame.placement,
            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
        )
    )
    datas = pin.StdVec_RigidConstraintData()
    datas.append(models[0].createData())
    pin.initConstraintDynamics(model, data, models, datas)
    prox = pin.ProximalSettings(1e-14, 1e-12, 10)
    for k in range(N_STATES):
        qd_minus = out["qd_minus"][k]
        v_after = pin.impulseDynamics(model, data, q[k], qd_minus, models, datas, 0.0, prox)
        assert np.abs(out["qd_plus_3d"][k] - v_after).max() <= RTOL * np.abs(qd_minus).max()
        lam = np.asarray(data.impulse_c)
        assert np.abs(out["impulses_3d"][k] - lam).max() <= RTOL * np.abs(lam).max()


@names
def test_consistent_impacts_give_nonnegative_impulses(name, rng):
    """Built backwards from impulses > 0 (Pinocchio's M_r): approaching, and recovered exactly.

    qd_plus is any velocity with J_N qd_plus = 0, qd_minus = qd_plus - M_r^-1 J_N^T lambda.
    lambda = 1 or G^-1 1 (G = J_N M_r^-1 J_N^T), whichever makes every contact approach.
    """
    robot, q, out = _case(name)
    model = _pin_with_armature(name, robot)
    data = model.createData()
    qd_minus, lams, qd_pluses = [], [], []
    for k in range(N_STATES):
        J_N = out["J_N"][k]
        Mr = pin.crba(model, data, q[k])
        Mr = np.triu(Mr) + np.triu(Mr, 1).T  # includes the armature B
        MinvJt = np.linalg.solve(Mr, J_N.T)
        G = J_N @ MinvJt
        ones = np.ones(J_N.shape[0])
        lam = next(
            x for x in (ones, np.linalg.solve(G, ones)) if np.all(x > 0) and np.all(G @ x > 0)
        )
        w = rng.normal(size=robot.n)
        qd_plus = w - np.linalg.pinv(J_N) @ (J_N @ w)
        qd_minus.append(qd_plus - MinvJt @ lam)
        lams.append(lam)
        qd_pluses.append(qd_plus)
        assert np.all(J_N @ qd_minus[-1] < 0)  # every contact approaches
    got_plus, got_lam = _impact_batch(name)(q, np.stack(qd_minus), out["J_N"])
    assert np.all(np.asarray(got_lam) >= 0)
    np.testing.assert_allclose(got_lam, np.stack(lams), rtol=1e-9)
    scale = np.abs(np.stack(qd_minus)).max()
    np.testing.assert_allclose(got_plus, np.stack(qd_pluses), rtol=0, atol=1e-9 * scale)


def test_face_down_plate_moving_down_gives_nonnegative_impulses(planar):
    """The plate facing down, translating straight down onto a horizontal surface.

    Both corners approach at the same speed. eq. (4) is an equality, not a complementarity
    problem, so lambda >= 0 is not guaranteed by it: with a plate offset from joint 6's axis,
    134 of 183 such configurations give one negative impulse. With flat_end_effector.toml's
    plate, centred under joint 6, none does.
    """

    @jax.jit
    @jax.vmap
    def downward(q):
        J_N = jm.contact_normal_jacobian(planar, q, 0.0)
        qd_minus = jnp.linalg.pinv(jm.ee_jacobian(planar, q)) @ jnp.array([0, 0, -0.3, 0, 0, 0.0])
        pos, R = jm.ee_pose(planar, q)
        return J_N @ qd_minus, jm.impact_map(planar, q, qd_minus, J_N)[1], R[2, 2], pos[2]

    q, _ = random_states("panda_planar", np.random.default_rng(3), 1000)
    approach, impulses, zz, height = (np.asarray(x) for x in downward(q))
    face_down = (zz < -0.97) & (height > 0.05)
    assert face_down.sum() > 30
    np.testing.assert_allclose(approach[face_down], -0.3, rtol=1e-9)
    assert np.all(impulses[face_down] >= 0)


def _closed_form_projection(Mr, J_N, qd_minus):
    """The M_r-orthogonal projection onto {J_N qd = 0} from a null-space basis N (SVD):
    qd_plus = N (N^T M_r N)^-1 N^T M_r qd_minus. No Delassus matrix, no pseudo-inverse."""
    _, s, Vt = np.linalg.svd(J_N)
    rank = int(np.sum(s > 1e-10 * s[0]))
    N = Vt[rank:].T
    return N @ np.linalg.solve(N.T @ Mr @ N, N.T @ Mr @ qd_minus)


def _plate_flat_state(panda, k):
    """The 7-DoF arm with its plate face down (surface normal along the plate's -z), all four
    corners touching, approaching at 0.3 m/s plus a random self-motion; returns q, qd_minus,
    the 4 corner rows J_N (rank 3) and M_r."""
    robot, q, out = _case("panda")
    qk = jnp.asarray(q[k])
    _, R = jm.ee_pose(robot, qk)
    nrm = -R[:, 2]
    J4 = np.asarray(jnp.einsum("d,cdn->cn", nrm, jm.corner_jacobians(robot, qk)))
    Mr = np.asarray(jm.mass_matrix(robot, qk)) + np.diag(np.asarray(robot.B))
    return robot, q[k], out["qd_minus"][k], J4, Mr


def test_four_coplanar_corners_rank_3(panda):
    """Four coplanar corners constrain three directions only."""
    for k in range(N_STATES):
        _, _, _, J4, _ = _plate_flat_state(panda, k)
        assert J4.shape == (4, 7) and np.linalg.matrix_rank(J4) == 3


def test_four_corners_equal_pinocchio_on_three_independent_corners(panda):
    """qd_plus with all 4 coplanar corners == Pinocchio's impulseDynamics on corners 0, 1, 2
    (independent; the 4th row is implied), restitution 0, armature B: to 1e-9 of |qd_minus|;
    J_N^T impulses is Pinocchio's J_3^T impulse (the impact's joint-space impulse is unique even
    where its split among the corners is not)."""
    robot = jm.load_robot("panda")
    model = _pin_with_armature("panda", robot)
    data = model.createData()
    for k in range(N_STATES):
        _, q, qd_minus, J4, _ = _plate_flat_state(panda, k)
        qd_plus, impulses = _impact_batch("panda")(q[None], qd_minus[None], J4[None])
        qd_plus, impulses = np.asarray(qd_plus[0]), np.asarray(impulses[0])
        v_after = pin.impulseDynamics(model, data, q, qd_minus, J4[:3], 0.0, 0.0)
        scale = np.abs(qd_minus).max()
        assert np.abs(qd_plus - v_after).max() <= RTOL * scale
        p_pin = J4[:3].T @ np.asarray(data.impulse_c)
        np.testing.assert_allclose(J4.T @ impulses, p_pin, rtol=0, atol=RTOL * np.abs(p_pin).max())


def test_four_corners_closed_form_projection(panda):
    """Against the closed-form projection from a null-space basis (1e-9), and its properties:
    J_N qd_plus = 0, M_r (qd_plus - qd_minus) = J_N^T impulses, the impulses minimum-norm (no
    component along J_N^T's null space, here the corners' (1, -1, 1, -1) pattern), energy lost."""
    for k in range(N_STATES):
        _, q, qd_minus, J4, Mr = _plate_flat_state(panda, k)
        qd_plus, impulses = _impact_batch("panda")(q[None], qd_minus[None], J4[None])
        qd_plus, impulses = np.asarray(qd_plus[0]), np.asarray(impulses[0])
        scale = np.abs(qd_minus).max()
        np.testing.assert_allclose(qd_plus, _closed_form_projection(Mr, J4, qd_minus),
                                   rtol=0, atol=RTOL * scale)
        assert np.abs(J4 @ qd_plus).max() <= RTOL * scale
        lhs = Mr @ (qd_plus - qd_minus)
        np.testing.assert_allclose(lhs, J4.T @ impulses, rtol=0, atol=1e-9 * np.abs(lhs).max())
        _, s, Vt = np.linalg.svd(J4.T)
        null = Vt[-1]  # J4^T null = 0: the corners' redundant load pattern
        assert s[-1] < 1e-10 * s[0]
        assert abs(null @ impulses) <= 1e-9 * np.abs(impulses).max()
        assert qd_plus @ Mr @ qd_plus < qd_minus @ Mr @ qd_minus


def test_duplicate_rows_give_the_single_row_impact(planar):
    """A contact row given twice (or scaled) is one constraint: the same qd_plus as the row
    alone, the impulse split by minimum norm (J_N^T impulses unchanged), under jit and vmap."""
    _, q, out = _case("panda_planar")
    q, J_N, qd = q[0], out["J_N"][0], out["qd_minus"][0]
    dup = np.stack([J_N[0], 2.0 * J_N[0]])
    single = np.stack([J_N[0], J_N[1]])
    qd_plus, impulses = _impact_batch("panda_planar")(
        np.stack([q, q]), np.stack([qd, qd]), np.stack([dup, single])
    )
    qd_one, lam_one = jm.impact_map(planar, q, qd, J_N[:1])
    scale = np.abs(qd).max()
    np.testing.assert_allclose(qd_plus[0], qd_one, rtol=0, atol=RTOL * scale)
    np.testing.assert_allclose(dup.T @ np.asarray(impulses[0]), J_N[0] * float(lam_one[0]),
                               rtol=0, atol=RTOL * abs(float(lam_one[0])) * np.abs(J_N).max())
    # the min-norm split of lambda over rows r and 2 r: lambda (1, 2) / 5
    np.testing.assert_allclose(impulses[0], float(lam_one[0]) * np.array([1.0, 2.0]) / 5.0,
                               rtol=1e-9)
    # the independent pair in the same batch is eq. (4)'s
    np.testing.assert_allclose(qd_plus[1], out["qd_plus"][0], rtol=0, atol=1e-12 * scale)


def test_gradient_through_dependent_rows_is_finite(panda):
    """jax.grad of the post-impact kinetic energy through the rank-3 four-corner impact."""
    _, q, qd_minus, J4, _ = _plate_flat_state(panda, 0)
    robot = jm.load_robot("panda")

    def energy(qd):
        qd_plus, _ = jm.impact_map(robot, jnp.asarray(q), qd, jnp.asarray(J4))
        return jm.kinetic_energy(robot, jnp.asarray(q), qd_plus)

    g = jax.jit(jax.grad(energy))(jnp.asarray(qd_minus))
    assert np.all(np.isfinite(np.asarray(g)))


def test_bad_shapes_raise(planar):
    q = jnp.zeros(3)
    with pytest.raises(ValueError, match=r"J_N has shape \(2, 7\); needs \[n_c, 3\]"):
        jm.impact_map(planar, q, q, jnp.zeros((2, 7)))
    with pytest.raises(ValueError, match=r"qd_minus has shape \(7,\)"):
        jm.impact_map(planar, q, jnp.zeros(7), jnp.zeros((2, 3)))


def test_normal_jacobian_and_gaps(planar):
    """contact_normal_jacobian(beta = phi) is the face-parallel J_N; both corner gaps agree."""
    q = jnp.asarray([0.3, -2.0, 2.2])
    phi = jm.planar_pose(planar, q)[2]
    J_ref, _ = _normal_jacobian(planar, q, 2)
    np.testing.assert_allclose(jm.contact_normal_jacobian(planar, q, phi), J_ref, atol=1e-14)
    corners = jm.corner_positions(planar, q)
    gaps = jm.corner_gaps(planar, q, corners[0] - 0.01 * jm.surface_normal(phi), phi)
    np.testing.assert_allclose(gaps, 0.01, atol=1e-14)


def test_gradient_through_impact_map_is_finite(planar):
    q = jnp.asarray([0.3, -2.0, 2.2])
    qd = jnp.asarray([0.1, -0.4, 0.3])

    def loss(x):
        qd_plus, impulses = jm.impact_map(planar, x, qd, jm.contact_normal_jacobian(planar, x, 0.0))
        return jnp.sum(qd_plus**2) + jnp.sum(impulses)

    grad = jax.jit(jax.grad(loss))(q)
    assert np.all(np.isfinite(grad)) and np.any(grad != 0)
