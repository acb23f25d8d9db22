"""Cost of a matrix before it starts: steps and wall time per engine, and the limit that guards it.

A run is estimated as ``startup + particles x steps / rate`` per engine, where

- ``startup`` [s] (launch, set-up, writing and reading the output of a tiny run) is the median wall
  time of the store's startup-dominated runs of that engine (at most :data:`SMALL` particle-steps),
- ``rate`` [particle-steps/s] is the median over the store's runs of that engine *of a similar
  size* (particles within a factor :data:`SIMILAR` of the run's; of the same stage if there are
  such) of ``particles x steps run / (wall - startup)``, and
- ``steps`` is the scene's steps, times, for a scene whose stages may end early (``until``), the
  median fraction of their steps that similar runs of the same stage (particles and planned steps
  within a factor :data:`SIMILAR`) really took (1, an upper bound, without any),

each falling back to the figures each adapter ships (its ``cost``: measured on this project's machine)
where the store has no such runs. The store's runs are read from their ``provenance.json``
(engine, cores, particles, planned and run steps, engine wall time): :meth:`CostModel.from_store`.
"""

from __future__ import annotations

import statistics
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .adapters import ENGINES, get_adapter
from .adapters.costs import UNKNOWN_COST, EngineCost


def shipped_figures() -> dict[str, EngineCost]:
    """Each registered engine's shipped startup and rate (its adapter's
    :attr:`~demxval.adapters.base.Adapter.cost`); an engine whose adapter cannot be imported has none
    (it gets :data:`UNKNOWN`).

    The figures were measured 2026-12-17 on the 2-core build machine (Intel Xeon, Debian 12, the
    Debian engine builds, one core per run) with ``python3 -m demxval.cost --from-store S``
    (:func:`fit_figures`) on the store of a quick suite and a ci packings suite, at load average
    ~1-2 (other engineers' tests): startup is the median wall time of the pair runs, the rate the
    median over the 900-bead packing and moduli runs of particles x steps run / (wall - startup).
    """
    out = {}
    for engine in ENGINES:
        try:
            out[engine] = get_adapter(engine).cost
        except ImportError:
            continue
    return out


#: for an engine with no figure: slow on purpose, so that an estimate errs on the safe side
UNKNOWN = UNKNOWN_COST
#: default --max-cost: an estimated wall time above this asks first (or is refused off a terminal)
DEFAULT_MAX_COST = 3600.0
#: a run of at most this many particle-steps is startup-dominated (the pair impacts: < 2e3)
SMALL = 1e5
#: runs whose particle counts are within this factor of each other are of a similar size
SIMILAR = 2.0
#: a run whose wall time is less than this much above the startup says nothing about the rate
RATE_SIGNAL = 0.5



class CostRefused(RuntimeError):
    """The estimated cost is above the limit and nobody confirmed it."""


@dataclass(frozen=True)
class RunSpec:
    """What is known of a run before it starts."""

    engine: str
    particles: int
    steps: int  # the scene's steps: all stages at their full duration
    cores: int = 1
    stage: str = "run"
    #: the scene has stages that may end early (``until``): ``steps`` is an upper bound
    ends_early: bool = False


@dataclass(frozen=True)
class PastRun:
    """A complete run of the store, as its provenance tells it."""

    engine: str
    particles: int
    planned_steps: int
    steps_run: int
    cores: int
    stage: str
    wall: float  # engine wall time [s]
    ends_early: bool = False
    key: str = ""


@dataclass(frozen=True)
class RunCost:
    """The estimate of one run and where its figures come from."""

    seconds: float
    startup: float
    rate: float
    steps: float
    sources: tuple[str, ...]


@dataclass
class CostModel:
    """Per-engine startup and rate, calibrated on past runs (see the module docstring)."""

    history: list[PastRun] = field(default_factory=list)
    shipped: dict[str, EngineCost] = field(default_factory=shipped_figures)

    @classmethod
    def from_store(cls, root: str | Path) -> "CostModel":
        """The model calibrated on the complete runs of the run store ``root``."""
        return cls(past_runs(root))

    def _runs(self, engine: str, cores: int) -> list[PastRun]:
        return [r for r in self.history if r.engine == engine and r.cores == cores and r.wall > 0]

    def startup(self, engine: str, cores: int = 1) -> tuple[float, str]:
        """Startup [s] and its source."""
        small = [r.wall for r in self._runs(engine, cores) if r.particles * r.steps_run <= SMALL]
        if len(small) >= 3:
            return statistics.median(small), f"startup of {len(small)} small runs"
        return self.shipped.get(engine, UNKNOWN).startup, "shipped startup"

    def rate(self, engine: str, particles: int, cores: int = 1, stage: str | None = None) -> tuple[float, str]:
        """Particle-steps per second at this size (from runs of ``stage`` if the store has some: a
        servo stage costs more per step than a free run), and its source."""
        s0, _ = self.startup(engine, cores)
        alike = [r for r in self._runs(engine, cores)
                 if _similar(r.particles, particles) and r.wall - s0 >= RATE_SIGNAL * r.wall]
        alike = [r for r in alike if r.stage == stage] or alike
        if alike:
            rates = [r.particles * r.steps_run / (r.wall - s0) for r in alike]
            return statistics.median(rates), f"rate of {len(rates)} similar runs"
        return self.shipped.get(engine, UNKNOWN).rate, "shipped rate"

    def step_fraction(self, spec: RunSpec) -> tuple[float, str]:
        """The fraction of its steps a run will take (1 for a scene that runs to its end), and its source."""
        if not spec.ends_early:
            return 1.0, ""
        # of a similar planned length too: a stage planned ten times longer settles at another fraction of it
        # (the invariance packings end at ~15 % of 386k steps; the stability map's 5k-step packings run to the
        # end, and set the fraction of the first made them 5x high, issue 18)
        alike = [r for r in self.history if r.ends_early and r.stage == spec.stage and r.planned_steps > 0
                 and _similar(r.particles, spec.particles) and _similar(r.planned_steps, spec.steps)]
        same = [r for r in alike if r.engine == spec.engine] or alike
        if same:
            return statistics.median(r.steps_run / r.planned_steps for r in same), f"steps of {len(same)} similar runs"
        return 1.0, "steps at most (stages may end early)"

    def cost(self, spec: RunSpec) -> RunCost:
        """The estimate of one run."""
        s0, src0 = self.startup(spec.engine, spec.cores)
        rate, src1 = self.rate(spec.engine, spec.particles, spec.cores, spec.stage)
        frac, src2 = self.step_fraction(spec)
        steps = spec.steps * frac
        return RunCost(s0 + spec.particles * steps / rate, s0, rate, steps, tuple(x for x in (src0, src1, src2) if x))

    def seconds(self, spec: RunSpec) -> float:
        """Estimated wall time [s] of one run."""
        return self.cost(spec).seconds


def _similar(a: int, b: int) -> bool:
    return max(a, b) <= SIMILAR * max(1, min(a, b))


def past_runs(root: str | Path) -> list[PastRun]:
    """The complete runs of a store that tell their size and steps run (provenance ``particles``,
    ``planned_steps``, ``steps_run``: runs committed by this version of demxval or later)."""
    from .store import COMPLETE, PARTIAL, STALE, read_json

    out = []
    for prov_path in Path(root).glob("*/*/provenance.json"):
        folder = prov_path.parent
        if folder.parent.name.startswith(".") or PARTIAL in folder.name or STALE in folder.name \
                or not (folder / COMPLETE).exists():
            continue
        p = read_json(prov_path)
        try:
            out.append(PastRun(p["engine"], int(p["particles"]), int(p["planned_steps"]), int(p["steps_run"]),
                               int(p.get("cores") or 1), str(p.get("stage", "run")), float(p["engine_wall_time"]),
                               bool(p.get("ends_early", False)), str(p.get("key", ""))))
        except (KeyError, TypeError, ValueError):
            continue  # a run from before these fields: it does not calibrate
    return out


@dataclass
class Estimate:
    """Cost of the runs a matrix still has to do."""

    per_engine: dict[str, dict]  # engine -> runs, steps, particle_steps, seconds, longest, cores, sources
    slots: int

    @property
    def core_seconds(self) -> float:
        return sum(e["seconds"] * e["cores"] for e in self.per_engine.values())

    @property
    def wall_seconds(self) -> float:
        """Wall time with ``slots`` runs at once (never less than the longest single run)."""
        longest = max((e["longest"] for e in self.per_engine.values()), default=0.0)
        return max(longest, sum(e["seconds"] for e in self.per_engine.values()) / max(1, self.slots))

    @property
    def runs(self) -> int:
        return sum(e["runs"] for e in self.per_engine.values())


def estimate(items, slots: int, model: CostModel | None = None) -> Estimate:
    """Estimate runs given as :class:`RunSpec` or (engine, particles, steps, cores) tuples."""
    model = model or CostModel()
    per: dict[str, dict] = {}
    for item in items:
        spec = item if isinstance(item, RunSpec) else RunSpec(*item)
        c = model.cost(spec)
        e = per.setdefault(spec.engine, {"runs": 0, "steps": 0, "particle_steps": 0, "seconds": 0.0, "longest": 0.0,
                                         "cores": spec.cores, "sources": {}})
        e["runs"] += 1
        e["steps"] += spec.steps
        e["particle_steps"] += spec.particles * spec.steps
        e["seconds"] += c.seconds
        e["longest"] = max(e["longest"], c.seconds)
        for src in c.sources:
            e["sources"][src] = e["sources"].get(src, 0) + 1
    return Estimate(per, slots)


def format_estimate(est: Estimate) -> str:
    """A small table: per engine runs, steps, particle-steps, estimated seconds and where the
    figures come from; then the wall time."""
    from .progress import fmt_time

    lines = [f"cost estimate ({est.runs} run(s) to do, {est.slots} at once):"]
    for engine, e in sorted(est.per_engine.items()):
        src = "; ".join(sorted(e["sources"]))
        lines.append(f"  {engine:9s} {e['runs']:5d} runs {e['steps']:>12,d} steps {e['particle_steps']:>14,d} "
                     f"particle-steps  ~{fmt_time(e['seconds'])} ({src})")
    lines.append(f"  estimated wall time ~{fmt_time(est.wall_seconds)} ({fmt_time(est.core_seconds)} of engine time)")
    return "\n".join(lines)


def check_budget(est: Estimate, max_cost: float | None, *, yes: bool = False, ask=None) -> None:
    """Refuse (:class:`CostRefused`) an estimate above ``max_cost`` seconds unless confirmed.

    ``yes`` confirms in advance; otherwise ``ask(question) -> bool`` is called (give None off a
    terminal: then it is refused).
    """
    if max_cost is None or est.wall_seconds <= max_cost or yes:
        return
    from .progress import fmt_time

    question = (f"estimated wall time ~{fmt_time(est.wall_seconds)} exceeds --max-cost {fmt_time(max_cost)}; "
                "run anyway? [y/N] ")
    if ask is not None and ask(question):
        return
    raise CostRefused(f"refused: estimated wall time ~{fmt_time(est.wall_seconds)} exceeds --max-cost "
                      f"{max_cost:g} s; raise --max-cost or pass --yes")


def ask_terminal(question: str) -> bool:
    """Ask on the terminal (None-equivalent off one: the caller passes ``ask=None`` then)."""
    try:
        return input(question).strip().lower() in ("y", "yes")
    except EOFError:
        return False


# ----------------------------------------------------------------------------- the shipped figures
def fit_figures(root: str | Path, particles: int = 900) -> dict[str, EngineCost]:
    """Startup and rate per engine from a store's runs, as the adapters' ``cost`` ships them: the startup of
    its small runs, the rate of its runs of a size similar to ``particles`` (the ci packings)."""
    model = CostModel.from_store(root)
    out = {}
    for engine in sorted({r.engine for r in model.history}):
        (s0, src0), (rate, src1) = model.startup(engine), model.rate(engine, particles)
        if "shipped" not in src0 + src1:
            out[engine] = EngineCost(round(s0, 3), float(f"{rate:.2g}"), "shipped")
            print(f"{engine:9s} startup {s0:.3f} s ({src0}), {rate:.3g} particle-steps/s ({src1})")
    return out


if __name__ == "__main__":  # python3 -m demxval.cost --from-store STORE
    if len(sys.argv) != 3 or sys.argv[1] != "--from-store":
        sys.exit("usage: python3 -m demxval.cost --from-store STORE  (fits the adapters' shipped cost figures on a store's runs)")
    fit_figures(sys.argv[2])
