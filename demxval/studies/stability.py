"""The stability study: stability maps of the stiff and extreme families, double against extended
precision, and error against the engine's own run time (``demxval report --suite stability``).

Stability maps. For every family member (``demxval.scenarios.extremes``) and engine, the largest
stable timestep as a fraction of the Rayleigh time is searched, its bracket reported: a run is
*stable* when its status is "ok" (it passed every health check, ``metrics/health.py``) and
*unstable* when it "blew up"; any other status (an engine that cannot run the scene, a run over its
budget) ends that search with a note. The search starts at ``start`` (0.25 T_R, the library's
packings' timestep) and goes up by ``factor`` while the runs are stable (down while they are
not), then bisects the bracket ``refinements`` times in log(dt). What it finds is the top of the
stable range that reaches down to small timesteps: a pair whose collision is resolved in ~2
steps can lose energy again above the first unstable timestep (measured: islands between 1.7
and 2 steps per contact), which is no stable range. Every round of every search is one matrix,
so the runs of a round go in parallel, and a second invocation follows the same path through
the store and reruns nothing.

Double against extended precision. YADE's quadruple-precision build (Debian's libyade ships
``yade-float128`` beside ``yade-double``; the adapter variant ``float128``) runs the stiffest pair
at a few timesteps and in its own search: round-off reference for the double build.

Work precision. Pairs: the library's elastic pair at 4 .. 256 steps per contact (``PAIR_STEPS``),
error against closed-form Hertz (the largest of the peak force, overlap, contact duration and
restitution errors), ``repetitions`` runs each (the loop time taken is their median), against
the engine's loop time. Packings: the smoke oedometric packing at ``PACKING_FRACTIONS`` of T_R
(seeds ``seeds``), packing fraction and coordination against the finest dt; moduli of one shared
packing (LIGGGHTS' at the library's dt) at the same timesteps, M and G against the finest dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from ..adapters import REFERENCE, get_adapter
from ..matrix import Cell
from ..status import Status
from ..scenarios import load_scenario
from ..scenarios.extremes import at_rayleigh, check_range, get_family, hertz_time
from . import Study
from .packings import packing_engines

#: steps per elastic Hertz contact of the pair work-precision series
PAIR_STEPS = (4, 8, 16, 32, 64, 128, 256)
#: timesteps of the packing and moduli work-precision series [T_R] (the library's is 0.25)
PACKING_FRACTIONS = (0.5, 0.3536, 0.25, 0.1768, 0.125)
PAIR_SCENE = "pair-elastic"
#: the adapter variant of the double against extended precision comparison (YADE's quadruple-precision build)
PRECISION_VARIANT = "float128"


@dataclass(frozen=True)
class MapPlan:
    """What the stability maps search, and within what.

    Attributes
    ----------
    families : tuple of str
        Family names (``demxval.scenarios.extremes.FAMILIES``).
    values : dict
        Family name -> the member values to use instead of the family's own.
    dt_range : (float, float)
        Lowest and highest timestep tried [T_R]; the top is the scenario format's limit (10 T_R),
        so that a search closes its bracket wherever an engine goes unstable.
    start : float
        The first timestep of every search [T_R] (the library's packings run at 0.25), inside
        ``dt_range``.
    factor : float
        Ratio of the scan up (from a stable start) or down (from an unstable one), > 1.
    refinements : int
        Bisections of the bracket once found (>= 0): its width is factor^(1/2^refinements).
    budget : float
        Wall-clock budget of one run [s] (> 0): a run over it ends its search.
    max_steps : int
        Step budget of one run (>= 1): a timestep that needs more is not run.
    precision : tuple of (family, value)
        Members searched again on YADE's float128 build.
    """

    families: tuple[str, ...]
    values: dict = field(default_factory=dict)
    dt_range: tuple[float, float] = (0.05, 10.0)
    start: float = 0.25
    factor: float = 2.0
    refinements: int = 3
    budget: float = 300.0
    max_steps: int = 2_000_000
    precision: tuple[tuple[str, float], ...] = (("stiffness", 1e12),)

    def __post_init__(self):
        check_range("stability dt_range", *self.dt_range)
        if not (isinstance(self.start, (int, float)) and self.dt_range[0] <= self.start <= self.dt_range[1]):
            raise ValueError(f"stability start = {self.start!r} T_R: must lie in dt_range {list(self.dt_range)}")
        if not (isinstance(self.factor, (int, float)) and self.factor > 1):
            raise ValueError(f"stability factor = {self.factor!r}: the descending scan needs a ratio > 1")
        if not (isinstance(self.refinements, int) and self.refinements >= 0):
            raise ValueError(f"stability refinements = {self.refinements!r}: a whole number >= 0")
        check_budget(self.budget, self.max_steps)
        if not self.families:
            raise ValueError("stability families: none given; known: " + ", ".join(_family_names()))
        for name in self.families:
            get_family(name, self.values.get(name)).members()  # unknown names, families without members


def check_budget(seconds: float, steps: int) -> None:
    """``ValueError`` unless the wall-clock budget [s] and the step budget are positive."""
    if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"run budget = {seconds!r} s: must be a positive number of seconds")
    if not (isinstance(steps, int) and steps >= 1):
        raise ValueError(f"step budget = {steps!r}: must be a whole number of steps >= 1")


def _family_names() -> list[str]:
    from ..scenarios.extremes import FAMILIES

    return list(FAMILIES)


# ============================================================================ the search
@dataclass
class Search:
    """The largest stable dt of one member on one engine (variant): the points tried so far."""

    family: str
    value: float
    engine: str
    variant: str | None
    scene: object
    kind: str
    points: list = field(default_factory=list)
    refined: int = 0
    note: str = ""

    def verdicts(self) -> dict[float, str]:
        return {p["fraction"]: p["verdict"] for p in self.points}

    def bracket(self) -> tuple[float | None, float | None]:
        """(largest stable, smallest unstable) fraction of T_R tried; None where there is none.

        The largest stable below the smallest unstable: a stable island above the first unstable
        timestep (a pair's collision resolved in ~2 steps may lose energy by its phase) is not the
        stable range."""
        v = self.verdicts()
        bad = [f for f, x in v.items() if x == "unstable"]
        top = min(bad) if bad else None
        good = [f for f, x in v.items() if x == "stable" and (top is None or f < top)]
        return (max(good) if good else None), top

    def next(self, plan: MapPlan) -> float | None:
        """The next fraction to run, or None when the search is over (module docstring)."""
        if self.note:
            return None
        lo, hi = plan.dt_range
        if not self.points:
            return plan.start
        good, bad = self.bracket()
        if bad is None:  # stable so far: up by the factor, up to the top of the range
            return min(good * plan.factor, hi) if good < hi * (1 - 1e-12) else None
        if good is None:  # unstable from the start: down, to the bottom of the range
            return max(bad / plan.factor, lo) if bad > lo * (1 + 1e-12) else None
        if self.refined >= plan.refinements:
            return None
        self.refined += 1
        return math.sqrt(good * bad)

    def record(self, fraction: float, outcome=None, status: str | None = None) -> None:
        """What the run at ``fraction`` gave (an outcome, or a status for a run not made)."""
        status = status or outcome.record.status
        verdict = {Status.OK: "stable", Status.BLEW_UP: "unstable"}.get(status, status)
        sc = at_rayleigh(self.scene, fraction)
        self.points.append({
            "fraction": fraction, "verdict": verdict, "status": status,
            "dt": sc.dt, "dt_hertz": sc.dt / hertz_time(sc), "steps": sc.n_steps,
            "message": outcome.record.message if outcome is not None else status,
            "flags": list(outcome.record.flags) if outcome is not None else [],
            "loop_time": outcome.record.loop_time if outcome is not None else None,
            "wall_time": outcome.record.wall_time if outcome is not None else None,
            "run": outcome.key if outcome is not None else ""})
        if verdict not in ("stable", "unstable"):
            self.note = f"search ended at {fraction:.4g} T_R: {status}" + \
                (f" ({outcome.record.message})" if outcome is not None and outcome.record.message else "")

    def row(self) -> dict:
        """The search's result: bracket in T_R and in T_c, the reason at its unstable end."""
        good, bad = self.bracket()
        by = {p["fraction"]: p for p in self.points}
        ratio = self.scene.rayleigh_time() / hertz_time(self.scene)
        crit = math.sqrt(good * bad) if good and bad else (good or bad)
        return {"family": self.family, "value": self.value, "engine": self.engine + (f"[{self.variant}]"
                                                                                      if self.variant else ""),
                "stable_max": good, "unstable_min": bad, "critical": crit if (good and bad) else math.nan,
                "stable_max_hertz": good * ratio if good else None, "unstable_min_hertz": bad * ratio if bad else None,
                "t_hertz_over_t_rayleigh": 1.0 / ratio, "runs": len(self.points),
                "blew_up_by": by[bad]["message"] if bad else "", "note": self.note or _open_note(good, bad)}


def _open_note(good, bad) -> str:
    if bad is None and good is not None:
        return "stable over the whole range"
    if good is None and bad is not None:
        return "unstable down to the bottom of the range"
    return ""


def searches(plan: MapPlan, engines: list[str]) -> list[Search]:
    """One search per member and engine (packings on the DEM engines that run periodic cells), and
    the float128 searches of ``plan.precision``."""
    out = []
    periodic = packing_engines(engines)
    for name in plan.families:
        fam = get_family(name, plan.values.get(name))
        for value, sc in fam.members():
            for e in engines:
                if fam.kind == "packing" and e not in periodic:
                    continue
                out.append(Search(name, value, e, None, sc, fam.kind))
    for name, value in plan.precision:
        for e in precision_engines(engines):
            if name in plan.families:
                sc = dict(get_family(name, [value]).members())[float(value)]
                out.append(Search(name, float(value), e, PRECISION_VARIANT, sc, get_family(name).kind))
    return out


def run_maps(plan: MapPlan, engines: list[str], run_cells) -> tuple[list[Search], list]:
    """Every search to its end, one matrix per round; (searches, every outcome)."""
    todo, outcomes = searches(plan, engines), []
    while True:
        round_ = [(s, f) for s in todo if (f := s.next(plan)) is not None]
        if not round_:
            return todo, outcomes
        cells = []
        for s, f in round_:
            sc = at_rayleigh(s.scene, f)
            if sc.n_steps > plan.max_steps:
                s.record(f, status=f"over the step budget ({sc.n_steps} > {plan.max_steps} steps)")
                continue
            cells.append((s, f, Cell(sc, s.engine, s.variant, stage="packing" if s.kind == "packing" else "run")))
        outs = run_cells([c for *_, c in cells], timeout=plan.budget, expected=(Status.BLEW_UP,)) if cells else []
        for (s, f, _), o in zip(cells, outs):
            s.record(f, o)
        outcomes += outs


# ============================================================================ precision
def precision_engines(engines: list[str]) -> list[str]:
    """The engines of ``engines`` with an extended-precision build (the adapter variant
    :data:`PRECISION_VARIANT`: YADE's float128)."""
    return [e for e in engines if PRECISION_VARIANT in get_adapter(e).variants]


def precision_cells(plan: MapPlan, engines: list[str], fractions=(0.05, 0.25, 1.0)) -> list[Cell]:
    """The members of ``plan.precision`` on the double and extended-precision builds (YADE's double
    and float128) at ``fractions``."""
    cells = []
    for e in precision_engines(engines):
        for name, value in plan.precision:
            if name not in plan.families:
                continue
            sc = dict(get_family(name, [value]).members())[float(value)]
            cells += [Cell(at_rayleigh(sc, f), e, v) for f in fractions for v in (None, PRECISION_VARIANT)]
    return cells


# ============================================================================ work precision
@dataclass(frozen=True)
class WorkPlan:
    """The work-precision series: pair steps per contact, timing repetitions, packing timesteps and seeds."""

    pair_steps: tuple[int, ...] = PAIR_STEPS
    repetitions: int = 3
    packing_fractions: tuple[float, ...] = PACKING_FRACTIONS
    seeds: tuple[int, ...] = (1,)
    #: engines of the packing and moduli series (None: every engine that runs periodic packings)
    packing_engines: tuple[str, ...] | None = None
    moduli: bool = True

    def packers(self, engines: list[str]) -> list[str]:
        """The engines of ``engines`` that run the packing and moduli series."""
        periodic = packing_engines(engines)
        return periodic if self.packing_engines is None else [e for e in engines if e in self.packing_engines]

    def __post_init__(self):
        if not self.pair_steps or any(not (isinstance(n, int) and n >= 1) for n in self.pair_steps):
            raise ValueError(f"work-precision pair_steps = {self.pair_steps!r}: whole numbers >= 1, at least one")
        if not (isinstance(self.repetitions, int) and self.repetitions >= 1):
            raise ValueError(f"work-precision repetitions = {self.repetitions!r}: a whole number >= 1")
        if self.packing_fractions:
            check_range("work-precision packing_fractions", min(self.packing_fractions),
                        max(self.packing_fractions) * (1 + 1e-9))
        if not self.seeds:
            raise ValueError("work-precision seeds: none given")


def pair_work_cells(plan: WorkPlan, engines: list[str]) -> list[Cell]:
    """The elastic pair at every steps-per-contact of ``plan``, ``repetitions`` distinct runs each."""
    base = load_scenario(PAIR_SCENE)
    cells = []
    for n in plan.pair_steps:
        ts = {"fraction": 1.0 / n, "of": "hertz", "stability_study": bool(base.hertz_time() / n > base.rayleigh_time())}
        sc = base.with_changes(timestep=ts)
        for r in range(plan.repetitions):
            rep = sc if r == 0 else sc.with_changes(meta=sc.meta.model_dump(mode="json") | {
                "name": f"{PAIR_SCENE}-rep{r + 1}", "description": f"{sc.meta.description} (timing repetition {r + 1})"})
            cells += [Cell(rep, e) for e in engines]
    return cells


def packing_work_cells(plan: WorkPlan, engines: list[str]) -> list[Cell]:
    """The smoke packing at every timestep and seed of ``plan`` on its packing engines."""
    from .packings import packing_scene

    cells = []
    for seed in plan.seeds:
        base = packing_scene("smoke", "55kpa", seed)
        cells += [Cell(at_rayleigh(base, f), e, stage="packing") for f in plan.packing_fractions
                  for e in plan.packers(engines)]
    return cells


def moduli_work_cells(plan: WorkPlan, engines: list[str], packings: list, store: Path) -> list[Cell]:
    """The moduli of the library-dt seed-1 packing at every timestep of ``plan``."""
    from .packings import moduli_scene, packing_file, shared_outcomes

    if not plan.moduli:
        return []
    library = [o for o in packings if math.isclose(o.scenario.timestep.fraction or 0, 0.25)]
    cells = []
    for o in shared_outcomes(library).values():
        path = packing_file(o, store)
        for f in plan.packing_fractions:
            sc = moduli_scene(at_rayleigh(o.scenario, f), path)
            cells += [Cell(sc, e, stage="moduli", upstream=(o.key,)) for e in plan.packers(engines)]
    return cells


# ============================================================================ the study
@dataclass(frozen=True)
class StabilityStudy:
    """Both plans of one study."""

    maps: MapPlan
    work: WorkPlan


def run(plan: StabilityStudy, engines: list[str], run_cells, store: Path):
    """Maps, precision, then the work-precision series; everything the report needs, as its one typed
    result (:class:`demxval.reports.stability.StabilityResult`)."""
    from ..reports.stability import StabilityResult

    found, map_outcomes = run_maps(plan.maps, engines, run_cells)
    precision = run_cells(precision_cells(plan.maps, engines), timeout=plan.maps.budget)
    pairs = run_cells(pair_work_cells(plan.work, engines))
    packings = run_cells(packing_work_cells(plan.work, engines))
    moduli_cells = moduli_work_cells(plan.work, engines, packings, store)
    moduli = run_cells(moduli_cells) if moduli_cells else []
    search = {"start": plan.maps.start, "factor": plan.maps.factor, "dt_range": tuple(plan.maps.dt_range),
              "refinements": plan.maps.refinements}
    return StabilityResult(tuple(found), tuple(map_outcomes), tuple(precision), tuple(pairs), tuple(packings),
                           tuple(moduli), plan.work.repetitions, search)


def write(result, engines: list[str], out: Path) -> Path:
    """The stability report (:func:`demxval.reports.stability.write_stability_report`)."""
    from ..reports.stability import write_stability_report

    return write_stability_report(result, engines, out)


FULL = StabilityStudy(
    MapPlan(("stiffness", "size-ratio", "density-ratio", "high-speed", "friction", "packing-stiffness",
             "packing-size-ratio")),
    WorkPlan(seeds=(1, 2, 3)))
#: the CI study (~1-2 min on 2 free cores): the fastest high-speed member and one packing, one
#: bisection each, a short pair series and the packing series on LIGGGHTS; float128 is tested apart
SMOKE = StabilityStudy(
    MapPlan(("high-speed", "packing-stiffness"), values={"high-speed": (0.05,), "packing-stiffness": (6.5e10,)},
            refinements=1, precision=()),
    WorkPlan(pair_steps=(4, 16, 64), repetitions=1, packing_fractions=(0.5, 0.25, 0.125),
             packing_engines=(REFERENCE,), moduli=False))

STUDY = Study("stability", partial(run, FULL), write,
              "stability maps of the stiff and extreme families, double vs float128, work precision")
SMOKE_STUDY = Study("stability-smoke", partial(run, SMOKE), write,
                    "a small stability map and work-precision series (CI)")

__all__ = ["MapPlan", "WorkPlan", "StabilityStudy", "Search", "run_maps", "FULL", "SMOKE", "STUDY", "SMOKE_STUDY"]
