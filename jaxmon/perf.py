"""Performance devices of the compiled closed loop, in one place.

Fusion barriers: XLA on CPU duplicates cheap-looking producers (sin, cos, the kinematics) into
every consumer fusion; its cost analysis showed ~6x the transcendentals of the model.
``optimization_barrier`` is dropped on CPU; a conditional is not, as long as its predicate is
not batched by vmap. Check again after JAX upgrades (``tests/test_fusions.py``,
``tests/test_plant_fast.py``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def fusion_barrier(tree, pred: jax.Array):
    """Identity that XLA cannot fuse through: a ``lax.cond`` on a runtime, UNBATCHED predicate."""
    # the false branch is never taken; it differs from the true one so XLA keeps the conditional
    return jax.lax.cond(pred, lambda t: t, lambda t: jax.tree_util.tree_map(jnp.zeros_like, t), tree)


__all__ = ["fusion_barrier"]
