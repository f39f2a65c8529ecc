"""Independent references (MuJoCo C, Pinocchio) for the rigid-body tests, and tests of ``mjcf``.

The helpers here build, from the same example-robot-data URDF, the MuJoCo model of
``jaxmon._src.model.mjcf`` and a Pinocchio model (locked joints reduced away, the plate appended as an
inertia on ``panda_hand``'s parent joint, frames at the corners and the plate centre), and
evaluate on them what ``jaxmon._src.model.robot`` computes. ``test_robot.py`` and ``test_impact_map.py``
import them.
"""

from __future__ import annotations

import functools
import tomllib

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import jaxmon as jm
from jaxmon._src.model import mjcf
from jaxmon._src.model.robot import MODELS_DIR, panda_urdf_path

#: (robot name, end effector) pairs every rigid-body test runs on.
CASES = [
    ("panda_planar", "flat"),
    ("panda_planar", None),
    ("panda", "flat"),
    ("panda", None),
]
CASE_IDS = [f"{n}-{e or 'none'}" for n, e in CASES]


@functools.cache
def mujoco_model(name: str, end_effector: str | None) -> tuple[mujoco.MjModel, mjcf.MjInfo]:
    """The compiled MuJoCo model of ``jaxmon._src.model.mjcf`` (cached per case)."""
    return mjcf.panda_mjmodel(name, end_effector)


def joint_limits(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper URDF limits [n] of the active joints, as MuJoCo imported them."""
    m, info = mujoco_model(name, None)
    jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in info.joint_names]
    rng = m.jnt_range[jids]
    return rng[:, 0].copy(), rng[:, 1].copy()


def random_states(name: str, rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``k`` configurations strictly inside the joint limits [k, n], and velocities [k, n]."""
    lo, hi = joint_limits(name)
    margin = 0.02 * (hi - lo)
    q = rng.uniform(lo + margin, hi - margin, size=(k, lo.size))
    qd = rng.normal(scale=1.0, size=(k, lo.size))
    return q, qd


def mujoco_terms(name: str, end_effector: str | None, q: np.ndarray, qd: np.ndarray) -> dict:
    """MuJoCo C at one state: M (mj_fullM), qfrc_bias, site Jacobians (mj_jacSite), poses."""
    m, info = mujoco_model(name, end_effector)
    d = mujoco.MjData(m)
    d.qpos[info.qpos_adr] = q
    d.qvel[info.dof_adr] = qd
    mujoco.mj_forward(m, d)
    dof = info.dof_adr
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)

    def jac(site: int) -> tuple[np.ndarray, np.ndarray]:
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, site)
        return jp[:, dof], jr[:, dof]

    corner_J = (
        np.stack([jac(s)[0] for s in info.corner_sites])
        if info.corner_sites.size
        else (np.zeros((0, 3, info.n)))
    )
    ee_p, ee_r = jac(info.ee_site)
    return {
        "M": M[np.ix_(dof, dof)],
        "bias": d.qfrc_bias[dof].copy(),
        "corner_J": corner_J,
        "corner_pos": d.site_xpos[info.corner_sites].copy(),
        "ee_J": np.concatenate([ee_p, ee_r]),
        "ee_pos": d.site_xpos[info.ee_site].copy(),
        "ee_R": d.site_xmat[info.ee_site].reshape(3, 3).copy(),
    }


@functools.cache
def pinocchio_model(name: str, end_effector: str | None) -> pin.Model:
    """Pinocchio model of the same robot: URDF, locked joints reduced, plate appended.

    The plate's inertia is appended to the joint that ``panda_hand`` hangs from, at the hand
    frame's placement; frames ``corner{i}`` and ``ee`` mark the contact corners and the plate
    centre (the flange ``panda_link8`` without plate). ``armature`` is 0; set it per test.
    """
    robot = jm.load_robot(name, end_effector)
    full = pin.buildModelFromUrdf(str(panda_urdf_path()))
    q0 = pin.neutral(full)
    lock = []
    for jname, value in robot.locked_dict.items():
        jid = full.getJointId(jname)
        lock.append(jid)
        q0[full.joints[jid].idx_q] = value
    model = pin.buildReducedModel(full, lock, q0)
    assert tuple(model.names[1:]) == robot.joint_names
    if end_effector == "flat":
        with open(MODELS_DIR / "flat_end_effector.toml", "rb") as f:
            ee = tomllib.load(f)
        fid = model.getFrameId(ee["parent"])
        hand = model.frames[fid]
        inertia = pin.Inertia(ee["mass"], np.array(ee["center"]), np.diag(ee["inertia"]))
        model.appendBodyToJoint(hand.parentJoint, inertia, hand.placement)
        key = "corners_planar" if name == "panda_planar" else "corners_full"
        points = {f"corner{i}": c for i, c in enumerate(ee[key])} | {"ee": ee["center"]}
        for fname, c in points.items():
            placement = hand.placement * pin.SE3(np.eye(3), np.array(c, float))
            model.addFrame(
                pin.Frame(fname, hand.parentJoint, fid, placement, pin.FrameType.OP_FRAME)
            )
    else:
        fid = model.getFrameId("panda_link8")
        fl = model.frames[fid]
        model.addFrame(pin.Frame("ee", fl.parentJoint, fid, fl.placement, pin.FrameType.OP_FRAME))
    return model


def pinocchio_terms(name: str, end_effector: str | None, q: np.ndarray, qd: np.ndarray) -> dict:
    """Pinocchio at one state: crba, computeCoriolisMatrix, computeGeneralizedGravity, Jacobians."""
    model = pinocchio_model(name, end_effector)
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    C = pin.computeCoriolisMatrix(model, data, q, qd).copy()
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    n_c = sum(1 for f in model.frames if f.name.startswith("corner"))

    def jac(fname: str) -> np.ndarray:
        return pin.getFrameJacobian(
            model, data, model.getFrameId(fname), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        ).copy()

    corner_J = (
        np.stack([jac(f"corner{i}")[:3] for i in range(n_c)]) if n_c else np.zeros((0, 3, q.size))
    )
    return {"M": M, "C": C, "g": g, "corner_J": corner_J, "ee_J": jac("ee")}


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
