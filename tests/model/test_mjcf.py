"""``jaxmon._src.model.mjcf``: the MuJoCo scene built from the same URDF (structure, compiler
options, locked joints, bad names, MJX)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from rigid_references import CASE_IDS, CASES, mujoco_model, random_states

import jaxmon as jm
from jaxmon._src.model import mjcf

# ------------------------------------------------------------------------------------------
# Tests of jaxmon._src.model.mjcf itself
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "end_effector"), CASES, ids=CASE_IDS)
def test_mjcf_model_structure(name, end_effector):
    m, info = mujoco_model(name, end_effector)
    robot = jm.load_robot(name, end_effector)
    assert m.nq == m.nv == robot.n == info.n
    assert info.joint_names == robot.joint_names
    assert m.neq == 0  # the fingers (and their mimic) are fixed
    assert info.corner_sites.size == robot.n_c
    assert (info.plate_body >= 0) == (end_effector == "flat")
    # Mass that moves: the URDF's links (+ plate) behind the first active joint, none from geoms.
    moving = m.body_weldid > 0
    np.testing.assert_allclose(m.body_mass[moving].sum(), robot.mass.sum(), rtol=1e-14)
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0)


def test_mjcf_compiler_options_kept_inertia():
    m, _ = mujoco_model("panda", None)
    link1 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "panda_link1")
    assert m.body_mass[link1] == 4.970684
    # Principal moments of the URDF inertia (MuJoCo stores the diagonalised tensor).
    I = np.array(
        [
            [0.70337, -0.000139, 0.006772],
            [-0.000139, 0.70661, 0.019169],
            [0.006772, 0.019169, 0.009117],
        ]
    )
    np.testing.assert_allclose(np.sort(m.body_inertia[link1]), np.linalg.eigvalsh(I), rtol=1e-13)
    hand = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "panda_hand")
    assert hand >= 0  # fusestatic="false" keeps fixed-joint bodies by name


def test_mjcf_locked_as_fixed_equals_locked_dofs(rng):
    """Fixing locked joints in the URDF == keeping them as dofs, taking the active sub-block."""
    name = "panda_planar"
    m_fix, info = mujoco_model(name, "flat")
    spec = mujoco.MjSpec.from_string(mjcf.urdf_for_mujoco(None))
    for j in spec.joints:
        j.damping = np.zeros_like(j.damping)
    mjcf.add_plate(spec, name)
    m_all = spec.compile()
    q, qd = random_states(name, rng, 1)
    d_fix, d_all = mujoco.MjData(m_fix), mujoco.MjData(m_all)
    d_fix.qpos[info.qpos_adr], d_fix.qvel[info.dof_adr] = q[0], qd[0]
    adr = {}
    for jname in info.joint_names + tuple(info.locked):
        jid = mujoco.mj_name2id(m_all, mujoco.mjtObj.mjOBJ_JOINT, jname)
        adr[jname] = (m_all.jnt_qposadr[jid], m_all.jnt_dofadr[jid])
    for jname, v in info.locked.items():
        d_all.qpos[adr[jname][0]] = v
    act_q = [adr[j][0] for j in info.joint_names]
    act_v = [adr[j][1] for j in info.joint_names]
    d_all.qpos[act_q], d_all.qvel[act_v] = q[0], qd[0]
    for m, d in ((m_fix, d_fix), (m_all, d_all)):
        mujoco.mj_forward(m, d)
    M_fix, M_all = np.zeros((m_fix.nv,) * 2), np.zeros((m_all.nv,) * 2)
    mujoco.mj_fullM(m_fix, d_fix, M_fix)
    mujoco.mj_fullM(m_all, d_all, M_all)
    np.testing.assert_allclose(M_all[np.ix_(act_v, act_v)], M_fix, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(d_all.qfrc_bias[act_v], d_fix.qfrc_bias, rtol=1e-12, atol=1e-12)


def test_mjcf_bad_names():
    with pytest.raises(ValueError, match="panda, panda_planar"):
        mjcf.panda_mjmodel("ur5")
    with pytest.raises(ValueError, match="'flat' or None"):
        mjcf.panda_mjmodel("panda", "round")
    with pytest.raises(ValueError, match="movable joints"):
        mjcf.urdf_for_mujoco({"panda_joint8": 0.0})


def test_mjx_accepts_model():
    from mujoco import mjx

    m, _ = mjcf.panda_mjmodel("panda_planar", "flat", meshes=False)
    assert m.ngeom == 1  # the plate only
    mx = mjx.put_model(m)
    assert mx.nv == 3
