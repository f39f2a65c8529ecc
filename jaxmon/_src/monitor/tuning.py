"""Classifier tuning parameters (Algorithm 1), the paper's Tab. 1 / Tab. 2, TOML load / save.

A :class:`Tuning` is a frozen pytree whose EIGHT fields are all leaves, the integers ``m_max`` and
``m_c`` included: a batch of tunings (leading axis on every field, see :func:`stack_tunings`) can
be ``jax.vmap``-ed, e.g. to classify one simulation with many tunings or to grid-search
``m_max`` / ``m_c``. Because ``m_max`` may be traced, the envelope's shift register capacity is a
separate static argument (``max_window`` of :func:`jaxmon.run_monitor`).

Per-joint e_m: ``e_m`` is one number for every joint, or ``[n]``, one per joint
(a TOML list ``e_m = [0.1, 0.1, 0.2]``; a Python list or tuple is turned into a float array).
Eq. (17) then reads lb_k,i - e_m,i <= 0 <= ub_k,i + e_m,i for every joint i. A tuning is
per-joint when ``e_m`` has one axis more than ``m_max`` (``[n]`` alone, ``[B, n]`` in a batch);
the number of joints is checked where it is known (:meth:`Tuning.validate` with ``n``,
:func:`jaxmon.run_monitor`, :func:`jaxmon.margin_parts`, the sweep and the tuner).
"""

from __future__ import annotations

import pathlib
import tomllib
from collections.abc import Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np

from jaxmon import models
from jaxmon._src.pytree import concrete, is_traced, pytree_dataclass

#: Field order of :class:`Tuning` (also the TOML keys).
TUNING_FIELDS = ("m_max", "m_c", "a", "epsilon", "zeta", "xi", "e_m", "iota")
_INT_FIELDS = ("m_max", "m_c")
#: The paper's tunings by name: Tab. 1 (Fig. 7 a-c) and Tab. 2 (Fig. 8 a-b).
TUNING_NAMES = ("fig7a", "fig7b", "fig7c", "fig8a", "fig8b")
_TUNINGS_TOML = models.path("tunings.toml")

# field -> (predicate on a numpy array, what is allowed)
_RULES = {
    "m_max": (lambda v: v >= 1, "an integer >= 1 [samples]"),
    "m_c": (lambda v: v >= 0, "an integer >= 0 [samples]"),
    "a": (lambda v: v > 0, "a number > 0 [1/s]"),
    "epsilon": (lambda v: v > 0, "a number > 0 [rad]"),
    "zeta": (lambda v: v > 0, "a number > 0 [s]"),
    "xi": (lambda v: v > 0, "a number > 0 [s]"),
    "e_m": (lambda v: v >= 0, "a number >= 0 [rad/s] (every joint) or a list of such numbers, "
                              "one per joint"),
    "iota": (lambda v: v > 0, "a number > 0 [s]"),
}


def _is_number(x: Any) -> bool:
    """An int or float as TOML gives them (not a bool, a string, a date, a list or a table)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


_E_M_ALLOWED = "one number >= 0 [rad/s] for every joint, or a list of numbers >= 0, one per joint"


def _as_e_m(x: Any) -> Any:
    """A per-joint e_m given as a list / tuple (a TOML list) as one float array (or a traced
    stack); anything else unchanged. A list must not stay a list: it would be a pytree of n
    leaves instead of one ``[n]`` leaf."""
    if not isinstance(x, (list, tuple)):
        return x
    if any(is_traced(v) for v in x):
        return jnp.stack([jnp.asarray(v) for v in x])
    if len(x) == 0 or any(
        isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating))
        for v in x
    ):
        raise ValueError(f"Tuning.e_m = {list(x)!r}: must be {_E_M_ALLOWED}")
    return np.asarray(x, dtype=float)


def _fmt_e_m(v: np.ndarray) -> str:
    return repr(v.item()) if v.ndim == 0 else repr(v.tolist())


def check_e_m_joints(e_m: Any, n: int, where: str = "Tuning") -> None:
    """Check that an (unbatched) e_m is a scalar or ``[n]`` (its shape is static, so this works
    on traced values too).

    Raises:
        ValueError: naming the value, the joint count and what is allowed.
    """
    shape = np.shape(e_m)
    if shape in ((), (n,)):
        return
    c = concrete(e_m)
    shown = _fmt_e_m(c) if c is not None else f"<traced, shape {shape}>"
    got = f"{shape[0]} values" if len(shape) == 1 else f"shape {shape}"
    raise ValueError(
        f"{where}.e_m = {shown}: {got} for {n} joints; allowed: one number >= 0 [rad/s] "
        f"(every joint) or a list of {n} numbers >= 0, one per joint"
    )


@pytree_dataclass
class Tuning:
    """Parameters of the classifier, Algorithm 1 (every field a pytree leaf).

    Construction from concrete values validates them (:meth:`validate`); under ``jit`` / ``vmap``
    (traced fields) nothing is checked here, see :func:`jaxmon.run_monitor` for what is checked
    at run time.

    Attributes:
        m_max: maximum envelope window length m_max [samples] (integer >= 1), Sec. III-E.
        m_c: samples after an impact before time-window classification starts, eq. (18)
            (integer >= 0).
        a: envelope decay rate a [1/s] (> 0), eq. (16); a * dt < 1 is required at use.
        epsilon: impact configuration error threshold [rad] (> 0), eq. (11).
        zeta: impact time error threshold [s] (> 0), eq. (10).
        xi: time until final classification [s] (> 0), t_end = t_j + xi.
        e_m: envelope margin [rad/s] (>= 0), eq. (17): a scalar (every joint) or ``[n]`` (per
            joint; a list / tuple is converted to a float array).
        iota: admissible time between consecutive impacts [s] (> 0), eq. (12).
        Each field is a scalar, or ``[B]`` for a batch of tunings (:func:`stack_tunings`);
        a per-joint e_m is ``[n]``, or ``[B, n]`` in a batch.
    """

    m_max: Any
    m_c: Any
    a: Any
    epsilon: Any
    zeta: Any
    xi: Any
    e_m: Any
    iota: Any

    def __post_init__(self) -> None:
        if isinstance(self.e_m, (list, tuple)):
            object.__setattr__(self, "e_m", _as_e_m(self.e_m))
        values = [getattr(self, f) for f in TUNING_FIELDS]
        if all(concrete(v) is not None for v in values):
            self.validate()

    def validate(self, dt: float | None = None, n: int | None = None) -> Tuning:
        """Check every concrete field (traced fields are skipped); return ``self``.

        Args:
            dt: the sampling time [s] the tuning will be used with (a float or an array of
                step sizes); when given, a * dt < 1 is checked too (eq. 16 is a convex
                combination only then).
            n: the number of joints the tuning will be used with; when given, a per-joint e_m
                must have n values (checked on traced values too: the shape is static).

        Raises:
            ValueError: naming the field, the bad value and what is allowed.
        """
        nb = np.ndim(self.m_max)
        e_shape = np.shape(self.e_m)
        if len(e_shape) not in (nb, nb + 1) or e_shape[:nb] != np.shape(self.m_max) or (
            len(e_shape) == nb + 1 and e_shape[-1] == 0
        ):
            c = concrete(self.e_m)
            raise ValueError(
                f"Tuning.e_m = {_fmt_e_m(c) if c is not None else '<traced>'} (shape {e_shape}): "
                f"must be {_E_M_ALLOWED}"
                + (f" (a batch of {np.shape(self.m_max)} tunings: shape {np.shape(self.m_max)} "
                   f"or {np.shape(self.m_max)} + (n,))" if nb else "")
            )
        if n is not None and nb == 0:
            check_e_m_joints(self.e_m, n)
        elif n is not None and len(e_shape) == nb + 1 and e_shape[-1] != n:
            raise ValueError(
                f"Tuning.e_m has {e_shape[-1]} values per tuning for {n} joints; allowed: one "
                f"number >= 0 [rad/s] (every joint) or a list of {n} numbers >= 0, one per joint"
            )
        for name in TUNING_FIELDS:
            v = concrete(getattr(self, name))
            if v is None:
                continue
            if name in _INT_FIELDS:
                if v.dtype == np.bool_ or not np.issubdtype(v.dtype, np.integer):
                    raise ValueError(
                        f"Tuning.{name} = {getattr(self, name)!r}: must be {_RULES[name][1]} "
                        f"(got dtype {v.dtype})"
                    )
            elif v.dtype == np.bool_ or not (
                np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)
            ):
                raise ValueError(
                    f"Tuning.{name} = {getattr(self, name)!r}: must be {_RULES[name][1]}"
                )
            ok, allowed = _RULES[name]
            bad = ~ok(v) | (~np.isfinite(v) if v.dtype.kind == "f" else False)
            if np.any(bad):
                shown = (v[bad].flat[0] if v.ndim else v).item()
                if name == "e_m" and v.ndim == nb + 1 and nb == 0:  # one per-joint e_m
                    i = int(np.flatnonzero(bad)[0])
                    raise ValueError(
                        f"Tuning.e_m = {v.tolist()!r}: joint {i + 1}'s value {shown!r} is not "
                        f"allowed; each entry must be a number >= 0 [rad/s]"
                    )
                raise ValueError(f"Tuning.{name} = {shown!r}: must be {allowed}")
        if dt is not None:
            a = concrete(self.a)
            d = concrete(dt)
            if a is not None and d is not None:
                adt = np.max(a) * np.max(d)
                if not adt < 1:
                    raise ValueError(
                        f"Tuning.a * dt = {np.max(a)!r} * {np.max(d)!r} = {adt!r}: must be < 1 "
                        "(eq. 16); lower a or sample faster"
                    )
        return self

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading (batch) shape of the fields: () for one tuning, (B,) for a stacked batch."""
        return tuple(np.shape(self.m_max))

    @property
    def per_joint_e_m(self) -> bool:
        """Whether e_m gives one value per joint (one axis more than m_max)."""
        return np.ndim(self.e_m) > np.ndim(self.m_max)

    def as_dict(self) -> dict[str, int | float | list[float]]:
        """The (unbatched, concrete) tuning as ``{field: Python number}`` (a per-joint e_m as a
        list of floats)."""
        out: dict[str, int | float | list[float]] = {}
        for name in TUNING_FIELDS:
            v = concrete(getattr(self, name))
            vector_ok = name == "e_m" and v is not None and v.ndim == 1
            if v is None or (v.ndim != 0 and not vector_ok):
                raise ValueError(
                    f"Tuning.{name}: as_dict / save_tuning need one concrete tuning "
                    f"(scalar fields), got {'a traced value' if v is None else f'shape {v.shape}'}"
                )
            if vector_ok:
                out[name] = [float(x) for x in v]
            else:
                out[name] = int(v) if name in _INT_FIELDS else float(v)
        return out


def _from_mapping(d: dict[str, Any], where: str) -> Tuning:
    keys = set(d)
    missing = [f for f in TUNING_FIELDS if f not in keys]
    unknown = sorted(keys - set(TUNING_FIELDS))
    if missing or unknown:
        parts = []
        if missing:
            parts.append(f"missing keys {missing}")
        if unknown:
            parts.append(f"unknown keys {unknown}")
        raise ValueError(f"{where}: {'; '.join(parts)}; expected exactly {list(TUNING_FIELDS)}")
    for f in TUNING_FIELDS:  # Tuning() skips values that are not numbers (pytree placeholders)
        v = d[f]
        if not (_is_number(v) or (f == "e_m" and isinstance(v, list))):
            raise ValueError(f"{where}: {f} = {v!r}; allowed: {_RULES[f][1]}")
    try:
        return Tuning(**{f: d[f] for f in TUNING_FIELDS})
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def tuning(name: str) -> Tuning:
    """The paper's tuning by name: "fig7a", "fig7b", "fig7c" (Tab. 1), "fig8a", "fig8b" (Tab. 2).

    The numbers are read from ``models/tunings.toml``.

    Raises:
        ValueError: for an unknown name (the message lists the allowed ones).
    """
    if name not in TUNING_NAMES:
        raise ValueError(f"unknown tuning {name!r}; allowed: {', '.join(TUNING_NAMES)}")
    table = models.read_toml("tunings.toml")
    return _from_mapping(table[name], f"{_TUNINGS_TOML} [{name}]")


def load_tuning(path: str | pathlib.Path) -> Tuning:
    """Load a tuning from a TOML file with exactly one top-level key per :class:`Tuning` field.

    Raises:
        ValueError: for missing / unknown keys or invalid values (naming the file and field).
        FileNotFoundError: if ``path`` does not exist.
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        hint = (f"; {str(path)!r} is one of the paper's tunings: jaxmon.tuning({str(path)!r})"
                if str(path) in TUNING_NAMES else "")
        raise FileNotFoundError(f"tuning file {str(path)!r} not found{hint}") from None
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or exc
        raise ValueError(f"{path}: not readable TOML ({why})") from None
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    return _from_mapping(d, str(path))


def save_tuning(t: Tuning, path: str | pathlib.Path) -> None:
    """Write one concrete tuning as TOML (one key per field, ints for m_max / m_c)."""
    import tomli_w

    d = t.as_dict()
    pathlib.Path(path).write_text(tomli_w.dumps(d))


def stack_tunings(tunings: Sequence[Tuning]) -> Tuning:
    """Stack tunings into one batched :class:`Tuning` (every field ``[B]``) for ``jax.vmap``.

    ``m_max`` / ``m_c`` become integer arrays, the other fields float arrays (the default JAX
    float: float64 with x64 enabled). If any tuning has a per-joint e_m (``[n]``), e_m becomes
    ``[B, n]`` with the scalar ones repeated on every joint (the same verdicts, eq. 17).

    Raises:
        ValueError: no tuning, or per-joint e_m of different lengths.
    """
    if len(tunings) == 0:
        raise ValueError("stack_tunings: need at least one tuning")
    lengths = sorted({np.shape(t.e_m)[0] for t in tunings if np.ndim(t.e_m) == 1})
    if len(lengths) > 1:
        raise ValueError(f"stack_tunings: per-joint e_m of different lengths {lengths}; "
                         "allowed: the same number of joints in every tuning")
    fields = {}
    for name in TUNING_FIELDS:
        vals = [getattr(t, name) for t in tunings]
        dtype = jnp.int32 if name in _INT_FIELDS else float
        arrs = [jnp.asarray(v, dtype=dtype) for v in vals]
        if name == "e_m" and lengths:
            arrs = [jnp.broadcast_to(a, (lengths[0],)) for a in arrs]
        fields[name] = jnp.stack(arrs)
    return Tuning(**fields)
