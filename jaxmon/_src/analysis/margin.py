"""The signed verdict margin of a scenario or of logs, and what ``jax.grad`` needs of it.

The margin itself, ``mu >= 0`` iff Algorithm 1's final verdict is Expected (exact at
temperature 0, smooth and differentiable at T > 0), is :func:`jaxmon.margin_parts` of ONE log
(:mod:`jaxmon._src.monitor.monitor`, where its definition is; ``jm.run_monitor`` and
``jm.classify`` report it as ``margin``). This module simulates first: :func:`margin` of one
scenario (differentiable with respect to every float field of the scenario, the tuning and
``jm.Params``), :func:`margins` of a batch of logs a caller already has.
"""

from __future__ import annotations

import jax

from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.monitor.monitor import (
    YET_UNKNOWN_CAP,
    MarginParts,
    MonitorInput,
    margin_parts,
    max_window_of,
)
from jaxmon._src.monitor.tuning import Tuning
from jaxmon._src.plant.simulate import Log, simulate


def margins(
    tuning: Tuning, logs: Log | MonitorInput, temperature: float = 0.0, *,
    max_window: int | None = None,
) -> jax.Array:
    """Margin mu of precomputed log(s): one :class:`jaxmon.Log` or :class:`jaxmon.MonitorInput`,
    or a batch of them (leading axes).

    Works inside ``jit`` / ``vmap`` (pass ``max_window`` when m_max is traced), so a sweep can
    fill its ``margin`` column from the logs it already has, without simulating again.

    Returns:
        mu, shaped like the logs' batch axes (``()`` for one log).
    """
    batch = logs.t.ndim - 1
    mw = max_window_of(tuning, max_window, "margins")
    f = lambda lg: margin_parts(tuning, lg, temperature, max_window=mw).mu
    for _ in range(batch):
        f = jax.vmap(f)
    return f(logs)


def default_config() -> SimConfig:
    """The closed loop :func:`margin` uses by default: ``SimConfig(checkpoint=True)``."""
    return SimConfig(checkpoint=True)


def margin(
    tuning: Tuning,
    scenario: Scenario,
    temperature: float = 0.0,
    config: SimConfig | None = None,
    *,
    params=None,
    max_window: int | None = None,
) -> jax.Array:
    """Signed verdict margin of one scenario: simulate its closed loop, then :func:`margin_parts`.

    ``mu >= 0`` iff Expected (temperature 0: exactly Algorithm 1's verdict; YetUnknown < 0).
    Differentiable (``jax.grad``, ``jax.jacfwd``) with respect to every float field of the
    scenario, of the tuning and of ``params`` (every float leaf of ``jm.Params``), and
    vmappable. The integer fields (``Scenario.seed``, ``Tuning.m_max``, ``m_c``) are not
    differentiable: differentiate a function of the float fields
    (:func:`jaxmon._src.analysis.sensitivity.margin_and_grad` does) or pass ``allow_int=True``.

    Args:
        tuning: one :class:`jaxmon.Tuning`.
        scenario: one :class:`jaxmon.Scenario` (traced fields allowed).
        temperature: 0 for the exact margin, > 0 for the smooth one (:func:`margin_parts`).
        config: closed-loop settings; default :func:`default_config` (``checkpoint=True``, so
            reverse-mode gradients keep one state per 1 kHz step instead of every substep's
            intermediates). For gradients with respect to the noise levels keep
            ``sensor_noise=True`` (the default under tracing).
        params: the physical numbers, ``jm.Params`` (traced); None: ``jm.default_params``.
        max_window: static envelope capacity (>= m_max); default the concrete ``tuning.m_max``.

    Returns:
        () mu (NaN for an invalid or diverged simulation).
    """
    config = default_config() if config is None else config
    mw = max_window_of(tuning, max_window, "margin")
    log = simulate(scenario, config, params)
    return margin_parts(tuning, log, temperature, max_window=mw).mu


__all__ = [
    "YET_UNKNOWN_CAP", "MarginParts", "default_config", "margin", "margin_parts", "margins",
    "max_window_of",
]
