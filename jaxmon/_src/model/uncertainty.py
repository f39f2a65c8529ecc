"""Model-uncertainty Monte Carlo: draws of ``jm.Params`` leaves, one set per sweep seed.

A spec (a TOML file; ``"default"`` is ``models/uncertainty.toml``) names Params leaves by
their dotted path, each with a distribution::

    ["world.robot.K"]        # all entries of the array leaf scaled together
    dist = "normal"          # relative: value = nominal * max(1 + spread * z, 0.01)
    spread = 0.1

    ["world.surface_dz"]
    dist = "normal_abs"      # additive: value = nominal + spread * z
    spread = 0.002

Distributions (z ~ N(0, 1), u ~ U(0, 1), one independent draw per leaf and seed):

============  ==========================================  ==============
``dist``      drawn value                                  CSV column
============  ==========================================  ==============
normal        nominal * max(1 + spread z, 0.01)             scale_<leaf>
lognormal     nominal * exp(spread z)                       scale_<leaf>
uniform       nominal * (low + (high - low) u)              scale_<leaf>
normal_abs    nominal + spread z                            offset_<leaf>
uniform_abs   nominal + low + (high - low) u                offset_<leaf>
============  ==========================================  ==============

``uniform`` takes ``low`` / ``high`` (relative scales, e.g. 0.8 / 1.2) or ``spread`` (then
1 - spread .. 1 + spread); ``uniform_abs`` takes ``low`` / ``high`` offsets in the leaf's unit.
A leaf entry is named ``"world.robot.K[1]"`` (that joint alone). The relative distributions
need a nonzero nominal value. An additive draw must stay where ``jm.Params`` allows the leaf: a
leaf that must be >= 0 or > 0 (a damping, ``world.mu``, a stiffness) takes ``uniform_abs`` with
nominal + low inside that range, never ``normal_abs``; e.g. friction drawn between 0 and 0.3::

    ["world.mu"]
    dist = "uniform_abs"
    low = 0.0
    high = 0.3

Seed 0 is the nominal model (every scale exactly 1, every offset exactly 0). Seed s >= 1 draws
from ``fold_in(PRNGKey(s), STREAM)``: a stream independent of the sensor noise's (which uses
``PRNGKey(s)`` itself), so a row of ``results.csv`` is reproduced from its seed and its
``scale_*`` / ``offset_*`` columns alone.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import tomllib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxmon import models
from jaxmon._src.model.params import (
    Params,
    default_params,
    get_leaf,
    leaf_lower_bound,
    parse_name,
    set_leaf,
)

#: fold_in constant of the model-uncertainty stream (the sensor noise uses PRNGKey(seed) itself)
STREAM = 0x6D6F64  # "mod"
DEFAULT_FILE = models.path("uncertainty.toml")
RELATIVE = ("normal", "lognormal", "uniform")
ABSOLUTE = ("normal_abs", "uniform_abs")
DISTRIBUTIONS = RELATIVE + ABSOLUTE


@dataclasses.dataclass(frozen=True)
class Spread:
    """One drawn leaf.

    Attributes:
        leaf: dotted Params path, optionally with an entry index (``"world.robot.K[1]"``).
        dist: one of :data:`DISTRIBUTIONS`.
        spread: standard deviation (relative for normal / lognormal, absolute for normal_abs).
        low, high: bounds of the uniform distributions (relative scales or absolute offsets).
    """

    leaf: str
    dist: str
    spread: float = 0.0
    low: float = 0.0
    high: float = 0.0

    @property
    def relative(self) -> bool:
        return self.dist in RELATIVE

    @property
    def column(self) -> str:
        """The results.csv column: ``scale_<leaf>`` or ``offset_<leaf>``."""
        return f"{'scale' if self.relative else 'offset'}_{self.leaf}"


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """A model-uncertainty spec (hashable: a static jit argument).

    Attributes:
        name: where it came from (``"default"`` or the file's path).
        spreads: the drawn leaves, in file order.
    """

    name: str
    spreads: tuple[Spread, ...]

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(s.column for s in self.spreads)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "spreads": [dataclasses.asdict(s) for s in self.spreads]}

    def draw(self, seed: Any, dtype: Any = jnp.float64) -> jax.Array:
        """[n_spreads] scales (relative) or offsets (absolute) of ``seed``; nominal at seed 0."""
        n = len(self.spreads)
        if n == 0:
            return jnp.zeros((0,), dtype)
        seed = jnp.asarray(seed, jnp.uint32)
        key = jax.random.fold_in(jax.random.PRNGKey(seed), STREAM)
        kz, ku = jax.random.split(key)
        z = jax.random.normal(kz, (n,), dtype)
        u = jax.random.uniform(ku, (n,), dtype)
        out = []
        for i, s in enumerate(self.spreads):
            if s.dist == "normal":
                v, nominal = jnp.maximum(1.0 + s.spread * z[i], 0.01), 1.0
            elif s.dist == "lognormal":
                v, nominal = jnp.exp(s.spread * z[i]), 1.0
            elif s.dist == "uniform":
                v, nominal = s.low + (s.high - s.low) * u[i], 1.0
            elif s.dist == "normal_abs":
                v, nominal = s.spread * z[i], 0.0
            else:  # uniform_abs
                v, nominal = s.low + (s.high - s.low) * u[i], 0.0
            out.append(jnp.where(seed == 0, jnp.asarray(nominal, dtype), v))
        return jnp.stack(out).astype(dtype)

    def apply(self, params: Params, draws: jax.Array) -> Params:
        """``params`` with each spec'd leaf scaled / offset by its draw (jit- and vmap-able)."""
        for i, s in enumerate(self.spreads):
            v = get_leaf(params, s.leaf)
            params = set_leaf(params, s.leaf, v * draws[i] if s.relative else v + draws[i])
        return params


def _spread(name: str, body: Any, params: Params, where: str) -> Spread:
    if not isinstance(body, dict) or "dist" not in body:
        raise ValueError(
            f"{where}: [{name}] is not a leaf spec; write the leaf's dotted name quoted, "
            '["world.robot.K"], with dist = ... and spread = ... (or low / high)'
        )
    try:
        parse_name(name, params)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    unknown = set(body) - {"dist", "spread", "low", "high"}
    if unknown:
        raise ValueError(f"{where}: [{name}] has unknown key(s) {sorted(unknown)}; allowed: "
                         "dist, spread, low, high")  # fmt: skip
    dist = body["dist"]
    if dist not in DISTRIBUTIONS:
        raise ValueError(f"{where}: [{name}] dist = {dist!r}; allowed: {', '.join(DISTRIBUTIONS)}")
    num = {}
    for k in ("spread", "low", "high"):
        if k in body:
            v = body[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{where}: [{name}] {k} = {v!r}; allowed: a finite number")
            num[k] = float(v)
    if dist in ("normal", "lognormal", "normal_abs"):
        if "spread" not in num or num["spread"] <= 0:
            raise ValueError(f"{where}: [{name}] dist = {dist!r} needs spread > 0")
        s = Spread(name, dist, spread=num["spread"])
    else:
        if "low" in num or "high" in num:
            low, high = num.get("low"), num.get("high")
            if low is None or high is None or not low < high or not math.isfinite(high - low):
                raise ValueError(f"{where}: [{name}] low = {low!r}, high = {high!r}; allowed: "
                                 "both given, low < high (a finite range)")  # fmt: skip
        elif dist == "uniform" and "spread" in num and 0 < num["spread"] < 1:
            low, high = 1.0 - num["spread"], 1.0 + num["spread"]
        else:
            raise ValueError(f"{where}: [{name}] dist = {dist!r} needs low < high"
                             + (" (or 0 < spread < 1)" if dist == "uniform" else ""))  # fmt: skip
        if dist == "uniform" and low <= 0:
            raise ValueError(f"{where}: [{name}] low = {low}; allowed: > 0 (a relative scale)")
        s = Spread(name, dist, low=low, high=high)
    nominal = np.asarray(get_leaf(params, name))
    if s.relative and np.any(nominal == 0):
        raise ValueError(f"{where}: [{name}] has nominal value 0, which a relative dist cannot "
                         "move; allowed there: normal_abs, uniform_abs")  # fmt: skip
    # an additive draw must stay where the leaf is allowed (a relative one keeps its sign)
    bound = leaf_lower_bound(parse_name(name, params)[0])
    if bound is not None and not s.relative:
        what = "> 0" if bound[1] else ">= 0"
        if dist == "normal_abs":
            raise ValueError(f"{where}: [{name}] dist = 'normal_abs' can draw it below 0; it must "
                             f"stay {what}: allowed there a relative dist or uniform_abs with "
                             "nominal + low within it")  # fmt: skip
        least = float(np.min(nominal)) + s.low
        if least < 0 or (bound[1] and least == 0):
            raise ValueError(f"{where}: [{name}] low = {s.low:g} draws {least:g} (nominal "
                             f"{float(np.min(nominal)):g} + low); allowed: nominal + low "
                             f"{what}")  # fmt: skip
    return s


def load_uncertainty(spec: Any, params: Params | None = None) -> Uncertainty | None:
    """An :class:`Uncertainty` from ``"default"``, ``"none"`` / None (no draws), a TOML path, a
    mapping ``{leaf: {dist: ..., ...}}`` or an Uncertainty.

    Raises:
        ValueError: a missing or unreadable file, an unknown leaf or distribution, a bad spread,
            naming the bad value and what is allowed.
    """
    if spec is None or isinstance(spec, Uncertainty):
        return spec
    params = params if params is not None else default_params()
    if isinstance(spec, dict):
        data, where, name = spec, "uncertainty", "custom"
    else:
        s = os.fspath(spec)
        if s == "none":
            return None
        path = DEFAULT_FILE if s == "default" else pathlib.Path(s)
        name = "default" if s == "default" else str(path)
        where = f"uncertainty file {name}" if s == "default" else f"uncertainty file {s}"
        try:
            with open(path, "rb") as f:
                data = tomllib.load(f)
        except FileNotFoundError:
            raise ValueError(f"uncertainty file {s!r} not found; allowed: default, none or a "
                             "TOML file") from None  # fmt: skip
        except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{where}: not readable TOML ({exc})") from None
    spreads = tuple(_spread(k, v, params, where) for k, v in data.items())
    if not spreads:
        raise ValueError(f"{where}: names no leaf; allowed: at least one [\"leaf\"] table")
    leaves = [s.leaf for s in spreads]
    for s in spreads:  # an entry and its whole array would be drawn twice
        base = s.leaf.split("[")[0]
        if "[" in s.leaf and base in leaves:
            raise ValueError(f"{where}: both {base} and {s.leaf} are drawn; allowed: one of them")
    return Uncertainty(name, spreads)
