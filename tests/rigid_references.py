"""Independent references (MuJoCo C, Pinocchio) for the rigid-body tests, and tests of ``mjcf``.

The helpers here build, from the same example-robot-data URDF, the MuJoCo model of
``jaxmon._src.model.mjcf`` and a Pinocchio model (locked joints reduced away, the plate appended as
an inertia on ``panda_hand``'s parent joint, frames at the corners and the plate centre), and
evaluate on them what ``jaxmon._src.model.robot`` computes. ``model/model/test_robot.py``,
``model/model/test_impact_map.py`` and ``model/test_mjcf.py`` import them.
"""

from __future__ import annotations

import functools
import tomllib

import mujoco
import numpy as np
import pinocchio as pin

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


