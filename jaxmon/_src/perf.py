"""Performance devices of the compiled closed loop, in one place: the physics does not see them.

Fusion barriers. XLA on CPU duplicates cheap-looking producers (sin, cos, the planar
kinematics) into every consumer fusion; its cost analysis showed ~6x the transcendentals of the
model. ``optimization_barrier`` is dropped on CPU; a ``lax.cond`` is not, as long as its
predicate is a runtime value that ``vmap`` does not batch. The physics marks its fusion points
with :func:`barrier` (an identity, no argument but the values); the loop that runs it opens
:func:`fusion_barriers` with such a value (the closed loop: the scan's time t_k), and only
inside that block, while it is traced, do the marks become conditionals. Outside it (tests, the
array API, the planner) :func:`barrier` is a plain identity. ``tests/analysis/test_hlo.py`` and
``tests/plant/test_rfj.py`` check that the conditionals survive compilation and do their job;
check again after JAX upgrades.

The block is a trace-time setting (a thread-local stack), not a traced argument: nothing in a
physics signature carries it, and it ends with the ``with`` block (also on errors).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

import jax
import jax.numpy as jnp

_local = threading.local()


def _stack() -> list:
    if not hasattr(_local, "preds"):
        _local.preds = []
    return _local.preds


@contextlib.contextmanager
def fusion_barriers(counter: jax.Array) -> Iterator[None]:
    """Turn the :func:`barrier` marks traced inside the block into real fusion barriers.

    Args:
        counter: a runtime, UNBATCHED scalar >= 0 of the trace the block is in (a scan's time
            or a loop index: not a constant, which XLA would fold, nor a vmapped value, which
            turns the conditional into a select).
    """
    stack = _stack()
    stack.append(counter >= 0)
    try:
        yield
    finally:
        stack.pop()


def barrier(tree):
    """Identity; a value XLA cannot fuse through inside :func:`fusion_barriers`."""
    stack = _stack()
    if not stack:
        return tree
    # the false branch is never taken; it differs from the true one so XLA keeps the conditional
    return jax.lax.cond(stack[-1], lambda t: t, lambda t: jax.tree_util.tree_map(jnp.zeros_like, t),
                        tree)


__all__ = ["barrier", "fusion_barriers"]
