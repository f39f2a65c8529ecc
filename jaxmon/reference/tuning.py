"""Classifier tunings of the NumPy reference (Tab. 1): the eight thresholds of Algorithm 1.

:class:`TuningParams`, :func:`as_tuning` (from a mapping, a name or a TOML file),
:func:`load_tuning` (models/tunings.toml by name, or a file) and :func:`e_m_per_joint`.
Written independently of jaxmon's JAX code (nothing here imports it).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import tomllib
from collections.abc import Mapping
from typing import Any

import numpy as np

from jaxmon.models import path as _model_path
from jaxmon.models import read_toml as _read_model_toml

__all__ = ["TuningParams", "as_tuning", "e_m_per_joint", "load_tuning"]

_TUNINGS = _model_path("tunings.toml")
_FIELDS = ("m_max", "m_c", "a", "epsilon", "zeta", "xi", "e_m", "iota")


@dataclasses.dataclass(frozen=True)
class TuningParams:
    """Classifier thresholds of Algorithm 1 (the paper's Tab. 1 / Tab. 2 rows).

    Attributes:
        m_max: maximum envelope window length [samples], >= 1.
        m_c: samples after an impact before time-window classification starts (18), >= 0.
        a: envelope decay rate (16) [1/s], > 0 (and a * dt < 1).
        epsilon: impact-configuration threshold (11) [rad], > 0.
        zeta: impact-time threshold (10) [s], > 0.
        xi: time until final classification (13) [s], > 0.
        e_m: envelope margin (17) [rad/s], >= 0: a float (every joint) or a tuple of floats,
            one per joint (its length is checked against the joints by :class:`Monitor`).
        iota: admissible time between consecutive impacts (12) [s], > 0.
    """

    m_max: int
    m_c: int
    a: float
    epsilon: float
    zeta: float
    xi: float
    e_m: float | tuple[float, ...]
    iota: float


def as_tuning(tuning: Any) -> TuningParams:
    """Validate and convert a tuning: any object with the 8 attributes, or a mapping.

    Raises:
        ValueError: a missing field, a non-integer m_max / m_c, or a value out of range.
    """
    if isinstance(tuning, TuningParams):
        return tuning
    get = tuning.__getitem__ if isinstance(tuning, Mapping) else lambda k: getattr(tuning, k)
    vals = {}
    for f in _FIELDS:
        try:
            x = get(f)
        except (KeyError, AttributeError):
            raise ValueError(f"tuning lacks field {f!r}; needs {', '.join(_FIELDS)}") from None
        if f == "e_m" and np.ndim(x) == 1:  # one per joint (a TOML list, an [n] array)
            vals[f] = _per_joint_e_m(x)
            continue
        try:
            vals[f] = float(np.asarray(x))
        except (TypeError, ValueError):
            raise ValueError(f"tuning.{f} = {x!r} is not a real scalar") from None
    for f in ("m_max", "m_c"):
        x = vals[f]
        lo = 1 if f == "m_max" else 0
        if not (math.isfinite(x) and x == int(x) and x >= lo):
            raise ValueError(f"tuning.{f} = {x!r}; allowed: an integer >= {lo}")
        vals[f] = int(x)
    for f in ("a", "epsilon", "zeta", "xi", "iota"):
        if not (math.isfinite(vals[f]) and vals[f] > 0):
            raise ValueError(f"tuning.{f} = {vals[f]!r}; allowed: a finite value > 0")
    if isinstance(vals["e_m"], float) and not (math.isfinite(vals["e_m"]) and vals["e_m"] >= 0):
        raise ValueError(
            f"tuning.e_m = {vals['e_m']!r}; allowed: a finite value >= 0 (every joint) or a list "
            "of such values, one per joint"
        )
    return TuningParams(**vals)


def _per_joint_e_m(x: Any) -> tuple[float, ...]:
    """A per-joint e_m as a tuple of finite floats >= 0 (ValueError naming the entry)."""
    items = list(x) if isinstance(x, (list, tuple)) else np.asarray(x).tolist()
    if not items or any(
        isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating))
        for v in items
    ):
        raise ValueError(
            f"tuning.e_m = {items!r}; allowed: a finite value >= 0 (every joint) or a non-empty "
            "list of such values, one per joint"
        )
    out = tuple(float(v) for v in items)
    for i, v in enumerate(out):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(
                f"tuning.e_m = {list(out)!r}: entry {i + 1} (joint {i + 1}) = {v!r}; allowed: "
                "finite values >= 0"
            )
    return out


def e_m_per_joint(tuning: TuningParams, n: int) -> list[float]:
    """The tuning's e_m as n floats (a scalar repeated on every joint).

    Raises:
        ValueError: a per-joint e_m whose length is not n.
    """
    if isinstance(tuning.e_m, tuple):
        if len(tuning.e_m) != n:
            raise ValueError(
                f"tuning.e_m = {list(tuning.e_m)!r}: {len(tuning.e_m)} values for {n} joints; "
                f"allowed: one value >= 0 (every joint) or a list of {n} values >= 0"
            )
        return list(tuning.e_m)
    return [tuning.e_m] * n


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def load_tuning(name_or_path: str | pathlib.Path) -> TuningParams:
    """A tuning by name ("fig7a", "fig7b", "fig7c", "fig8a", "fig8b": the paper's Tab. 1 / 2,
    from ``models/tunings.toml``) or from a TOML file with one key per field."""
    tables = _read_model_toml("tunings.toml")
    if str(name_or_path) in tables:
        return as_tuning(tables[str(name_or_path)])
    path = pathlib.Path(name_or_path)
    if not path.is_file():
        raise ValueError(
            f"unknown tuning {str(name_or_path)!r}; allowed: {', '.join(tables)} "
            "or the path of a TOML file with keys " + ", ".join(_FIELDS)
        )
    where = f"tuning file {path}"
    try:
        d = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{where}: not readable TOML ({exc})") from None
    unknown = sorted(set(d) - set(_FIELDS))
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; allowed: {', '.join(_FIELDS)}")
    for f, v in d.items():  # as_tuning is lenient with Python objects ("10" -> 10); a file is not
        if not (_is_number(v) or (f == "e_m" and isinstance(v, list) and all(map(_is_number, v)))):
            allowed = "a number (e_m: or a list of numbers, one per joint)"
            raise ValueError(f"{where}: {f} = {v!r}; allowed: {allowed}")
    try:
        return as_tuning(d)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
