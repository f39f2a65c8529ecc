"""jaxmon's model files, shipped as package data and read with ``importlib.resources``.

``panda_flexible.toml`` (the joints' B, K, D), ``flat_end_effector.toml`` (the plate),
``closed_loop.toml`` (the closed loop's defaults), ``tunings.toml`` (the paper's tunings),
``uncertainty.toml`` (the default uncertainty spec) and the MJCF contact scenes
``panda_planar*_scene.xml`` (written by ``python -m jaxmon._src.model.mjcf``).

Standard library only: the NumPy reference (``jaxmon.reference``) reads the same files through
this module without importing the JAX code.
"""

from __future__ import annotations

import importlib.resources
import pathlib
import tomllib

__all__ = ["path", "read_toml"]


def path(name: str = "") -> pathlib.Path:
    """The file-system path of the model file ``name`` (the folder itself for ``""``).

    A wheel installs the package unzipped, so the resources are plain files; a zipped import of
    jaxmon (not supported: MuJoCo opens the scene files by path) is refused in one line.
    """
    root = importlib.resources.files(__name__)
    if not isinstance(root, pathlib.Path):
        raise RuntimeError(f"jaxmon's model files must lie on the file system, not in {root}")
    return root / name if name else root


def read_toml(name: str) -> dict:
    """The parsed TOML model file ``name`` (e.g. ``"closed_loop.toml"``)."""
    return tomllib.loads(importlib.resources.files(__name__).joinpath(name).read_text("utf-8"))
