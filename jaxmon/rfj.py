"""The flexible-joint (RFJ) plant, eq. (1), with the plate's contact, integrated semi-implicitly.

    M(q) qdd + C(q, qd) qd + g(q) = tau_J + D K^-1 dtau_J + tau_ext,
    B thdd + D K^-1 dtau_J + tau_J = tau_act,          tau_J = K (theta - q),

where D K^-1 dtau_J = D (thd - qd). One plant step of length h is the semi-implicit (symplectic)
Euler method: velocities first from the accelerations at the current state, then positions
from the NEW velocities. It is first-order accurate, needs one evaluation of the dynamics per
step, and keeps the energy of the undamped, uncontrolled system bounded (no drift) at
O(h) error, which ``tests/test_closed_loop.py`` checks together with its convergence order.

Written for the planar model's closed-form dynamics (``jaxmon.planar``); the linear solve is an
unrolled Cholesky factorisation so that XLA fuses it with the rest of the step.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxmon import planar
from jaxmon.contact import hunt_crossley


class PlantState(NamedTuple):
    """Link and motor positions / velocities, each [n]."""

    q: jax.Array
    qd: jax.Array
    theta: jax.Array
    theta_d: jax.Array


class PlantParams(NamedTuple):
    """Traced plant parameters (the TRUE plant: may differ from the monitor's nominal model).

    Attributes:
        pp: planar chain constants; B, K, D: [n]; surf_point: [2] a point of the surface (x, z);
        normal: [2] its unit normal; k_c, c_hc: Hunt-Crossley constants; delta0: softplus width.
    """

    pp: planar.PlanarParams
    B: jax.Array
    K: jax.Array
    D: jax.Array
    surf_point: jax.Array
    normal: jax.Array
    k_c: jax.Array
    c_hc: jax.Array
    delta0: float


def spd_solve(A: jax.Array, b: jax.Array) -> jax.Array:
    """Solve A x = b for a small SPD ``A`` [n, n] by an unrolled Cholesky factorisation."""
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        s = A[j, j] - sum(L[j][k] * L[j][k] for k in range(j))
        L[j][j] = jnp.sqrt(s)
        inv = 1.0 / L[j][j]
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) * inv
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return jnp.stack(x)


def contact(p: PlantParams, q: jax.Array, qd: jax.Array, kin: planar.Kinematics):
    """Corner normal forces F [n_c] and the contact torques tau_ext = sum_i J_i^T n F_i [n]."""
    P = planar.corners(p.pp, q, kin)  # [n_c, 2]
    J = planar.corner_jacobians(p.pp, q, kin)  # [n_c, 2, n]
    JN = jnp.einsum("d,cdn->cn", p.normal, J)  # normal Jacobian rows
    delta = -(P - p.surf_point) @ p.normal  # penetration
    ddelta = -JN @ qd
    F = hunt_crossley(delta, ddelta, p.k_c, p.c_hc, p.delta0)
    return F, JN.T @ F


def accelerations(p: PlantParams, s: PlantState, tau_act: jax.Array):
    """(qdd, thdd, contact forces) of eq. (1) at state ``s``."""
    kin = planar.kinematics(p.pp, s.q)
    M = planar.mass_matrix(p.pp, s.q, kin)
    h = planar.bias_forces(p.pp, s.q, s.qd, kin)
    F, tau_ext = contact(p, s.q, s.qd, kin)
    tau_J = p.K * (s.theta - s.q)
    tau_D = p.D * (s.theta_d - s.qd)  # = D K^-1 dtau_J
    qdd = spd_solve(M, tau_J + tau_D + tau_ext - h)
    thdd = (tau_act - tau_J - tau_D) / p.B
    return qdd, thdd, F


def step(p: PlantParams, s: PlantState, tau_act: jax.Array, h: float) -> PlantState:
    """One semi-implicit Euler step of length ``h`` with the motor torque held."""
    qdd, thdd, _ = accelerations(p, s, tau_act)
    qd = s.qd + h * qdd
    thd = s.theta_d + h * thdd
    return PlantState(s.q + h * qd, qd, s.theta + h * thd, thd)


def energy(p: PlantParams, s: PlantState) -> jax.Array:
    """Kinetic + gravitational + spring energy (contact excluded): conserved without control,
    damping and contact."""
    M = planar.mass_matrix(p.pp, s.q)
    kin = planar.kinematics(p.pp, s.q)
    V = p.pp.g * jnp.sum(p.pp.mass * kin.c[:, 1])
    spring = 0.5 * jnp.sum(p.K * (s.theta - s.q) ** 2)
    return 0.5 * s.qd @ M @ s.qd + 0.5 * jnp.sum(p.B * s.theta_d**2) + V + spring


# --------------------------------------------------------------------------------------------
# Fast path: the same step in "scalar" (structure-of-arrays) form
# --------------------------------------------------------------------------------------------
# Under vmap, a per-scenario [n] vector becomes a [B, n] array whose minor axis is tiny, which XLA
# on CPU vectorises badly. Written on Python lists of scalars, every quantity becomes one [B]
# array and the whole substep one elementwise loop over the batch. The maths is identical to
# ``accelerations`` / ``step`` above (tests check it to round-off).


class ChainConsts(NamedTuple):
    """The planar chain's constants as Python floats (static: folded into the compiled step)."""

    o0: tuple
    links: tuple
    d: tuple
    mass: tuple
    I: tuple
    s: tuple
    corners: tuple
    g: float


def chain_consts(pp: planar.PlanarParams) -> ChainConsts:
    """Static Python-float copy of concrete planar constants."""
    import numpy as np

    f = lambda a: tuple(map(tuple, np.asarray(a).tolist())) if np.ndim(a) == 2 else tuple(np.asarray(a).tolist())  # noqa: E731
    return ChainConsts(
        f(pp.o0), f(pp.links), f(pp.d), f(pp.mass), f(pp.I), f(pp.s), f(pp.corners), float(pp.g)
    )


def with_last_body(cc: ChainConsts, pp: planar.PlanarParams) -> ChainConsts:
    """``cc`` with the LAST body's mass, centre of mass and inertia taken from ``pp`` (traced).

    The plate (``jm.Params``'s ``plate_mass`` / ``plate_inertia``) only changes the last body;
    every other constant stays a Python float folded into the compiled step.
    """
    m, d, I = pp.mass[-1], pp.d[-1], pp.I[-1]
    return cc._replace(
        mass=cc.mass[:-1] + (m,), d=cc.d[:-1] + ((d[0], d[1]),), I=cc.I[:-1] + (I,)
    )


def fusion_barrier(tree, pred: jax.Array):
    """Identity that XLA cannot fuse through: a ``lax.cond`` on a runtime, UNBATCHED predicate.

    XLA on CPU duplicates cheap-looking producers (sin, cos, the kinematics) into every consumer
    fusion; its cost analysis showed ~6x the transcendentals of the model. ``optimization_barrier``
    is dropped on CPU; a conditional is not, as long as its predicate is not batched by vmap
    (here: derived from the fori_loop counter). Check the cost analysis again after JAX upgrades
    (``benchmarks/bench_plant.py``).
    """
    # the false branch is never taken; it differs from the true one so XLA keeps the conditional
    return jax.lax.cond(pred, lambda t: t, lambda t: jax.tree_util.tree_map(jnp.zeros_like, t), tree)


def _kin_scalar(cc: ChainConsts, q: list):
    """Planar kinematics on scalars: (cos psi, sin psi, joint origins, centres of mass)."""
    n = len(cc.mass)
    cps, sps, acc = [], [], 0.0
    for i in range(n):
        acc = acc + cc.s[i] * q[i]
        cps.append(jnp.cos(acc))
        sps.append(jnp.sin(acc))
    o = [(cc.o0[0] + 0.0 * q[0], cc.o0[1] + 0.0 * q[0])]
    com = []
    for i in range(n):
        dl = _rot(cps[i], sps[i], cc.links[i])
        dc = _rot(cps[i], sps[i], cc.d[i])
        com.append((o[i][0] + dc[0], o[i][1] + dc[1]))
        o.append((o[i][0] + dl[0], o[i][1] + dl[1]))
    return cps, sps, o, com


def _rot(c, s, v):
    return (c * v[0] - s * v[1], s * v[0] + c * v[1])


def _mass_scalar(cc: ChainConsts, o: list, com: list) -> list:
    """M_jk = s_j s_k sum_{i >= max(j, k)} [m_i (c_i - o_j).(c_i - o_k) + I_i]."""
    n = len(cc.mass)
    M = [[None] * n for _ in range(n)]
    for j in range(n):
        for k in range(j, n):
            acc = 0.0
            for i in range(k, n):
                rj = (com[i][0] - o[j][0], com[i][1] - o[j][1])
                rk = (com[i][0] - o[k][0], com[i][1] - o[k][1])
                acc = acc + cc.mass[i] * (rj[0] * rk[0] + rj[1] * rk[1]) + cc.I[i]
            M[j][k] = M[k][j] = cc.s[j] * cc.s[k] * acc
    return M


def _bias_scalar(cc: ChainConsts, o: list, com: list, qd: list) -> list:
    """C(q, qd) qd + g(q) by the planar Newton-Euler recursion with qdd = 0."""
    n = len(cc.mass)
    w, wacc = [], 0.0
    for i in range(n):
        wacc = wacc + cc.s[i] * qd[i]
        w.append(wacc)
    ax, az = 0.0, cc.g
    Fx, Fz, Mo = [], [], []
    for i in range(n):
        rc = (com[i][0] - o[i][0], com[i][1] - o[i][1])
        w2 = w[i] * w[i]
        fx = cc.mass[i] * (ax - w2 * rc[0])
        fz = cc.mass[i] * (az - w2 * rc[1])
        Fx.append(fx)
        Fz.append(fz)
        Mo.append(rc[0] * fz - rc[1] * fx)
        rl = (o[i + 1][0] - o[i][0], o[i + 1][1] - o[i][1])
        ax, az = ax - w2 * rl[0], az - w2 * rl[1]
    hb = [None] * n
    fx, fz, m = 0.0, 0.0, 0.0
    for i in reversed(range(n)):
        if i < n - 1:
            rl = (o[i + 1][0] - o[i][0], o[i + 1][1] - o[i][1])
            m = m + rl[0] * fz - rl[1] * fx
        fx, fz = fx + Fx[i], fz + Fz[i]
        m = m + Mo[i]
        hb[i] = cc.s[i] * m
    return hb


def _gravity_scalar(cc: ChainConsts, o: list, com: list) -> list:
    """g_j = g s_j sum_{i >= j} m_i (c_i - o_j)_x  (dV/dq_j, V = g sum m_i z_ci)."""
    n = len(cc.mass)
    return [
        cc.g * cc.s[j] * sum(cc.mass[i] * (com[i][0] - o[j][0]) for i in range(j, n))
        for j in range(n)
    ]


def _contact_scalar(cc: ChainConsts, p: PlantParams, cps, sps, o: list, qd: list):
    """Corner normal forces [n_c] and contact torques [n] on scalars."""
    n = len(cc.mass)
    nx, nz = p.normal[0], p.normal[1]
    sx, sz = p.surf_point[0], p.surf_point[1]
    tau_ext = [0.0] * n
    forces = []
    for e in cc.corners:
        de = _rot(cps[n - 1], sps[n - 1], e)
        P = (o[n - 1][0] + de[0], o[n - 1][1] + de[1])
        # n . (s_j perp(P - o_j)) = s_j ((P - o_j)_x n_z - (P - o_j)_z n_x)
        JN = [cc.s[j] * ((P[0] - o[j][0]) * nz - (P[1] - o[j][1]) * nx) for j in range(n)]
        delta = -((P[0] - sx) * nx + (P[1] - sz) * nz)
        ddelta = -sum(JN[j] * qd[j] for j in range(n))
        F = hunt_crossley(delta, ddelta, p.k_c, p.c_hc, p.delta0)
        forces.append(F)
        for j in range(n):
            tau_ext[j] = tau_ext[j] + JN[j] * F
    return forces, tau_ext


def _step_scalar(
    cc: ChainConsts, p: PlantParams, x: tuple, tau: tuple, h: float, pred: jax.Array | None = None
) -> tuple:
    """One semi-implicit Euler step on scalars; x = (q..., qd..., theta..., theta_d...).

    Returns (new x, corner forces at the old state).
    """
    n = len(cc.mass)
    q, qd, th, thd = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
    kin = _kin_scalar(cc, q)
    if pred is not None:
        kin = fusion_barrier(kin, pred)
    cps, sps, o, com = kin
    M = _mass_scalar(cc, o, com)
    hb = _bias_scalar(cc, o, com, qd)
    forces, tau_ext = _contact_scalar(cc, p, cps, sps, o, qd)
    tau_J = [p.K[i] * (th[i] - q[i]) for i in range(n)]
    tau_D = [p.D[i] * (thd[i] - qd[i]) for i in range(n)]
    rhs = [tau_J[i] + tau_D[i] + tau_ext[i] - hb[i] for i in range(n)]
    if pred is not None:
        M, rhs = fusion_barrier((M, rhs), pred)
    qdd = _spd_solve_list(M, rhs)
    out_qd = [qd[i] + h * qdd[i] for i in range(n)]
    out_thd = [thd[i] + h * (tau[i] - tau_J[i] - tau_D[i]) / p.B[i] for i in range(n)]
    out_q = [q[i] + h * out_qd[i] for i in range(n)]
    out_th = [th[i] + h * out_thd[i] for i in range(n)]
    return tuple(out_q + out_qd + out_th + out_thd), forces


class ModelTerms(NamedTuple):
    """The nominal model at a measured (q, qd), for the observer and the controller."""

    M: jax.Array  # [n, n]
    h: jax.Array  # [n] C qd + g
    CTqd_minus_g: jax.Array  # [n] C^T qd - g = dM/dt qd - (C qd + g)
    x: jax.Array  # [3] (x, z, phi) of the end-effector frame
    xd: jax.Array  # [3]
    J: jax.Array  # [3, n]
    Jdot_qd: jax.Array  # [3]


def model_terms(cc: ChainConsts, q: jax.Array, qd: jax.Array, phi0: float, pred=None) -> ModelTerms:
    """M, C qd + g, C^T qd - g and the task kinematics at (q, qd), computed once (scalar form)."""
    n = len(cc.mass)
    ql = [q[i] for i in range(n)]
    qdl = [qd[i] for i in range(n)]

    def mass_of(qq):
        _, _, o_, com_ = _kin_scalar(cc, qq)
        return _mass_scalar(cc, o_, com_)

    kin = _kin_scalar(cc, ql)
    if pred is not None:
        kin = fusion_barrier(kin, pred)
    cps, sps, o, com = kin
    M = _mass_scalar(cc, o, com)
    hb = _bias_scalar(cc, o, com, qdl)
    Mdot = jax.jvp(mass_of, (ql,), (qdl,))[1]
    CTg = [sum(Mdot[j][k] * qdl[k] for k in range(n)) - hb[j] for j in range(n)]
    # task kinematics of the end-effector frame origin o[n]
    P = o[n]
    J = [[cc.s[j] * -(P[1] - o[j][1]) for j in range(n)], [cc.s[j] * (P[0] - o[j][0]) for j in range(n)]]
    J.append([cc.s[j] + 0.0 * q[0] for j in range(n)])
    psi = sum(cc.s[i] * ql[i] for i in range(n))
    x = [P[0], P[1], phi0 + psi]
    xd = [sum(J[a][j] * qdl[j] for j in range(n)) for a in range(3)]
    w, wacc = [], 0.0
    for i in range(n):
        wacc = wacc + cc.s[i] * qdl[i]
        w.append(wacc)
    ax = -sum(w[i] ** 2 * (o[i + 1][0] - o[i][0]) for i in range(n))
    az = -sum(w[i] ** 2 * (o[i + 1][1] - o[i][1]) for i in range(n))
    st = lambda v: jnp.stack(v)  # noqa: E731
    return ModelTerms(
        M=st([st(r) for r in M]),
        h=st(hb),
        CTqd_minus_g=st(CTg),
        x=st(x),
        xd=st(xd),
        J=st([st(r) for r in J]),
        Jdot_qd=st([ax, az, 0.0 * ax]),
    )


def _spd_solve_list(A: list, b: list) -> list:
    n = len(b)
    L = [[None] * n for _ in range(n)]
    inv = [None] * n
    for j in range(n):
        s = A[j][j] - sum(L[j][k] * L[j][k] for k in range(j))
        inv[j] = jax.lax.rsqrt(s)
        L[j][j] = s * inv[j]
        for i in range(j + 1, n):
            L[i][j] = (A[i][j] - sum(L[i][k] * L[j][k] for k in range(j))) * inv[j]
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum(L[i][k] * y[k] for k in range(i))) * inv[i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) * inv[i]
    return x


def integrate(
    cc: ChainConsts, p: PlantParams, s: PlantState, tau_act: jax.Array, h: float, substeps: int,
    pred: jax.Array | None = None,
) -> tuple[PlantState, jax.Array]:
    """``substeps`` semi-implicit Euler steps of length ``h`` (fast scalar form).

    Returns the new state and the corner forces [n_c] at the initial state. ``pred`` must be a
    runtime, unbatched True (e.g. from a loop counter) to enable the fusion barriers.
    """
    n = s.q.shape[0]
    x = tuple(s.q[i] for i in range(n)) + tuple(s.qd[i] for i in range(n))
    x = x + tuple(s.theta[i] for i in range(n)) + tuple(s.theta_d[i] for i in range(n))
    tau = tuple(tau_act[i] for i in range(n))
    x, forces = _step_scalar(cc, p, x, tau, h, pred)
    x = jax.lax.fori_loop(
        1, substeps, lambda i, y: _step_scalar(cc, p, y, tau, h, i >= 0)[0], x
    )
    v = [jnp.stack(x[k * n : (k + 1) * n]) for k in range(4)]
    return PlantState(*v), jnp.stack(forces)
