"""Gradients of the verdict margin (:mod:`jaxmon._src.analysis.margin`) and the classification
boundary in beta.

- :func:`margin_and_grad`: mu and d mu / d(every float field) of ONE scenario and tuning, and
  d mu / d(every leaf of ``jm.Params``: plant, contact, controller, observer, task), by one
  reverse pass through the closed loop (``SimConfig(checkpoint=True)``: one saved state per
  1 kHz step). The integer fields (``Scenario.seed``, ``Tuning.m_max``, ``m_c``) are held fixed,
  so nothing needs ``allow_int``.
- :func:`sensitivity`: the same over a batch of scenarios (``jit(vmap(...))`` in fixed-size
  chunks, one compile: :func:`jaxmon._src.analysis.batching.map_sequential`), refused before
  anything is allocated if it would not fit in memory (:func:`check_sensitivity_memory`).
- :func:`boundary`: for one (alpha, x_imp), the beta on each side of an Expected beta at which
  the verdict flips (mu = 0), by a safeguarded Newton iteration on the margin with its gradient,
  falling back to bisection on the SIGN of the exact margin (the verdict), so that the result
  brackets Algorithm 1's own flip to ``tol`` even where mu jumps (a discrete event, e.g. a new
  detected impact, can make the verdict flip at a discontinuity of mu).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmon._src.analysis import batching
from jaxmon._src.analysis.margin import default_config, margin, max_window_of
from jaxmon._src.model.params import astype, resolve
from jaxmon._src.model.scenario import FLOAT_FIELDS, Scenario, SimConfig
from jaxmon._src.monitor.tuning import TUNING_FIELDS, Tuning
from jaxmon.runtime import sensitivity_memory

#: Float fields of a scenario (differentiated), in order.
SCENARIO_FLOAT_FIELDS = FLOAT_FIELDS
#: Float fields of a tuning (differentiated), in order.
TUNING_FLOAT_FIELDS = tuple(f for f in TUNING_FIELDS if f not in ("m_max", "m_c"))


class MarginGrad(NamedTuple):
    """mu and its gradient (leading batch axis from :func:`sensitivity`).

    Attributes:
        mu: () the margin.
        d_scenario: {field: d mu / d field} for :data:`SCENARIO_FLOAT_FIELDS` (per deg for the
            angles, per m for x_imp ...).
        d_tuning: {field: d mu / d field} for :data:`TUNING_FLOAT_FIELDS` (d / d xi is 0).
        d_params: a ``jm.Params`` of d mu / d leaf (same tree; ``jaxmon._src.model.params.get_leaf``
            reads one by name). d / d noise.* is 0: a scenario carries its own noise levels.
    """

    mu: jax.Array
    d_scenario: dict
    d_tuning: dict
    d_params: Any = None


def split_floats(scenario: Scenario, tuning: Tuning, dtype) -> tuple[dict, dict]:
    """The float fields of ``scenario`` and ``tuning`` as two dicts of ``dtype`` arrays: the
    arguments a margin is differentiated with respect to (seed, m_max, m_c stay apart)."""
    sf = {f: jnp.asarray(getattr(scenario, f), dtype) for f in SCENARIO_FLOAT_FIELDS}
    tf = {f: jnp.asarray(getattr(tuning, f), dtype) for f in TUNING_FLOAT_FIELDS}
    return sf, tf


def _margin_of(sf, tf, pr, scenario, tuning, temperature, config, max_window):
    s = Scenario(seed=scenario.seed, **sf)
    tu = Tuning(m_max=tuning.m_max, m_c=tuning.m_c, **tf)
    return margin(tu, s, temperature, config, params=pr, max_window=max_window)


def margin_and_grad(
    tuning: Tuning,
    scenario: Scenario,
    temperature: float = 0.0,
    config: SimConfig | None = None,
    *,
    params: Any = None,
    max_window: int | None = None,
) -> MarginGrad:
    """mu of one scenario and its gradient w.r.t. every float field of scenario and tuning and
    every leaf of ``params``.

    Args: as :func:`jaxmon._src.analysis.margin` (default config ``SimConfig(checkpoint=True)``;
        ``params`` None: ``jm.default_params``).

    Returns:
        :class:`MarginGrad`.
    """
    config = default_config() if config is None else config
    params = resolve(params, config)
    mw = max_window_of(tuning, max_window, "margin_and_grad")
    return _value_and_grad(tuning, scenario, params, temperature, config, mw)


@functools.partial(jax.jit, static_argnames=("temperature", "config", "max_window"))
def _value_and_grad(tuning, scenario, params, temperature, config, max_window):
    sf, tf = split_floats(scenario, tuning, config.jdtype)
    pr = astype(params, config.jdtype)
    f = functools.partial(
        _margin_of, scenario=scenario, tuning=tuning, temperature=temperature, config=config,
        max_window=max_window,
    )
    mu, (ds, dt, dp) = jax.value_and_grad(f, argnums=(0, 1, 2))(sf, tf, pr)
    return MarginGrad(mu, ds, dt, dp)


@functools.partial(jax.jit, static_argnames=("temperature", "config", "max_window"))
def _grad_chunk(tuning, scenarios, params, temperature, config, max_window):
    return jax.vmap(
        lambda s: margin_and_grad(tuning, s, temperature, config, params=params,
                                  max_window=max_window)
    )(scenarios)


def sensitivity(
    tuning: Tuning,
    scenarios: Scenario,
    temperature: float = 0.0,
    config: SimConfig | None = None,
    *,
    params: Any = None,
    chunk: int = 64,
    max_window: int | None = None,
) -> MarginGrad:
    """:func:`margin_and_grad` over a batch of scenarios (every field with a leading [B] axis).

    Runs ``jit(vmap)`` over chunks of ``chunk`` scenarios (the last one padded), so one program
    is compiled; results are NumPy arrays [B].

    Raises:
        ValueError: a pass too big for memory (:func:`check_sensitivity_memory`).
    """
    config = default_config() if config is None else config
    params = resolve(params, config)
    mw = max_window_of(tuning, max_window, "sensitivity")
    leaves = jax.tree_util.tree_leaves(scenarios)
    B = int(np.shape(leaves[0])[0])
    scen = jax.tree_util.tree_map(np.asarray, scenarios)
    check_sensitivity_memory(B, 1, int(chunk), config)

    def block(idx):
        part = batching.take(scen, idx)
        part = Scenario(**{f.name: getattr(part, f.name) for f in dataclasses.fields(Scenario)})
        return _grad_chunk(tuning, part, params, temperature, config, mw)

    return batching.map_sequential(block, B, chunk)


def check_sensitivity_memory(n_points: int, n_tunings: int, block: int, config: SimConfig) -> None:
    """Refuse a gradient pass whose size would not fit in memory, before anything is allocated
    (:func:`jaxmon.runtime.sensitivity_memory`).

    Raises:
        ValueError: one line with the request's size (grid points, tunings, block, steps).
    """
    n_steps = config.n_steps
    need = sensitivity_memory(n_points, n_tunings, block, n_steps,
                              np.dtype(config.jdtype).itemsize)
    batching.check_memory(
        need, "the gradient pass",
        f"{n_points} grid points x {n_tunings} tuning(s), {n_steps} steps, block {block}",
        "fewer grid points or tunings, a smaller --chunk, a shorter --duration")


class Boundary(NamedTuple):
    """Classification boundary of one (alpha, x_imp) in beta.

    Attributes:
        beta_lo, beta_hi: the flip below / above the Expected start beta [deg] (NaN if none was
            found inside the search range); Expected (mu >= 0) on the inner side.
        bracket_lo, bracket_hi: [2] final brackets (inner, outer), width <= tol.
        iterations: margin evaluations (each one simulation + one reverse pass).
    """

    beta_lo: float
    beta_hi: float
    bracket_lo: tuple
    bracket_hi: tuple
    iterations: int


@functools.partial(jax.jit, static_argnames=("temperature", "config", "max_window"))
def _boundary_val_grad(tuning, base, params, alpha_deg, x_imp, beta, temperature, config,
                       max_window):
    """(hard mu, soft mu, d soft mu / d beta) at one scenario: ONE compile for all grid points
    (alpha, x_imp, beta and the tuning are traced)."""

    def f(b):
        s = base.replace(alpha_deg=alpha_deg, x_imp=x_imp, beta_deg=b)
        hard = margin(tuning, s, 0.0, config, params=params, max_window=max_window)
        soft = hard if temperature == 0 else margin(tuning, s, temperature, config,
                                                   params=params, max_window=max_window)
        return soft, hard

    (soft, hard), g = jax.value_and_grad(f, has_aux=True)(beta)
    return hard, soft, g


def boundary(
    tuning: Tuning,
    alpha_deg: float,
    x_imp: float,
    beta_start: float = 0.0,
    beta_range: tuple[float, float] = (-10.0, 10.0),
    step: float = 1.0,
    *,
    temperature: float = 0.0,
    tol: float = 1e-3,
    max_iter: int = 40,
    config: SimConfig | None = None,
    base: Scenario | None = None,
    params: Any = None,
) -> Boundary:
    """Betas on each side of ``beta_start`` (which must be Expected) where the verdict flips.

    Bracketing: walk from ``beta_start`` in steps of ``step`` deg until the exact margin turns
    negative (or ``beta_range`` ends: NaN). Refinement: a Newton step on mu (the exact margin,
    or the smooth one for ``temperature > 0``, with its gradient d mu / d beta); accepted if it
    lands strictly inside the bracket and shrinks it by at least a quarter, else bisection. The
    bracket is always updated with the SIGN of the exact margin, i.e. Algorithm 1's verdict.

    Args:
        tuning: one tuning; alpha_deg, x_imp: the grid point; base: other scenario fields.
        tol: bracket width at which to stop [deg].
        params: ``jm.Params`` (None: the defaults).

    Raises:
        ValueError: if ``beta_start`` is not Expected.
    """
    config = default_config() if config is None else config
    base = Scenario() if base is None else base
    params = astype(resolve(params, config), config.jdtype)
    mw = max_window_of(tuning, None, "boundary")
    count = [0]

    def ev(beta):
        count[0] += 1
        h, s, g = _boundary_val_grad(
            tuning, base, params, jnp.asarray(alpha_deg, config.jdtype),
            jnp.asarray(x_imp, config.jdtype),
            jnp.asarray(beta, config.jdtype), float(temperature), config, mw,
        )
        return float(h), float(s), float(g)

    h0, _, _ = ev(beta_start)
    if not h0 >= 0:
        raise ValueError(
            f"boundary: beta_start = {beta_start} is not Expected (mu = {h0}) at "
            f"alpha = {alpha_deg}, x_imp = {x_imp}"
        )

    def side(direction):
        inner = beta_start
        outer = None
        b = beta_start
        while True:
            b = b + direction * step
            if not beta_range[0] <= b <= beta_range[1]:
                break
            if ev(b)[0] >= 0:
                inner = b
            else:
                outer = b
                break
        if outer is None:
            return float("nan"), (inner, float("nan"))
        last_x, last = outer, ev(outer)
        for _ in range(max_iter):
            if abs(outer - inner) <= tol:
                break
            lo, hi = min(inner, outer), max(inner, outer)
            # Newton from the latest point, on the smooth (or exact) margin
            _, s, g = last
            cand = last_x - s / g if g != 0 and np.isfinite(g) else None
            if cand is None or not lo < cand < hi or max(cand - lo, hi - cand) > 0.75 * (hi - lo):
                cand = 0.5 * (lo + hi)  # bisection
            last_x, last = cand, ev(cand)
            if last[0] >= 0:
                inner = cand
            else:
                outer = cand
        return 0.5 * (inner + outer), (inner, outer)

    lo, br_lo = side(-1.0)
    hi, br_hi = side(+1.0)
    return Boundary(lo, hi, br_lo, br_hi, count[0])


__all__ = [
    "SCENARIO_FLOAT_FIELDS",
    "TUNING_FLOAT_FIELDS",
    "Boundary",
    "MarginGrad",
    "boundary",
    "margin_and_grad",
    "sensitivity",
]
