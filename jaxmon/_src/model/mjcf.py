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
(``compile_spec``). The contact scenes (a rotor body per flexible joint, a tiltable impact
platform) are further stages that edit the spec before compiling; ``MjInfo`` records the
addresses that the comparisons need, so they keep working when dofs are added.
"""

from __future__ import annotations

import dataclasses
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping

import mujoco
import numpy as np

from jaxmon import models
from jaxmon._src.model.robot import (
    END_EFFECTORS,
    PLANAR_Q7,
    ROBOT_NAMES,
    axis_angle,
    panda_urdf_path,
    rpy_matrix,
)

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


def _fix_joint(joint: ET.Element, value: float) -> None:
    """Turn a movable URDF joint into a fixed one at ``value``, folding the motion into its
    origin."""
    origin = joint.find("origin")
    if origin is None:
        origin = ET.SubElement(joint, "origin")
    xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
    R = rpy_matrix(np.array([float(v) for v in origin.get("rpy", "0 0 0").split()]))
    ax_el = joint.find("axis")
    axis = np.array(
        [float(v) for v in (ax_el.get("xyz") if ax_el is not None else "1 0 0").split()]
    )
    if value != 0.0:
        if joint.get("type") in ("revolute", "continuous"):
            R = R @ axis_angle(axis, value)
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
    return models.read_toml(name)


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


# --------------------------------------------------------------------------------------------
# The planar Panda contact scene (flexible or rigid joints, tiltable impact platform)
# --------------------------------------------------------------------------------------------

#: scene variants: "flexible" (RFJ, eq. 1: a rotor per joint) and "rigid" (M + B / (1 + k_T))
SCENE_KINDS = ("flexible", "rigid")
#: the scene files in models/, written by ``write_scene_files``
#: (``python -m jaxmon._src.model.mjcf``)
SCENE_FILES = {
    "flexible": models.path("panda_planar_flexible_scene.xml"),
    "rigid": models.path("panda_planar_scene.xml"),
}
#: plant step of the closed loop (models/closed_loop.toml: dt / substeps)
PLANT_DT = 1e-4
#: mass [kg] and inertia [kg m^2] of the rotor bodies (MuJoCo needs > 1e-15; 1e-12 of B)
ROTOR_MASS = 1e-12
#: plate-platform contact: soft constraint in MuJoCo's direct form (-stiffness, -damping):
#: damping 5000 1/s removes the approach velocity in ~2 plant steps, stiffness 1e4 1/s^2 only
#: slowly pushes the ~0.1 mm penetration out, so the contact is (nearly) inelastic as eq. (4).
#: The default (0.02, 1) and even (5e-4, 1) rebound at 15-25 % of the impact speed.
CONTACT_SOLREF = (-1e4, -5000.0)
CONTACT_SOLIMP = (0.99, 0.99, 0.001, 0.5, 2.0)


@dataclasses.dataclass(frozen=True)
class SceneInfo:
    """Where jaxmon's quantities live in a compiled contact scene.

    Attributes:
        kind: "flexible" or "rigid".
        joint_names: the link joints (panda_joint2, 4, 6; "panda": 1 .. 7), jaxmon's q order.
        q_qpos, q_dof: [n] qpos / dof address of each link joint. Rigid: q itself. Flexible:
            the spring deflection phi = q - theta (the link body hangs from its rotor body).
        theta_qpos, theta_dof: [n] qpos / dof address of each rotor joint (flexible), else empty.
        actuators: [n] motor ids (torque on the link joint, rigid; on the rotor, flexible).
        corner_sites: [n_c] site ids of the plate's contact corners (jaxmon's corner order).
        plate_geom, platform_geom: geom ids; platform_mocap: mocap index of the platform.
    """

    kind: str
    joint_names: tuple[str, ...]
    q_qpos: np.ndarray
    q_dof: np.ndarray
    theta_qpos: np.ndarray
    theta_dof: np.ndarray
    actuators: np.ndarray
    corner_sites: np.ndarray
    plate_geom: int
    platform_geom: int
    platform_mocap: int

    @property
    def flexible(self) -> bool:
        """True for the RFJ scene."""
        return self.kind == "flexible"

    def get(self, data: mujoco.MjData) -> tuple[np.ndarray, ...]:
        """(q, qd) (rigid) or (q, qd, theta, theta_d) (flexible) in jaxmon's coordinates."""
        phi, phid = data.qpos[self.q_qpos], data.qvel[self.q_dof]
        if not self.flexible:
            return phi.copy(), phid.copy()
        th, thd = data.qpos[self.theta_qpos], data.qvel[self.theta_dof]
        return th + phi, thd + phid, th.copy(), thd.copy()

    def set(self, data: mujoco.MjData, q, qd, theta=None, theta_d=None) -> None:
        """Set the state from jaxmon's coordinates (theta, theta_d needed for the flexible
        scene)."""
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        if self.flexible:
            theta, theta_d = np.asarray(theta, float), np.asarray(theta_d, float)
            data.qpos[self.theta_qpos], data.qvel[self.theta_dof] = theta, theta_d
            q, qd = q - theta, qd - theta_d
        data.qpos[self.q_qpos], data.qvel[self.q_dof] = q, qd


def _fmt(x) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(x))


def _joint_params(name: str) -> dict[str, float]:
    return _read_toml("panda_flexible.toml")["joints"][name]


def scene_xml(kind: str = "rigid", k_T: float | None = None, robot: str = "panda_planar") -> str:
    """MJCF text of the Panda contact scene, generated from the URDF model.

    Every number is written at full precision from the compiled ``panda_mjmodel(robot,
    meshes=False)`` (``MjSpec.to_xml`` writes 6 digits), so the inertias are those of the URDF
    to round-off (MuJoCo's principal axes). The scene adds:

    - ``kind="flexible"``: a (nearly: ``ROTOR_MASS``) massless rotor body per link joint, placed
      where the link body was, with a hinge ``rotor_jointX`` of the same axis and ``armature = B``;
      the link body hangs from it by the original hinge, now a spring of ``stiffness = K``,
      ``damping = D`` (its angle is phi = q - theta, so its spring torque is K (theta - q) = tau_J
      and the armature is exactly the motor's 1/2 B thd^2 of eq. (1)). Motors act on the rotor
      joints.
    - ``kind="rigid"``: link joints with ``armature = B / (1 + k_T)`` (M_r of the planned impact
      map under the joint torque controller); motors act on the link joints.
    - the plate as a box geom (frictionless, ``condim=1``, ``CONTACT_SOLREF`` / ``_SOLIMP``),
      sites ``corner0``, ``corner1`` (``panda``: to ``corner3``; jaxmon's contact corners) and
      ``ee``;
    - a mocap body ``platform`` with a plane geom: set its pose per scenario (``set_platform``);
      only the plate and the platform collide.
    - options: step 1e-4 s, Euler (semi-implicit, as ``rfj.step``) with ``eulerdamp`` disabled
      (joint damping explicit, as jaxmon), Newton solver, no joint limits (jaxmon has none).

    Args:
        kind: "flexible" or "rigid".
        k_T: joint torque controller gain for the rigid armature; default from closed_loop.toml.
        robot: "panda_planar" (joints 2, 4, 6; the scene files of ``SCENE_FILES``) or "panda"
            (all 7 joints, the four-corner plate).
    """
    if kind not in SCENE_KINDS:
        raise ValueError(f"unknown scene kind {kind!r}; allowed: {', '.join(SCENE_KINDS)}")
    if k_T is None:
        k_T = float(_read_toml("closed_loop.toml")["control"]["k_T"])
    m, info = panda_mjmodel(robot, "flat", meshes=False)
    root = ET.Element("mujoco", model=f"{robot}_{kind}_scene")
    ET.SubElement(
        root,
        "compiler",
        angle="radian",
        inertiafromgeom="false",
        balanceinertia="false",
        autolimits="true",
    )
    opt = ET.SubElement(
        root,
        "option",
        timestep=repr(PLANT_DT),
        integrator="Euler",
        solver="Newton",
        iterations="100",
        ls_iterations="50",
        tolerance="1e-12",
        gravity="0 0 -9.81",
    )
    ET.SubElement(opt, "flag", eulerdamp="disable")
    world = ET.SubElement(root, "worldbody")
    solref, solimp = _fmt(CONTACT_SOLREF), _fmt(CONTACT_SOLIMP)
    contact = {
        "condim": "1",
        "solref": solref,
        "solimp": solimp,
        "contype": "1",
        "conaffinity": "1",
    }

    def inertial(el: ET.Element, b: int) -> None:
        if m.body_mass[b] > 0 or np.any(m.body_inertia[b] > 0):
            ET.SubElement(
                el,
                "inertial",
                pos=_fmt(m.body_ipos[b]),
                quat=_fmt(m.body_iquat[b]),
                mass=repr(float(m.body_mass[b])),
                diaginertia=_fmt(m.body_inertia[b]),
            )

    def add(parent_el: ET.Element, b: int) -> None:
        name = m.body(b).name
        pos, quat = _fmt(m.body_pos[b]), _fmt(m.body_quat[b])
        joints = [j for j in range(m.njnt) if m.jnt_bodyid[j] == b]
        if kind == "flexible" and joints:
            (j,) = joints
            jname = m.joint(j).name
            rotor = ET.SubElement(parent_el, "body", name=f"rotor_{jname}", pos=pos, quat=quat)
            # MuJoCo refuses massless moving bodies: a negligible point inertia on the axis
            ET.SubElement(
                rotor,
                "inertial",
                pos=_fmt(m.jnt_pos[j]),
                mass=repr(ROTOR_MASS),
                diaginertia=_fmt([ROTOR_MASS] * 3),
            )
            ET.SubElement(
                rotor,
                "joint",
                name=f"rotor_{jname}",
                type="hinge",
                pos=_fmt(m.jnt_pos[j]),
                axis=_fmt(m.jnt_axis[j]),
                armature=repr(float(_joint_params(jname)["B"])),
            )
            el = ET.SubElement(rotor, "body", name=name)
        else:
            el = ET.SubElement(parent_el, "body", name=name, pos=pos, quat=quat)
        inertial(el, b)
        for j in joints:
            jname, jp = m.joint(j).name, _joint_params(m.joint(j).name)
            attrs = {
                "name": jname,
                "type": "hinge",
                "pos": _fmt(m.jnt_pos[j]),
                "axis": _fmt(m.jnt_axis[j]),
            }
            if kind == "flexible":
                attrs.update(stiffness=repr(float(jp["K"])), damping=repr(float(jp["D"])))
            else:
                attrs.update(armature=repr(float(jp["B"]) / (1.0 + k_T)))
            ET.SubElement(el, "joint", attrs)
        for g in range(m.ngeom):
            if m.geom_bodyid[g] == b and m.geom(g).name == "plate":
                ET.SubElement(
                    el,
                    "geom",
                    name="plate",
                    type="box",
                    size=_fmt(m.geom_size[g]),
                    pos=_fmt(m.geom_pos[g]),
                    quat=_fmt(m.geom_quat[g]),
                    mass="0",
                    rgba="0.2 0.6 0.9 1",
                    **contact,
                )
        for s in range(m.nsite):
            if m.site_bodyid[s] == b:
                ET.SubElement(
                    el, "site", name=m.site(s).name, pos=_fmt(m.site_pos[s]), size="0.005"
                )
        for c in range(1, m.nbody):
            if m.body_parentid[c] == b:
                add(el, c)

    for c in range(1, m.nbody):
        if m.body_parentid[c] == 0:
            add(world, c)
    plat = ET.SubElement(world, "body", name="platform", mocap="true", pos="0 0 -1")
    ET.SubElement(
        plat,
        "geom",
        name="platform",
        type="plane",
        size="0.3 0.3 0.01",
        rgba="0.8 0.8 0.8 1",
        **contact,
    )
    act = ET.SubElement(root, "actuator")
    for jname in info.joint_names:
        target = f"rotor_{jname}" if kind == "flexible" else jname
        ET.SubElement(act, "motor", name=f"motor_{jname}", joint=target, gear="1")
    ET.indent(root)
    head = (
        "<!-- Generated by jaxmon._src.model.mjcf.write_scene_files "
        "(python -m jaxmon._src.model.mjcf) from "
        f"example-robot-data's panda.urdf: do not edit. kind={kind}"
        + (f", rigid armature B / (1 + k_T), k_T = {k_T!r}" if kind == "rigid" else "")
        + ". -->\n"
    )
    return head + ET.tostring(root, encoding="unicode") + "\n"


def scene_info(model: mujoco.MjModel, kind: str, robot: str = "panda_planar") -> SceneInfo:
    """Locate jaxmon's quantities in a compiled scene of ``kind`` of ``robot``."""
    active, _ = active_and_locked(robot)
    jid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)
    links = [jid(j) for j in active]
    rotors = [jid(f"rotor_{j}") for j in active] if kind == "flexible" else []
    if min(links + rotors + [0]) < 0:
        raise ValueError(f"model is not a {kind!r} jaxmon scene (joints missing)")
    name2id = lambda t, n: mujoco.mj_name2id(model, t, n)
    platform_body = name2id(mujoco.mjtObj.mjOBJ_BODY, "platform")
    return SceneInfo(
        kind=kind,
        joint_names=active,
        q_qpos=np.array([model.jnt_qposadr[j] for j in links]),
        q_dof=np.array([model.jnt_dofadr[j] for j in links]),
        theta_qpos=np.array([model.jnt_qposadr[j] for j in rotors], dtype=int),
        theta_dof=np.array([model.jnt_dofadr[j] for j in rotors], dtype=int),
        actuators=np.array([name2id(mujoco.mjtObj.mjOBJ_ACTUATOR, f"motor_{j}") for j in active]),
        corner_sites=np.array([name2id(mujoco.mjtObj.mjOBJ_SITE, f"corner{i}")
                               for i in range(2 if robot == "panda_planar" else 4)]),
        plate_geom=name2id(mujoco.mjtObj.mjOBJ_GEOM, "plate"),
        platform_geom=name2id(mujoco.mjtObj.mjOBJ_GEOM, "platform"),
        platform_mocap=int(model.body_mocapid[platform_body]),
    )


def scene_mjmodel(kind: str = "rigid", from_file: bool = False,
                  robot: str = "panda_planar") -> tuple[mujoco.MjModel, SceneInfo]:
    """The compiled contact scene of ``kind`` ("flexible" or "rigid").

    Args:
        kind: see ``scene_xml``.
        from_file: load ``SCENE_FILES[kind]`` from models/ instead of generating it (the same
            text when the file is up to date; ``tests/analysis/test_crosscheck.py`` checks that);
            planar scenes only.
        robot: "panda_planar" or "panda" (generated: the 7-joint scenes have no file).
    """
    if kind not in SCENE_KINDS:
        raise ValueError(f"unknown scene kind {kind!r}; allowed: {', '.join(SCENE_KINDS)}")
    if from_file and robot != "panda_planar":
        raise ValueError(f"from_file: the scene files are the planar ones, not {robot!r}'s")
    model = (
        mujoco.MjModel.from_xml_path(str(SCENE_FILES[kind]))
        if from_file
        else mujoco.MjModel.from_xml_string(scene_xml(kind, robot=robot))
    )
    return model, scene_info(model, kind, robot)


def platform_pose(point_xz, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """Mocap (pos [3], quat [4]) of the platform: plane through (x, 0, z), inclination beta (rad).

    The plane's normal is its z axis rotated by -beta about y: (-sin beta, 0, cos beta), as
    ``jaxmon._src.plant.contact.surface_normal_xz``.
    """
    x, z = (float(v) for v in point_xz)
    return np.array([x, 0.0, z]), np.array([np.cos(-beta / 2), 0.0, np.sin(-beta / 2), 0.0])


def set_platform(data: mujoco.MjData, info: SceneInfo, point_xz, beta: float) -> None:
    """Place the platform for a scenario (before stepping; call ``mj_forward`` after)."""
    pos, quat = platform_pose(point_xz, beta)
    data.mocap_pos[info.platform_mocap] = pos
    data.mocap_quat[info.platform_mocap] = quat


def write_scene_files() -> list[str]:
    """Write ``SCENE_FILES`` (both kinds) into models/; returns their paths."""
    out = []
    for kind, path in SCENE_FILES.items():
        path.write_text(scene_xml(kind))
        out.append(str(path))
    return out


__all__ = [
    "COMPILER_OPTIONS",
    "CONTACT_SOLIMP",
    "CONTACT_SOLREF",
    "PLANT_DT",
    "SCENE_FILES",
    "SCENE_KINDS",
    "MjInfo",
    "SceneInfo",
    "active_and_locked",
    "add_plate",
    "compile_spec",
    "panda_mjmodel",
    "panda_spec",
    "platform_pose",
    "scene_info",
    "scene_mjmodel",
    "scene_xml",
    "set_platform",
    "urdf_for_mujoco",
    "write_scene_files",
]


if __name__ == "__main__":
    for p in write_scene_files():
        print(p)
