"""The whole arm's flexible-joint plant in 3-D, of the reference: NumPy, no JAX.

An independent second implementation of :mod:`jaxmon._src.plant.rfj3d`: the same model, its own
code. The rigid-body terms are the reference robot's (:mod:`jaxmon.reference.robot`: M(q) by the
composite-rigid-body algorithm, C qd + g by the spatial Newton-Euler algorithm in the world frame,
the corner Jacobians from its own forward kinematics), where the JAX plant uses Jacobian sums and
a body-frame recursion.

    M(q) qdd + C(q, qd) qd + g(q) = tau_J + D (thd - qd) + tau_ext,
    B thdd + D (thd - qd) + tau_J = tau_act,          tau_J = K (theta - q),

one semi-implicit Euler step: velocities from the accelerations at the current state, then
positions from the new velocities. Contact per corner c with the plane through S of unit normal
n: the Hunt-Crossley force F_c (:func:`jaxmon.reference.plant.hunt_crossley`) at the penetration
-(p_c - S) . n and its rate -n . v_c, and the friction against the slip v_t = v_c - (n . v_c) n,
F_t = -mu F_c v_t / sqrt(|v_t|^2 + v_stick^2); tau_ext = sum_c J_c^T (n F_c + F_t).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxmon.reference.plant import hunt_crossley
from jaxmon.reference.robot import (
    RobotModel,
    bias_forces,
    corner_jacobians,
    corner_positions,
    mass_matrix,
)

__all__ = ["PlantParams3D", "accelerations", "contact", "step", "surface_normal"]


@dataclasses.dataclass(frozen=True)
class PlantParams3D:
    """The TRUE 3-D plant (floats and NumPy arrays).

    Attributes:
        B, K, D: [n] motor inertia, joint stiffness, joint damping.
        surf: [3] a point of the surface; normal: [3] its upward unit normal.
        k_c, c_hc, delta0: the Hunt-Crossley law; mu, v_stick: friction [1], [m/s].
    """

    B: np.ndarray
    K: np.ndarray
    D: np.ndarray
    surf: np.ndarray
    normal: np.ndarray
    k_c: float
    c_hc: float
    delta0: float
    mu: float = 0.0
    v_stick: float = 0.01


def surface_normal(beta: float, gamma: float = 0.0) -> np.ndarray:
    """Upward unit normal [3] of the plane inclined by ``beta`` (rad) in the approach plane x-z
    and rolled by ``gamma`` (rad) about its line t = (cos beta, 0, sin beta) there: t x w, with
    w the plate-width direction y rolled about t by gamma (Rodrigues)."""
    t = np.array([math.cos(beta), 0.0, math.sin(beta)])
    y = np.array([0.0, 1.0, 0.0])
    w = math.cos(gamma) * y + math.sin(gamma) * np.cross(t, y)  # t . y = 0
    n = np.cross(t, w)
    return n / np.linalg.norm(n)


def contact(robot: RobotModel, p: PlantParams3D, q, qd):
    """Corner normal forces F [n_c], friction forces F_t [n_c, 3], joint torques tau_ext [n]."""
    P = corner_positions(robot, q)
    J = corner_jacobians(robot, q)
    n = np.asarray(p.normal, float)
    F = np.zeros(len(P))
    F_t = np.zeros((len(P), 3))
    tau = np.zeros(robot.n)
    for c in range(len(P)):
        v = J[c] @ qd
        vn = float(n @ v)
        F[c] = hunt_crossley(float(-(P[c] - p.surf) @ n), -vn, p.k_c, p.c_hc, p.delta0)
        v_t = v - vn * n
        F_t[c] = -p.mu * F[c] * v_t / math.sqrt(float(v_t @ v_t) + p.v_stick**2)
        tau += J[c].T @ (n * F[c] + F_t[c])
    return F, F_t, tau


def accelerations(robot: RobotModel, p: PlantParams3D, x, tau_act):
    """(qdd, thdd) of eq. (1) at x = (q, qd, theta, theta_d) under ``tau_act``."""
    q, qd, th, thd = (np.asarray(v, float) for v in x)
    tau_J = p.K * (th - q)
    tau_D = p.D * (thd - qd)
    _, _, tau_ext = contact(robot, p, q, qd)
    rhs = tau_J + tau_D + tau_ext - bias_forces(robot, q, qd)
    qdd = np.linalg.solve(mass_matrix(robot, q), rhs)
    return qdd, (np.asarray(tau_act, float) - tau_J - tau_D) / p.B


def step(robot: RobotModel, p: PlantParams3D, x, tau_act, h: float) -> tuple:
    """One semi-implicit Euler step of length ``h``; x and the result are (q, qd, theta,
    theta_d)."""
    q, qd, th, thd = (np.asarray(v, float) for v in x)
    qdd, thdd = accelerations(robot, p, x, tau_act)
    qd = qd + h * qdd
    thd = thd + h * thdd
    return q + h * qd, qd, th + h * thd, thd
