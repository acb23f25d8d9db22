"""The invariance study: each scene beside its translated, permuted, relabelled and axis-turned twins.

In the spirit of OpenKIM's verification checks: a transformation that changes nothing physical must
leave every metric unchanged within its stated tolerance, on every engine (``demxval report --suite
invariance``; ``invariance-smoke`` is the default report's part). The transforms are
:mod:`demxval.scenarios.transforms` (translated, permuted, relabelled, axes_cycled); a check maps the
twin's particles (order, coordinates) and per-particle metric names back to the base scene, and the
report (:mod:`demxval.reports.invariance`) compares. A check that fails names itself and the metric;
an engine that is not invariant is a finding, reported as such.

Scenes: the pair impacts of the pairs study at the timesteps it runs them (T_c/50; the oblique and
spinning impacts at T_c/100, at a sticking and a gross-sliding angle), so that in the default report
their base runs are the pairs study's own; the periodic oedometric cell at smoke size (the
packings-smoke preparation, seed 1: LIGGGHTS, LAMMPS, YADE); in the full study also the walled box
with 40 beads (:func:`demxval.studies.packings.small_box`), the packing all four engines run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np

from ..matrix import Cell
from ..runner import Outcome
from ..scenarios import Scenario, load_scenario
from ..scenarios.transforms import SHIFT, at_angle, at_fraction, axes_cycled, permutation, permuted, relabelled, translated
from . import Study
from .packings import packing_scene, small_box
from .pairs import OBLIQUE_DT_FRACTION, PAIR_SCENES

#: the pair scenes' timestep (one the pairs study runs, and where its Hertz tolerance applies)
PAIR_DT_FRACTION = 1 / 50
#: incidence angles [deg] of plane-oblique: one sticking then rolling, one in gross sliding
OBLIQUE_ANGLES = (30.0, 65.0)
SPIN_SCENES = ("pair-spin",)
#: the packing scenes, by name: the periodic smoke cell and the 40-bead walled box
PACKINGS = {"smoke": lambda: packing_scene("smoke", "55kpa", 1), "box-40": lambda: small_box(40)}


@dataclass(frozen=True)
class Check:
    """One invariance check: the transform, and how the twin maps back onto the base scene.

    Attributes
    ----------
    name : str
    what : str
        One line for the report.
    transform : callable
        ``transform(scene) -> twin scene``.
    back : callable
        ``back(positions, base scene) -> positions`` of the twin's particles in the base scene's
        order and frame (N x 3).
    renamed : callable
        ``renamed(base scene) -> {twin metric name: base metric name}`` for per-particle metrics
        whose particle changed its index; names not listed are the same.
    """

    name: str
    what: str
    transform: Callable[[Scenario], Scenario]
    back: Callable[[np.ndarray, Scenario], np.ndarray]
    renamed: Callable[[Scenario], dict] = field(default=lambda sc: {})

    def not_applicable(self, sc: Scenario) -> str:
        """Why the check says nothing about ``sc`` ('' if it applies)."""
        if self.name == "permutation" and len(sc.particles) < 2:
            return "one particle: there is no other order"
        return ""


def _pair_swap(sc: Scenario) -> dict:
    """A pair's per-particle metrics after its two particles swapped places in the list."""
    return {"rebound_angular_velocity": "rebound_angular_velocity_1",
            "rebound_angular_velocity_1": "rebound_angular_velocity"} if len(sc.particles) == 2 else {}


CHECKS = (
    Check("translation", f"the whole scene moved by {list(SHIFT)} m", translated,
          lambda x, sc: x - np.array(SHIFT)),
    Check("permutation", "the particles listed in another order (two: swapped; more: a seeded shuffle)", permuted,
          lambda x, sc: x[np.argsort(permutation(len(sc.particles)))], _pair_swap),
    Check("relabelling", "every material renamed and renumbered (an unused material first, the others reversed)",
          relabelled, lambda x, sc: x),
    Check("axes", "the whole scene turned x -> y -> z -> x (its vertical y becomes z; a pair along x lies along y)",
          axes_cycled, lambda x, sc: x[:, [1, 2, 0]]),
)


@dataclass
class Twin:
    """A check on one scene and engine: the base outcome and its twin's (None if not applicable)."""

    check: Check
    kind: str  # "contact" or "packing"
    base: Outcome
    twin: Outcome | None
    reason: str = ""


def pair_scenes(names=PAIR_SCENES, angles=OBLIQUE_ANGLES, spins=SPIN_SCENES) -> list[Scenario]:
    """The single-contact scenes, at the timesteps the pairs study runs them."""
    scenes = [at_fraction(load_scenario(n), PAIR_DT_FRACTION) for n in names]
    scenes += [at_fraction(at_angle(load_scenario("plane-oblique"), a), OBLIQUE_DT_FRACTION) for a in angles]
    return scenes + [at_fraction(load_scenario(n), OBLIQUE_DT_FRACTION) for n in spins]


def plan(engines: list[str], contacts: list[Scenario], packings: list[Scenario]) -> list[tuple]:
    """(check, kind, base cell, twin cell or None, why not applicable) for every scene, engine and check."""
    out = []
    for kind, stage, scenes in (("contact", "run", contacts), ("packing", "packing", packings)):
        for sc in scenes:
            twins = {c.name: (None if c.not_applicable(sc) else c.transform(sc)) for c in CHECKS}
            for e in engines:
                base = Cell(sc, e, stage=stage)
                out += [(c, kind, base, Cell(twins[c.name], e, stage=stage) if twins[c.name] else None,
                         c.not_applicable(sc)) for c in CHECKS]
    return out


def run_invariance(engines: list[str], run_cells, store: Path, *, contacts: Callable = pair_scenes,
                   packings: tuple[str, ...] = ("smoke",)) -> list[Twin]:
    """Every base scene and twin in one matrix; the twins, paired with their base outcomes."""
    rows = plan(engines, contacts(), [PACKINGS[name]() for name in packings])
    cells = list({id(c): c for row in rows for c in row[2:4] if c is not None}.values())
    index = {id(c): i for i, c in enumerate(cells)}
    outcomes = run_cells(cells)
    return [Twin(check, kind, outcomes[index[id(base)]], outcomes[index[id(twin)]] if twin else None, reason)
            for check, kind, base, twin, reason in rows]


def result(twins: list[Twin], engines: list[str]):
    """The study's one typed result (:class:`demxval.reports.invariance.InvarianceResult`): the twins, every
    check's name and what it changes, the engines."""
    from ..reports.invariance import InvarianceResult

    return InvarianceResult(tuple(twins), tuple((c.name, c.what) for c in CHECKS), tuple(engines))


def run_study(engines: list[str], run_cells, store: Path, **plan):
    """:func:`run_invariance`, handed to the report as :func:`result`."""
    return result(run_invariance(engines, run_cells, store, **plan), engines)


def write(result, engines: list[str], out: Path) -> Path:
    """The invariance report (:func:`demxval.reports.invariance.write_invariance_report`)."""
    from ..reports.invariance import write_invariance_report

    return write_invariance_report(result, out)


STUDY = Study("invariance", partial(run_study, packings=("smoke", "box-40")), write,
              "translation, permutation, relabelling and turned axes of the pair scenes, the smoke cell and a "
              "40-bead walled box")
SMOKE = Study("invariance-smoke", partial(run_study, packings=("smoke",)), write,
              "translation, permutation, relabelling and turned axes of the pair scenes and the smoke cell")
