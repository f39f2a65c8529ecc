"""``python -m jaxmon.cli``: the same as ``jaxmon``.

The package :mod:`jaxmon.cli` is imported before this file runs as ``__main__``, so the
``UsageError`` the commands raise is the one ``main`` catches (no second copy of the class, as
a ``python -m`` of a single-file module would make).
"""

import sys

from jaxmon.cli import main

sys.exit(main())
