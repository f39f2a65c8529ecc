"""Plain-NumPy reference implementation of jaxmon's pipeline.

An independent second implementation: nothing here imports jaxmon's JAX code (or JAX).
``robot`` is the Panda's rigid-body model (CRBA, Newton-Euler, Christoffel-consistent Coriolis
matrix, kinematics), with ``codegen`` the observer's generated straight-line terms;
``observer`` the momentum observer; ``tuning`` the classifier's thresholds; ``monitor`` the
impact detector, envelope filter and Algorithm 1, with an online :class:`Monitor` for a 1 kHz
loop (``online``: :class:`OnlineMonitor`, observer included); ``plant`` (planar kinematics,
dynamics, Hunt-Crossley contact, the flexible-joint plant), ``plant3d`` (the whole arm's
flexible-joint plant in 3-D with the four-corner plate and friction), ``trajectory`` (reference
spreading, the impact map), ``simulate`` (the closed loop, :func:`simulate` and
:func:`classify`) and ``simulate3d`` (the 7-joint closed loop in 3-D,
``jaxmon.reference.simulate3d.simulate3d``).

``import jaxmon.reference`` runs ``jaxmon/__init__.py`` first, which imports nothing of JAX (its
exports are lazy), so the reference loads without JAX (``tests/integration/test_imports.py`` checks
it in a fresh process).
"""

from jaxmon.reference.monitor import (
    Mode,
    Monitor,
    MonitorResult,
    detect_impacts,
    envelope,
    run_monitor,
)
from jaxmon.reference.observer import MomentumObserver, momentum_observer
from jaxmon.reference.plant import PlanarChain, PlantParams, planar_chain
from jaxmon.reference.robot import (
    RobotModel,
    bias_forces,
    body_poses,
    coriolis_matrix,
    coriolis_transpose_qd,
    corner_jacobians,
    corner_positions,
    ee_jacobian,
    ee_pose,
    fast_momentum_terms,
    gravity,
    inverse_dynamics,
    load_robot,
    mass_matrix,
    momentum,
    momentum_terms,
    panda_urdf,
    planar_pose,
)
from jaxmon.reference.simulate import (
    STATUS_NAMES,
    Log,
    Phase,
    Scenario,
    SimConfig,
    as_config,
    as_scenario,
    classify,
    simulate,
)
from jaxmon.reference.trajectory import Plan, impact_map
from jaxmon.reference.tuning import TuningParams, as_tuning, load_tuning

__all__ = [
    "STATUS_NAMES",
    "Log",
    "Mode",
    "MomentumObserver",
    "Monitor",
    "MonitorResult",
    "Phase",
    "Plan",
    "PlanarChain",
    "PlantParams",
    "RobotModel",
    "Scenario",
    "SimConfig",
    "TuningParams",
    "as_config",
    "as_scenario",
    "as_tuning",
    "bias_forces",
    "body_poses",
    "classify",
    "coriolis_matrix",
    "coriolis_transpose_qd",
    "corner_jacobians",
    "corner_positions",
    "detect_impacts",
    "ee_jacobian",
    "ee_pose",
    "envelope",
    "fast_momentum_terms",
    "gravity",
    "impact_map",
    "inverse_dynamics",
    "load_robot",
    "load_tuning",
    "mass_matrix",
    "momentum",
    "momentum_observer",
    "momentum_terms",
    "panda_urdf",
    "planar_chain",
    "planar_pose",
    "run_monitor",
    "simulate",
]
