"""The flexible-joint (RFJ) plant, eq. (1), with the plate's contact, integrated semi-implicitly.

    M(q) qdd + C(q, qd) qd + g(q) = tau_J + D K^-1 dtau_J + tau_ext,
    B thdd + D K^-1 dtau_J + tau_J = tau_act,          tau_J = K (theta - q),

where D K^-1 dtau_J = D (thd - qd). One plant step of length h is the semi-implicit (symplectic)
Euler method: velocities first from the accelerations at the current state, then positions
from the NEW velocities. It is first-order accurate, needs one evaluation of the dynamics per
step, and keeps the energy of the undamped, uncontrolled system bounded (no drift) at
O(h) error, which ``tests/plant/test_simulate.py`` checks together with its convergence order.

Written once, on Python lists of scalars, on the planar model's closed-form dynamics
(``jaxmon._src.model.planar``'s list form; see there why): ``integrate`` runs it in the closed loop
with the chain's constants folded in (``planar.ChainConsts``), ``step`` / ``contact`` / ``energy``
are the array API of the same code on traced ``planar.PlanarParams``. The linear solve is an
unrolled Cholesky factorisation so that XLA fuses it with the rest of the step; the fusion barriers
are ``jaxmon._src.perf``'s.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src import perf
from jaxmon._src.model import planar
from jaxmon._src.plant.contact import friction, hunt_crossley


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
        mu: Coulomb friction coefficient [1] (0: frictionless); v_stick: the regularisation
            speed of the friction law [m/s] (``jaxmon._src.plant.contact.friction``).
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
    mu: jax.Array | float = 0.0
    v_stick: jax.Array | float = 0.01


def spd_solve_list(A: list, b: list) -> list:
    """Solve A x = b for a small SPD ``A`` [n][n] (lists) by an unrolled Cholesky factorisation."""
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


def spd_solve(A: jax.Array, b: jax.Array) -> jax.Array:
    """Solve A x = b for a small SPD ``A`` [n, n] (array form of ``spd_solve_list``)."""
    n = A.shape[0]
    return jnp.stack(spd_solve_list([[A[i, j] for j in range(n)] for i in range(n)],
                                    [b[i] for i in range(n)]))


def _contact(c, p: PlantParams, kin: planar.Chain, qd: list):
    """Corner normal forces [n_c] and contact torques [n] (lists):
    tau_ext = sum_i J_N,i^T F_i + J_T,i^T F_t,i (normal Hunt-Crossley, tangential friction)."""
    n = len(c.mass)
    o = kin.o
    nx, nz = p.normal[0], p.normal[1]
    sx, sz = p.surf_point[0], p.surf_point[1]
    tau_ext = [0.0] * n
    forces = []
    for e in c.corners:
        P = planar.corner(c, kin, e)
        # n . (s_j perp(P - o_j)) = s_j ((P - o_j)_x n_z - (P - o_j)_z n_x)
        JN = [c.s[j] * ((P[0] - o[j][0]) * nz - (P[1] - o[j][1]) * nx) for j in range(n)]
        delta = -((P[0] - sx) * nx + (P[1] - sz) * nz)  # penetration
        ddelta = -sum(JN[j] * qd[j] for j in range(n))
        F = hunt_crossley(delta, ddelta, p.k_c, p.c_hc, p.delta0)
        forces.append(F)
        # the tangent t = (n_z, -n_x) (along the surface, uphill for beta > 0):
        # t . (s_j perp(P - o_j)) = -s_j (P - o_j) . n
        JT = [-c.s[j] * ((P[0] - o[j][0]) * nx + (P[1] - o[j][1]) * nz) for j in range(n)]
        F_t = friction(sum(JT[j] * qd[j] for j in range(n)), F, p.mu, p.v_stick)
        for j in range(n):
            tau_ext[j] = tau_ext[j] + JN[j] * F
            tau_ext[j] = tau_ext[j] + JT[j] * F_t  # exactly + 0 when mu = 0
    return forces, tau_ext


def _step(c, p: PlantParams, x: tuple, tau: tuple, h) -> tuple:
    """One semi-implicit Euler step on scalars; x = (q..., qd..., theta..., theta_d...).

    ``c``: the chain's constants (``planar.ChainConsts`` or ``planar.PlanarParams``). Returns
    (new x, corner forces at the old state).
    """
    n = len(c.mass)
    q, qd, th, thd = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
    kin = planar.chain(c, q)
    o, com = perf.barrier((kin.o, kin.com))  # cos / sin: already a fusion point of chain
    cps, sps = kin.cps, kin.sps
    M = planar.mass(c, o, com)
    hb = planar.bias(c, o, com, qd)
    forces, tau_ext = _contact(c, p, planar.Chain(kin.psi, cps, sps, o, com), qd)
    tau_J = [p.K[i] * (th[i] - q[i]) for i in range(n)]
    tau_D = [p.D[i] * (thd[i] - qd[i]) for i in range(n)]  # = D K^-1 dtau_J
    rhs = [tau_J[i] + tau_D[i] + tau_ext[i] - hb[i] for i in range(n)]
    # no fusion barrier before the solve: letting XLA fuse M, rhs and the unrolled Cholesky
    # made the plant ~10 % faster (closed loop of a 512-scenario block on one core: 0.38 ->
    # 0.35 s) with bit-identical results; the one after the chain's cos / sin is what stops
    # the duplication of transcendentals
    qdd = spd_solve_list(M, rhs)
    out_qd = [qd[i] + h * qdd[i] for i in range(n)]
    out_thd = [thd[i] + h * (tau[i] - tau_J[i] - tau_D[i]) / p.B[i] for i in range(n)]
    out_q = [q[i] + h * out_qd[i] for i in range(n)]
    out_th = [th[i] + h * out_thd[i] for i in range(n)]
    return tuple(out_q + out_qd + out_th + out_thd), forces


def _flat(s: PlantState) -> tuple:
    n = s.q.shape[0]
    return tuple(v[i] for v in s for i in range(n))


def _state(x: tuple, n: int) -> PlantState:
    return PlantState(*(jnp.stack(x[k * n : (k + 1) * n]) for k in range(4)))


def contact(p: PlantParams, q: jax.Array, qd: jax.Array, kin: planar.Kinematics | None = None):
    """Corner normal forces F [n_c] and the contact torques tau_ext = sum_i J_i^T n F_i [n]."""
    F, tau_ext = _contact(p.pp, p, planar._chain(p.pp, q, kin), [qd[i] for i in range(qd.shape[0])])
    F = jnp.stack(F) if F else jnp.zeros((0,), q.dtype)
    return F, jnp.stack([jnp.asarray(t, q.dtype) for t in tau_ext])


def step(p: PlantParams, s: PlantState, tau_act: jax.Array, h: float) -> PlantState:
    """One semi-implicit Euler step of length ``h`` with the motor torque held (traced
    constants)."""
    x, _ = _step(p.pp, p, _flat(s), tuple(tau_act[i] for i in range(s.q.shape[0])), h)
    return _state(x, s.q.shape[0])


def energy(p: PlantParams, s: PlantState) -> jax.Array:
    """Kinetic + gravitational + spring energy (contact excluded): conserved without control,
    damping and contact."""
    M = planar.mass_matrix(p.pp, s.q)
    kin = planar.kinematics(p.pp, s.q)
    V = p.pp.g * jnp.sum(p.pp.mass * kin.c[:, 1])
    spring = 0.5 * jnp.sum(p.K * (s.theta - s.q) ** 2)
    return 0.5 * s.qd @ M @ s.qd + 0.5 * jnp.sum(p.B * s.theta_d**2) + V + spring


def integrate(
    cc: planar.ChainConsts, p: PlantParams, s: PlantState, tau_act: jax.Array, h: float,
    substeps: int,
) -> tuple[PlantState, jax.Array]:
    """``substeps`` semi-implicit Euler steps of length ``h`` with the chain's constants ``cc``
    folded in (the closed loop's form).

    Returns the new state and the corner forces [n_c] at the initial state.
    """
    n = s.q.shape[0]
    tau = tuple(tau_act[i] for i in range(n))
    x, forces = _step(cc, p, _flat(s), tau, h)
    x = jax.lax.fori_loop(1, substeps, lambda i, y: _step(cc, p, y, tau, h)[0], x)
    return _state(x, n), jnp.stack(forces)
