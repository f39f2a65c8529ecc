"""The planar chain (panda_planar), written once: kinematics, M(q), C qd + g, g(q), task terms.

When every active joint axis is parallel to the base y axis, every point moves in the x-z plane,
every body's angular velocity is omega_i = psi_dot_i about y, and the kinetic energy of body i is
1/2 m_i |v_ci|^2 + 1/2 I_i omega_i^2 with I_i = y^T I_i^world y (invariant under rotations about y).
The 3-D model therefore reduces EXACTLY to a planar chain:

    psi_i = sum_{j <= i} s_j q_j           (s_j = -axis_j . y: counter-clockwise, z up)
    o_{i+1} = o_i + Rot(psi_i) l_i          (joint origins; l_i the in-plane link vectors at q = 0)
    c_i = o_i + Rot(psi_i) d_i              (centres of mass)

which costs one sin/cos per joint and a few dozen multiply-adds instead of 3x3 rotation products.
The constants are read off the folded 3-D model at q = 0 (``from_robot_arrays``); tests check
every function against the general 3-D path (``jaxmon._src.model.robot``), Pinocchio and the NumPy
reference.

ONE implementation, two readings:

- the list form (``chain``, ``mass``, ``mass_rate``, ``bias``, ``gravity_terms``, ``corner``,
  ``point_jacobian``, ``task``, ``model_terms``) works on Python lists of scalars. It is what the
  closed loop runs: under ``vmap`` every quantity is one [B] array and a whole plant substep one
  elementwise loop over the batch (a per-scenario [n] vector would become a [B, n] array whose
  tiny minor axis XLA on CPU vectorises badly). Its constants ``c`` are either a
  :class:`ChainConsts` (Python floats, folded into the compiled step) or a :class:`PlanarParams`
  (arrays, traced): both are indexed the same way.
- the array API (``kinematics``, ``mass_matrix``, ``inverse_dynamics``, ``bias_forces``,
  ``gravity``, ``corners``, ``corner_jacobians``, ``coriolis_transpose_qd``, ``task_kinematics``,
  ``pose``) takes ``q: [n]`` and returns arrays; each unstacks, calls the list form, and stacks.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmon._src import perf
from jaxmon._src.numerics import sin_cos

GRAVITY = 9.81


class PlanarParams(NamedTuple):
    """Constants of the planar chain (arrays; a pytree).

    Attributes:
        o0: [2] first joint origin (x, z).
        links: [n, 2] in-plane vector from joint i to joint i + 1 at q = 0 (last row: joint n ->
            end-effector frame origin).
        d: [n, 2] joint i -> centre of mass of body i at q = 0.
        mass: [n]; I: [n] inertia about y through the centre of mass.
        s: [n] axis signs.
        corners: [n_c, 2] joint n -> contact corner at q = 0.
        g: () gravity magnitude (acts along -z).
    """

    o0: jax.Array
    links: jax.Array
    d: jax.Array
    mass: jax.Array
    I: jax.Array
    s: jax.Array
    corners: jax.Array
    g: jax.Array


class ChainConsts(NamedTuple):
    """The planar chain's constants as Python floats (static: folded into the compiled step).

    The same fields as :class:`PlanarParams`, as (nested) tuples; see :func:`with_last_body` for
    the traced plate.
    """

    o0: tuple
    links: tuple
    d: tuple
    mass: tuple
    I: tuple
    s: tuple
    corners: tuple
    g: float


def from_robot_arrays(T_fixed, axis, mass, com, inertia, T_ee, corners,
                      gravity_vec) -> PlanarParams:
    """Planar constants from the folded 3-D model's NumPy arrays (evaluated at q = 0)."""
    n = len(mass)
    R = np.eye(3)
    p = np.zeros(3)
    origins, Rs, axes = [], [], []
    for i in range(n):
        p = p + R @ T_fixed[i][:3, 3]
        R = R @ T_fixed[i][:3, :3]
        axes.append(R @ axis[i])
        origins.append(p.copy())
        Rs.append(R.copy())
    ee = origins[-1] + Rs[-1] @ T_ee[:3, 3]
    nxt = origins[1:] + [ee]
    xz = lambda v: np.array([v[0], v[2]])  # noqa: E731
    y = np.array([0.0, 1.0, 0.0])
    return PlanarParams(
        o0=xz(origins[0]),
        links=np.stack([xz(nxt[i] - origins[i]) for i in range(n)]),
        d=np.stack([xz(Rs[i] @ com[i]) for i in range(n)]),
        mass=np.asarray(mass, float),
        I=np.array([y @ Rs[i] @ inertia[i] @ Rs[i].T @ y for i in range(n)]),
        s=np.array([-(a @ y) for a in axes]),
        corners=np.stack([xz(Rs[-1] @ c) for c in corners]) if len(corners) else np.zeros((0, 2)),
        g=np.asarray(-gravity_vec[2], float),
    )


def chain_consts(pp: PlanarParams) -> ChainConsts:
    """Static Python-float copy of concrete planar constants."""

    def f(a):
        a = np.asarray(a)
        return tuple(map(tuple, a.tolist())) if a.ndim == 2 else tuple(a.tolist())

    return ChainConsts(
        f(pp.o0), f(pp.links), f(pp.d), f(pp.mass), f(pp.I), f(pp.s), f(pp.corners), float(pp.g)
    )


def with_last_body(cc: ChainConsts, pp: PlanarParams) -> ChainConsts:
    """``cc`` with the LAST body's mass, centre of mass and inertia taken from ``pp`` (traced).

    The plate (``jm.Params``'s ``plate_mass`` / ``plate_inertia``) only changes the last body;
    every other constant stays a Python float folded into the compiled step.
    """
    m, d, I = pp.mass[-1], pp.d[-1], pp.I[-1]
    return cc._replace(
        mass=cc.mass[:-1] + (m,), d=cc.d[:-1] + ((d[0], d[1]),), I=cc.I[:-1] + (I,)
    )


# --------------------------------------------------------------------------------------------
# The list form (THE implementation)
# --------------------------------------------------------------------------------------------


class Chain(NamedTuple):
    """Planar positions at one configuration, on scalars (lists over the bodies).

    Attributes:
        psi: [n] absolute body angles; cps, sps: [n] their cos / sin.
        o: [n + 1] joint origins (x, z) and the end-effector frame origin.
        com: [n] centres of mass (x, z).
    """

    psi: list
    cps: list
    sps: list
    o: list
    com: list


def rotate(c, s, v):
    """Rot(psi) v for v = (x, z), given cos psi and sin psi."""
    return (c * v[0] - s * v[1], s * v[0] + c * v[1])


def chain(c: Any, q: list) -> Chain:
    """Body angles, their cos / sin, joint origins and centres of mass."""
    n = len(c.mass)
    psi, cps, sps, acc = [], [], [], 0.0
    for i in range(n):
        acc = acc + c.s[i] * q[i]
        psi.append(acc)
        sin, cos = sin_cos(jnp.asarray(acc))
        cps.append(cos)
        sps.append(sin)
    cps, sps = perf.barrier((cps, sps))
    o = [(c.o0[0] + 0.0 * q[0], c.o0[1] + 0.0 * q[0])]
    com = []
    for i in range(n):
        dl = rotate(cps[i], sps[i], c.links[i])
        dc = rotate(cps[i], sps[i], c.d[i])
        com.append((o[i][0] + dc[0], o[i][1] + dc[1]))
        o.append((o[i][0] + dl[0], o[i][1] + dl[1]))
    return Chain(psi, cps, sps, o, com)


def mass(c: Any, o: list, com: list) -> list:
    """M_jk = s_j s_k sum_{i >= max(j, k)} [m_i (c_i - o_j).(c_i - o_k) + I_i]."""
    n = len(c.mass)
    M = [[None] * n for _ in range(n)]
    for j in range(n):
        for k in range(j, n):
            acc = 0.0
            for i in range(k, n):
                rj = (com[i][0] - o[j][0], com[i][1] - o[j][1])
                rk = (com[i][0] - o[k][0], com[i][1] - o[k][1])
                acc = acc + c.mass[i] * (rj[0] * rk[0] + rj[1] * rk[1]) + c.I[i]
            M[j][k] = M[k][j] = c.s[j] * c.s[k] * acc
    return M


def mass_rate(c: Any, q: list, qd: list) -> list:
    """dM/dt = dM/dq qd (forward mode), [n][n]."""

    def mass_of(qq):
        kin = chain(c, qq)
        return mass(c, kin.o, kin.com)

    return jax.jvp(mass_of, (q,), (qd,))[1]


def bias(c: Any, o: list, com: list, qd: list, qdd: list | None = None) -> list:
    """C(q, qd) qd + g(q) (+ M(q) qdd when ``qdd`` is given) by the planar Newton-Euler recursion.

    Gravity enters as a fictitious base acceleration; in the plane there is no gyroscopic term.
    """
    n = len(c.mass)
    w, al, wacc, aacc = [], [], 0.0, 0.0
    for i in range(n):
        wacc = wacc + c.s[i] * qd[i]
        w.append(wacc)
        if qdd is not None:
            aacc = aacc + c.s[i] * qdd[i]
            al.append(aacc)
    ax, az = 0.0, c.g
    Fx, Fz, Mo = [], [], []
    for i in range(n):
        rc = (com[i][0] - o[i][0], com[i][1] - o[i][1])
        w2 = w[i] * w[i]
        if qdd is None:
            fx = c.mass[i] * (ax - w2 * rc[0])
            fz = c.mass[i] * (az - w2 * rc[1])
        else:  # a + al perp(rc) - w^2 rc, perp(x, z) = (-z, x)
            fx = c.mass[i] * (ax - al[i] * rc[1] - w2 * rc[0])
            fz = c.mass[i] * (az + al[i] * rc[0] - w2 * rc[1])
        Fx.append(fx)
        Fz.append(fz)
        mo = rc[0] * fz - rc[1] * fx
        Mo.append(mo if qdd is None else c.I[i] * al[i] + mo)
        rl = (o[i + 1][0] - o[i][0], o[i + 1][1] - o[i][1])
        if qdd is None:
            ax, az = ax - w2 * rl[0], az - w2 * rl[1]
        else:
            ax, az = ax - al[i] * rl[1] - w2 * rl[0], az + al[i] * rl[0] - w2 * rl[1]
    hb = [None] * n
    fx, fz, m = 0.0, 0.0, 0.0
    for i in reversed(range(n)):
        if i < n - 1:
            rl = (o[i + 1][0] - o[i][0], o[i + 1][1] - o[i][1])
            m = m + rl[0] * fz - rl[1] * fx
        fx, fz = fx + Fx[i], fz + Fz[i]
        m = m + Mo[i]
        hb[i] = c.s[i] * m
    return hb


def gravity_terms(c: Any, o: list, com: list) -> list:
    """g_j = g s_j sum_{i >= j} m_i (c_i - o_j)_x  (dV/dq_j, V = g sum m_i z_ci)."""
    n = len(c.mass)
    return [
        c.g * c.s[j] * sum(c.mass[i] * (com[i][0] - o[j][0]) for i in range(j, n))
        for j in range(n)
    ]


def corner(c: Any, kin: Chain, e) -> tuple:
    """Position (x, z) of the point ``e`` (joint n -> point at q = 0) of the last body."""
    n = len(c.mass)
    de = rotate(kin.cps[n - 1], kin.sps[n - 1], e)
    return (kin.o[n - 1][0] + de[0], kin.o[n - 1][1] + de[1])


def point_jacobian(c: Any, o: list, P: tuple) -> list:
    """Linear Jacobian [2][n] of a point ``P`` of the last body: column j is s_j perp(P - o_j)."""
    n = len(c.mass)
    return [[c.s[j] * -(P[1] - o[j][1]) for j in range(n)],
            [c.s[j] * (P[0] - o[j][0]) for j in range(n)]]


def task(c: Any, kin: Chain, q: list, qd: list, phi0) -> tuple[list, list, list, list]:
    """(x, z, phi) of the end-effector frame origin, its rate, J [3][n] and Jdot qd [3].

    P = o_0 + sum_i Rot(psi_i) l_i, so J[:2, j] = s_j perp(P - o_j), J[2, j] = s_j and, with
    qdd = 0, the acceleration of P is Jdot qd = -sum_i psidot_i^2 Rot(psi_i) l_i.
    """
    n = len(c.mass)
    o = kin.o
    P = o[n]
    J = point_jacobian(c, o, P)
    J.append([c.s[j] + 0.0 * q[0] for j in range(n)])
    x = [P[0], P[1], phi0 + kin.psi[n - 1]]
    xd = [sum(J[a][j] * qd[j] for j in range(n)) for a in range(3)]
    w, wacc = [], 0.0
    for i in range(n):
        wacc = wacc + c.s[i] * qd[i]
        w.append(wacc)
    ax = -sum(w[i] ** 2 * (o[i + 1][0] - o[i][0]) for i in range(n))
    az = -sum(w[i] ** 2 * (o[i + 1][1] - o[i][1]) for i in range(n))
    return x, xd, J, [ax, az, 0.0 * ax]


class ModelTerms(NamedTuple):
    """The nominal model at a measured (q, qd), for the observer and the controller."""

    M: jax.Array  # [n, n]
    h: jax.Array  # [n] C qd + g
    CTqd_minus_g: jax.Array  # [n] C^T qd - g = dM/dt qd - (C qd + g)
    x: jax.Array  # [3] (x, z, phi) of the end-effector frame
    xd: jax.Array  # [3]
    J: jax.Array  # [3, n]
    Jdot_qd: jax.Array  # [3]


def _st(v):
    return jnp.stack(v)


def _st2(rows):
    return jnp.stack([jnp.stack(r) for r in rows])


def model_terms(c: Any, q: jax.Array, qd: jax.Array, phi0) -> ModelTerms:
    """M, C qd + g, C^T qd - g and the task kinematics at (q, qd), computed once."""
    n = len(c.mass)
    ql = [q[i] for i in range(n)]
    qdl = [qd[i] for i in range(n)]
    kin = chain(c, ql)
    o, com = perf.barrier((kin.o, kin.com))  # cos / sin: already a fusion point of chain
    cps, sps = kin.cps, kin.sps
    M = mass(c, o, com)
    hb = bias(c, o, com, qdl)
    Mdot = mass_rate(c, ql, qdl)
    CTg = [sum(Mdot[j][k] * qdl[k] for k in range(n)) - hb[j] for j in range(n)]
    x, xd, J, Jdot_qd = task(c, Chain(kin.psi, cps, sps, o, com), ql, qdl, phi0)
    return ModelTerms(
        M=_st2(M), h=_st(hb), CTqd_minus_g=_st(CTg), x=_st(x), xd=_st(xd), J=_st2(J),
        Jdot_qd=_st(Jdot_qd),
    )


# --------------------------------------------------------------------------------------------
# The array API (one configuration q [n]; the list form underneath)
# --------------------------------------------------------------------------------------------


class Kinematics(NamedTuple):
    """Planar positions at one configuration (arrays)."""

    psi: jax.Array  # [n] absolute body angles
    cs: jax.Array  # [n, 2] (cos psi, sin psi)
    o: jax.Array  # [n + 1, 2] joint origins and the end-effector frame origin
    c: jax.Array  # [n, 2] centres of mass


def _list(v: jax.Array) -> list:
    return [v[i] for i in range(v.shape[0])]


def _chain(pp: PlanarParams, q: jax.Array, kin: Kinematics | None) -> Chain:
    if kin is None:
        return chain(pp, _list(q))
    pts = lambda a: [(a[i, 0], a[i, 1]) for i in range(a.shape[0])]  # noqa: E731
    return Chain(_list(kin.psi), _list(kin.cs[:, 0]), _list(kin.cs[:, 1]), pts(kin.o), pts(kin.c))


def kinematics(pp: PlanarParams, q: jax.Array) -> Kinematics:
    """Body angles, joint origins and centres of mass."""
    k = chain(pp, _list(q))
    return Kinematics(
        _st(k.psi), jnp.stack([_st(k.cps), _st(k.sps)], axis=-1), _st2(k.o), _st2(k.com)
    )


def mass_matrix(pp: PlanarParams, q: jax.Array, kin: Kinematics | None = None) -> jax.Array:
    """M(q) [n, n]."""
    k = _chain(pp, q, kin)
    return _st2(mass(pp, k.o, k.com))


def inverse_dynamics(pp: PlanarParams, q, qd, qdd, kin: Kinematics | None = None) -> jax.Array:
    """M qdd + C qd + g by the planar Newton-Euler recursion."""
    k = _chain(pp, q, kin)
    return _st(bias(pp, k.o, k.com, _list(qd), _list(qdd)))


def bias_forces(pp: PlanarParams, q, qd, kin: Kinematics | None = None) -> jax.Array:
    """C(q, qd) qd + g(q)."""
    k = _chain(pp, q, kin)
    return _st(bias(pp, k.o, k.com, _list(qd)))


def gravity(pp: PlanarParams, q, kin: Kinematics | None = None) -> jax.Array:
    """g(q) = dV/dq with V = g sum m_i z_ci."""
    k = _chain(pp, q, kin)
    return _st(gravity_terms(pp, k.o, k.com))


def corners(pp: PlanarParams, q, kin: Kinematics | None = None) -> jax.Array:
    """Corner positions [n_c, 2] (x, z)."""
    k = _chain(pp, q, kin)
    pts = [_st(corner(pp, k, e)) for e in pp.corners]
    return jnp.stack(pts) if pts else jnp.zeros((0, 2), jnp.asarray(q).dtype)


def corner_jacobians(pp: PlanarParams, q, kin: Kinematics | None = None) -> jax.Array:
    """Corner Jacobians [n_c, 2, n]."""
    k = _chain(pp, q, kin)
    Js = [_st2(point_jacobian(pp, k.o, corner(pp, k, e))) for e in pp.corners]
    return jnp.stack(Js) if Js else jnp.zeros((0, 2, len(pp.mass)), jnp.asarray(q).dtype)


def coriolis_transpose_qd(pp: PlanarParams, q, qd, kin: Kinematics | None = None) -> jax.Array:
    """C(q, qd)^T qd = dM/dt qd - C qd (since dM/dt = C + C^T), forward mode only."""
    k = _chain(pp, q, kin)
    ql, qdl = _list(q), _list(qd)
    n = len(ql)
    Mdot = mass_rate(pp, ql, qdl)
    hb = bias(pp, k.o, k.com, qdl)
    g = gravity_terms(pp, k.o, k.com)
    return _st([sum(Mdot[j][i] * qdl[i] for i in range(n)) - (hb[j] - g[j]) for j in range(n)])


class TaskKinematics(NamedTuple):
    """End-effector (plate centre) pose, velocity, Jacobian and Jdot qd in (x, z, phi)."""

    x: jax.Array  # [3]
    xd: jax.Array  # [3]
    J: jax.Array  # [3, n]
    Jdot_qd: jax.Array  # [3]


def task_kinematics(pp: PlanarParams, q, qd, phi0: float = 0.0, kin: Kinematics | None = None):
    """(x, z, phi) of the end-effector frame origin, its rate, J and Jdot qd (see ``task``)."""
    k = _chain(pp, q, kin)
    x, xd, J, Jdq = task(pp, k, _list(q), _list(qd), phi0)
    return TaskKinematics(_st(x), _st(xd), _st2(J), _st(Jdq))


def pose(c: Any, q: jax.Array, phi0) -> jax.Array:
    """(x, z, phi) [3] of the end-effector frame origin (``c``: ``PlanarParams`` or
    ``ChainConsts``)."""
    n = len(c.mass)
    k = chain(c, [q[i] for i in range(n)])
    return _st([k.o[n][0], k.o[n][1], phi0 + k.psi[n - 1]])


def solve3(A: jax.Array, b: jax.Array) -> jax.Array:
    """Solve a 3x3 system by Cramer's rule (fusible; A well conditioned)."""
    a, bb, c = A[0], A[1], A[2]
    c0 = jnp.cross(bb, c)
    det = a @ c0
    inv = jnp.stack([c0, jnp.cross(c, a), jnp.cross(a, bb)], axis=1) / det
    return inv @ b
