"""The pybullet engine: its adapter (:mod:`.adapter`) and its parameter mappings (:mod:`.mapping`)."""

from .adapter import PybulletAdapter

__all__ = ["PybulletAdapter"]
