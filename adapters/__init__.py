"""Engine adapters: one module per engine, all behind :class:`base.Adapter`."""

from __future__ import annotations

from importlib import import_module


#: engine name -> "module:Class"; imported lazily so a broken adapter cannot break the others
REGISTRY = {
    "liggghts": "demxval.adapters.liggghts:LiggghtsAdapter",
    "yade": "demxval.adapters.yade:YadeAdapter",
    "lammps": "demxval.adapters.lammps:LammpsAdapter",
    "pybullet": "demxval.adapters.pybullet:PybulletAdapter",
}
ENGINES = tuple(REGISTRY)


def get_adapter(name: str) -> "Adapter":
    """The adapter instance for an engine name."""
    try:
        target = REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown engine {name!r}; known: {', '.join(ENGINES)}") from None
    module, cls = target.split(":")
    return getattr(import_module(module), cls)()


_BASE_NAMES = ("Adapter", "EngineInfo", "Job", "RunRecord", "Support")


def __getattr__(name: str):
    """The base classes, imported on first use: ``ENGINES`` (the command line's parser) needs no
    pandas (:mod:`.base` reads results into tables)."""
    if name in _BASE_NAMES:
        from . import base

        return getattr(base, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Adapter", "EngineInfo", "Job", "RunRecord", "Support", "get_adapter", "ENGINES", "REGISTRY"]
