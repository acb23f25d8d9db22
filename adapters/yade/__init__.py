"""The YADE engine: its adapter (:mod:`.adapter`) and its parameter mappings (:mod:`.mapping`)."""

from .adapter import YadeAdapter

__all__ = ["YadeAdapter"]
