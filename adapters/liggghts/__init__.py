"""The LIGGGHTS engine: its adapter (:mod:`.adapter`) and its parameter mappings (:mod:`.mapping`)."""

from .adapter import LiggghtsAdapter

__all__ = ["LiggghtsAdapter"]
