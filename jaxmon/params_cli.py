"""``jaxmon params``: every ``jm.Params`` leaf with its default value (the names ``--param``,
``jaxmon sensitivity --param`` and uncertainty files use)."""

from __future__ import annotations

import argparse


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    import numpy as np

    from jaxmon.params import default_params, leaves
    from jaxmon.scenario import SimConfig

    lv = leaves(default_params(SimConfig(dtype=args.dtype)))
    width = max(len(k) for k in lv)
    print(f"{'leaf':<{width}}  shape  default")
    for name, v in lv.items():
        a = np.asarray(v)
        shape = "()" if a.ndim == 0 else f"[{', '.join(map(str, a.shape))}]"
        val = f"{a.item():.6g}" if a.ndim == 0 else "[" + ", ".join(f"{x:.6g}" for x in a.ravel()) + "]"
        print(f"{name:<{width}}  {shape:<5}  {val}")
    print("believed.*: the robot's nominal model (planner, controller, observer); world.*: the "
          "true plant and surface (defaults equal: no model error)")
    return 0
