"""MuJoCo models of the Panda, generated from the same example-robot-data URDF as ``robot.py``.

MuJoCo's URDF importer needs a few changes to the shipped ``panda.urdf`` before it loads, and a
few compiler options so that the inertias come out *exactly* as in the URDF (which is what the
cross-checks against jaxmon's own model rely on):

- ``package://example-robot-data/...`` mesh paths are rewritten to absolute paths of the installed
  package, and the ``<visual>`` elements (Collada ``.dae`` meshes, which MuJoCo cannot read) are
  dropped; the collision STLs stay as geoms (they carry no mass, see below).
- A ``<mujoco><compiler .../></mujoco>`` block sets
  ``fusestatic="false"`` (keep the URDF's fixed-joint bodies, e.g. ``panda_hand``, so the plate
  and frames can be attached to them by name; fusing would be exact too, but loses the names),
  ``inertiafromgeom="false"`` (never infer inertia from the collision meshes),
  ``balanceinertia="false"`` (never alter an inertia), ``discardvisual="false"``,
  ``strippath="false"`` (keep the absolute mesh paths) and ``angle="radian"``.
  MuJoCo still re-expresses every inertia in its principal axes (``body_quat``/``body_inertia``),
  which is exact up to round-off.
- Locked joints (see ``robot.load_robot``) become ``fixed`` joints whose origin includes the
  locked motion, so the MuJoCo model has exactly the active joints as dofs, in q order. The
  finger joints' ``<mimic>`` (an equality constraint in MuJoCo) goes with them.
- The URDF's joint damping (0.003) is set to 0: jaxmon's rigid model has no joint friction
  (damping lives in the flexible-joint model, eq. 1); it does not affect ``qfrc_bias``.
- ``end_effector="flat"`` appends the plate of ``models/flat_end_effector.toml`` as a body
  ``plate`` on ``panda_hand`` with its given mass and inertia (a box geom of its size, massless for
  the compiler), sites ``corner0..`` at the contact corners and a site ``ee`` at its centre.
  Without a plate, site ``ee`` sits at the flange (``panda_link8``), as ``robot.ee_pose``.

The model is built in stages on an ``mujoco.MjSpec`` (``panda_spec``), then compiled
(``compile_spec``). Later scenes (issue 7: a rotor body per flexible joint, a tiltable impact
platform) are further stages that edit the spec before compiling; ``MjInfo`` records the
addresses that the comparisons need, so they keep working when dofs are added.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Mapping

import mujoco
import numpy as np

from jaxmon.robot import END_EFFECTORS, MODELS_DIR, PLANAR_Q7, ROBOT_NAMES, panda_urdf_path

#: Compiler options that keep the URDF's inertial parameters unchanged (see module docstring).
COMPILER_OPTIONS = {
    "angle": "radian",
    "fusestatic": "false",
    "inertiafromgeom": "false",
    "balanceinertia": "false",
    "discardvisual": "false",
    "strippath": "false",
}

_PACKAGE_PREFIX = "package://example-robot-data/"


@dataclasses.dataclass(frozen=True)
class MjInfo:
    """Where jaxmon's quantities live in a compiled ``mujoco.MjModel``.

    Attributes:
        name: robot name ("panda" or "panda_planar").
        end_effector: "flat" or None.
        joint_names: active joint names, in jaxmon's q order (tuple of n).
        locked: URDF joint name -> locked value (converted to fixed joints).
        qpos_adr: [n] ``qpos`` address of each active joint.
        dof_adr: [n] ``qvel`` / dof address of each active joint.
        corner_sites: [n_c] site ids of the plate's contact corners (empty without plate).
        ee_site: site id of the plate centre (flange without plate).
        plate_body: body id of the plate (-1 without plate).
    """

    name: str
    end_effector: str | None
    joint_names: tuple[str, ...]
    locked: Mapping[str, float]
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    corner_sites: np.ndarray
    ee_site: int
    plate_body: int

    @property
    def n(self) -> int:
        """Number of active joints."""
        return len(self.joint_names)


def active_and_locked(name: str) -> tuple[tuple[str, ...], dict[str, float]]:
    """Active joint names and locked joint values of robot ``name``, as ``robot.load_robot``."""
    if name not in ROBOT_NAMES:
        raise ValueError(f"unknown robot {name!r}; allowed: {', '.join(ROBOT_NAMES)}")
    movable = [
        j.get("name")
        for j in ET.parse(panda_urdf_path()).getroot().findall("joint")
        if j.get("type") != "fixed"
    ]
    if name == "panda":
        active, values = tuple(f"panda_joint{i}" for i in range(1, 8)), {}
    else:
        active, values = (
            ("panda_joint2", "panda_joint4", "panda_joint6"),
            {"panda_joint7": PLANAR_Q7},
        )
    return active, {j: values.get(j, 0.0) for j in movable if j not in active}


def _rpy_from_matrix(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) of a rotation matrix."""
    p = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    r = np.arctan2(R[2, 1], R[2, 2])
    y = np.arctan2(R[1, 0], R[0, 0])
    return np.array([r, p, y])


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _fix_joint(joint: ET.Element, value: float) -> None:
    """Turn a movable URDF joint into a fixed one at ``value``, folding the motion into its origin."""
    origin = joint.find("origin")
    if origin is None:
        origin = ET.SubElement(joint, "origin")
    xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
    R = _rpy_matrix(np.array([float(v) for v in origin.get("rpy", "0 0 0").split()]))
    ax_el = joint.find("axis")
    axis = np.array(
        [float(v) for v in (ax_el.get("xyz") if ax_el is not None else "1 0 0").split()]
    )
    if value != 0.0:
        if joint.get("type") in ("revolute", "continuous"):
            R = R @ _axis_angle(axis, value)
        elif joint.get("type") == "prismatic":
            xyz = xyz + R @ (axis / np.linalg.norm(axis) * value)
        else:  # pragma: no cover
            raise ValueError(
                f"cannot lock joint {joint.get('name')!r} of type {joint.get('type')!r}"
            )
    origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
    origin.set("rpy", " ".join(repr(float(v)) for v in _rpy_from_matrix(R)))
    joint.set("type", "fixed")
    for tag in ("axis", "limit", "mimic", "dynamics", "safety_controller", "calibration"):
        for el in joint.findall(tag):
            joint.remove(el)


def urdf_for_mujoco(locked: Mapping[str, float] | None = None, meshes: bool = True) -> str:
    """example-robot-data's ``panda.urdf``, rewritten so MuJoCo's URDF importer loads it.

    Args:
        locked: URDF joint name -> value; these joints become fixed at that value. None or {}
            keeps every joint movable (the fingers' mimic then becomes a MuJoCo equality).
        meshes: keep the collision geometry (STL meshes, the fingers' boxes); False drops it
            (faster ``mjx.put_model``; no effect on the dynamics, the geoms carry no mass).

    Returns:
        The URDF text: absolute mesh paths, no visual meshes, the compiler options of
        ``COMPILER_OPTIONS`` in a ``<mujoco>`` block.
    """
    path = panda_urdf_path()
    root = ET.parse(path).getroot()
    share = path.parents[3]  # .../share/example-robot-data/robots/panda_description/urdf
    for link in root.findall("link"):
        for el in link.findall("visual") + ([] if meshes else link.findall("collision")):
            link.remove(el)
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename", "")
        if fn.startswith(_PACKAGE_PREFIX):
            mesh.set("filename", str(share / fn[len(_PACKAGE_PREFIX) :]))
    joints = {j.get("name"): j for j in root.findall("joint")}
    for jname, value in (locked or {}).items():
        if jname not in joints or joints[jname].get("type") == "fixed":
            movable = [k for k, j in joints.items() if j.get("type") != "fixed"]
            raise ValueError(f"cannot lock {jname!r}; movable joints: {', '.join(movable)}")
        _fix_joint(joints[jname], float(value))
    ext = ET.Element("mujoco")
    ET.SubElement(ext, "compiler", COMPILER_OPTIONS)
    root.insert(0, ext)
    text = ET.tostring(root, encoding="unicode")
    return re.sub(r"xmlns:xacro=\"[^\"]*\"", "", text)


def _read_toml(name: str) -> dict:
    with open(MODELS_DIR / name, "rb") as f:
        return tomllib.load(f)


def add_plate(spec: mujoco.MjSpec, name: str) -> None:
    """Stage: append the flat end-effector plate (body ``plate``, corner sites, site ``ee``)."""
    ee = _read_toml("flat_end_effector.toml")
    parent = spec.body(ee["parent"])
    center = np.asarray(ee["center"], float)
    plate = parent.add_body(name="plate", pos=center)
    plate.explicitinertial = True
    plate.mass = float(ee["mass"])
    plate.ipos = np.zeros(3)
    plate.iquat = np.array([1.0, 0.0, 0.0, 0.0])
    plate.inertia = np.asarray(ee["inertia"], float)
    plate.add_geom(
        name="plate",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=0.5 * np.asarray(ee["size"], float),
        mass=0.0,
        density=0.0,
    )
    key = "corners_planar" if name == "panda_planar" else "corners_full"
    for i, c in enumerate(np.asarray(ee[key], float)):
        plate.add_site(name=f"corner{i}", pos=c - center, size=[0.005, 0, 0])
    plate.add_site(name="ee", pos=[0.0, 0.0, 0.0], size=[0.005, 0, 0])


def panda_spec(
    name: str = "panda_planar", end_effector: str | None = "flat", meshes: bool = True
) -> mujoco.MjSpec:
    """An editable MuJoCo spec of robot ``name`` (locked joints fixed), before compilation.

    Args:
        name: "panda" or "panda_planar" (joints as ``robot.load_robot``).
        end_effector: "flat" (the plate, see ``add_plate``) or None (exactly the URDF's links).
        meshes: keep the links' collision geometry (see ``urdf_for_mujoco``).
    """
    _, locked = active_and_locked(name)
    if end_effector not in END_EFFECTORS:
        raise ValueError(f"unknown end_effector {end_effector!r}; allowed: 'flat' or None")
    spec = mujoco.MjSpec.from_string(urdf_for_mujoco(locked, meshes))
    for joint in spec.joints:
        joint.damping = np.zeros_like(joint.damping)
        joint.frictionloss = 0.0
        joint.armature = 0.0
    if end_effector == "flat":
        add_plate(spec, name)
    else:
        spec.body("panda_link8").add_site(name="ee", pos=[0.0, 0.0, 0.0], size=[0.005, 0, 0])
    return spec


def compile_spec(
    spec: mujoco.MjSpec, name: str, end_effector: str | None
) -> tuple[mujoco.MjModel, MjInfo]:
    """Compile a spec from ``panda_spec`` (plus any later stages) and locate jaxmon's quantities."""
    model = spec.compile()
    active, locked = active_and_locked(name)
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in active]
    if min(jids) < 0:  # pragma: no cover
        raise ValueError(f"joints {active} not all in the MuJoCo model")
    n_c = sum(1 for i in range(model.nsite) if model.site(i).name.startswith("corner"))
    info = MjInfo(
        name=name,
        end_effector=end_effector,
        joint_names=active,
        locked=dict(locked),
        qpos_adr=np.array([model.jnt_qposadr[j] for j in jids]),
        dof_adr=np.array([model.jnt_dofadr[j] for j in jids]),
        corner_sites=np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"corner{i}") for i in range(n_c)],
            dtype=int,
        ),
        ee_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee"),
        plate_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "plate"),
    )
    return model, info


def panda_mjmodel(
    name: str = "panda_planar", end_effector: str | None = "flat", meshes: bool = True
) -> tuple[mujoco.MjModel, MjInfo]:
    """A compiled MuJoCo model of robot ``name`` with the same inertias as ``robot.load_robot``.

    Args:
        name: "panda" (7 dofs) or "panda_planar" (3 dofs: joints 2, 4, 6).
        end_effector: "flat" adds the plate; None keeps exactly the URDF's inertias.
        meshes: keep the links' collision geometry (see ``urdf_for_mujoco``).

    Returns:
        (model, info): ``info.qpos_adr`` / ``info.dof_adr`` map jaxmon's q order to MuJoCo's.
    """
    return compile_spec(panda_spec(name, end_effector, meshes), name, end_effector)


__all__ = [
    "COMPILER_OPTIONS",
    "MjInfo",
    "active_and_locked",
    "add_plate",
    "compile_spec",
    "panda_mjmodel",
    "panda_spec",
    "urdf_for_mujoco",
]
