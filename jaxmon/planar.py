"""Closed-form planar dynamics for a chain whose active axes are all parallel (panda_planar).

When every active joint axis is parallel to the base y axis, every point moves in the x-z plane,
every body's angular velocity is omega_i = psi_dot_i about y, and the kinetic energy of body i is
1/2 m_i |v_ci|^2 + 1/2 I_i omega_i^2 with I_i = y^T I_i^world y (invariant under rotations about y).
The 3-D model therefore reduces EXACTLY to a planar chain:

    psi_i = sum_{j <= i} s_j q_j           (s_j = -axis_j . y: counter-clockwise, z up)
    o_{i+1} = o_i + Rot(psi_i) l_i          (joint origins; l_i the in-plane link vectors at q = 0)
    c_i = o_i + Rot(psi_i) d_i              (centres of mass)

which costs one sin/cos per joint and a few dozen multiply-adds instead of 3x3 rotation products.
The constants are read off the folded 3-D model at q = 0 (``from_robot``); tests check every
function against the general 3-D path (``jaxmon.robot``) and Pinocchio.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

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


def from_robot_arrays(T_fixed, axis, mass, com, inertia, T_ee, corners, gravity_vec) -> PlanarParams:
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


def _perp(v: jax.Array) -> jax.Array:
    """Counter-clockwise rotation by 90 deg of (x, z) vectors [..., 2]."""
    return jnp.stack([-v[..., 1], v[..., 0]], axis=-1)


def _cross2(a: jax.Array, b: jax.Array) -> jax.Array:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


class Kinematics(NamedTuple):
    """Planar positions at one configuration."""

    psi: jax.Array  # [n] absolute body angles
    cs: jax.Array  # [n, 2] (cos psi, sin psi)
    o: jax.Array  # [n + 1, 2] joint origins and the end-effector frame origin
    c: jax.Array  # [n, 2] centres of mass


def _rot(cs: jax.Array, v: jax.Array) -> jax.Array:
    c, s = cs[..., 0:1], cs[..., 1:2]
    return jnp.concatenate([c * v[..., 0:1] - s * v[..., 1:2], s * v[..., 0:1] + c * v[..., 1:2]], -1)


def kinematics(pp: PlanarParams, q: jax.Array) -> Kinematics:
    """Body angles, joint origins and centres of mass."""
    psi = jnp.cumsum(pp.s * q)
    cs = jnp.stack([jnp.cos(psi), jnp.sin(psi)], axis=-1)
    steps = _rot(cs, pp.links)
    o = jnp.concatenate([pp.o0[None], pp.o0[None] + jnp.cumsum(steps, axis=0)], axis=0)
    c = o[:-1] + _rot(cs, pp.d)
    return Kinematics(psi, cs, o, c)


def _jac_points(pp: PlanarParams, kin: Kinematics, pts: jax.Array, body: jax.Array) -> jax.Array:
    """Linear Jacobians [m, 2, n] of points ``pts`` [m, 2] fixed to bodies ``body`` [m]."""
    n = pp.mass.shape[0]
    rel = pts[:, None, :] - kin.o[None, :n, :]  # [m, n, 2]
    cols = pp.s[None, :, None] * _perp(rel)
    mask = (jnp.arange(n)[None, :] <= body[:, None])[..., None]
    return jnp.swapaxes(jnp.where(mask, cols, 0.0), 1, 2)


def mass_matrix(pp: PlanarParams, q: jax.Array, kin: Kinematics | None = None) -> jax.Array:
    """M(q) [n, n]."""
    kin = kinematics(pp, q) if kin is None else kin
    n = pp.mass.shape[0]
    Jc = _jac_points(pp, kin, kin.c, jnp.arange(n))  # [n, 2, n]
    Jw = jnp.where(jnp.arange(n)[None, :] <= jnp.arange(n)[:, None], pp.s[None, :], 0.0)  # [n, n]
    return jnp.einsum("i,iaj,iak->jk", pp.mass, Jc, Jc) + jnp.einsum("i,ij,ik->jk", pp.I, Jw, Jw)


def inverse_dynamics(pp: PlanarParams, q, qd, qdd, kin: Kinematics | None = None) -> jax.Array:
    """M qdd + C qd + g by the planar Newton-Euler recursion."""
    kin = kinematics(pp, q) if kin is None else kin
    n = pp.mass.shape[0]
    w = jnp.cumsum(pp.s * qd)  # body angular velocities
    al = jnp.cumsum(pp.s * qdd)  # body angular accelerations (no gyroscopic term in the plane)
    a = jnp.stack([jnp.zeros_like(pp.g), pp.g])  # gravity as a fictitious base acceleration
    forces, moments = [], []
    for i in range(n):
        rc = kin.c[i] - kin.o[i]
        ac = a + al[i] * _perp(rc) - w[i] ** 2 * rc
        forces.append(pp.mass[i] * ac)
        moments.append(pp.I[i] * al[i] + _cross2(rc, forces[i]))
        rl = kin.o[i + 1] - kin.o[i]
        a = a + al[i] * _perp(rl) - w[i] ** 2 * rl
    tau = [None] * n
    f = jnp.zeros(2, q.dtype)
    m = jnp.zeros((), q.dtype)
    for i in reversed(range(n)):
        if i < n - 1:
            m = m + _cross2(kin.o[i + 1] - kin.o[i], f)
        f = f + forces[i]
        m = m + moments[i]
        tau[i] = pp.s[i] * m
    return jnp.stack(tau)


def bias_forces(pp: PlanarParams, q, qd, kin: Kinematics | None = None) -> jax.Array:
    """C(q, qd) qd + g(q)."""
    return inverse_dynamics(pp, q, qd, jnp.zeros_like(q), kin)


def gravity(pp: PlanarParams, q, kin: Kinematics | None = None) -> jax.Array:
    """g(q) = dV/dq with V = g sum m_i z_ci."""
    kin = kinematics(pp, q) if kin is None else kin
    n = pp.mass.shape[0]
    Jc = _jac_points(pp, kin, kin.c, jnp.arange(n))
    return pp.g * jnp.einsum("i,ij->j", pp.mass, Jc[:, 1, :])


def corners(pp: PlanarParams, q, kin: Kinematics | None = None) -> jax.Array:
    """Corner positions [n_c, 2] (x, z)."""
    kin = kinematics(pp, q) if kin is None else kin
    n = pp.mass.shape[0]
    return kin.o[n - 1][None] + _rot(kin.cs[n - 1][None], pp.corners)


def corner_jacobians(pp: PlanarParams, q, kin: Kinematics | None = None) -> jax.Array:
    """Corner Jacobians [n_c, 2, n]."""
    kin = kinematics(pp, q) if kin is None else kin
    n = pp.mass.shape[0]
    pts = corners(pp, q, kin)
    return _jac_points(pp, kin, pts, jnp.full((pts.shape[0],), n - 1))


def coriolis_transpose_qd(pp: PlanarParams, q, qd, kin: Kinematics | None = None) -> jax.Array:
    """C(q, qd)^T qd = dM/dt qd - C qd (since dM/dt = C + C^T), forward mode only."""
    kin = kinematics(pp, q) if kin is None else kin
    Mdot = jax.jvp(lambda x: mass_matrix(pp, x), (q,), (qd,))[1]
    h = bias_forces(pp, q, qd, kin)
    return Mdot @ qd - (h - gravity(pp, q, kin))


class TaskKinematics(NamedTuple):
    """End-effector (plate centre) pose, velocity, Jacobian and Jdot qd in (x, z, phi)."""

    x: jax.Array  # [3]
    xd: jax.Array  # [3]
    J: jax.Array  # [3, n]
    Jdot_qd: jax.Array  # [3]


def task_kinematics(pp: PlanarParams, q, qd, phi0: float = 0.0, kin: Kinematics | None = None):
    """(x, z, phi) of the end-effector frame origin, its rate, J and Jdot qd, in closed form.

    P = o_0 + sum_i Rot(psi_i) l_i, so J[:2, j] = s_j perp(P - o_j), J[2, j] = s_j and, with
    qdd = 0, the acceleration of P is Jdot qd = -sum_i psidot_i^2 Rot(psi_i) l_i.
    """
    kin = kinematics(pp, q) if kin is None else kin
    n = pp.mass.shape[0]
    P = kin.o[n]
    psi_d = jnp.cumsum(pp.s * qd)
    steps = kin.o[1:] - kin.o[:-1]  # Rot(psi_i) l_i
    Jp = (pp.s[:, None] * _perp(P[None, :] - kin.o[:n])).T  # [2, n]
    J = jnp.concatenate([Jp, pp.s[None, :]], axis=0)
    x = jnp.stack([P[0], P[1], phi0 + kin.psi[n - 1]])
    acc = -jnp.sum((psi_d**2)[:, None] * steps, axis=0)
    Jdot_qd = jnp.stack([acc[0], acc[1], jnp.zeros_like(acc[0])])
    return TaskKinematics(x, J @ qd, J, Jdot_qd)


def solve3(A: jax.Array, b: jax.Array) -> jax.Array:
    """Solve a 3x3 system by Cramer's rule (fusible; A well conditioned)."""
    a, bb, c = A[0], A[1], A[2]
    c0 = jnp.cross(bb, c)
    det = a @ c0
    inv = jnp.stack([c0, jnp.cross(c, a), jnp.cross(a, bb)], axis=1) / det
    return inv @ b
