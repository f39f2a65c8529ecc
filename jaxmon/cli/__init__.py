"""The ``jaxmon`` command line.

Each subcommand lives in its own module of this package (``jaxmon/cli/<command>.py``), which
defines ``register(parser)`` (add the subcommand's arguments to an ``argparse`` parser) and
``run(args) -> int`` (the exit code); the library it drives stays in ``jaxmon/*.py``. Only the
module of the command being run is imported (its arguments registered): ``jaxmon --help``
imports no command module, ``jaxmon monitor LOG`` only :mod:`jaxmon.cli.monitor`, and so neither
loads JAX or MuJoCo. Bad input exits with code 2 and ONE line on stderr
(``UsageError`` or argparse's own errors), never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from jaxmon import __version__  # jaxmon/__init__.py imports nothing heavy (lazy exports)

#: subcommand -> (module, one-line help). Modules are imported lazily (fast --help).
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("jaxmon.cli.demo", "print the Panda's M(q) and an impact-map result"),
    "simulate": ("jaxmon.cli.simulate",
                 "simulate one scenario, print its verdict, write plots / a log"),
    "monitor": ("jaxmon.cli.monitor", "classify a recorded robot log with Algorithm 1"),
    "reference": ("jaxmon.cli.reference",
                  "data-driven post-impact reference from nominal logs -> JSON (Sec. IV-B)"),
    "sweep": ("jaxmon.cli.sweep",
              "Monte Carlo sweep of scenarios x tunings -> results CSV, Fig. 7 PNG"),
    "crosscheck": ("jaxmon.cli.crosscheck",
                   "cross-check the plant and contact dynamics against MuJoCo C and MJX"),
    "bench": ("jaxmon.cli.bench",
              "benchmark the paper sweep against MuJoCo C, the NumPy reference and MJX"),
    "tune": ("jaxmon.cli.tune",
             "batch-tune the classifier's thresholds to a wanted band of beta -> TOML, Fig. 7 PNG"),
    "params": ("jaxmon.cli.params",
               "list the physical parameters (jm.Params leaves) with their defaults"),
    "sensitivity": ("jaxmon.cli.sensitivity",
                    "d margin / d(scenario, tuning) over a grid -> CSV, heat map; "
                    "--boundary: the beta where mu = 0"),
}


class UsageError(Exception):
    """Bad user input: printed as one line on stderr, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser(commands: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``jaxmon`` parser: every command listed, the arguments of ``commands`` registered
    (their modules imported; default all of them, [] none)."""
    parser = _Parser(prog="jaxmon", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    wanted = set(COMMANDS if commands is None else commands)
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name in wanted:
            importlib.import_module(module).register(p)
    return parser


def _command(argv: Sequence[str]) -> str | None:
    """The command word of ``argv``: its first argument that is not an option (``jaxmon`` itself
    has only flags, --help and --version)."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    command = _command(argv)
    if command is not None and command not in COMMANDS:
        print(
            f"jaxmon: error: unknown command {command!r}; allowed: {', '.join(COMMANDS)}",
            file=sys.stderr,
        )
        return 2
    parser = build_parser([] if command is None else [command])
    args = parser.parse_args(argv)
    if args.version:
        print(__version__)
        return 0
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(importlib.import_module(COMMANDS[args.command][0]).run(args) or 0)
    except UsageError as exc:
        print(f"jaxmon {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxmon: interrupted", file=sys.stderr)
        return 130

