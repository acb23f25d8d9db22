"""Cost of a matrix before it starts: steps and wall time per engine, and the limit that guards it.

A run is estimated as ``startup + particles x steps / rate`` with a per-engine start-up time and
particle-steps-per-second rate measured on this project's machine (:data:`RATES`; re-measure with
``python3 -m demxval.cost``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class EngineCost:
    """How fast one engine runs on one core."""

    startup: float  # [s] from launch to the first step, plus reading the output of a tiny run
    rate: float  # particle-steps per second on a dense bead gas (see :func:`bench_scene`)
    source: str = ""


#: Measured 2026-12-13 with ``python3 -m demxval.cost`` (:func:`measure`) on the 2-core build
#: machine (Intel Xeon, Debian 12, the Debian engine builds, one core per run), which other work
#: shared at the time (load average 2-3): startup is the median wall time of three 2-bead,
#: 45-step pair runs (engine start, MPI or Python init, writing and reading the dump); the rate
#: is particle-steps per second of the 4096-bead squeezed lattice of :func:`bench_scene` over
#: 5000 steps, start-up subtracted (pybullet: 216 beads, 500 steps). ENGINE-NOTES has 0.7-1.2e7
#: (LIGGGHTS), 0.5-1.0e7 (LAMMPS) and 0.9e6 (YADE with a Python servo) on dense packings.
RATES: dict[str, EngineCost] = {
    "liggghts": EngineCost(0.17, 1.4e7, "measured"),
    "lammps": EngineCost(0.22, 2.2e7, "measured"),
    "yade": EngineCost(1.2, 3.1e6, "measured"),
    "pybullet": EngineCost(0.17, 4.6e4, "measured"),
}
#: for an engine with no figure: slow on purpose, so that an estimate errs on the safe side
UNKNOWN = EngineCost(1.0, 1.0e5, "no figure for this engine (a deliberately slow guess)")
#: default --max-cost: an estimated wall time above this asks first (or is refused off a terminal)
DEFAULT_MAX_COST = 3600.0


#: (beads per side, steps) of the rate scene per engine; pybullet's Python-side contact loop is
#: too slow for 4096 beads x 5000 steps within the 600 s run timeout
BENCH_SIZES = {"pybullet": (6, 500)}


class CostRefused(RuntimeError):
    """The estimated cost is above the limit and nobody confirmed it."""


def run_seconds(engine: str, n_particles: int, n_steps: int) -> float:
    """Estimated wall time [s] of one run on one core."""
    c = RATES.get(engine, UNKNOWN)
    return c.startup + n_particles * n_steps / c.rate


@dataclass
class Estimate:
    """Cost of the runs a matrix still has to do."""

    per_engine: dict[str, dict]  # engine -> runs, steps, particle_steps, seconds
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


def estimate(items: list[tuple[str, int, int, int]], slots: int) -> Estimate:
    """Estimate runs given as (engine, particles, steps, cores) tuples."""
    per: dict[str, dict] = {}
    for engine, n, steps, cores in items:
        e = per.setdefault(engine, {"runs": 0, "steps": 0, "particle_steps": 0, "seconds": 0.0, "longest": 0.0,
                                    "cores": cores})
        s = run_seconds(engine, n, steps)
        e["runs"] += 1
        e["steps"] += steps
        e["particle_steps"] += n * steps
        e["seconds"] += s
        e["longest"] = max(e["longest"], s)
    return Estimate(per, slots)


def format_estimate(est: Estimate) -> str:
    """A small table: per engine runs, steps, particle-steps, estimated seconds; then the wall time."""
    from .progress import fmt_time

    lines = [f"cost estimate ({est.runs} run(s) to do, {est.slots} at once):"]
    for engine, e in sorted(est.per_engine.items()):
        src = RATES.get(engine, UNKNOWN)
        lines.append(f"  {engine:9s} {e['runs']:5d} runs {e['steps']:>12,d} steps {e['particle_steps']:>14,d} "
                     f"particle-steps  ~{fmt_time(e['seconds'])} ({src.rate:.2g} p-steps/s, {src.source})")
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


# ----------------------------------------------------------------------------- measuring
def bench_scene(n_side: int = 16, steps: int = 5000):
    """A cubic lattice of ``n_side**3`` glass beads 0.01 % apart, squeezed by a uniform converging
    velocity field (neighbours close at 0.02 m/s), in an open box that every engine can run: about
    six contacts per bead that open and close, a stand-in for a packing (which the format cannot
    yet start from)."""
    from .scenarios import load_scenario

    base = load_scenario("pair-elastic")
    r = 4e-4
    a = 2 * r * 1.0001
    centre, rate = n_side * a / 2, 0.02 / a  # velocity gradient [1/s]
    parts = [{"position": p, "radius": r, "material": "glass", "velocity": [-rate * (c - centre) for c in p]}
             for i in range(n_side) for j in range(n_side) for k in range(n_side)
             for p in [[(i + 0.5) * a, (j + 0.5) * a, (k + 0.5) * a]]]
    sc = base.with_changes(meta={"name": f"cost-bench-{n_side ** 3}"},
                           domain={"lo": [-a] * 3, "hi": [(n_side + 1) * a] * 3}, particles=parts,
                           timestep={"fraction": 0.1, "of": "rayleigh", "impact_velocity": 0.02})
    return sc.with_changes(run={"duration": steps * sc.dt * (1 - 1e-9)},
                           probes=[{"kind": "particles", "fields": ["position"], "every": steps}])


def measure(engines: list[str], store: Path, repeats: int = 3) -> dict[str, EngineCost]:
    """Measure start-up and rate of each engine found (fresh runs in ``store``)."""
    import statistics

    from .runner import run_scenario
    from .scenarios import load_scenario
    from .scenarios.transforms import at_fraction

    out = {}
    for engine in engines:
        big = bench_scene(*BENCH_SIZES.get(engine, (16, 5000)))
        walls = []
        small = at_fraction(load_scenario("pair-elastic"), 1 / 25)
        for k in range(repeats):  # a fresh store each time: nothing is reused
            o = run_scenario(small, engine, store / f"startup{k}")
            if o.record.status != "ok":
                print(f"{engine}: {o.record.status} {o.record.message}", file=sys.stderr)
                break
            walls.append(o.record.wall_time)
        if not walls:
            continue
        startup = statistics.median(walls)
        o = run_scenario(big, engine, store / "rate")
        if o.record.status != "ok":
            print(f"{engine} bench scene: {o.record.status} {o.record.message}", file=sys.stderr)
            continue
        rate = len(big.particles) * big.n_steps / max(1e-9, o.record.wall_time - startup)
        out[engine] = EngineCost(round(startup, 3), float(f"{rate:.2g}"), "measured")
        print(f"{engine:9s} startup {startup:.3f} s, {rate:.3g} particle-steps/s "
              f"({len(big.particles)} beads x {big.n_steps} steps in {o.record.wall_time:.2f} s)")
    return out


if __name__ == "__main__":  # python3 -m demxval.cost [engine ...]
    import tempfile

    from .adapters import ENGINES

    with tempfile.TemporaryDirectory(prefix="demxval-cost-") as tmp:
        measure(sys.argv[1:] or list(ENGINES), Path(tmp))
