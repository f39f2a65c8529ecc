"""Fig. 7 of the paper: expected-classification percentage against the surface inclination beta
for the three tunings of Tab. 1 (fig7a, fig7b, fig7c) over the paper's scenario grid.

    python experiments/fig7.py [--grid paper|small|FILE.toml] [--seeds N] [--out DIR]

Runs ``jaxmon sweep`` (one simulation per scenario, classified with all three tunings) and
writes into DIR (default ``out/fig7``): ``fig7.png``, ``expected_vs_beta.csv``, ``results.csv``,
``run.json``. Interrupted runs resume where they stopped.
"""

from __future__ import annotations

import argparse
import sys

from jaxmon.cli import main as jaxmon_main


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments and run the sweep through the ``jaxmon sweep`` entry point."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grid", default="paper", help="paper (default), small or a grid TOML file")
    p.add_argument("--seeds", type=int, default=1, help="seeds per grid point (default 1)")
    p.add_argument("--out", default="out/fig7", help="output folder (default out/fig7)")
    p.add_argument("--chunk", type=int, default=None, help="scenarios per chunk")
    p.add_argument("--overwrite", action="store_true", help="replace a run with other settings")
    args = p.parse_args(argv)
    cmd = ["sweep", "--grid", args.grid, "--seeds", str(args.seeds), "--out", args.out]
    for name in ("fig7a", "fig7b", "fig7c"):
        cmd += ["--tuning", name]
    if args.chunk is not None:
        cmd += ["--chunk", str(args.chunk)]
    if args.overwrite:
        cmd.append("--overwrite")
    return jaxmon_main(cmd)


if __name__ == "__main__":
    sys.exit(main())
