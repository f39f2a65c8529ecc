"""``jaxmon params``: every ``jm.Params`` leaf with its default value (the names ``--param``,
``jaxmon sensitivity --param`` and uncertainty files use); and the ``--param NAME=VALUE`` flag of
the simulating commands (:func:`add_param_flag`, :func:`params_from_args`)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from jaxmon.cli import UsageError

if TYPE_CHECKING:  # jaxmon._src.model.params imports JAX: only when a command runs
    from jaxmon._src.model.params import Params
    from jaxmon._src.model.scenario import SimConfig


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    import numpy as np

    # deferred: registering a command (jaxmon --help) loads no JAX
    from jaxmon._src.model.params import default_params, leaves
    from jaxmon._src.model.scenario import SimConfig

    lv = leaves(default_params(SimConfig(dtype=args.dtype)))
    width = max(len(k) for k in lv)
    print(f"{'leaf':<{width}}  shape  default")
    for name, v in lv.items():
        a = np.asarray(v)
        shape = "()" if a.ndim == 0 else f"[{', '.join(map(str, a.shape))}]"
        val = f"{a.item():.6g}" if a.ndim == 0 else "[" + ", ".join(
            f"{x:.6g}" for x in a.ravel()) + "]"
        print(f"{name:<{width}}  {shape:<5}  {val}")
    print("believed.*: the robot's nominal model (planner, controller, observer); world.*: the "
          "true plant and surface (defaults equal: no model error)")
    return 0


def add_param_flag(parser: argparse.ArgumentParser) -> None:
    """The ``--param NAME=VALUE`` flag (repeatable) shared by the simulating commands."""
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="set a jm.Params leaf, e.g. world.robot.K[1]=9000 or "
                             "control.f_press=30 (repeatable; names: jaxmon params)")


def params_from_args(args: argparse.Namespace, config: SimConfig) -> Params:
    """The default ``jm.Params`` with the ``--param`` overrides; UsageError naming a bad one."""
    # deferred: registering a command (jaxmon --help) loads no JAX
    from jaxmon._src.model.params import default_params, set_leaf, validate

    params = default_params(config)
    for item in getattr(args, "param", []) or []:
        name, eq, value = item.partition("=")
        if not eq:
            raise UsageError(f"--param {item!r}; allowed: NAME=VALUE, e.g. control.f_press=30")
        try:
            v = float(value)
        except ValueError:
            raise UsageError(f"--param {item!r}: {value!r} is not a number") from None
        try:
            params = set_leaf(params, name.strip(), v)
        except ValueError as exc:
            raise UsageError(f"--param {item!r}: {exc}") from None
    try:
        validate(params, n=7 if config.robot == "panda" else 3)
    except ValueError as exc:
        raise UsageError(f"--param: {exc}") from None
    return params
