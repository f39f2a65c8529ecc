"""jaxmon._src.model.robot against MuJoCo C and Pinocchio, and its structural properties (float64).

Compile time dominates here (robot.py unrolls the chain; XLA on this CPU takes seconds per
graph), so all quantities come from ONE jitted, vmapped function per model and dtype: the
no-plate robot differs from the plate robot only in array values, and is evaluated through the
same compiled function (see ``_as_plate_structure``). The tests' compiled code uses XLA's
backend optimisation level 0: it halves compile time and does not change float results beyond
round-off.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from rigid_references import (
    CASE_IDS,
    CASES,
    mujoco_terms,
    pinocchio_terms,
    random_states,
)

import jaxmon as jm

#: Relative tolerance against the references (MuJoCo C, Pinocchio: float64 round-off).
RTOL = 1e-9
#: float32 against float64: max abs error relative to the largest entry of each quantity.
RTOL_F32 = 2e-6
N_STATES = 4
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def _rel(a, b) -> float:
    """max |a - b| / max |b| (b the reference)."""
    a, b = np.asarray(a), np.asarray(b)
    scale = max(float(np.abs(b).max(initial=0.0)), 1e-300)
    return float(np.abs(a - b).max(initial=0.0)) / scale


def _one(robot, q, qd):
    # M and dM/dt along qd in one forward-mode pass (dM/dt for the skew-symmetry property).
    M, Mdot = jax.jvp(lambda x: jm.mass_matrix(robot, x), (q,), (qd,))
    C = jm.coriolis_matrix(robot, q, qd)
    g = jm.gravity(robot, q)
    pos, R = jm.ee_pose(robot, q)
    return {
        "M": M,
        "Mdot": Mdot,
        "C": C,
        "g": g,
        "Cqd_g": C @ qd + g,
        "bias": jm.bias_forces(robot, q, qd),
        "corner_J": jm.corner_jacobians(robot, q),
        "corner_pos": jm.corner_positions(robot, q),
        "ee_J": jm.ee_jacobian(robot, q),
        "ee_pos": pos,
        "ee_R": R,
        "CTqd": jm.coriolis_transpose_qd(robot, q, qd),
        # inverse dynamics at qdd = qd (any vector will do): M qdd + C qd + g.
        "tau": jm.inverse_dynamics(robot, q, qd, qd),
    }


def _one_f32(robot, q, qd):
    """The float32 check's subset (smaller graph: float32 is compiled separately)."""
    return {
        "M": jm.mass_matrix(robot, q),
        "g": jm.gravity(robot, q),
        "bias": jm.bias_forces(robot, q, qd),
        "corner_J": jm.corner_jacobians(robot, q),
        "ee_J": jm.ee_jacobian(robot, q),
    }


_terms = jax.jit(jax.vmap(_one, in_axes=(None, 0, 0)), compiler_options=FAST_COMPILE)
_terms_f32 = jax.jit(jax.vmap(_one_f32, in_axes=(None, 0, 0)), compiler_options=FAST_COMPILE)


def _as_plate_structure(robot):
    """``robot`` with the plate robot's static fields and corner count (values unchanged).

    Only the corner outputs of such a stand-in are meaningless (dummy corners, dropped below);
    everything else depends on the arrays, which are the no-plate robot's own.
    """
    flat = jm.load_robot(robot.name, "flat")
    if robot.end_effector == "flat":
        return robot
    return robot.replace(end_effector="flat", corners=jnp.zeros_like(flat.corners))


@functools.cache
def _case(name: str, end_effector: str | None, dtype=jnp.float64):
    """Robot, batch of states and jaxmon's terms for one case (computed once per session)."""
    robot = jm.load_robot(name, end_effector)
    q, qd = random_states(name, np.random.default_rng(2024), N_STATES)
    f = _terms
    if dtype != jnp.float64:
        robot, f = robot.astype(dtype), _terms_f32
    out = f(_as_plate_structure(robot), jnp.asarray(q, dtype), jnp.asarray(qd, dtype))
    out = jax.tree_util.tree_map(np.asarray, out)
    if end_effector is None:
        out["corner_J"] = np.zeros((N_STATES, 0, 3, robot.n))
        out["corner_pos"] = np.zeros((N_STATES, 0, 3))
    return robot, q, qd, out


case_params = pytest.mark.parametrize(("name", "end_effector"), CASES, ids=CASE_IDS)


# ------------------------------------------------------------------------------------------
# Against the references
# ------------------------------------------------------------------------------------------


@case_params
def test_against_mujoco(name, end_effector):
    robot, q, qd, ours = _case(name, end_effector)
    for k in range(N_STATES):
        ref = mujoco_terms(name, end_effector, q[k], qd[k])
        assert _rel(ours["M"][k], ref["M"]) <= RTOL
        assert _rel(ours["bias"][k], ref["bias"]) <= RTOL  # Newton-Euler C qd + g
        assert _rel(ours["Cqd_g"][k], ref["bias"]) <= RTOL  # Christoffel C, times qd, + g
        assert _rel(ours["ee_J"][k], ref["ee_J"]) <= RTOL
        assert _rel(ours["ee_pos"][k], ref["ee_pos"]) <= RTOL
        assert _rel(ours["ee_R"][k], ref["ee_R"]) <= RTOL
        assert ours["corner_J"][k].shape == (robot.n_c, 3, robot.n)
        if robot.n_c:
            assert _rel(ours["corner_J"][k], ref["corner_J"]) <= RTOL
            assert _rel(ours["corner_pos"][k], ref["corner_pos"]) <= RTOL


@case_params
def test_against_pinocchio(name, end_effector):
    robot, q, qd, ours = _case(name, end_effector)
    for k in range(N_STATES):
        ref = pinocchio_terms(name, end_effector, q[k], qd[k])
        assert _rel(ours["M"][k], ref["M"]) <= RTOL
        # Pinocchio's C (Echeandia-Wensing factorisation) equals the Christoffel one here.
        assert _rel(ours["C"][k], ref["C"]) <= RTOL
        assert _rel(ours["g"][k], ref["g"]) <= RTOL
        assert _rel(ours["ee_J"][k], ref["ee_J"]) <= RTOL
        if robot.n_c:
            assert _rel(ours["corner_J"][k], ref["corner_J"]) <= RTOL


# ------------------------------------------------------------------------------------------
# Properties
# ------------------------------------------------------------------------------------------


@case_params
def test_mass_matrix_symmetric_positive_definite(name, end_effector):
    _, _, _, ours = _case(name, end_effector)
    for M in ours["M"]:
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14 * np.abs(M).max())
        assert np.linalg.eigvalsh(M)[0] > 0


@case_params
def test_mdot_minus_2c_skew(name, end_effector):
    _, _, qd, ours = _case(name, end_effector)
    for k in range(N_STATES):
        N = ours["Mdot"][k] - 2 * ours["C"][k]
        scale = np.abs(ours["Mdot"][k]).max() + np.abs(ours["C"][k]).max()
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-12 * scale)
        # The observer's term C^T qd (eq. 6), computed by its own route.
        np.testing.assert_allclose(ours["CTqd"][k], ours["C"][k].T @ qd[k], rtol=1e-10, atol=1e-12)


@case_params
def test_inverse_dynamics_is_m_qdd_plus_bias(name, end_effector):
    _, _, qd, ours = _case(name, end_effector)
    expect = np.einsum("kij,kj->ki", ours["M"], qd) + ours["bias"]
    np.testing.assert_allclose(ours["tau"], expect, rtol=1e-12, atol=1e-12)


def test_planar_model_stays_in_plane(planar, rng):
    """Corners and plate of the planar model stay in the base x-z plane for ANY q."""

    @jax.jit
    @jax.vmap
    def kin(x):
        pos, R = jm.ee_pose(planar, x)
        return (
            jm.corner_positions(planar, x),
            pos,
            R,
            jm.ee_jacobian(planar, x),
            jm.planar_pose(planar, x),
        )

    q = jnp.asarray(rng.uniform(-np.pi, np.pi, size=(16, planar.n)))
    corners, pos, R, J, pose = kin(q)
    assert planar.planar and planar.n_c == 2
    np.testing.assert_allclose(corners[..., 1], 0.0, atol=1e-14)
    np.testing.assert_allclose(pos[:, 1], 0.0, atol=1e-14)
    # The plate's y axis stays the base y axis: its x and z axes lie in the plane.
    np.testing.assert_allclose(np.abs(R[:, 1, 1]), 1.0, atol=1e-14)
    # No velocity out of the plane, angular velocity about y only.
    np.testing.assert_allclose(J[:, [1, 3, 5], :], 0.0, atol=1e-14)
    # planar_pose: phi is the plate x axis angle in x-z.
    np.testing.assert_allclose(np.cos(pose[:, 2]), R[:, 0, 0], atol=1e-12)
    np.testing.assert_allclose(np.sin(pose[:, 2]), R[:, 2, 0], atol=1e-12)


# ------------------------------------------------------------------------------------------
# Transformations: jit, vmap, grad, float32
# ------------------------------------------------------------------------------------------


def test_jit_does_not_retrace_and_vmap_matches_loop(planar, rng):
    traces = []

    @jax.jit
    def f(q):
        traces.append(1)
        return jm.mass_matrix(planar, q)

    q = rng.uniform(-1, 1, size=(3, planar.n))
    loop = [np.asarray(f(jnp.asarray(x))) for x in q]
    assert len(traces) == 1
    batched = jax.jit(jax.vmap(lambda x: jm.mass_matrix(planar, x)))(jnp.asarray(q))
    np.testing.assert_allclose(batched, np.stack(loop), rtol=1e-14, atol=1e-15)


def test_grad_matches_finite_differences(planar, rng):
    q = jnp.asarray(rng.uniform(-1, 1, size=planar.n))
    qd = jnp.asarray(rng.normal(size=planar.n))

    def energy(x):
        return 0.5 * qd @ jm.mass_matrix(planar, x) @ qd + jm.gravity(planar, x) @ x

    grad = jax.jit(jax.grad(energy))(q)
    eps = 1e-6
    steps = eps * jnp.eye(planar.n)
    e = jax.jit(jax.vmap(energy))(jnp.concatenate([q + steps, q - steps]))
    fd = (e[: planar.n] - e[planar.n :]) / (2 * eps)
    np.testing.assert_allclose(grad, fd, rtol=1e-7, atol=1e-8)
    # Reverse mode through the kinematics: d(sum of corner heights)/dq = sum of Jacobian rows.
    gr = jax.jit(jax.grad(lambda x: jnp.sum(jm.corner_positions(planar, x)[:, 2])))(q)
    np.testing.assert_allclose(gr, jm.corner_jacobians(planar, q)[:, 2, :].sum(0), rtol=1e-12)


@pytest.mark.parametrize("name", ["panda_planar", "panda"])
def test_float32_close_to_float64(name):
    _, _, _, f64 = _case(name, "flat")
    robot32, _, _, f32 = _case(name, "flat", jnp.float32)
    assert robot32.mass.dtype == jnp.float32
    for key in ("M", "g", "bias", "corner_J", "ee_J"):
        assert f32[key].dtype == np.float32, key
        assert _rel(f32[key], f64[key]) <= RTOL_F32, (key, _rel(f32[key], f64[key]))


# ------------------------------------------------------------------------------------------
# Errors
# ------------------------------------------------------------------------------------------


def test_bad_names_raise():
    with pytest.raises(ValueError, match="allowed: panda, panda_planar"):
        jm.load_robot("ur5")
    with pytest.raises(ValueError, match="allowed: 'flat' or None"):
        jm.load_robot("panda", end_effector="round")


def test_bad_shapes_raise(planar):
    q = jnp.zeros(planar.n)
    with pytest.raises(ValueError, match=r"q has shape \(7,\).*needs shape \(3,\)"):
        jm.mass_matrix(planar, jnp.zeros(7))
    with pytest.raises(ValueError, match=r"needs shape \(3,\).*jax.vmap"):
        jm.gravity(planar, jnp.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"qd has shape \(4,\)"):
        jm.coriolis_matrix(planar, q, jnp.zeros(4))
    with pytest.raises(ValueError, match=r"qdd has shape"):
        jm.inverse_dynamics(planar, q, q, jnp.zeros(2))
    with pytest.raises(ValueError, match=r"q has shape \(\)"):
        jm.corner_jacobians(planar, 0.0)
