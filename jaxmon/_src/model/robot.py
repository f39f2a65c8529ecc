"""Rigid-body model of the Franka Panda (example-robot-data's URDF) in JAX.

The URDF is parsed once, in NumPy, into a static serial chain of *active* bodies: every locked
joint (and every fixed joint) is folded into a constant transform and its child link's inertia is
merged into the active body it hangs from. What remains per active joint ``i`` is

- ``T_fixed[i]``: the constant 4x4 transform from the frame of active joint ``i - 1`` (after its
  rotation; the base frame for ``i = 0``) to the frame of joint ``i`` (before its rotation);
- ``axis[i]``: the joint axis in its own frame;
- ``mass[i]``, ``com[i]``, ``inertia[i]``: the composite rigid body attached after joint ``i``,
  expressed in the frame of joint ``i`` after its rotation.

The dynamics functions are pure JAX, written for ONE configuration (``q: [n]``); ``jax.vmap``
them for batches. ``M(q)`` is built from the body Jacobians, ``C(q, qd)`` from the Christoffel
symbols of ``M`` (so ``dM/dt - 2C`` is skew-symmetric, which the momentum observer eq. (6) uses),
and ``C(q, qd) qd + g(q)`` by the recursive Newton-Euler algorithm for the plant.
"""

from __future__ import annotations

import functools
import importlib.metadata
import pathlib
import xml.etree.ElementTree as ET
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxmon import models
from jaxmon._src.model import planar
from jaxmon._src.pytree import pytree_dataclass, static_field

ROBOT_NAMES = ("panda", "panda_planar")
END_EFFECTORS = ("flat", None)
#: the model files (package data, ``models/``)
MODELS_DIR = models.path()
GRAVITY = np.array([0.0, 0.0, -9.81])

#: Lock value of panda_joint7 for the planar model: pi/4 aligns the hand (and the plate's x axis)
#: with the base x axis, so the plate's corners lie in the x-z motion plane.
PLANAR_Q7 = float(np.pi / 4)


def panda_urdf_path() -> pathlib.Path:
    """The Panda URDF shipped by the installed ``example-robot-data`` (cmeel) package."""
    rel = "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:  # pragma: no cover
        raise RuntimeError(
            "example-robot-data is not installed; `pip install example-robot-data`"
        ) from exc
    path = pathlib.Path(str(dist.locate_file(rel)))
    if not path.is_file():  # pragma: no cover
        raise RuntimeError(f"panda.urdf not found in example-robot-data at {path}")
    return path


# --------------------------------------------------------------------------------------------
# URDF parsing (NumPy, static)
# --------------------------------------------------------------------------------------------


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """The rotation of URDF roll-pitch-yaw angles [rad]: R = Rz(y) Ry(p) Rx(r) (NumPy)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _origin(elem: ET.Element | None) -> np.ndarray:
    T = np.eye(4)
    if elem is None:
        return T
    xyz = np.array([float(v) for v in elem.get("xyz", "0 0 0").split()])
    rpy = np.array([float(v) for v in elem.get("rpy", "0 0 0").split()])
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation by ``angle`` [rad] about ``axis`` (Rodrigues' formula, NumPy)."""
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _joint_motion(jtype: str, axis: np.ndarray, value: float) -> np.ndarray:
    T = np.eye(4)
    if jtype in ("revolute", "continuous"):
        T[:3, :3] = axis_angle(axis, value)
    elif jtype == "prismatic":
        T[:3, 3] = axis / np.linalg.norm(axis) * value
    return T


class _Inertia:
    """A rigid body's mass, centre of mass and inertia about its centre, in one frame."""

    def __init__(self, mass: float = 0.0, com: Any = None, inertia: Any = None):
        self.mass = float(mass)
        self.com = np.zeros(3) if com is None else np.asarray(com, float)
        self.inertia = np.zeros((3, 3)) if inertia is None else np.asarray(inertia, float)

    def transformed(self, T: np.ndarray) -> _Inertia:
        R, p = T[:3, :3], T[:3, 3]
        return _Inertia(self.mass, R @ self.com + p, R @ self.inertia @ R.T)

    def __add__(self, other: _Inertia) -> _Inertia:
        m = self.mass + other.mass
        if m == 0.0:
            return _Inertia()
        c = (self.mass * self.com + other.mass * other.com) / m

        def shifted(b: _Inertia) -> np.ndarray:
            d = b.com - c
            return b.inertia + b.mass * (d @ d * np.eye(3) - np.outer(d, d))

        return _Inertia(m, c, shifted(self) + shifted(other))


def _link_inertia(link: ET.Element) -> _Inertia:
    inertial = link.find("inertial")
    if inertial is None:
        return _Inertia()
    T = _origin(inertial.find("origin"))
    mass = float(inertial.find("mass").get("value"))
    a = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
    Ic = np.array(
        [
            [a["ixx"], a["ixy"], a["ixz"]],
            [a["ixy"], a["iyy"], a["iyz"]],
            [a["ixz"], a["iyz"], a["izz"]],
        ]
    )
    return _Inertia(mass, np.zeros(3), Ic).transformed(T)


def _read_toml(name: str) -> dict:
    return models.read_toml(name)


# --------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------


@pytree_dataclass
class Robot:
    """A serial-chain robot with flexible joints, folded to its active joints.

    Attributes:
        name: "panda" or "panda_planar".
        joint_names: active URDF joint names, in q order (tuple of n).
        locked: URDF joint name -> locked value, for every other movable joint.
        n: number of active joints.
        end_effector: "flat" or None.
        planar: True when all active axes are parallel (motion in the base x-z plane).
        T_fixed: [n, 4, 4] constant transforms, previous joint frame -> joint i frame.
        axis: [n, 3] joint axes in their own frames (unit).
        mass: [n] composite body masses.
        com: [n, 3] composite centres of mass, in the frame after joint i.
        inertia: [n, 3, 3] composite inertias about the centre of mass, same frame.
        T_ee: [4, 4] plate (or, without plate, flange) frame in the last body's frame.
        corners: [n_c, 3] contact points (plate corners) in the last body's frame.
        B, K, D: [n] reflected motor inertia, joint stiffness, joint damping (eq. 1).
        gravity_vec: [3] gravity in the base frame.
        lower, upper: [n] URDF joint position limits.
        pp: closed-form planar constants (``jaxmon._src.model.planar.PlanarParams``) of a planar
            robot.
    """

    name: str = static_field()
    joint_names: tuple = static_field()
    locked: tuple = static_field()  # tuple of (name, value) pairs: hashable; see `locked_dict`
    n: int = static_field()
    end_effector: str | None = static_field()
    planar: bool = static_field()
    T_fixed: jax.Array = None
    axis: jax.Array = None
    mass: jax.Array = None
    com: jax.Array = None
    inertia: jax.Array = None
    T_ee: jax.Array = None
    corners: jax.Array = None
    B: jax.Array = None
    K: jax.Array = None
    D: jax.Array = None
    gravity_vec: jax.Array = None
    lower: jax.Array = None
    upper: jax.Array = None
    # jaxmon._src.model.planar.PlanarParams for planar robots (closed-form fast path)
    pp: Any = None

    @property
    def locked_dict(self) -> dict[str, float]:
        """URDF joint name -> locked value, for every movable joint that is not active."""
        return dict(self.locked)

    @property
    def n_c(self) -> int:
        """Number of contact points."""
        return int(self.corners.shape[0])

    def astype(self, dtype: Any) -> Robot:
        """The same robot with every float array cast to ``dtype`` (e.g. jnp.float32)."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)


def load_robot(name: str = "panda_planar", end_effector: str | None = "flat") -> Robot:
    """Load the Panda from example-robot-data's URDF.

    Args:
        name: "panda" (7 arm joints active, fingers locked at 0) or "panda_planar" (joints 2, 4,
            6 active; 1, 3, 5 locked at 0; 7 locked at pi/4; fingers at 0), so that the plate
            moves in the vertical x-z plane of the base.
        end_effector: "flat" adds the flat plate of ``flat_end_effector.toml`` (2 corner
            contact points for the planar model, 4 for the full one); None keeps exactly the
            URDF's inertias (contact points: none; the end-effector frame is the flange).

    Returns:
        A float64 ``Robot`` (use ``robot.astype(jnp.float32)`` for float32).
    """
    if name not in ROBOT_NAMES:
        raise ValueError(f"unknown robot {name!r}; allowed: {', '.join(ROBOT_NAMES)}")
    if end_effector not in END_EFFECTORS:
        raise ValueError(f"unknown end_effector {end_effector!r}; allowed: 'flat' or None")
    return _load_robot_cached(name, end_effector)


@functools.lru_cache(maxsize=None)
def _load_robot_cached(name: str, end_effector: str | None) -> Robot:
    # Concrete arrays even when first called inside a jit trace (the robot is cached).
    with jax.ensure_compile_time_eval():
        return _build_robot(name, end_effector)


def _build_robot(name: str, end_effector: str | None) -> Robot:
    root = ET.parse(panda_urdf_path()).getroot()
    links = {lk.get("name"): lk for lk in root.findall("link")}
    joints = root.findall("joint")
    children: dict[str, list[ET.Element]] = {}
    for j in joints:
        children.setdefault(j.find("parent").get("link"), []).append(j)
    movable = [j.get("name") for j in joints if j.get("type") != "fixed"]
    if name == "panda":
        active = [f"panda_joint{i}" for i in range(1, 8)]
        lock_values = {}
    else:
        active = ["panda_joint2", "panda_joint4", "panda_joint6"]
        lock_values = {"panda_joint7": PLANAR_Q7}
    locked = {jn: lock_values.get(jn, 0.0) for jn in movable if jn not in active}

    # Walk the tree from the root; the active joints form a chain.
    child_links = {j.find("child").get("link") for j in joints}
    (root_link,) = [ln for ln in links if ln not in child_links]
    n = len(active)
    bodies = [_Inertia() for _ in range(n)]
    T_fixed = [np.eye(4) for _ in range(n)]
    axes = [np.zeros(3) for _ in range(n)]
    link_frame: dict[str, tuple[int, np.ndarray]] = {}  # link -> (body index, T body<-link)

    def visit(link: str, body: int, T: np.ndarray) -> None:
        link_frame[link] = (body, T)
        if body >= 0:
            bodies[body] = bodies[body] + _link_inertia(links[link]).transformed(T)
        for j in children.get(link, []):
            jname, jtype = j.get("name"), j.get("type")
            To = T @ _origin(j.find("origin"))
            ax_el = j.find("axis")
            ax = np.array([float(v)
                           for v in (ax_el.get("xyz") if ax_el is not None else "1 0 0").split()])
            child = j.find("child").get("link")
            if jname in active:
                i = active.index(jname)
                if i != body + 1:
                    raise ValueError(f"active joints are not a serial chain at {jname}")
                T_fixed[i] = To
                axes[i] = ax / np.linalg.norm(ax)
                visit(child, i, np.eye(4))
            else:
                value = locked.get(jname, 0.0)
                visit(child, body, To @ _joint_motion(jtype, ax, value))

    visit(root_link, -1, np.eye(4))
    limits = {}
    for j in joints:
        lim = j.find("limit")
        if lim is not None:
            limits[j.get("name")] = (float(lim.get("lower", "-inf")),
                                     float(lim.get("upper", "inf")))

    # End effector.
    if end_effector == "flat":
        ee = _read_toml("flat_end_effector.toml")
        body, T_pl = link_frame[ee["parent"]]
        if body != n - 1:
            raise ValueError("the plate's parent link must hang from the last active joint")
        plate = _Inertia(ee["mass"], ee["center"], np.diag(ee["inertia"])).transformed(T_pl)
        bodies[-1] = bodies[-1] + plate
        T_ee = T_pl.copy()
        T_ee[:3, 3] = T_pl[:3, :3] @ np.asarray(ee["center"]) + T_pl[:3, 3]
        key = "corners_planar" if name == "panda_planar" else "corners_full"
        c = np.asarray(ee[key], float)
        corners = (T_pl[:3, :3] @ c.T).T + T_pl[:3, 3]
    else:
        _, T_ee = link_frame["panda_link8"]
        corners = np.zeros((0, 3))

    params = _read_toml("panda_flexible.toml")["joints"]
    B = np.array([params[j]["B"] for j in active], float)
    K = np.array([params[j]["K"] for j in active], float)
    D = np.array([params[j]["D"] for j in active], float)

    # Planar iff every active axis is parallel to one base direction at q = 0 (true for all q
    # then, since rotations about parallel axes keep them parallel).
    R = np.eye(3)
    world_axes = []
    for i in range(n):
        R = R @ T_fixed[i][:3, :3]
        world_axes.append(R @ axes[i])
    is_planar = bool(all(abs(abs(world_axes[0] @ a) - 1.0) < 1e-12 for a in world_axes))

    f64 = lambda x: jnp.asarray(np.asarray(x, float), jnp.float64)  # noqa: E731
    pp = None
    if is_planar:
        pp_np = planar.from_robot_arrays(
            np.stack(T_fixed), np.stack(axes), [b.mass for b in bodies],
            np.stack([b.com for b in bodies]), np.stack([b.inertia for b in bodies]),
            T_ee, corners, GRAVITY,
        )
        pp = planar.PlanarParams(*(f64(x) for x in pp_np))
    return Robot(
        name=name,
        joint_names=tuple(active),
        locked=tuple(sorted(locked.items())),
        n=n,
        end_effector=end_effector,
        planar=is_planar,
        T_fixed=f64(np.stack(T_fixed)),
        axis=f64(np.stack(axes)),
        mass=f64([b.mass for b in bodies]),
        com=f64(np.stack([b.com for b in bodies])),
        inertia=f64(np.stack([b.inertia for b in bodies])),
        T_ee=f64(T_ee),
        corners=f64(corners),
        B=f64(B),
        K=f64(K),
        D=f64(D),
        gravity_vec=f64(GRAVITY),
        lower=f64([limits[j][0] for j in active]),
        upper=f64([limits[j][1] for j in active]),
        pp=pp,
    )


# --------------------------------------------------------------------------------------------
# Kinematics and dynamics (pure JAX, one configuration)
# --------------------------------------------------------------------------------------------


def check_q(robot: Robot, q: jax.Array, what: str = "q") -> jax.Array:
    """``q`` as an array of shape ``(robot.n,)`` (one configuration); ValueError naming ``what``
    otherwise (shapes are static, so this works on traced values too)."""
    q = jnp.asarray(q)
    if q.shape != (robot.n,):
        raise ValueError(
            f"{what} has shape {q.shape}; robot {robot.name!r} needs shape ({robot.n},) "
            f"(one configuration; use jax.vmap for batches)"
        )
    return q


def _rot(axis: jax.Array, angle: jax.Array) -> jax.Array:
    """Rodrigues' rotation about a unit ``axis``."""
    x, y, z = axis[0], axis[1], axis[2]
    zero = jnp.zeros_like(x)
    Kx = jnp.array([[zero, -z, y], [z, zero, -x], [-y, x, zero]])
    s, c = jnp.sin(angle), jnp.cos(angle)
    return jnp.eye(3, dtype=Kx.dtype) + s * Kx + (1 - c) * (Kx @ Kx)


def body_frames(robot: Robot, q: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """World rotation and origin of every active body frame, and the joint axes in the world.

    Returns:
        R: [n, 3, 3], p: [n, 3] (joint origins), z: [n, 3] (world joint axes).
    """
    q = check_q(robot, q)
    R = jnp.eye(3, dtype=q.dtype)
    p = jnp.zeros(3, dtype=q.dtype)
    Rs, ps, zs = [], [], []
    for i in range(robot.n):
        Tf = robot.T_fixed[i]
        p = p + R @ Tf[:3, 3]
        R = R @ Tf[:3, :3]
        zs.append(R @ robot.axis[i])
        R = R @ _rot(robot.axis[i], q[i])
        Rs.append(R)
        ps.append(p)
    return jnp.stack(Rs), jnp.stack(ps), jnp.stack(zs)


def _point_jacobian(p_joint: jax.Array, z: jax.Array, point: jax.Array, upto: int) -> jax.Array:
    """Linear Jacobian [3, n] of a world point rigidly attached to body ``upto``."""
    n = z.shape[0]
    cols = jnp.cross(z, point[None, :] - p_joint)  # [n, 3]
    mask = (jnp.arange(n) <= upto)[:, None]
    return jnp.where(mask, cols, 0.0).T


def mass_matrix_3d(robot: Robot, q: jax.Array) -> jax.Array:
    """M(q) [n, n] by the general 3-D Jacobian sum (any chain)."""
    R, p, z = body_frames(robot, q)
    n = robot.n
    M = jnp.zeros((n, n), dtype=R.dtype)
    for i in range(n):
        c = p[i] + R[i] @ robot.com[i]
        Jv = _point_jacobian(p, z, c, i)
        Jw = jnp.where((jnp.arange(n) <= i)[:, None], z, 0.0).T
        Iw = R[i] @ robot.inertia[i] @ R[i].T
        M = M + robot.mass[i] * Jv.T @ Jv + Jw.T @ Iw @ Jw
    return M


def gravity_3d(robot: Robot, q: jax.Array) -> jax.Array:
    """g(q) [n] by the general 3-D path."""
    R, p, z = body_frames(robot, q)
    g = jnp.zeros(robot.n, dtype=R.dtype)
    for i in range(robot.n):
        c = p[i] + R[i] @ robot.com[i]
        g = g - robot.mass[i] * _point_jacobian(p, z, c, i).T @ robot.gravity_vec
    return g


def coriolis_matrix(robot: Robot, q: jax.Array, qd: jax.Array) -> jax.Array:
    """Coriolis matrix C(q, qd) [n, n] from the Christoffel symbols of M.

    C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k, so that dM/dt - 2C is
    skew-symmetric and dM/dt = C + C^T (the property eq. (6) relies on).
    """
    q = check_q(robot, q)
    qd = check_q(robot, qd, "qd")
    dM = jax.jacfwd(lambda x: mass_matrix(robot, x))(q)  # dM[i, j, k] = dM_ij / dq_k
    return 0.5 * (
        jnp.einsum("ijk,k->ij", dM, qd)
        + jnp.einsum("ikj,k->ij", dM, qd)
        - jnp.einsum("jki,k->ij", dM, qd)
    )


def coriolis_transpose_qd(robot: Robot, q: jax.Array, qd: jax.Array) -> jax.Array:
    """C(q, qd)^T qd = 1/2 d(qd^T M(q) qd)/dq, the term of the momentum observer eq. (6)."""
    q = check_q(robot, q)
    qd = check_q(robot, qd, "qd")
    if _use_planar(robot):
        return planar.coriolis_transpose_qd(robot.pp, q, qd)
    return jax.grad(lambda x: 0.5 * qd @ mass_matrix(robot, x) @ qd)(q)


def inverse_dynamics_3d(robot: Robot, q: jax.Array, qd: jax.Array, qdd: jax.Array) -> jax.Array:
    """M(q) qdd + C(q, qd) qd + g(q) by the 3-D recursive Newton-Euler algorithm (world frame)."""
    q = check_q(robot, q)
    qd = check_q(robot, qd, "qd")
    qdd = check_q(robot, qdd, "qdd")
    R, p, z = body_frames(robot, q)
    n = robot.n
    w = jnp.zeros(3, dtype=R.dtype)
    dw = jnp.zeros(3, dtype=R.dtype)
    a = -robot.gravity_vec.astype(R.dtype)  # base acceleration: gravity as a fictitious lift
    p_prev = jnp.zeros(3, dtype=R.dtype)
    forces, moments, coms = [], [], []
    for i in range(n):
        d = p[i] - p_prev
        a = a + jnp.cross(dw, d) + jnp.cross(w, jnp.cross(w, d))  # joint-origin acceleration
        dw = dw + z[i] * qdd[i] + jnp.cross(w, z[i] * qd[i])
        w = w + z[i] * qd[i]
        rc = R[i] @ robot.com[i]
        ac = a + jnp.cross(dw, rc) + jnp.cross(w, jnp.cross(w, rc))
        Iw = R[i] @ robot.inertia[i] @ R[i].T
        forces.append(robot.mass[i] * ac)
        moments.append(Iw @ dw + jnp.cross(w, Iw @ w))
        coms.append(rc)
        p_prev = p[i]
    tau = [None] * n
    f = jnp.zeros(3, dtype=R.dtype)
    m = jnp.zeros(3, dtype=R.dtype)
    for i in reversed(range(n)):
        if i < n - 1:
            m = m + jnp.cross(p[i + 1] - p[i], f)  # moment of the child's force about o_i
        f = f + forces[i]
        m = m + moments[i] + jnp.cross(coms[i], forces[i])
        tau[i] = z[i] @ m
    return jnp.stack(tau)


def _use_planar(robot: Robot) -> bool:
    return robot.planar and robot.pp is not None


def mass_matrix(robot: Robot, q: jax.Array) -> jax.Array:
    """Joint-space inertia matrix M(q) [n, n] of the rigid links (eq. 1; no motor inertia).

    Planar robots use the exact closed-form planar chain (``jaxmon._src.model.planar``), others the
    3-D path.
    """
    q = check_q(robot, q)
    if _use_planar(robot):
        return planar.mass_matrix(robot.pp, q)
    return mass_matrix_3d(robot, q)


def gravity(robot: Robot, q: jax.Array) -> jax.Array:
    """Gravity torques g(q) [n] (eq. 1: M qdd + C qd + g = tau)."""
    q = check_q(robot, q)
    if _use_planar(robot):
        return planar.gravity(robot.pp, q)
    return gravity_3d(robot, q)


def inverse_dynamics(robot: Robot, q: jax.Array, qd: jax.Array, qdd: jax.Array) -> jax.Array:
    """M(q) qdd + C(q, qd) qd + g(q) by the recursive Newton-Euler algorithm."""
    q = check_q(robot, q)
    qd = check_q(robot, qd, "qd")
    qdd = check_q(robot, qdd, "qdd")
    if _use_planar(robot):
        return planar.inverse_dynamics(robot.pp, q, qd, qdd)
    return inverse_dynamics_3d(robot, q, qd, qdd)


def bias_forces(robot: Robot, q: jax.Array, qd: jax.Array) -> jax.Array:
    """C(q, qd) qd + g(q) [n], by Newton-Euler (cheaper than forming C)."""
    return inverse_dynamics(robot, q, qd, jnp.zeros_like(jnp.asarray(q)))


def ee_pose(robot: Robot, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World position [3] and rotation [3, 3] of the plate centre (flange without plate)."""
    R, p, _ = body_frames(robot, q)
    T = robot.T_ee
    return p[-1] + R[-1] @ T[:3, 3], R[-1] @ T[:3, :3]


def planar_pose(robot: Robot, q: jax.Array) -> jax.Array:
    """Task-space pose (x, z, phi) [3] of the plate centre in the base x-z plane.

    phi is the angle of the plate's x axis in the x-z plane, counter-clockwise with x to the
    right and z up: the plate's x axis is (cos phi, 0, sin phi). phi = 0 is the plate lying flat
    (face down), and a surface of inclination beta (tangent (cos beta, 0, sin beta)) is met
    flat when phi = beta.
    """
    pos, R = ee_pose(robot, q)
    phi = jnp.arctan2(R[2, 0], R[0, 0])
    return jnp.stack([pos[0], pos[2], phi])


def corner_positions(robot: Robot, q: jax.Array) -> jax.Array:
    """World positions [n_c, 3] of the plate's contact corners."""
    R, p, _ = body_frames(robot, q)
    return p[-1][None, :] + robot.corners @ R[-1].T


def corner_jacobians(robot: Robot, q: jax.Array) -> jax.Array:
    """Linear Jacobians [n_c, 3, n] of the plate's contact corners."""
    R, p, z = body_frames(robot, q)
    pts = p[-1][None, :] + robot.corners @ R[-1].T
    return jax.vmap(lambda c: _point_jacobian(p, z, c, robot.n - 1))(pts)


def ee_jacobian(robot: Robot, q: jax.Array) -> jax.Array:
    """Geometric Jacobian [6, n] (linear; angular) of the plate centre, world frame."""
    R, p, z = body_frames(robot, q)
    c = p[-1] + R[-1] @ robot.T_ee[:3, 3]
    return jnp.concatenate([_point_jacobian(p, z, c, robot.n - 1), z.T], axis=0)
