"""jaxmon's private implementation modules, one subpackage per stage of the pipeline.

The public API is ``jaxmon`` (``import jaxmon as jm``), re-exported once in jaxmon/__init__.py;
these paths may change.
"""
