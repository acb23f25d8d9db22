"""Engine adapters: one module per engine, all behind :class:`base.Adapter`."""

from __future__ import annotations

from importlib import import_module

from .base import Adapter, EngineInfo, Job, RunRecord, Support

#: engine name -> "module:Class"; imported lazily so a broken adapter cannot break the others
REGISTRY = {
    "liggghts": "demxval.adapters.liggghts:LiggghtsAdapter",
    "yade": "demxval.adapters.yade:YadeAdapter",
    "lammps": "demxval.adapters.lammps:LammpsAdapter",
    "pybullet": "demxval.adapters.pybullet:PybulletAdapter",
    "kratos": "demxval.adapters.kratos:KratosAdapter",
}
ENGINES = tuple(REGISTRY)


def get_adapter(name: str) -> Adapter:
    """The adapter instance for an engine name."""
    try:
        target = REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown engine {name!r}; known: {', '.join(ENGINES)}") from None
    module, cls = target.split(":")
    return getattr(import_module(module), cls)()


__all__ = ["Adapter", "EngineInfo", "Job", "RunRecord", "Support", "get_adapter", "ENGINES", "REGISTRY"]
