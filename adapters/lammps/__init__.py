"""The LAMMPS GRANULAR engine: its adapter (:mod:`.adapter`) and its parameter mappings (:mod:`.mapping`)."""

from .adapter import LammpsAdapter

__all__ = ["LammpsAdapter"]
