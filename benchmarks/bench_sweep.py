"""The paper sweep's speed against MuJoCo C, the NumPy reference and MJX (see
``jaxmon._src.analysis.bench``).

    python benchmarks/bench_sweep.py [--quick] [--grid paper|small] [--out FILE.json]

is ``jaxmon bench`` with the same arguments. Not a test.
"""

import sys

from jaxmon.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
