"""jaxmon: aim-aware collision monitoring (JAX differentiable simulator + NumPy reference)."""

from jaxmon.robot import (
    Robot,
    bias_forces,
    body_frames,
    coriolis_matrix,
    coriolis_transpose_qd,
    corner_jacobians,
    corner_positions,
    ee_jacobian,
    ee_pose,
    gravity,
    inverse_dynamics,
    load_robot,
    mass_matrix,
    planar_pose,
)

__version__ = "0.1.0"
from jaxmon.impact_map import (
    contact_normal_jacobian,
    corner_gaps,
    impact_map,
    kinetic_energy,
    surface_normal,
)
