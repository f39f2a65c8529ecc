"""The whole arm's flexible-joint plant in 3-D, eq. (1), with the plate's corners on a tilted plane.

The equations and the integrator of :mod:`jaxmon._src.plant.rfj`, for any chain of
:class:`jaxmon._src.model.robot.Robot` (the 7-joint Panda with its four-corner plate):

    M(q) qdd + C(q, qd) qd + g(q) = tau_J + D (thd - qd) + tau_ext,
    B thdd + D (thd - qd) + tau_J = tau_act,          tau_J = K (theta - q),

one semi-implicit Euler step of length h: velocities from the accelerations at the current
state, then positions from the new velocities. M(q) is the 3-D Jacobian sum
(``robot.mass_matrix_3d``), C qd + g the recursive Newton-Euler algorithm at qdd = 0
(``robot.inverse_dynamics_3d``), both checked against MuJoCo C and Pinocchio.

Contact of every corner c with the plane through S with unit normal n (``surface_normal``: the
inclination beta in the approach plane x-z and the roll gamma out of it): penetration
delta_c = -(p_c - S) . n, its rate -n . v_c with v_c = J_c qd, the Hunt-Crossley normal force
F_c of :mod:`jaxmon._src.plant.contact`, and friction against the corner's slip along the plane,
v_t,c = v_c - (n . v_c) n:

    F_t,c = -mu F_c v_t,c / sqrt(|v_t,c|^2 + v_stick^2),
    tau_ext = sum_c J_c^T (n F_c + F_t,c).

In the plane x-z (gamma = 0, joints 1, 3, 5 at 0 and 7 at the planar task's value) each of the
planar plant's two corners is a pair of these four, one on each side of the plate's width: with
the same k_c the in-plane joints get exactly twice the planar contact torques, so a 3-D loop
that is to match the planar one takes k_c / 2 per corner.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src.model.robot import (
    Robot,
    body_frames,
    corner_jacobians,
    corner_positions,
    gravity_3d,
    inverse_dynamics_3d,
    mass_matrix_3d,
)
from jaxmon._src.plant.contact import hunt_crossley
from jaxmon._src.plant.rfj import PlantState, spd_solve


class PlantParams(NamedTuple):
    """Traced constants of the 3-D plant (the TRUE arm and surface).

    Attributes:
        B, K, D: [n] reflected motor inertia [kg m^2], joint stiffness [Nm/rad], joint damping
            [Nms/rad].
        surf_point: [3] a point of the surface [m]; normal: [3] its upward unit normal.
        k_c [N/m^1.5], c_hc [s/m], delta0 [m]: the Hunt-Crossley law per corner.
        mu: Coulomb friction coefficient [1]; v_stick: the friction law's regularisation speed
            [m/s].
    """

    B: jax.Array
    K: jax.Array
    D: jax.Array
    surf_point: jax.Array
    normal: jax.Array
    k_c: jax.Array
    c_hc: jax.Array
    delta0: jax.Array | float
    mu: jax.Array | float = 0.0
    v_stick: jax.Array | float = 0.01


def surface_normal(beta: jax.Array, gamma: jax.Array = 0.0) -> jax.Array:
    """Upward unit normal [3] of a plane inclined by ``beta`` (rad) in the approach plane x-z and
    rolled by ``gamma`` (rad) about its own line in that plane, t = (cos beta, 0, sin beta):

        n = cos(gamma) (-sin beta, 0, cos beta) + sin(gamma) (0, -1, 0).

    Its section with the approach plane is the planar task's line of slope beta whatever gamma;
    gamma = 0 is the planar task's surface (``contact.surface_normal_xz`` in x-z), gamma > 0
    lowers the plane on the +y side.
    """
    beta, gamma = jnp.asarray(beta), jnp.asarray(gamma)
    cg = jnp.cos(gamma)
    return jnp.stack([-jnp.sin(beta) * cg, -jnp.sin(gamma), jnp.cos(beta) * cg])


def contact(robot: Robot, p: PlantParams, q: jax.Array, qd: jax.Array):
    """Corner normal forces F [n_c], friction forces F_t [n_c, 3] and the contact's joint
    torques tau_ext [n] at the state (q, qd)."""
    P = corner_positions(robot, q)  # [n_c, 3]
    J = corner_jacobians(robot, q)  # [n_c, 3, n]
    v = J @ qd  # [n_c, 3]
    n = p.normal
    delta = -(P - p.surf_point) @ n
    vn = v @ n
    F = hunt_crossley(delta, -vn, p.k_c, p.c_hc, p.delta0)
    v_t = v - vn[:, None] * n[None, :]
    scale = -p.mu * F * jax.lax.rsqrt(jnp.sum(v_t * v_t, axis=-1) + p.v_stick * p.v_stick)
    F_t = scale[:, None] * v_t
    f = n[None, :] * F[:, None] + F_t  # [n_c, 3]
    return F, F_t, jnp.einsum("cdn,cd->n", J, f)


def accelerations(robot: Robot, p: PlantParams, s: PlantState, tau_act: jax.Array):
    """(qdd, thdd) of eq. (1) at the state ``s`` under the motor torque ``tau_act``."""
    M = mass_matrix_3d(robot, s.q)
    h = inverse_dynamics_3d(robot, s.q, s.qd, jnp.zeros_like(s.q))  # C qd + g
    _, _, tau_ext = contact(robot, p, s.q, s.qd)
    tau_J = p.K * (s.theta - s.q)
    tau_D = p.D * (s.theta_d - s.qd)  # = D K^-1 dtau_J
    qdd = spd_solve(M, tau_J + tau_D + tau_ext - h)  # unrolled Cholesky: fuses under vmap
    thdd = (tau_act - tau_J - tau_D) / p.B
    return qdd, thdd


def step(robot: Robot, p: PlantParams, s: PlantState, tau_act: jax.Array, h) -> PlantState:
    """One semi-implicit Euler step of length ``h`` [s] with the motor torque held."""
    qdd, thdd = accelerations(robot, p, s, tau_act)
    qd = s.qd + h * qdd
    thd = s.theta_d + h * thdd
    return PlantState(s.q + h * qd, qd, s.theta + h * thd, thd)


def rest_state(robot: Robot, p: PlantParams, q0: jax.Array) -> PlantState:
    """At rest at q0 with the springs pre-loaded by gravity: K (theta - q) = g(q)."""
    z = jnp.zeros_like(q0)
    return PlantState(q0, z, q0 + gravity_3d(robot, q0) / p.K, z)


def energy(robot: Robot, p: PlantParams, s: PlantState) -> jax.Array:
    """Kinetic + gravitational + spring energy (contact excluded): conserved without control,
    damping and contact."""
    M = mass_matrix_3d(robot, s.q)
    R, o, _ = body_frames(robot, s.q)
    com = o + jnp.einsum("nij,nj->ni", R, robot.com)
    V = -jnp.sum(robot.mass * (com @ robot.gravity_vec))
    spring = 0.5 * jnp.sum(p.K * (s.theta - s.q) ** 2)
    return 0.5 * s.qd @ M @ s.qd + 0.5 * jnp.sum(p.B * s.theta_d**2) + V + spring
