"""A small frozen-dataclass pytree helper (static vs traced fields kept apart), and the one
"is this value traced?" test of the JAX side.

Fields declared with ``static_field()`` go into the treedef (hashable, used in Python
control flow); all other fields are pytree leaves (traced under jit, vmappable,
differentiable). :func:`is_traced` and :func:`concrete` tell a concrete value (checked in
Python, errors raised) from a traced one (checks go into the result).
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax
import numpy as np

T = TypeVar("T")


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is part of the treedef, not a leaf."""
    metadata = dict(kwargs.pop("metadata", {}))
    metadata["static"] = True
    return dataclasses.field(metadata=metadata, **kwargs)


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass registered as a JAX pytree."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    meta = [f.name for f in fields if f.metadata.get("static", False)]
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)

    def replace(self: T, **changes: Any) -> T:
        return dataclasses.replace(self, **changes)

    cls.replace = replace  # type: ignore[attr-defined]
    return cls


def is_traced(tree: Any) -> bool:
    """Whether any leaf of ``tree`` is a JAX tracer (an abstract value inside jit / vmap / grad).

    Concrete inputs can be checked in Python and raise; traced ones cannot (their checks go into
    the result instead, e.g. a NaN or a log's ``status``). ``tree`` may be one value or any
    pytree (``None`` and other leafless trees are not traced).
    """
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def concrete(x: Any) -> np.ndarray | None:
    """``x`` as a NumPy array when it is a concrete number / array; None when traced or odd.

    ``jax.tree_util`` sometimes rebuilds pytrees with placeholder leaves (``None``, ``object()``):
    those give None too, so a check on them is skipped rather than failing.
    """
    if x is None or is_traced(x):
        return None
    if isinstance(x, (bool, np.bool_)):
        return np.asarray(x)
    if isinstance(x, (int, float, np.ndarray, np.generic, jax.Array)):
        try:
            return np.asarray(x)
        except Exception:  # noqa: BLE001 - e.g. deleted / donated buffers
            return None
    return None
