"""Engine adapters: one folder per engine (``adapters/<engine>/``), all behind :class:`base.Adapter`.

:data:`REGISTRY` is the one place that names the engines; everything else asks an adapter what it
supports (:func:`supporting`) or how to treat it (its class attributes). docs/adding-an-engine.md.
"""

from __future__ import annotations

from importlib import import_module


#: engine name -> "module:Class"; imported lazily so a broken adapter cannot break the others
REGISTRY = {
    "liggghts": "demxval.adapters.liggghts.adapter:LiggghtsAdapter",
    "yade": "demxval.adapters.yade.adapter:YadeAdapter",
    "lammps": "demxval.adapters.lammps.adapter:LammpsAdapter",
    "pybullet": "demxval.adapters.pybullet.adapter:PybulletAdapter",
    "kratos": "demxval.adapters.kratos.adapter:KratosAdapter",
}
ENGINES = tuple(REGISTRY)
#: the order in which a study picks one engine to stand for the others (the packer whose packing
#: every engine loads, the reference of the pairs and packings reports): LIGGGHTS first, whose
#: `hertz tangential history` is the study's reference contact model (seed NOTES.md), then LAMMPS,
#: the faster per step of the other two; an engine not listed comes after these, in registry order
PREFERENCE = ("liggghts", "lammps", "yade")
#: the study's reference engine
REFERENCE = PREFERENCE[0]


def get_adapter(name: str) -> "Adapter":
    """The adapter instance for an engine name."""
    try:
        target = REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown engine {name!r}; known: {', '.join(ENGINES)}") from None
    module, cls = target.split(":")
    return getattr(import_module(module), cls)()


def supporting(feature: str, engines=None, exact: bool = False) -> list[str]:
    """The engines of ``engines`` (default: every registered one), in their order, whose adapter
    supports ``feature`` (``exact``: exactly, not approximated); an unknown engine, or one whose
    adapter cannot be imported, supports nothing."""
    out = []
    for name in ENGINES if engines is None else engines:
        try:
            level = get_adapter(name).support(feature).level
        except (ValueError, ImportError):
            continue
        if level == "exact" or (level == "approximated" and not exact):
            out.append(name)
    return out


def by_preference(engines) -> list[str]:
    """``engines`` in :data:`PREFERENCE` order (the ones it does not list after, in their own order)."""
    engines = list(engines)
    rank = {e: i for i, e in enumerate(PREFERENCE)}
    return sorted(engines, key=lambda e: rank.get(e, len(PREFERENCE)))


_BASE_NAMES = ("Adapter", "EngineCost", "EngineInfo", "Job", "RunRecord", "Support")


def __getattr__(name: str):
    """The base classes, imported on first use: ``ENGINES`` (the command line's parser) needs no
    pandas (:mod:`.base` reads results into tables)."""
    if name in _BASE_NAMES:
        from . import base

        return getattr(base, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Adapter", "EngineCost", "EngineInfo", "Job", "RunRecord", "Support", "get_adapter", "supporting",
           "by_preference", "ENGINES", "REGISTRY", "PREFERENCE", "REFERENCE"]
