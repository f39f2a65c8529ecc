"""Planar closed-loop model of the reference: kinematics, dynamics, contact, plant integration.

Plain Python floats on purpose: for n = 3 joints NumPy's per-call overhead would dominate the
6000 fine plant steps of a scenario. Nothing here imports jaxmon's JAX code.

The constants come from the reference's own 3-D model (:mod:`jaxmon.reference.robot`) at
q = 0: for "panda_planar" every active axis is +-y, so every point of body i moves in the x-z
plane by the rotation Rot(psi_i), psi_i = sum_{j <= i} s_j q_j, about the current joint
origin o_i, with s_j = -(axis_j . y) (a rotation about +y turns the (x, z) plane clockwise).

Dynamics in the Jacobian (Lagrangian) form rather than by a recursion: with Jc_i the centre of
mass Jacobians (column j <= i: s_j perp(c_i - o_j), perp(x, z) = (-z, x)) and the body angular
rate omega_i = sum_{j <= i} s_j qd_j (a constant Jacobian in the plane, so no rotational
velocity-product terms),

    M = sum_i m_i Jc_i^T Jc_i + I_i jw_i^T jw_i,        jw_i = (s_0, .., s_i, 0, ..),
    C qd + g = sum_i m_i Jc_i^T (a_c,i + (0, g)),      a_c,i = d(Jc_i)/dt qd
             = -sum_{j < i} omega_j^2 Rot(psi_j) l_j - omega_i^2 Rot(psi_i) d_i.

Contact (Hunt-Crossley with regularised Coulomb friction, as ``jaxmon._src.plant.contact``
documents it): penetration delta = -(P - S) . n of a corner P below the plane through S with
unit normal n, rate ddelta = -J_N qd, and F = k_c s^(3/2) max(0, 1 + c_hc ddelta) with the
softplus gap s = delta0 log(1 + exp(delta / delta0)); the corner's velocity along the surface's
in-plane direction t = (n_z, -n_x) is v_t = J_T qd, its friction force
F_t = -mu F v_t / sqrt(v_t^2 + v_s^2), and tau_ext = sum_c J_N,c^T F_c + J_T,c^T F_t,c.

The plant, eq. (1): M qdd + C qd + g = tau_J + D (thd - qd) + tau_ext,
B thdd = tau_act - tau_J - D (thd - qd), tau_J = K (theta - q), one semi-implicit Euler step:
velocities from the accelerations at the current state, then positions from the new velocities.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET

import numpy as np

from jaxmon.reference.robot import RobotModel, body_poses, panda_urdf

__all__ = [
    "PlanarChain",
    "PlantParams",
    "contact_forces",
    "contact_torques",
    "hunt_crossley",
    "integrate",
    "joint_limits",
    "planar_chain",
    "planar_dynamics",
    "planar_fk",
    "planar_ik",
    "task_jacobian",
    "task_state",
]


@dataclasses.dataclass(frozen=True)
class PlanarChain:
    """Constants of the planar chain, (x, z) components, as Python floats.

    Attributes:
        n: number of joints.
        o0: first joint origin.
        links: [n] l_i = o_{i+1} - o_i at q = 0 (the last one: joint n -> plate centre).
        d: [n] joint i -> centre of mass of body i at q = 0.
        mass, inertia: [n] body masses and inertias about the y axis through the com.
        s: [n] axis signs (+1: counter-clockwise in the x-z plane, z up).
        corners: [n_c] joint n -> contact corner at q = 0.
        phi0: plate angle at q = 0 (phi = phi0 + psi_n).
        face: contact-face centre minus plate centre with the plate flat (phi = 0).
        lower, upper: [n] URDF joint limits.
        g: gravity magnitude (along -z).
    """

    n: int
    o0: tuple
    links: tuple
    d: tuple
    mass: tuple
    inertia: tuple
    s: tuple
    corners: tuple
    phi0: float
    face: tuple
    lower: tuple
    upper: tuple
    g: float


def joint_limits(names: tuple) -> tuple[tuple, tuple]:
    """(lower, upper) position limits [rad] of the named URDF joints (inf where none)."""
    root = ET.parse(panda_urdf()).getroot()
    lim = {}
    for j in root.iter("joint"):
        el = j.find("limit")
        if el is not None:
            lim[j.get("name")] = (float(el.get("lower", "-inf")), float(el.get("upper", "inf")))
    lo = tuple(lim.get(nm, (-math.inf, math.inf))[0] for nm in names)
    hi = tuple(lim.get(nm, (-math.inf, math.inf))[1] for nm in names)
    return lo, hi


_CHAINS: dict = {}


def planar_chain(robot: RobotModel) -> PlanarChain:
    """The planar constants of a reference robot whose active axes are all along +-y."""
    key = (robot.name, robot.end_effector, robot.plate)
    if key in _CHAINS:
        return _CHAINS[key]
    if not robot.planar or robot.n_c == 0:
        raise ValueError(
            f"robot {robot.name!r} (end_effector={robot.end_effector!r}) is not a planar chain "
            "with contact corners; the closed loop needs load_robot('panda_planar', 'flat')"
        )
    n = robot.n
    T = body_poses(robot, np.zeros(n))  # world poses at q = 0
    xz = lambda v: (float(v[0]), float(v[2]))
    axes = T[:, :3, 2]
    if np.abs(np.abs(axes[:, 1]) - 1.0).max() > 1e-12:
        raise ValueError("the planar closed loop needs every joint axis along the base y axis")
    s = tuple(float(-np.sign(a[1])) for a in axes)
    o = [T[i, :3, 3] for i in range(n)]
    R_last = T[-1, :3, :3]
    plate = R_last @ robot.ee_p + o[-1]
    nxt = o[1:] + [plate]
    coms = [T[i, :3, :3] @ robot.com[i] + o[i] for i in range(n)]
    inertia = tuple(
        float(axes[i] @ T[i, :3, :3] @ robot.Ic[i] @ T[i, :3, :3].T @ axes[i]) for i in range(n)
    )
    corners_w = [R_last @ c + o[-1] for c in robot.corners]
    R_plate = R_last @ robot.ee_R
    phi0 = math.atan2(R_plate[2, 0], R_plate[0, 0])
    fx, fz = xz(np.mean(corners_w, axis=0) - plate)
    c0, s0 = math.cos(phi0), math.sin(phi0)
    face = (c0 * fx + s0 * fz, -s0 * fx + c0 * fz)  # Rot(-phi0) (fx, fz)
    lower, upper = joint_limits(robot.joint_names)
    ch = PlanarChain(
        n=n,
        o0=xz(o[0]),
        links=tuple(xz(nxt[i] - o[i]) for i in range(n)),
        d=tuple(xz(coms[i] - o[i]) for i in range(n)),
        mass=tuple(float(m) for m in robot.mass),
        inertia=inertia,
        s=s,
        corners=tuple(xz(c - o[-1]) for c in corners_w),
        phi0=phi0,
        face=face,
        lower=lower,
        upper=upper,
        g=float(-robot.g_vec[2]),
    )
    _CHAINS[key] = ch
    return ch


# ------------------------------------------------------------------------------------------
# Kinematics
# ------------------------------------------------------------------------------------------


def _angles(ch: PlanarChain, q) -> tuple[list, list, list]:
    psi, cs, sn, acc = [], [], [], 0.0
    for si, qi in zip(ch.s, q):
        acc += si * qi
        psi.append(acc)
        cs.append(math.cos(acc))
        sn.append(math.sin(acc))
    return psi, cs, sn


def _origins(ch: PlanarChain, cs: list, sn: list) -> list:
    """Joint origins o_0 .. o_{n-1} and the plate centre o_n."""
    ox, oz = ch.o0
    o = [(ox, oz)]
    for (lx, lz), c, s in zip(ch.links, cs, sn):
        ox += c * lx - s * lz
        oz += s * lx + c * lz
        o.append((ox, oz))
    return o


def planar_fk(ch: PlanarChain, q) -> list:
    """(x, z, phi) of the plate centre at q."""
    psi, cs, sn = _angles(ch, q)
    x, z = _origins(ch, cs, sn)[-1]
    return [x, z, ch.phi0 + psi[-1]]


def task_jacobian(ch: PlanarChain, q) -> list:
    """d(x, z, phi)/dq of the plate centre, [3][n] nested lists."""
    _, cs, sn = _angles(ch, q)
    o = _origins(ch, cs, sn)
    px, pz = o[-1]
    return [
        [-s * (pz - oj[1]) for s, oj in zip(ch.s, o)],
        [s * (px - oj[0]) for s, oj in zip(ch.s, o)],
        list(ch.s),
    ]


def task_state(ch: PlanarChain, q, qd) -> tuple[list, list, list, list]:
    """(x [3], xd [3], J [3][n], Jdot qd [3]) of the plate centre in (x, z, phi)."""
    psi, cs, sn = _angles(ch, q)
    o = _origins(ch, cs, sn)
    px, pz = o[-1]
    J = [
        [-s * (pz - oj[1]) for s, oj in zip(ch.s, o)],
        [s * (px - oj[0]) for s, oj in zip(ch.s, o)],
        list(ch.s),
    ]
    xd = [sum(a * b for a, b in zip(row, qd)) for row in J]
    # P = o_0 + sum_i Rot(psi_i) l_i, so with qdd = 0: Pdd = -sum_i omega_i^2 Rot(psi_i) l_i
    ax = az = w = 0.0
    for i in range(ch.n):
        w += ch.s[i] * qd[i]
        w2 = w * w
        ax -= w2 * (o[i + 1][0] - o[i][0])
        az -= w2 * (o[i + 1][1] - o[i][1])
    return [px, pz, ch.phi0 + psi[-1]], xd, J, [ax, az, 0.0]


def _acos(c: float) -> float:
    return math.acos(c) if -1.0 <= c <= 1.0 else math.nan  # unreachable (or NaN) -> NaN


def _wrap(a: float) -> float:
    """a into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _elbow(ch: PlanarChain) -> float:
    """Sign of the law-of-cosines branch: the one through the middle of joint 2's limits."""
    (ax, az), (bx, bz) = ch.links[0], ch.links[1]
    mid = 0.5 * (ch.lower[1] + ch.upper[1])
    theta = _wrap(ch.s[1] * mid + math.atan2(bz, bx) - math.atan2(az, ax))
    return 1.0 if theta >= 0 else -1.0


def planar_ik(ch: PlanarChain, pose) -> list:
    """Exact inverse kinematics (x, z, phi) -> q of the 3-joint planar chain (NaN if unreachable).

    psi_3 = phi - phi0 fixes the wrist point w = P - o_0 - Rot(psi_3) l_3 = Rot(psi_1) l_1 +
    Rot(psi_2) l_2; the law of cosines gives the angle between the two link vectors (branch:
    :func:`_elbow`), atan2 the rest.
    """
    if ch.n != 3:
        raise ValueError(f"planar_ik needs a 3-joint chain, got n = {ch.n}")
    x, z, phi = (float(v) for v in pose)
    (ax, az), (bx, bz), (cx, cz) = ch.links
    psi3 = phi - ch.phi0
    c3, s3 = math.cos(psi3), math.sin(psi3)
    wx = x - ch.o0[0] - (c3 * cx - s3 * cz)
    wz = z - ch.o0[1] - (s3 * cx + c3 * cz)
    la2, lb2 = ax * ax + az * az, bx * bx + bz * bz
    theta = _elbow(ch) * _acos((wx * wx + wz * wz - la2 - lb2) / (2.0 * math.sqrt(la2 * lb2)))
    # angle between l_2 and l_1 after the rotations: theta = gamma + ang(l_2) - ang(l_1)
    gamma = theta - (math.atan2(bz, bx) - math.atan2(az, ax))
    cg, sg = math.cos(gamma), math.sin(gamma)
    vx, vz = ax + cg * bx - sg * bz, az + sg * bx + cg * bz  # Rot(-psi_1) w
    psi1 = _wrap(math.atan2(wz, wx) - math.atan2(vz, vx))
    psi2 = psi1 + gamma
    s = ch.s
    return [s[0] * psi1, s[1] * (psi2 - psi1), s[2] * (psi3 - psi2)]


# ------------------------------------------------------------------------------------------
# Dynamics
# ------------------------------------------------------------------------------------------


def _dynamics(ch: PlanarChain, cs: list, sn: list, o: list, qd) -> tuple[list, list]:
    """M [n][n] and C qd + g [n] (see the module docstring) at the configuration of (cs, sn, o)."""
    n = ch.n
    s = ch.s
    g = ch.g
    M = [[0.0] * n for _ in range(n)]
    h = [0.0] * n
    w = 0.0
    # centripetal acceleration of joint origin o_i (qdd = 0), accumulated outwards
    aox = aoz = 0.0
    for i in range(n):
        c, si = cs[i], sn[i]
        dx, dz = ch.d[i]
        rx, rz = c * dx - si * dz, si * dx + c * dz  # Rot(psi_i) d_i
        cx, cz = o[i][0] + rx, o[i][1] + rz
        w += s[i] * qd[i]
        w2 = w * w
        acx, acz = aox - w2 * rx, aoz - w2 * rz + g  # a_c,i + (0, g)
        m, inertia = ch.mass[i], ch.inertia[i]
        Jx = [-s[j] * (cz - o[j][1]) for j in range(i + 1)]
        Jz = [s[j] * (cx - o[j][0]) for j in range(i + 1)]
        for j in range(i + 1):
            mjx, mjz = m * Jx[j], m * Jz[j]
            h[j] += mjx * acx + mjz * acz
            row = M[j]
            for k in range(j, i + 1):
                row[k] += mjx * Jx[k] + mjz * Jz[k] + inertia * s[j] * s[k]
        aox -= w2 * (o[i + 1][0] - o[i][0])
        aoz -= w2 * (o[i + 1][1] - o[i][1])
    for j in range(n):
        for k in range(j):
            M[j][k] = M[k][j]
    return M, h


def planar_dynamics(ch: PlanarChain, q, qd) -> tuple[list, list]:
    """(M(q) [n][n], C(q, qd) qd + g(q) [n]) of the planar chain (nested lists)."""
    _, cs, sn = _angles(ch, q)
    return _dynamics(ch, cs, sn, _origins(ch, cs, sn), qd)


def solve(A: list, b: list) -> list:
    """x with A x = b for a small square A [n][n]: Gaussian elimination with partial pivoting."""
    n = len(b)
    a = [list(row) + [bi] for row, bi in zip(A, b)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(a[r][c]))
        if p != c:
            a[c], a[p] = a[p], a[c]
        piv = a[c][c]
        if piv == 0.0:  # singular (or NaN pivots): no solution
            return [math.nan] * n
        for r in range(c + 1, n):
            f = a[r][c] / piv
            if f != 0.0:
                ar, ac = a[r], a[c]
                for k in range(c, n + 1):
                    ar[k] -= f * ac[k]
    x = [0.0] * n
    for r in reversed(range(n)):
        acc = a[r][n]
        for k in range(r + 1, n):
            acc -= a[r][k] * x[k]
        x[r] = acc / a[r][r]
    return x


def _solve_spd(M: list, b: list) -> list:
    """x with M x = b, M symmetric positive definite: elimination without pivoting (LDL^T)."""
    n = len(b)
    a = [list(row) for row in M]
    y = list(b)
    for c in range(n):
        piv = a[c][c]
        for r in range(c + 1, n):
            f = a[r][c] / piv
            ar, ac = a[r], a[c]
            for k in range(c + 1, n):
                ar[k] -= f * ac[k]
            y[r] -= f * y[c]
    x = [0.0] * n
    for r in reversed(range(n)):
        acc = y[r]
        for k in range(r + 1, n):
            acc -= a[r][k] * x[k]
        x[r] = acc / a[r][r]
    return x


# ------------------------------------------------------------------------------------------
# Contact and the plant
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PlantParams:
    """The TRUE plant of a scenario (Python floats).

    Attributes:
        B, K, D: [n] motor inertia, joint stiffness (model error included), joint damping.
        surf: (x, z) a point of the surface; normal: (n_x, n_z) its upward unit normal.
        k_c, c_hc, delta0: Hunt-Crossley stiffness, damping and softplus width.
        mu, v_stick: Coulomb friction coefficient and the friction law's regularisation speed
            [m/s].
    """

    B: tuple
    K: tuple
    D: tuple
    surf: tuple
    normal: tuple
    k_c: float
    c_hc: float
    delta0: float
    mu: float = 0.0
    v_stick: float = 0.01


def _softplus_gap(delta: float, delta0: float) -> float:
    """s = delta0 log(1 + exp(delta / delta0)), without overflow."""
    x = delta / delta0
    return delta0 * (max(x, 0.0) + math.log1p(math.exp(-abs(x))))


def hunt_crossley(delta: float, ddelta: float, k_c: float, c_hc: float, delta0: float) -> float:
    """Normal force F = k_c s^(3/2) max(0, 1 + c_hc ddelta), s the softplus gap (floats)."""
    s = _softplus_gap(delta, delta0)
    s15 = s * math.sqrt(s) if s > 0.0 else 0.0
    damp = 1.0 + c_hc * ddelta
    return k_c * s15 * (damp if not damp < 0.0 else 0.0)  # max(0, damp), NaN kept


def _hunt_crossley(delta: float, ddelta: float, p: PlantParams) -> float:
    return hunt_crossley(delta, ddelta, p.k_c, p.c_hc, p.delta0)


def _contact(ch: PlanarChain, p: PlantParams, cs: list, sn: list, o: list, qd) -> tuple:
    """Corner normal forces F [n_c] and tau_ext = sum_c J_N,c^T F_c + J_T,c^T F_t,c [n]."""
    n = ch.n
    nx, nz = p.normal
    sx, sz = p.surf
    c, s = cs[-1], sn[-1]
    ox, oz = o[n - 1]
    F = []
    tau = [0.0] * n
    for ex, ez in ch.corners:
        Px, Pz = ox + c * ex - s * ez, oz + s * ex + c * ez
        # n . (s_j perp(P - o_j))
        JN = [ch.s[j] * ((Px - o[j][0]) * nz - (Pz - o[j][1]) * nx) for j in range(n)]
        delta = -((Px - sx) * nx + (Pz - sz) * nz)
        ddelta = -sum(a * b for a, b in zip(JN, qd))
        f = _hunt_crossley(delta, ddelta, p)
        F.append(f)
        # along t = (n_z, -n_x): t . (s_j perp(P - o_j)) = -s_j (P - o_j) . n
        JT = [-ch.s[j] * ((Px - o[j][0]) * nx + (Pz - o[j][1]) * nz) for j in range(n)]
        v_t = sum(a * b for a, b in zip(JT, qd))
        f_t = -p.mu * f * v_t / math.sqrt(v_t * v_t + p.v_stick * p.v_stick)
        for j in range(n):
            tau[j] += JN[j] * f
            tau[j] += JT[j] * f_t
    return F, tau


def contact_forces(ch: PlanarChain, p: PlantParams, q, qd) -> list:
    """Corner normal forces [n_c] at the state (q, qd)."""
    _, cs, sn = _angles(ch, q)
    return _contact(ch, p, cs, sn, _origins(ch, cs, sn), qd)[0]


def contact_torques(ch: PlanarChain, p: PlantParams, q, qd) -> list:
    """The contact's joint torques tau_ext [n] at the state (q, qd): normal and friction."""
    _, cs, sn = _angles(ch, q)
    return _contact(ch, p, cs, sn, _origins(ch, cs, sn), qd)[1]


def integrate(
    ch: PlanarChain, p: PlantParams, x: tuple, tau_act: list, h: float, substeps: int
) -> tuple:
    """``substeps`` semi-implicit Euler steps of eq. (1) with tau_act held.

    Args:
        x: (q, qd, theta, theta_d), each a list of n floats.

    Returns:
        The new (q, qd, theta, theta_d).
    """
    q, qd, th, thd = (list(v) for v in x)
    n = ch.n
    rn = range(n)
    K, D, B = p.K, p.D, p.B
    for _ in range(substeps):
        _, cs, sn = _angles(ch, q)
        o = _origins(ch, cs, sn)
        M, hb = _dynamics(ch, cs, sn, o, qd)
        _, tau_ext = _contact(ch, p, cs, sn, o, qd)
        tau_J = [K[i] * (th[i] - q[i]) for i in rn]
        tau_D = [D[i] * (thd[i] - qd[i]) for i in rn]  # = D K^-1 dtau_J
        qdd = _solve_spd(M, [tau_J[i] + tau_D[i] + tau_ext[i] - hb[i] for i in rn])
        qd = [qd[i] + h * qdd[i] for i in rn]
        thd = [thd[i] + h * (tau_act[i] - tau_J[i] - tau_D[i]) / B[i] for i in rn]
        q = [q[i] + h * qd[i] for i in rn]
        th = [th[i] + h * thd[i] for i in rn]
    return q, qd, th, thd
