"""``jaxmon demo``: print the planar Panda's M(q) and an impact-map result."""

from __future__ import annotations

import argparse

import jaxmon as jm  # the exports load their modules on first use: registering loads no JAX
from jaxmon.cli import UsageError


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="panda_planar", help="panda_planar (default) or panda")


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    try:
        robot = jm.load_robot(args.robot)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    # plate flat and face down, about 0.55 m in front of the base
    q = jnp.array([0.0, -1.5, 1.5] if robot.planar else [0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.785398])
    np.set_printoptions(precision=4, suppress=True)
    print(f"robot {robot.name}: active joints {', '.join(robot.joint_names)}")
    print(f"q = {np.asarray(q)}")
    print("M(q) =")
    print(np.asarray(jm.mass_matrix(robot, q)))
    print(f"g(q) = {np.asarray(jm.gravity(robot, q))}")
    if robot.planar:
        J_N = jm.contact_normal_jacobian(robot, q, 0.0)
        # the plate moving straight down at 0.3 m/s, without rotation
        J = jm.ee_jacobian(robot, q)
        v = jnp.array([0.0, 0.0, -0.3, 0.0, 0.0, 0.0])
        rows = jnp.array([0, 2, 4])  # x, z, rotation about y
        qd_minus = jnp.linalg.solve(J[rows], v[rows])
        qd_plus, impulses = jm.impact_map(robot, q, qd_minus, J_N)
        print(f"impact map, eq. (4): qd- = {np.asarray(qd_minus)} -> qd+ = {np.asarray(qd_plus)}")
        print(f"  normal impulses = {np.asarray(impulses)} N s, "
              f"J_N qd+ = {np.asarray(J_N @ qd_plus)}")
    return 0
