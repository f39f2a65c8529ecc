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
