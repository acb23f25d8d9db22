"""What a step of an engine costs: the figures an adapter ships (a leaf: the cost model of the
execution layer reads them without importing the adapters' result tables, i.e. pandas)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EngineCost:
    """How fast one engine runs on one core (the figures :mod:`demxval.cost` falls back to)."""

    startup: float  # [s] from launch to the first step, plus reading the output of a tiny run
    rate: float  # particle-steps per second at packing sizes (see :func:`demxval.cost.fit_figures`)
    source: str = ""


#: the cost of an engine that ships no figure: slow on purpose, so that an estimate errs on the safe side
UNKNOWN_COST = EngineCost(1.0, 1.0e5, "no figure for this engine (a deliberately slow guess)")
