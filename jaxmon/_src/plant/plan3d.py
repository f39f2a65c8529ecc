"""The 7-joint arm's impact plan: the planar task's desired impact, on the whole Panda.

The planner plans for the nominal task, a flat surface (beta = gamma = 0): the scenario's beta
and gamma are the true surface's, unknown to it. So the desired impact pose of the plate is the
planar task's (``trajectory.plan``: the plate flat, its contact face on the planned surface at
x_origin + x_imp, z_imp), and so is its approach velocity. The 7-joint arm reaches that pose in
the planar posture: joints 1, 3, 5 at 0 and 7 at the planar task's value, joints 2, 4, 6 from
the planar inverse kinematics. This is the redundancy resolution: of the arm's one-parameter
family of configurations at that pose, the one with the out-of-plane joints at the planar
task's values, at rest out of the plane (qd_1 = qd_3 = qd_5 = qd_7 = 0).

The post-impact velocity is eq. (4) on the 7-joint model with all four corners in contact with
the planned surface: four coplanar normal constraints of rank 3, whose unique M_r-orthogonal
projection ``impact_map`` gives (M_r = M + B / (1 + k_T)). The 7-joint M_r couples the in-plane
joints with the out-of-plane ones (the links' inertias are not symmetric about the plane), so
qd_plus has small out-of-plane components and its in-plane part differs slightly from the planar
plan's: :func:`plan_panda` returns both for comparison.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src.model.impact_map import impact_map
from jaxmon._src.model.params import resolve
from jaxmon._src.model.robot import PLANAR_Q7, Robot, corner_jacobians
from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.plant.simulate import believed_robot
from jaxmon._src.plant.trajectory import plan

#: indices of the planar task's joints (2, 4, 6) among the 7
IN_PLANE = (1, 3, 5)


class Plan3D(NamedTuple):
    """The 7-joint impact plan of one scenario.

    Attributes:
        q_imp: [7] the desired impact configuration; qd_minus, qd_plus: [7] the joint velocities
            before and after eq. (4) with the four corners on the planned surface.
        impulses: [4] the minimum-norm normal impulses (not unique: rank 3).
        planar_qd_plus: [3] the planar plan's qd_plus (joints 2, 4, 6) for comparison.
    """

    q_imp: jax.Array
    qd_minus: jax.Array
    qd_plus: jax.Array
    impulses: jax.Array
    planar_qd_plus: jax.Array


def embed(x3: jax.Array, q7: float = PLANAR_Q7) -> jax.Array:
    """The 7-joint vector of the planar posture: joints 2, 4, 6 from ``x3``, 1, 3, 5 at 0 and 7
    at ``q7`` (pass 0 for velocities)."""
    x3 = jnp.asarray(x3)
    z = jnp.zeros((), x3.dtype)
    return jnp.stack([z, x3[0], z, x3[1], z, x3[2], jnp.asarray(q7, x3.dtype)])


def plan_panda(robot: Robot, planar_robot: Robot, scenario: Scenario, config: SimConfig,
               params: Any = None) -> Plan3D:
    """The 7-joint plan (module docstring).

    Args:
        robot: the 7-joint robot as the planner believes it (``load_robot("panda")``: its own
            B, K, D and plate, ``jm.Params`` holding the planar arm's three joints).
        planar_robot: the planar robot of the same arm (``load_robot("panda_planar")``), whose
            planar plan (with ``params.believed``) gives the pose and the approach.
        scenario, config, params: as ``trajectory.plan`` (params: ``jm.Params``, default the
            defaults; its ``control.k_T`` sets M_r).
    """
    params = resolve(params, config)
    pl = plan(believed_robot(planar_robot, params, config), scenario, config, params)
    q = embed(pl.q_imp)
    qd_minus = embed(pl.qd_minus, 0.0)
    n = jnp.array([0.0, 0.0, 1.0], q.dtype)  # the planned surface
    J_N = jnp.einsum("d,cdn->cn", n, corner_jacobians(robot, q))
    B_theta = robot.B / (1.0 + params.control.k_T)
    qd_plus, impulses = impact_map(robot, q, qd_minus, J_N, B_theta)
    return Plan3D(q, qd_minus, qd_plus, impulses, pl.qd_plus)
