"""Simultaneous inelastic frictionless impact map, eq. (2)-(4), with M_r = M(q) + diag(B).

eq. (4) solves the KKT system

    [ M_r  -J_N^T ] [ qd_plus ]   [ M_r qd_minus ]
    [ J_N    0    ] [ Lambda  ] = [      0       ]

i.e. M_r (qd_plus - qd_minus) = J_N^T Lambda (eq. 2 without friction) and J_N qd_plus = 0
(eq. 3 with mu_N = 0). We solve it by the Schur complement

    G = J_N M_r^{-1} J_N^T,   Lambda = -G^{-1} J_N qd_minus,
    qd_plus = qd_minus + M_r^{-1} J_N^T Lambda,

which needs G to be invertible, i.e. the rows of J_N to be linearly independent. That holds
for the paper's planar case (two plate corners). Four coplanar corners of the full 7-DoF model
constrain only three directions (rank 3): there the post-impact velocity is still unique, the
M_r-orthogonal projection of qd_minus onto the constraint set (G's pseudo-inverse in place of
its inverse), and ``impact_map`` returns it with the minimum-norm impulses.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxmon._src.model.robot import Robot, check_q, corner_jacobians, corner_positions, mass_matrix

#: Relative tolerance on the smallest eigenvalue of the normalised G for "independent rows".
RANK_RTOL = 1e-10


def impact_map(
    robot: Robot, q: jax.Array, qd_minus: jax.Array, J_N: jax.Array,
    B_theta: jax.Array | None = None
) -> tuple[jax.Array, jax.Array]:
    """Post-impact velocity and normal impulses of a simultaneous inelastic impact, eq. (4).

    Args:
        robot: the robot (M from its links, B its reflected motor inertia).
        q: [n] configuration at impact (constant during the impact).
        qd_minus: [n] ante-impact joint velocity.
        J_N: [n_c, n] contact normal Jacobian rows (normals pointing out of the surface, towards
            the robot, so that an approaching contact has J_N qd_minus < 0).
        B_theta: [n] apparent reflected motor inertia in M_r = M + diag(B_theta); default
            ``robot.B``. Under a joint torque controller with gain k_T the motors appear as
            B / (1 + k_T) (the closed loop uses that).

    Returns:
        (qd_plus [n], impulses [n_c]): impulses >= 0 for approaching contacts.

    Independent rows (G = J_N M_r^-1 J_N^T invertible, e.g. the planar plate's 2 corners):
    eq. (4) by the Schur complement. Dependent rows (e.g. the 4 coplanar corners of the 7-DoF
    arm's plate, rank 3): qd_plus is the unique M_r-orthogonal projection of qd_minus onto
    {J_N qd = 0},

        qd_plus = qd_minus - M_r^-1 J_N^T G^+ J_N qd_minus,

    the same velocity as eq. (4) on any maximal independent subset of the rows; the impulses
    are then not unique (a rigid impact does not say how the load splits among redundant
    contacts) and the minimum-norm ones, -G^+ J_N qd_minus, are returned.
    """
    q = check_q(robot, q)
    qd_minus = check_q(robot, qd_minus, "qd_minus")
    J_N = jnp.asarray(J_N)
    if J_N.ndim != 2 or J_N.shape[1] != robot.n:
        raise ValueError(f"J_N has shape {J_N.shape}; needs [n_c, {robot.n}]")
    n_c = J_N.shape[0]
    B_theta = robot.B if B_theta is None else jnp.asarray(B_theta)
    Mr = mass_matrix(robot, q) + jnp.diag(B_theta)
    MinvJt = jnp.linalg.solve(Mr, J_N.T)  # [n, n_c]
    G = J_N @ MinvJt
    # Rank test on the scale-free G: D^-1/2 G D^-1/2 has unit diagonal.
    d = jnp.sqrt(jnp.clip(jnp.diagonal(G), 1e-300))
    Gn = G / d[:, None] / d[None, :]
    lam_min = jnp.linalg.eigvalsh(Gn)[0]
    dependent = lam_min < RANK_RTOL * n_c
    b = J_N @ qd_minus
    # independent rows: eq. (4). Where G is singular the unused branch solves G + I (positive
    # definite) instead, so that neither branch's value nor its gradient is NaN; adding a zero
    # matrix otherwise leaves G, and eq. (4)'s result, exactly as they are
    eye = jnp.eye(n_c, dtype=G.dtype)
    lam_full = -jnp.linalg.solve(G + jnp.where(dependent, 1.0, 0.0) * eye, b)
    # dependent rows: G^+ from G's eigen-decomposition, eigenvalues below RANK_RTOL n_c of the
    # largest dropped (G is symmetric positive semi-definite)
    G_sym = 0.5 * (G + G.T)
    w, V = jnp.linalg.eigh(G_sym)
    keep = w > RANK_RTOL * n_c * w[-1]
    w_inv = jnp.where(keep, 1.0 / jnp.where(keep, w, 1.0), 0.0)
    lam_pinv = -(V * w_inv[None, :]) @ (V.T @ b)
    # the velocities are formed per branch and selected last: one select after the products
    # keeps the independent-row result bit for bit that of eq. (4) alone
    qd_full = qd_minus + MinvJt @ lam_full
    qd_pinv = qd_minus + MinvJt @ lam_pinv
    return jnp.where(dependent, qd_pinv, qd_full), jnp.where(dependent, lam_pinv, lam_full)


def surface_normal(beta: jax.Array) -> jax.Array:
    """Unit normal [3] of a surface of inclination ``beta`` (rad) about the base y axis.

    The surface tangent in the x-z plane is (cos beta, 0, sin beta); its normal, pointing up
    (out of the surface, towards the robot), is (-sin beta, 0, cos beta).
    """
    beta = jnp.asarray(beta)
    return jnp.stack([-jnp.sin(beta), jnp.zeros_like(beta), jnp.cos(beta)])


def contact_normal_jacobian(robot: Robot, q: jax.Array, beta: jax.Array = 0.0) -> jax.Array:
    """J_N [n_c, n] of all plate corners on a surface of inclination ``beta`` (rad), eq. (2).

    Row i is n^T J_i(q), with J_i the corner's linear Jacobian: all corners in contact, as the
    reference-spreading planner assumes at the desired impact time.
    """
    nrm = surface_normal(beta).astype(jnp.asarray(q).dtype)
    return jnp.einsum("d,cdn->cn", nrm, corner_jacobians(robot, q))


def kinetic_energy(
    robot: Robot, q: jax.Array, qd: jax.Array, B_theta: jax.Array | None = None
) -> jax.Array:
    """Kinetic energy 1/2 qd^T M_r qd of the rigid-joint equivalent (links + motors)."""
    B_theta = robot.B if B_theta is None else jnp.asarray(B_theta)
    Mr = mass_matrix(robot, q) + jnp.diag(B_theta)
    return 0.5 * qd @ Mr @ qd


def corner_gaps(robot: Robot, q: jax.Array, point: jax.Array, beta: jax.Array) -> jax.Array:
    """Signed distances [n_c] of the corners to the plane through ``point`` [3], inclination
    beta."""
    nrm = surface_normal(beta).astype(jnp.asarray(q).dtype)
    return (corner_positions(robot, q) - jnp.asarray(point)) @ nrm


__all__ = [
    "impact_map",
    "surface_normal",
    "contact_normal_jacobian",
    "kinetic_energy",
    "corner_gaps",
]
