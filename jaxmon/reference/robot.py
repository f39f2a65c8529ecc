"""Plain-NumPy rigid-body model of the Franka Panda: an independent second implementation.

This module shares no code with :mod:`jaxmon._src.model.robot` (the JAX model); it reads the same
URDF (example-robot-data's ``panda.urdf``, found through the installed cmeel distribution) and the
same parameter files in ``models/``, and must give the same numbers.

Model (identical to the JAX model's documented one):

- ``"panda"``: the 7 arm joints active, the finger joints locked at 0.
- ``"panda_planar"``: joints 2, 4, 6 active; 1, 3, 5 locked at 0; 7 locked at pi/4; fingers at 0,
  so the plate moves in the base x-z plane.
- ``end_effector="flat"`` adds the plate of ``models/flat_end_effector.toml`` rigidly to
  ``panda_hand``; ``None`` keeps exactly the URDF's inertias (end-effector frame: the flange
  ``panda_link8``; no contact points).
- ``B``, ``K``, ``D`` from ``models/panda_flexible.toml``.

Formulation (deliberately different from the JAX model's Jacobian sums):

- Locked and fixed joints are folded into constant transforms, and each active joint frame is
  re-oriented so that its axis is the local z axis; the joint motion is then ``Rz(q_i)``.
  Each body's inertia is accumulated as (mass, first moment, rotational inertia about the body
  origin), which adds up without shifting.
- All dynamics use 6-D spatial vectors in the WORLD frame, ordered (angular; linear), with
  Plücker coordinates taken at the world origin: joint motion axes ``S_j = (z_j; p_j x z_j)``,
  body twists ``v_i = sum_{j<=i} S_j qd_j`` (a cumulative sum), ``dS_j/dt = v_j x S_j``.
  Everything per body is then one batched NumPy operation; only the forward kinematics is a loop
  (one 4x4 product per joint).
- ``M(q)``: composite-rigid-body algorithm, ``M_ij = S_i . (I^c_max(i,j) S_j)`` with ``I^c`` the
  spatial inertia of the subtree (reverse cumulative sum).
- ``C(q, qd) qd + g(q)``: recursive Newton-Euler in the world frame (gravity as a base
  acceleration).
- ``C(q, qd)``: the Christoffel-consistent factorisation of Echeandia & Wensing (2021), as in
  Pinocchio's ``computeCoriolisMatrix``: ``C = sum_i J_i^T (I_i dJ_i/dt + B_i J_i)`` with
  ``B_i = 1/2 (v_i x* I_i + (I_i v_i) xbar - I_i v_i x)``; exact, no finite differences.
- ``C(q, qd)^T qd`` in O(n): with ``H_j = sum_{i>=j} I_i v_i`` (subtree momentum),
  ``(C^T qd)_j = dT/dq_j = (v_j x S_j) . H_j``, and ``p = M qd`` has ``p_j = S_j . H_j``.
  :func:`momentum_terms` returns (M qd, C^T qd, g), what the momentum observer eq. (6) needs,
  from one forward kinematics pass.

Every public function takes ONE configuration (``q: [n]``) and checks its shape.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import math
import pathlib
import xml.etree.ElementTree as ET

import numpy as np

from jaxmon.models import read_toml as _read_model_toml
from jaxmon.reference.codegen import generate_momentum_terms

__all__ = [
    "RobotModel",
    "bias_forces",
    "body_poses",
    "coriolis_matrix",
    "coriolis_transpose_qd",
    "corner_jacobians",
    "corner_positions",
    "ee_jacobian",
    "ee_pose",
    "fast_momentum_terms",
    "gravity",
    "inverse_dynamics",
    "load_robot",
    "mass_matrix",
    "momentum",
    "momentum_terms",
    "panda_urdf",
    "planar_pose",
]

NAMES = ("panda", "panda_planar")
_G = 9.81
#: panda_joint7's lock value in the planar model (aligns the plate's x axis with the base x axis).
Q7_PLANAR = math.pi / 4


# ------------------------------------------------------------------------------------------
# Loading
# ------------------------------------------------------------------------------------------


def panda_urdf() -> pathlib.Path:
    """Path of ``panda.urdf`` inside the installed ``example-robot-data`` distribution."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:  # pragma: no cover
        raise RuntimeError("example-robot-data is not installed (pip install it)") from exc
    for f in dist.files or ():
        if str(f).replace("\\", "/").endswith("panda_description/urdf/panda.urdf"):
            path = pathlib.Path(str(dist.locate_file(f)))
            if path.is_file():
                return path
    raise RuntimeError("panda_description/urdf/panda.urdf not found in example-robot-data")


def _rot_rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: Rz(y) Ry(p) Rx(r)."""
    cr, sr = math.cos(r), math.sin(r)
    cp, sp = math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _rot_axis(u: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit vector ``u`` (matrix exponential of the skew)."""
    x, y, z = u
    c, s, t = math.cos(angle), math.sin(angle), 1.0 - math.cos(angle)
    return np.array(
        [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ]
    )


def _homog(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _floats(s: str | None, default: str) -> np.ndarray:
    return np.array([float(v) for v in (s or default).split()])


def _z_to(u: np.ndarray) -> np.ndarray:
    """A rotation Q with Q e_z = u (u unit), so that Rot(u, q) = Q Rz(q) Q^T."""
    ez = np.array([0.0, 0.0, 1.0])
    w = np.cross(ez, u)
    s, c = np.linalg.norm(w), float(ez @ u)
    if s < 1e-15:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return _rot_axis(w / s, math.atan2(s, c))


@dataclasses.dataclass
class _Body:
    """Inertia accumulated in one body frame: mass, first moment m c, inertia about the origin."""

    m: float = 0.0
    h: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    J: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((3, 3)))

    def add(self, T: np.ndarray, m: float, c, Ic) -> None:
        """Add a body of mass m, centre c and central inertia Ic given in frame T (of this one)."""
        R = T[:3, :3]
        cw = R @ np.asarray(c, float) + T[:3, 3]
        Iw = R @ np.asarray(Ic, float) @ R.T
        self.m += m
        self.h = self.h + m * cw
        self.J = self.J + Iw + m * (cw @ cw * np.eye(3) - np.outer(cw, cw))


@dataclasses.dataclass(frozen=True, eq=False)
class RobotModel:
    """A serial-chain robot folded to its active (revolute) joints; everything static is here.

    Attributes:
        name: "panda" or "panda_planar".
        joint_names: active URDF joint names in q order (tuple of n).
        locked: URDF joint name -> locked value, for every other movable joint.
        n: number of active joints.
        end_effector: "flat" or None.
        planar: True when all active axes stay parallel (motion in the base x-z plane).
        B, K, D: [n] reflected motor inertia, joint stiffness, joint damping (eq. 1).
        A: [n, 3, 3] constant rotation, frame of body i-1 -> joint i frame (axis = local z).
        pf: [n, 3] joint i origin in the frame of body i-1 (the base for i = 0).
        mass: [n]; com: [n, 3] (body frame); Ic: [n, 3, 3] inertia about the com (body frame).
        ee_R, ee_p: [3, 3], [3] plate frame (flange without plate) in the last body's frame.
        corners: [n_c, 3] contact points in the last body's frame (n_c = 0 without plate).
        g_vec: [3] gravity in the base frame.
    """

    name: str
    joint_names: tuple
    locked: dict
    n: int
    end_effector: str | None
    planar: bool
    B: np.ndarray
    K: np.ndarray
    D: np.ndarray
    A: np.ndarray
    pf: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    Ic: np.ndarray
    ee_R: np.ndarray
    ee_p: np.ndarray
    corners: np.ndarray
    g_vec: np.ndarray
    #: (plate mass, plate inertia about the last joint axis) when set by ``load_robot``'s
    #: ``plate_mass`` / ``plate_inertia``; () for the TOML's plate
    plate: tuple = ()
    _c: dict = dataclasses.field(repr=False, default_factory=dict)  # precomputed helpers

    @property
    def n_c(self) -> int:
        """Number of contact points."""
        return int(self.corners.shape[0])

    def __post_init__(self) -> None:
        n = self.n
        c = self._c
        T0 = np.zeros((n, 4, 4))
        T0[:, :3, 2] = self.A[:, :, 2]
        T0[:, :3, 3] = self.pf
        T0[:, 3, 3] = 1.0
        c["Tloc0"] = T0
        c["A0"] = self.A[:, :, 0].copy()
        c["A1"] = self.A[:, :, 1].copy()
        c["com_h"] = np.concatenate([self.com, np.ones((n, 1))], axis=1)[:, :, None]  # [n,4,1]
        c["m_col"] = self.mass[:, None]
        c["m_sub"] = np.cumsum(self.mass[::-1])[::-1].copy()  # subtree masses
        # corners (and the plate centre) as homogeneous points of the last body
        c["corners_h"] = np.concatenate([self.corners, np.ones((self.n_c, 1))], axis=1).T
        ar = np.arange(n)
        c["mx"] = np.maximum.outer(ar, ar)
        c["ar"] = ar
        c["momentum_terms"] = generate_momentum_terms(self)


def _read_toml(name: str) -> dict:
    return _read_model_toml(name)


_CACHE: dict = {}


def load_robot(
    name: str = "panda_planar", end_effector: str | None = "flat", *,
    plate_mass: float | None = None, plate_inertia: float | None = None,
) -> RobotModel:
    """Load the Panda from example-robot-data's URDF (cached per arguments).

    Args:
        name: "panda" (7 arm joints) or "panda_planar" (joints 2, 4, 6; 1, 3, 5 locked at 0;
            7 locked at pi/4; fingers at 0).
        end_effector: "flat" (the plate of ``flat_end_effector.toml``: 2 contact corners
            for the planar model, 4 for the full one) or None (the URDF's inertias only).
        plate_mass: the plate's mass [kg] instead of the TOML's (at the same centre).
        plate_inertia: the plate's inertia about the last joint's axis through its centre
            [kg m^2]: the TOML's inertia tensor scaled so that its component about that axis is
            this value.

    Returns:
        A :class:`RobotModel` (float64 NumPy arrays; treat as read-only).
    """
    if name not in NAMES:
        raise ValueError(f"unknown robot name {name!r}; allowed: 'panda', 'panda_planar'")
    if end_effector not in ("flat", None):
        raise ValueError(f"unknown end_effector {end_effector!r}; allowed: 'flat' or None")
    if end_effector != "flat" and (plate_mass is not None or plate_inertia is not None):
        raise ValueError("plate_mass / plate_inertia need end_effector='flat'")
    key = (name, end_effector, plate_mass, plate_inertia)
    if key not in _CACHE:
        _CACHE[key] = _build(name, end_effector, plate_mass, plate_inertia)
    return _CACHE[key]


def _build(name: str, end_effector: str | None, plate_mass: float | None = None,
           plate_inertia: float | None = None) -> RobotModel:
    root = ET.parse(panda_urdf()).getroot()
    link_el = {el.get("name"): el for el in root.iter("link")}
    joint_els = list(root.iter("joint"))
    by_parent: dict[str, list] = {}
    for j in joint_els:
        by_parent.setdefault(j.find("parent").get("link"), []).append(j)
    if name == "panda":
        active = tuple(f"panda_joint{i}" for i in range(1, 8))
        values: dict[str, float] = {}
    else:
        active = ("panda_joint2", "panda_joint4", "panda_joint6")
        values = {"panda_joint7": Q7_PLANAR}
    locked = {
        j.get("name"): values.get(j.get("name"), 0.0)
        for j in joint_els
        if j.get("type") != "fixed" and j.get("name") not in active
    }
    n = len(active)
    children = {j.find("child").get("link") for j in joint_els}
    roots = [ln for ln in link_el if ln not in children]
    if len(roots) != 1:  # pragma: no cover
        raise ValueError(f"URDF must have one root link, found {roots}")

    bodies = [_Body() for _ in range(n)]
    A = np.zeros((n, 3, 3))
    pf = np.zeros((n, 3))
    where: dict[str, tuple[int, np.ndarray]] = {}  # link -> (body, T body<-link); body -1: base
    # Depth-first walk; T is the pose of the current link in the current active body's frame.
    stack = [(roots[0], -1, np.eye(4))]
    while stack:
        link, body, T = stack.pop()
        where[link] = (body, T)
        inert = link_el[link].find("inertial")
        if inert is not None and body >= 0:
            o = inert.find("origin")
            To = T @ _homog(
                _rot_rpy(*_floats(o.get("rpy") if o is not None else None, "0 0 0")),
                _floats(o.get("xyz") if o is not None else None, "0 0 0"),
            )
            a = {k: float(v) for k, v in inert.find("inertia").attrib.items()}
            Ic = [
                [a["ixx"], a["ixy"], a["ixz"]],
                [a["ixy"], a["iyy"], a["iyz"]],
                [a["ixz"], a["iyz"], a["izz"]],
            ]
            bodies[body].add(To, float(inert.find("mass").get("value")), np.zeros(3), Ic)
        for j in by_parent.get(link, []):
            jn, jt = j.get("name"), j.get("type")
            o = j.find("origin")
            Tj = T @ _homog(
                _rot_rpy(*_floats(o.get("rpy") if o is not None else None, "0 0 0")),
                _floats(o.get("xyz") if o is not None else None, "0 0 0"),
            )
            ax_el = j.find("axis")
            u = _floats(ax_el.get("xyz") if ax_el is not None else None, "1 0 0")
            u = u / np.linalg.norm(u)
            child = j.find("child").get("link")
            if jn in active:
                i = active.index(jn)
                if i != body + 1 or jt not in ("revolute", "continuous"):
                    raise ValueError(f"active joints must form a revolute serial chain ({jn})")
                Q = _z_to(u)
                A[i] = Tj[:3, :3] @ Q
                pf[i] = Tj[:3, 3]
                # child link in the re-oriented body frame: Q^T (joint frame == link frame)
                stack.append((child, i, _homog(Q.T, np.zeros(3))))
            else:
                v = locked.get(jn, 0.0)
                if jt in ("revolute", "continuous"):
                    Tm = _homog(_rot_axis(u, v), np.zeros(3))
                elif jt == "prismatic":
                    Tm = _homog(np.eye(3), u * v)
                else:
                    Tm = np.eye(4)
                stack.append((child, body, Tj @ Tm))

    if end_effector == "flat":
        ee = _read_toml("flat_end_effector.toml")
        b, Tp = where[ee["parent"]]
        if b != n - 1:
            raise ValueError("the plate's parent link must hang from the last active joint")
        m_pl = float(ee["mass"]) if plate_mass is None else float(plate_mass)
        I_pl = np.diag(np.asarray(ee["inertia"], float))
        if plate_inertia is not None:
            # the body frame's z is the last joint's axis: scale the tensor to the wanted I_zz
            I_zz = float((Tp[:3, :3] @ I_pl @ Tp[:3, :3].T)[2, 2])
            I_pl = I_pl * (float(plate_inertia) / I_zz)
        bodies[b].add(Tp, m_pl, ee["center"], I_pl)
        ee_R = Tp[:3, :3].copy()
        ee_p = Tp[:3, :3] @ np.asarray(ee["center"], float) + Tp[:3, 3]
        cl = np.asarray(ee["corners_planar" if name == "panda_planar" else "corners_full"], float)
        corners = cl @ Tp[:3, :3].T + Tp[:3, 3]
    else:
        b, Tf = where["panda_link8"]
        ee_R, ee_p, corners = Tf[:3, :3].copy(), Tf[:3, 3].copy(), np.zeros((0, 3))

    mass = np.array([bd.m for bd in bodies])
    com = np.stack([bd.h / bd.m for bd in bodies])
    Ic = np.stack(
        [bd.J - bd.m * (c @ c * np.eye(3) - np.outer(c, c)) for bd, c in zip(bodies, com)]
    )
    jp = _read_toml("panda_flexible.toml")["joints"]
    B, K, D = (np.array([float(jp[j][k]) for j in active]) for k in ("B", "K", "D"))

    # planar iff all world axes at q = 0 are parallel (then they stay parallel for every q)
    R, zs = np.eye(3), []
    for i in range(n):
        R = R @ A[i]
        zs.append(R[:, 2].copy())
    planar = all(abs(abs(zs[0] @ z) - 1.0) < 1e-12 for z in zs)

    return RobotModel(
        name=name,
        joint_names=active,
        locked=locked,
        n=n,
        end_effector=end_effector,
        planar=planar,
        B=B,
        K=K,
        D=D,
        A=A,
        pf=pf,
        mass=mass,
        com=com,
        Ic=Ic,
        ee_R=ee_R,
        ee_p=ee_p,
        corners=corners,
        g_vec=np.array([0.0, 0.0, -_G]),
        plate=() if plate_mass is None and plate_inertia is None else (plate_mass, plate_inertia),
    )


# ------------------------------------------------------------------------------------------
# Kinematics
# ------------------------------------------------------------------------------------------


def _vec(robot: RobotModel, x, what: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape != (robot.n,):
        raise ValueError(
            f"{what} has shape {x.shape}; robot {robot.name!r} needs shape ({robot.n},) "
            "(one configuration)"
        )
    return x


def _fk(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """World 4x4 poses [n, 4, 4] of the body frames (z column = joint axis, translation =
    origin)."""
    c = robot._c
    cq = np.cos(q)[:, None]
    sq = np.sin(q)[:, None]
    A0, A1 = c["A0"], c["A1"]
    Tl = c["Tloc0"].copy()
    Tl[:, :3, 0] = A0 * cq + A1 * sq  # A Rz(q): columns (c A0 + s A1, -s A0 + c A1, A2)
    Tl[:, :3, 1] = A1 * cq - A0 * sq
    for i in range(1, robot.n):
        np.matmul(Tl[i - 1], Tl[i], out=Tl[i])
    return Tl


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of [..., 3] arrays (cheaper than np.cross for small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _skew(a: np.ndarray) -> np.ndarray:
    """[..., 3] -> [..., 3, 3] cross-product matrices."""
    S = np.zeros(a.shape + (3,))
    S[..., 0, 1] = -a[..., 2]
    S[..., 0, 2] = a[..., 1]
    S[..., 1, 0] = a[..., 2]
    S[..., 1, 2] = -a[..., 0]
    S[..., 2, 0] = -a[..., 1]
    S[..., 2, 1] = a[..., 0]
    return S


def _rcumsum(x: np.ndarray) -> np.ndarray:
    """Sum over the subtree: out[j] = sum_{i >= j} x[i] (the chain is serial)."""
    return np.cumsum(x[::-1], axis=0)[::-1]


class _Kin:
    """World-frame kinematic quantities of one configuration, shared by the dynamics functions.

    Attributes:
        T: [n, 4, 4] body poses; R: [n, 3, 3]; p: [n, 3] joint origins; z: [n, 3] joint axes.
        s: [n, 3] p x z (linear part of the Plücker axis S = (z; s)); c: [n, 3] world centres
        of mass; Iw: [n, 3, 3] central inertias in world axes.
    """

    __slots__ = ("Iw", "R", "T", "c", "p", "s", "z")

    def __init__(self, robot: RobotModel, q: np.ndarray):
        T = _fk(robot, q)
        self.T = T
        self.R = T[:, :3, :3]
        self.p = T[:, :3, 3]
        self.z = T[:, :3, 2]
        self.c = np.matmul(T, robot._c["com_h"])[:, :3, 0]
        self.s = _cross(self.p, self.z)
        self.Iw = self.R @ robot.Ic @ self.R.transpose(0, 2, 1)


def _spatial_inertia(robot: RobotModel, k: _Kin) -> np.ndarray:
    """World spatial inertias [n, 6, 6] about the world origin, (angular; linear) ordering."""
    m = robot.mass[:, None, None]
    cx = _skew(k.c)
    I6 = np.empty((robot.n, 6, 6))
    I6[:, :3, :3] = k.Iw - m * (cx @ cx)  # Ic + m [c]x [c]x^T
    I6[:, :3, 3:] = m * cx
    I6[:, 3:, :3] = -m * cx
    I6[:, 3:, 3:] = m * np.eye(3)
    return I6


def _twists(k: _Kin, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body twists (w, v_O) [n, 3] each: v_i = sum_{j<=i} S_j qd_j."""
    qc = qd[:, None]
    return np.cumsum(k.z * qc, axis=0), np.cumsum(k.s * qc, axis=0)


def body_poses(robot: RobotModel, q) -> np.ndarray:
    """World poses [n, 4, 4] of the body frames (after each active joint; z = joint axis)."""
    return _fk(robot, _vec(robot, q, "q")).copy()


# ------------------------------------------------------------------------------------------
# Dynamics
# ------------------------------------------------------------------------------------------


def mass_matrix(robot: RobotModel, q) -> np.ndarray:
    """Joint-space inertia M(q) [n, n] of the rigid links (eq. 1; no motor inertia), by CRBA."""
    k = _Kin(robot, _vec(robot, q, "q"))
    Ic = _rcumsum(_spatial_inertia(robot, k))  # composite inertias
    S = np.concatenate([k.z, k.s], axis=1)  # [n, 6]
    F = (Ic @ S[:, :, None])[:, :, 0]  # F_j = I^c_j S_j
    G = S @ F.T  # G_ij = S_i . F_j, = M_ij for i <= j
    return np.triu(G) + np.triu(G, 1).T


def inverse_dynamics(robot: RobotModel, q, qd, qdd) -> np.ndarray:
    """M(q) qdd + C(q, qd) qd + g(q) [n] by the world-frame spatial Newton-Euler algorithm."""
    q = _vec(robot, q, "q")
    qd = _vec(robot, qd, "qd")
    qdd = _vec(robot, qdd, "qdd")
    k = _Kin(robot, q)
    w, vo = _twists(k, qd)
    # dS_j/dt = v_j x S_j: (w x z; w x s + v_O x z)
    qc, ac = qd[:, None], qdd[:, None]
    dz = _cross(w, k.z)
    ds = _cross(w, k.s) + _cross(vo, k.z)
    # spatial accelerations; gravity enters as the base acceleration (0; -g)
    aw = np.cumsum(dz * qc + k.z * ac, axis=0)
    av = np.cumsum(ds * qc + k.s * ac, axis=0) - robot.g_vec
    # f_i = I_i a_i + v_i x* (I_i v_i), about the world origin:
    # I_O a = (Ic aw + c x l_a; l_a) with l_a = m (av + aw x c); v x* h = (w x k + v_O x l; w x l)
    lin, ang = _momenta(robot, k, w, vo)
    fl = robot._c["m_col"] * (av + _cross(aw, k.c))
    fa = (k.Iw @ aw[:, :, None])[:, :, 0] + _cross(k.c, fl) + _cross(w, ang) + _cross(vo, lin)
    fl = fl + _cross(w, lin)
    Fa, Fl = _rcumsum(fa), _rcumsum(fl)
    return np.sum(k.z * Fa, axis=1) + np.sum(k.s * Fl, axis=1)


def _momenta(robot: RobotModel, k: _Kin, w: np.ndarray, vo: np.ndarray):
    """Body spatial momenta I_i v_i about the world origin: linear l [n, 3], angular k [n, 3]."""
    lin = robot._c["m_col"] * (vo + _cross(w, k.c))  # m * (velocity of the centre of mass)
    ang = (k.Iw @ w[:, :, None])[:, :, 0] + _cross(k.c, lin)
    return lin, ang


def bias_forces(robot: RobotModel, q, qd) -> np.ndarray:
    """C(q, qd) qd + g(q) [n] (Newton-Euler with qdd = 0)."""
    return inverse_dynamics(robot, q, qd, np.zeros(robot.n))


def gravity(robot: RobotModel, q) -> np.ndarray:
    """Gravity torques g(q) [n] (eq. 1): g_j = -S_j . (gravity wrench of the subtree of j)."""
    k = _Kin(robot, _vec(robot, q, "q"))
    return _gravity(robot, k)


def _gravity(robot: RobotModel, k: _Kin) -> np.ndarray:
    mc = _rcumsum(robot._c["m_col"] * k.c)  # subtree first moments
    gv = robot.g_vec
    fn = _cross(mc, gv[None, :])  # moment of the subtree weight about the origin
    fl = robot._c["m_sub"][:, None] * gv[None, :]
    return -(np.sum(k.z * fn, axis=1) + np.sum(k.s * fl, axis=1))


def coriolis_matrix(robot: RobotModel, q, qd) -> np.ndarray:
    """Christoffel-consistent Coriolis matrix C(q, qd) [n, n] (dM/dt - 2C skew, C qd = bias - g).

    Echeandia & Wensing's factorisation (also Pinocchio's): C = sum_i J_i^T (I_i dJ_i/dt + B_i J_i)
    with B_i = 1/2 (crf(v_i) I_i + icrf(I_i v_i) - I_i crm(v_i)); with subtree sums,
    C_ij = S_i . (I^c_m dS_j/dt + B^c_m S_j), m = max(i, j).
    """
    q = _vec(robot, q, "q")
    qd = _vec(robot, qd, "qd")
    n = robot.n
    k = _Kin(robot, q)
    w, vo = _twists(k, qd)
    I6 = _spatial_inertia(robot, k)
    lin, ang = _momenta(robot, k, w, vo)
    wx, vx = _skew(w), _skew(vo)
    crm = np.zeros((n, 6, 6))  # v x (motion)
    crm[:, :3, :3] = wx
    crm[:, 3:, :3] = vx
    crm[:, 3:, 3:] = wx
    crf = -crm.transpose(0, 2, 1)  # v x* (force)
    icrf = np.zeros((n, 6, 6))  # icrf(h) u = u x* h, h = (k; l)
    kx, lx = _skew(ang), _skew(lin)
    icrf[:, :3, :3] = -kx
    icrf[:, :3, 3:] = -lx
    icrf[:, 3:, :3] = -lx
    Bm = 0.5 * (crf @ I6 + icrf - I6 @ crm)
    Ic, Bc = _rcumsum(I6), _rcumsum(Bm)
    S = np.concatenate([k.z, k.s], axis=1)
    dS = np.concatenate([_cross(w, k.z), _cross(w, k.s) + _cross(vo, k.z)], axis=1)
    P = Ic @ dS.T + Bc @ S.T  # [n(m), 6, n(j)]
    c = robot._c
    Psel = P[c["mx"], :, c["ar"][None, :]]  # [n(i), n(j), 6] = P[max(i, j), :, j]
    return np.einsum("ia,ija->ij", S, Psel)


def momentum_terms(robot: RobotModel, q, qd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M(q) qd, C(q, qd)^T qd, g(q)), each [n]: what the momentum observer eq. (6) needs.

    Computed in O(n) by generated straight-line code (see :func:`fast_momentum_terms`); the
    world-frame NumPy version of the same identities is ``_momentum_terms_np``.
    """
    q = _vec(robot, q, "q")
    qd = _vec(robot, qd, "qd")
    return tuple(np.array(x) for x in robot._c["momentum_terms"](q.tolist(), qd.tolist()))


def fast_momentum_terms(robot: RobotModel):
    """The generated ``f(q, qd) -> (M qd, C^T qd, g)`` on float sequences, returning tuples.

    No checks; for loops that call it once per sample (the observer). ``f.source`` is its code.
    """
    return robot._c["momentum_terms"]


def _momentum_terms_np(robot: RobotModel, q: np.ndarray, qd: np.ndarray):
    """World-frame NumPy version: with H_j the spatial momentum of the subtree of joint j,
    p_j = S_j . H_j and (C^T qd)_j = dT/dq_j = (v_j x S_j) . H_j (T the kinetic energy)."""
    k = _Kin(robot, q)
    w, vo = _twists(k, qd)
    lin, ang = _momenta(robot, k, w, vo)
    Ha, Hl = _rcumsum(ang), _rcumsum(lin)
    p = np.sum(k.z * Ha, axis=1) + np.sum(k.s * Hl, axis=1)
    dz = _cross(w, k.z)
    ds = _cross(w, k.s) + _cross(vo, k.z)
    ctqd = np.sum(dz * Ha, axis=1) + np.sum(ds * Hl, axis=1)
    return p, ctqd, _gravity(robot, k)


def momentum(robot: RobotModel, q, qd) -> np.ndarray:
    """Generalised momentum p = M(q) qd [n] (eq. 5)."""
    return momentum_terms(robot, q, qd)[0]


def coriolis_transpose_qd(robot: RobotModel, q, qd) -> np.ndarray:
    """C(q, qd)^T qd [n], the term of the momentum observer eq. (6)."""
    return momentum_terms(robot, q, qd)[1]


# ------------------------------------------------------------------------------------------
# End effector
# ------------------------------------------------------------------------------------------


def ee_pose(robot: RobotModel, q) -> tuple[np.ndarray, np.ndarray]:
    """World position [3] and rotation [3, 3] of the plate centre frame (flange without plate)."""
    T = _fk(robot, _vec(robot, q, "q"))[-1]
    R = T[:3, :3]
    return R @ robot.ee_p + T[:3, 3], R @ robot.ee_R


def planar_pose(robot: RobotModel, q) -> np.ndarray:
    """(x, z, phi) [3] of the plate centre; phi = atan2(R[2, 0], R[0, 0]) of the plate frame.

    The plate's x axis is (cos phi, 0, sin phi) in the base x-z plane (planar model).
    """
    pos, R = ee_pose(robot, q)
    return np.array([pos[0], pos[2], math.atan2(R[2, 0], R[0, 0])])


def corner_positions(robot: RobotModel, q) -> np.ndarray:
    """World positions [n_c, 3] of the plate's contact corners."""
    T = _fk(robot, _vec(robot, q, "q"))[-1]
    return (T @ robot._c["corners_h"])[:3].T


def _point_jac(k: _Kin, pts: np.ndarray) -> np.ndarray:
    """Linear Jacobians [m, 3, n] of world points on the last body: column j = z_j x (x - p_j)."""
    d = pts[:, None, :] - k.p[None, :, :]  # [m, n, 3]
    return _cross(np.broadcast_to(k.z, d.shape), d).transpose(0, 2, 1)


def corner_jacobians(robot: RobotModel, q) -> np.ndarray:
    """Linear Jacobians [n_c, 3, n] of the plate's contact corners (world frame)."""
    k = _Kin(robot, _vec(robot, q, "q"))
    pts = (k.T[-1] @ robot._c["corners_h"])[:3].T
    return _point_jac(k, pts)


def ee_jacobian(robot: RobotModel, q) -> np.ndarray:
    """Geometric Jacobian [6, n] (linear; angular) of the plate centre, world frame."""
    k = _Kin(robot, _vec(robot, q, "q"))
    x = k.R[-1] @ robot.ee_p + k.p[-1]
    return np.concatenate([_point_jac(k, x[None, :])[0], k.z.T], axis=0)
