"""jaxmon: aim-aware collision monitoring (JAX differentiable simulator + NumPy reference).

The public API is re-exported here from one-stage-per-module private homes (MJX style). The
exports are resolved lazily (PEP 562): ``import jaxmon.reference`` (the NumPy reference a
robot's 1 kHz loop runs) does not import JAX, while ``jm.simulate`` & co. import their module on
first use. Some functions share their module's name (``jm.simulate`` lives in
``jaxmon/simulate.py``); the package keeps the function under that name, also after the
submodule has been imported.
"""

from __future__ import annotations

import importlib
import sys
import types

__version__ = "0.1.0"

_MODULE_EXPORTS: dict[str, tuple[str, ...]] = {
    "classifier": ("ClassifierState", "Mode", "classifier_init", "classifier_step"),
    "contact_state": ("ContactCompletion", "contact_completion", "contact_completions"),
    "control": ("Phase",),
    "detector": ("DetectorState", "detector_init", "detector_step"),
    "envelope": ("EnvelopeState", "envelope", "envelope_init", "envelope_step"),
    "grids": ("Grid", "get_grid", "load_grid"),
    "impact_map": (
        "contact_normal_jacobian", "corner_gaps", "impact_map", "kinetic_energy", "surface_normal",
    ),
    "margin": ("MarginParts", "margin", "margin_parts", "margins"),
    "monitor": (
        "MonitorOutput", "MonitorParams", "MonitorSample", "MonitorState", "MonitorStepOutput",
        "monitor_init", "monitor_step", "run_monitor",
    ),
    "observer": ("ObserverState", "observer_init", "observer_step"),
    "params": ("Params", "default_params"),
    "results": ("Table", "read_csv"),
    "robot": (
        "Robot", "bias_forces", "body_frames", "coriolis_matrix", "coriolis_transpose_qd",
        "corner_jacobians", "corner_positions", "ee_jacobian", "ee_pose", "gravity",
        "inverse_dynamics", "load_robot", "mass_matrix", "planar_pose",
    ),
    "scenario": ("Scenario", "SimConfig"),
    "sensitivity": ("Boundary", "MarginGrad", "boundary", "margin_and_grad", "sensitivity"),
    "simulate": ("STATUS_NAMES", "Log", "classify", "simulate"),
    "sweep": ("SweepResult", "sweep"),
    "tune": ("TuneResult", "tune"),
    "uncertainty": ("Uncertainty", "load_uncertainty"),
    "tuning": (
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


class _Package(types.ModuleType):
    """Keeps an exported function when its same-named submodule is imported afterwards."""

    def __setattr__(self, name: str, value) -> None:
        if name in _EXPORTS and isinstance(value, types.ModuleType):
            self.__dict__.pop(name, None)  # resolved again (the function) by __getattr__
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
