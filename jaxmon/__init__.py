"""jaxmon: aim-aware collision monitoring (JAX differentiable simulator + NumPy reference).

The public API is re-exported here from one-stage-per-module private homes (MJX style).
"""

from jaxmon.classifier import ClassifierState, Mode, classifier_init, classifier_step
from jaxmon.detector import DetectorState, detector_init, detector_step
from jaxmon.envelope import EnvelopeState, envelope, envelope_init, envelope_step
from jaxmon.grids import Grid, get_grid, load_grid
from jaxmon.impact_map import (
    contact_normal_jacobian,
    corner_gaps,
    impact_map,
    kinetic_energy,
    surface_normal,
)
from jaxmon.margin import MarginParts, margin, margin_parts, margins
from jaxmon.monitor import (
    MonitorOutput,
    MonitorParams,
    MonitorSample,
    MonitorState,
    MonitorStepOutput,
    monitor_init,
    monitor_step,
    run_monitor,
)
from jaxmon.observer import ObserverState, observer_init, observer_step
from jaxmon.results import Table, read_csv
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
from jaxmon.scenario import Scenario, SimConfig
from jaxmon.sensitivity import Boundary, MarginGrad, boundary, margin_and_grad, sensitivity
from jaxmon.simulate import STATUS_NAMES, Log, classify, simulate
from jaxmon.sweep import SweepResult, sweep
from jaxmon.tune import TuneResult, tune
from jaxmon.tuning import (
    TUNING_NAMES,
    Tuning,
    load_tuning,
    save_tuning,
    stack_tunings,
    tuning,
)

__version__ = "0.1.0"

__all__ = [name for name in dir() if not name.startswith("_")]
