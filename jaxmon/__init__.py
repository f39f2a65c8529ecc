"""jaxmon: aim-aware collision monitoring (JAX differentiable simulator + NumPy reference).

The public API is re-exported here, once, from the private implementation modules under
``jaxmon/_src/`` (MJX style), one subpackage per stage of the pipeline: ``model`` (the robot,
the impact map, parameters, scenarios), ``plant`` (contact, the flexible-joint plant,
trajectories, control, the closed loop), ``monitor`` (observer, detector, Algorithm 1, tunings),
``analysis`` (batching, sweeps, margins, sensitivity, tuning, benchmarks, the MuJoCo cross-check)
and ``io`` (logs, tables, plots). Public modules: ``jaxmon.cli`` (one module per command),
``jaxmon.runtime`` (entry-point setup), ``jaxmon.reference`` (the NumPy reference) and
``jaxmon.models`` (the model files). The exports are resolved lazily (PEP 562): ``import
jaxmon.reference`` (the NumPy reference a robot's 1 kHz loop runs) does not import JAX, while
``jm.simulate`` & co. import their module on first use. The ``if TYPE_CHECKING:`` block imports
every exported name for editors and type checkers only; ``_MODULE_EXPORTS`` resolves them at
runtime (tests/integration/test_imports.py checks that the two list the same names).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # for editors and type checkers; at runtime __getattr__ resolves lazily
    from jaxmon._src.analysis.grids import Grid, get_grid, load_grid
    from jaxmon._src.analysis.margin import margin, margins
    from jaxmon._src.analysis.sensitivity import (
        Boundary,
        MarginGrad,
        boundary,
        margin_and_grad,
        sensitivity,
    )
    from jaxmon._src.analysis.sweep import SweepResult, sweep
    from jaxmon._src.analysis.tune import TuneResult, tune
    from jaxmon._src.analysis.tune_logs import Logs, classify_logs, compute_needs, simulate_logs
    from jaxmon._src.io.logs import read_log, read_robot_log, write_log_csv
    from jaxmon._src.io.plots import fig4, fig6a
    from jaxmon._src.io.results import Table, expected_vs_beta_figure, read_csv
    from jaxmon._src.io.robot_log import LogError, RobotLog, bridge_gaps
    from jaxmon._src.model.impact_map import (
        contact_normal_jacobian,
        corner_gaps,
        impact_map,
        kinetic_energy,
        surface_normal,
    )
    from jaxmon._src.model.params import Params, default_params, get_leaf, set_leaf
    from jaxmon._src.model.robot import (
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
    from jaxmon._src.model.scenario import Scenario, SimConfig
    from jaxmon._src.model.uncertainty import Uncertainty, load_uncertainty
    from jaxmon._src.monitor.classifier import (
        ClassifierState,
        Mode,
        classifier_init,
        classifier_step,
    )
    from jaxmon._src.monitor.datadriven import (
        Reference,
        apply_reference,
        biased,
        load_reference,
        reference_from_logs,
        save_reference,
    )
    from jaxmon._src.monitor.detector import DetectorState, detector_init, detector_step
    from jaxmon._src.monitor.envelope import EnvelopeState, envelope, envelope_init, envelope_step
    from jaxmon._src.monitor.monitor import (
        MarginParts,
        MonitorInput,
        MonitorOutput,
        MonitorParams,
        MonitorSample,
        MonitorState,
        MonitorStepOutput,
        margin_parts,
        monitor_init,
        monitor_step,
        robot_log_input,
        run_monitor,
    )
    from jaxmon._src.monitor.observer import ObserverState, observer_init, observer_step
    from jaxmon._src.monitor.tuning import (
        TUNING_NAMES,
        Tuning,
        load_tuning,
        save_tuning,
        stack_tunings,
        tuning,
    )
    from jaxmon._src.plant.contact_state import (
        ContactCompletion,
        contact_completion,
        contact_completions,
        impact_sequence_error,
    )
    from jaxmon._src.plant.control import Phase
    from jaxmon._src.plant.simulate import STATUS_NAMES, Log, classify, closed_loop, simulate

__version__ = "0.1.0"

_MODULE_EXPORTS: dict[str, tuple[str, ...]] = {
    "_src.monitor.classifier": ("ClassifierState", "Mode", "classifier_init", "classifier_step"),
    "_src.plant.contact_state": (
        "ContactCompletion", "contact_completion", "contact_completions", "impact_sequence_error",
    ),
    "_src.plant.control": ("Phase",),
    "_src.monitor.detector": ("DetectorState", "detector_init", "detector_step"),
    "_src.monitor.envelope": ("EnvelopeState", "envelope", "envelope_init", "envelope_step"),
    "_src.analysis.grids": ("Grid", "get_grid", "load_grid"),
    "_src.model.impact_map": (
        "contact_normal_jacobian", "corner_gaps", "impact_map", "kinetic_energy", "surface_normal",
    ),
    "_src.analysis.margin": ("margin", "margins"),
    "_src.monitor.monitor": (
        "MarginParts", "MonitorInput", "MonitorOutput", "MonitorParams", "MonitorSample",
        "MonitorState", "MonitorStepOutput", "margin_parts", "monitor_init", "monitor_step",
        "robot_log_input", "run_monitor",
    ),
    "_src.monitor.observer": ("ObserverState", "observer_init", "observer_step"),
    "_src.model.params": ("Params", "default_params", "get_leaf", "set_leaf"),
    "_src.io.results": ("Table", "expected_vs_beta_figure", "read_csv"),
    "_src.model.robot": (
        "Robot", "bias_forces", "body_frames", "coriolis_matrix", "coriolis_transpose_qd",
        "corner_jacobians", "corner_positions", "ee_jacobian", "ee_pose", "gravity",
        "inverse_dynamics", "load_robot", "mass_matrix", "planar_pose",
    ),
    "_src.model.scenario": ("Scenario", "SimConfig"),
    "_src.analysis.sensitivity": (
        "Boundary", "MarginGrad", "boundary", "margin_and_grad", "sensitivity",
    ),
    "_src.plant.simulate": ("STATUS_NAMES", "Log", "classify", "closed_loop", "simulate"),
    "_src.analysis.sweep": ("SweepResult", "sweep"),
    "_src.analysis.tune": ("TuneResult", "tune"),
    "_src.analysis.tune_logs": ("Logs", "classify_logs", "compute_needs", "simulate_logs"),
    "_src.io.logs": ("read_log", "read_robot_log", "write_log_csv"),
    "_src.io.robot_log": ("LogError", "RobotLog", "bridge_gaps"),
    "_src.io.plots": ("fig4", "fig6a"),
    "_src.monitor.datadriven": (
        "Reference", "apply_reference", "biased", "load_reference", "reference_from_logs",
        "save_reference",
    ),
    "_src.model.uncertainty": ("Uncertainty", "load_uncertainty"),
    "_src.monitor.tuning": (
        "TUNING_NAMES", "Tuning", "load_tuning", "save_tuning", "stack_tunings", "tuning",
    ),
}
_EXPORTS = {name: mod for mod, names in _MODULE_EXPORTS.items() for name in names}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'jaxmon' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"jaxmon.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))

