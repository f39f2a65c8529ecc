"""Scenario grids of a sweep: the paper's grid (Sec. IV-A), a small coarse subset, or a TOML file.

A :class:`Grid` is the Cartesian product of three axes, alpha_deg x x_imp x beta_deg, and an
optional fourth, gamma_deg (the surface's roll out of the approach plane, default 0: the 7-joint
``SimConfig(robot="panda")`` only); a sweep multiplies it by the noise seeds (see
:func:`jaxmon._src.analysis.sweep.sweep`). A grid file is TOML with the three axis keys (and
optionally gamma_deg), each given as a list, a single number, or an inclusive range::

    alpha_deg = [60, 90, 120]
    x_imp = 0.3
    beta_deg = {start = -10, stop = 10, step = 2}    # -10, -8, ..., 10
    gamma_deg = [0, 4]                                 # optional
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import tomllib
from typing import Any

import numpy as np

#: The grid axes, in the (outer to inner) order of a grid's scenarios.
AXES = ("alpha_deg", "x_imp", "beta_deg")
#: The optional axis (innermost), and its default
OPTIONAL_AXES = ("gamma_deg",)
GAMMA_DEFAULT = (0.0,)
#: Named grids.
GRID_NAMES = ("paper", "small")
_AXIS_FORMS = "a number, a non-empty list of numbers or a table {start, stop, step}"
#: most values one axis of a grid file may have
MAX_AXIS_VALUES = 1_000_000
# axis -> (open lower bound, open upper bound, unit), the values jaxmon.Scenario accepts
_BOUNDS = {"alpha_deg": (0.0, 180.0, "deg"), "x_imp": (-math.inf, math.inf, "m"),
           "beta_deg": (-60.0, 60.0, "deg"), "gamma_deg": (-60.0, 60.0, "deg")}


def inclusive_range(start: float, stop: float, step: float) -> tuple[float, ...]:
    """start, start + step, ..., stop (inclusive up to a 1e-9 relative slack), rounded to 12 digits.

    Rounding makes e.g. 0.2 + 7 * 0.02 exactly the float 0.34 a user would type.
    """
    n = math.floor(_range_steps(start, stop, step)) + 1
    return tuple(round(start + k * step, 12) + 0.0 for k in range(n))


def _range_steps(start: float, stop: float, step: float) -> float:
    """(stop - start) / step with ``inclusive_range``'s slack: its length is floor(this) + 1
    (may be inf: counted before anything is built)."""
    return (stop - start) / step * (1 + 1e-12) + 1e-9


@dataclasses.dataclass(frozen=True)
class Grid:
    """A Cartesian scenario grid.

    Attributes:
        alpha_deg: approach angles [deg], 0 < alpha < 180.
        x_imp: impact locations [m] (from ``SimConfig.x_origin``).
        beta_deg: true surface inclinations [deg], -60 < beta < 60.
        name: "paper", "small", or the grid file's path.
        gamma_deg: true surface rolls out of the approach plane [deg], -60 < gamma < 60
            (default (0,): the planar task's surface; others need ``SimConfig(robot="panda")``).
    """

    alpha_deg: tuple[float, ...]
    x_imp: tuple[float, ...]
    beta_deg: tuple[float, ...]
    name: str = "custom"
    gamma_deg: tuple[float, ...] = GAMMA_DEFAULT

    @property
    def has_gamma(self) -> bool:
        """The grid rolls the surface out of the approach plane (a gamma other than 0)."""
        return self.gamma_deg != GAMMA_DEFAULT

    def __post_init__(self) -> None:
        for axis in AXES + OPTIONAL_AXES:
            values = tuple(float(v) for v in getattr(self, axis))
            object.__setattr__(self, axis, values)
            lo, hi, unit = _BOUNDS[axis]
            if not values:
                raise ValueError(f"grid {self.name}: axis {axis} is empty; allowed: {_AXIS_FORMS}")
            for v in values:
                if not (math.isfinite(v) and lo < v < hi):
                    allowed = ("a finite number" if math.isinf(lo)
                               else f"{lo:g} < {axis} < {hi:g} {unit}")
                    raise ValueError(f"grid {self.name}: {axis} = {v!r}; allowed: {allowed}")
            if len(set(values)) != len(values):
                dup = next(v for i, v in enumerate(values) if v in values[:i])
                raise ValueError(f"grid {self.name}: axis {axis} repeats {dup!r}; allowed: "
                                 "distinct values")  # fmt: skip

    @property
    def shape(self) -> tuple[int, int, int]:
        """(n_alpha, n_x_imp, n_beta)."""
        return (len(self.alpha_deg), len(self.x_imp), len(self.beta_deg))

    def __len__(self) -> int:
        return math.prod(self.shape) * len(self.gamma_deg)

    def points(self) -> dict[str, np.ndarray]:
        """Every grid point as flat float64 arrays {axis: [len(self)]}, alpha outermost, then
        x_imp, beta, gamma innermost (gamma_deg is there only when the grid has it)."""
        axes = AXES + (OPTIONAL_AXES if self.has_gamma else ())
        mesh = np.meshgrid(*(np.asarray(getattr(self, a)) for a in axes), indexing="ij")
        return {a: m.reshape(-1) for a, m in zip(axes, mesh, strict=True)}

    def as_dict(self) -> dict[str, Any]:
        """JSON-able description (the axes' values and the name; gamma_deg when the grid has
        it)."""
        axes = AXES + (OPTIONAL_AXES if self.has_gamma else ())
        return {"name": self.name, **{a: list(getattr(self, a)) for a in axes}}


def paper_grid() -> Grid:
    """The paper's simulation grid (Sec. IV-A): alpha 60..120 deg step 2, x_imp 0.20..0.40 m step
    0.02, beta -10..10 deg step 1: 31 x 11 x 21 = 7161 scenarios."""
    return Grid(inclusive_range(60, 120, 2), inclusive_range(0.2, 0.4, 0.02),
                inclusive_range(-10, 10, 1), name="paper")


def small_grid() -> Grid:
    """A coarse subset of the paper's grid: alpha 60/90/120, x_imp 0.2/0.3/0.4, beta -10..10 step 2
    (3 x 3 x 11 = 99 scenarios)."""
    return Grid((60.0, 90.0, 120.0), (0.2, 0.3, 0.4), inclusive_range(-10, 10, 2), name="small")


def _axis_values(value: Any, axis: str, where: str) -> tuple[float, ...]:
    def number(v: Any, what: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{where}: {what} = {v!r}; allowed: a number")  # noqa: TRY004
        return float(v)

    if isinstance(value, dict):
        keys = set(value)
        if keys != {"start", "stop", "step"}:
            raise ValueError(
                f"{where}: {axis} as a table needs exactly the keys start, stop, step "
                f"(got {sorted(keys)})"
            )
        start, stop, step = (number(value[k], f"{axis}.{k}") for k in ("start", "stop", "step"))
        for k, v in (("start", start), ("stop", stop), ("step", step)):
            if not math.isfinite(v):
                raise ValueError(f"{where}: {axis}.{k} = {v!r}; allowed: a finite number")
        if not step > 0:
            raise ValueError(f"{where}: {axis}.step = {step!r}; allowed: a number > 0")
        if not stop >= start:
            raise ValueError(f"{where}: {axis}.stop = {stop!r} < start = {start!r}; "
                             "allowed: stop >= start")  # fmt: skip
        steps = _range_steps(start, stop, step)  # counted first: a tiny step would fill memory
        if not steps < MAX_AXIS_VALUES:
            n = f"{math.floor(steps) + 1:.3g}" if math.isfinite(steps) else "too many"
            raise ValueError(f"{where}: {axis} = {{start = {start:g}, stop = {stop:g}, step = "
                             f"{step:g}}} has {n} values; allowed: at most {MAX_AXIS_VALUES}")
        return inclusive_range(start, stop, step)
    if isinstance(value, list):
        return tuple(number(v, f"{axis}[{i}]") for i, v in enumerate(value))
    return (number(value, axis),)


def load_grid(path: str | pathlib.Path) -> Grid:
    """Load a grid from a TOML file (see the module docstring for the format).

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        ValueError: invalid TOML, missing / unknown keys or out-of-range values (naming the
            file, the axis and what is allowed).
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"grid file {str(path)!r} not found")
    try:
        d = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"grid file {path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ValueError(f"grid file {path}: not readable ({exc.strerror or exc})") from None
    missing = [a for a in AXES if a not in d]
    unknown = sorted(set(d) - set(AXES) - set(OPTIONAL_AXES))
    if missing or unknown:
        parts = ([f"missing keys {missing}"] if missing else []) + (
            [f"unknown keys {unknown}"] if unknown else [])
        raise ValueError(f"grid file {path}: {'; '.join(parts)}; expected exactly {list(AXES)}"
                         f" (and optionally {list(OPTIONAL_AXES)})")
    axes = {a: _axis_values(d[a], a, f"grid file {path}") for a in AXES + OPTIONAL_AXES
            if a in d}
    try:
        return Grid(**axes, name=str(path))
    except ValueError as exc:
        raise ValueError(str(exc).replace(f"grid {path}", f"grid file {path}", 1)) from None


def get_grid(grid: str | pathlib.Path | Grid) -> Grid:
    """A :class:`Grid` from a name ("paper", "small"), a TOML file path, or a Grid (returned as is).

    Raises:
        ValueError: unknown name or invalid file (the message says what is allowed).
    """
    if isinstance(grid, Grid):
        return grid
    s = str(grid)
    if s == "paper":
        return paper_grid()
    if s == "small":
        return small_grid()
    if s.endswith(".toml") or pathlib.Path(s).is_file():
        try:
            return load_grid(s)
        except FileNotFoundError as exc:
            raise ValueError(f"{exc}; allowed: {', '.join(GRID_NAMES)}"
                             " or a grid TOML file") from None
    raise ValueError(f"unknown grid {s!r}; allowed: {', '.join(GRID_NAMES)} or a grid TOML file")
