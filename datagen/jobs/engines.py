"""Where the engine interface lived: it is `schemas.engines` now (producers and consumers both
run on engines). Kept only for `datagen/render/cli.py`, which imports `Engine` from here; delete
this module once that import reads `from schemas.engines import Engine`."""

from schemas.engines import Engine

__all__ = ["Engine"]
