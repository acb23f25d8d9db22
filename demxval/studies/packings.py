"""The packings studies: oedometric packings per engine, stress and seed, then moduli of one shared packing.

``packings`` (ci size): every stress (10, 22, 55, 113 kPa) x seeds 1, 2, 3 x every engine asked
for (pybullet shows as unsupported: periodic scenes), and the walled-box variant of the cell
(``oedo-box-smoke-55kpa``: rigid side walls, which pybullet runs too; smoke size, seed 1, since
pybullet takes 8-17 min for it and cannot do the ci box in useful time, docs/protocols.md); then,
per stress, the periodic packing LIGGGHTS made from seed 1 (the reference engine, first of :func:`shared_packers`; another engine's if
LIGGGHTS has none) is loaded by every engine and probed for its moduli. ``packings-smoke``: the
periodic cell at smoke size, 55 kPa, one seed (part of the default report, hence no box).
``packings-paper``: the paper's size (4100 beads, 1 cm cross-section) at the two stresses the paper
gives moduli for, one seed, to see what the ci size changes.

Moduli scenes (``moduli-<size>-<stress>``) are built here in memory from the preparation run's
packing, written once into the run store (``<store>/packings/<run key>-<stage>.json``) rather than
committed: the scene is a template applied to whatever packing the preparation made. Its stages:

``hold`` (servo back to the target stress until at rest) -> ``strain`` (top wall moves along its
normal by a small strain) -> ``rehold`` (servo again) -> ``shear`` (top wall moves in its plane).

Choice of amplitude (linear response). Under a confining stress ``sigma`` a Hertzian packing's
mean contact overlap relative to the diameter is ``delta / d = (3 pi sigma / (2 Z phi Y*))^(2/3)``
(mean contact force ``f = pi d^2 sigma / (Z phi)`` from the Love-Weber average, Hertz with
``R* = d/4``), i.e. ``~ (sigma/Y*)^(2/3)``: 5e-5 at 10 kPa, 1.6e-4 at 55 kPa. The axial strain is
``eps = 0.05 delta/d``: contact stiffnesses (~ delta^(1/2)) change by ~2.5 % over the ramp, so the
fitted secant slope is within ~1 % of the tangent modulus, while the stress increment stays at
~4 % of ``sigma`` at every stress (eps ~ sigma^(2/3), M ~ sigma^(1/3)): well above the wall
noise. The shear strain is ``gamma = 0.02 delta/d``: a contact slides once its tangential
displacement reaches ``mu Y* / (6 G*) delta = 0.17 delta`` (Mindlin spring against Coulomb, mu =
0.22); ``gamma d = 0.02 delta`` keeps unloaded contacts an order of magnitude below that.
Measured (LIGGGHTS, smoke packing at 55 kPa): the response is not quite linear even there --
M = 247, 232, 217, 203 MPa for eps = 0.01, 0.02, 0.05, 0.1 delta/d (contacts that slide, on a
packing loaded without tangential history), the first half of each ramp ~6 % stiffer than the
second; the fits' uncertainty (module :mod:`demxval.metrics.moduli`) includes that difference.
Every engine gets the same amplitude, so the comparison between engines is unaffected.

Choice of rate (quasi-static). A wall moving at ``v`` launches a stress wave of amplitude
``rho c v`` (``rho c`` the column's impedance); measured against the increment ``M eps`` it is
``(h / c) / T``: one over the number of wave transits the ramp lasts. Each ramp lasts
``transits = 30`` transit times ``h / c`` (P-wave for the strain, S-wave for the shear, speeds
from Walton's smooth-contact moduli at Z = 6, an estimate within a factor ~1.5 of measured ones),
so the wave adds ~3 % around the quasi-static line and the fit averages it out; equivalently
``v << sigma / (rho c)`` by a factor ``transits / (eps M / sigma) ~ 700``. Measured: 90 transits
instead of 30 change M by 0.7 % and G by 1 %, within the fits' uncertainty.

Holds: the servo of the preparation, until the stress is within 0.2 % and the mean speed below
2e-5 m/s, for at most 2 ms (the wall stress of a reloaded packing settles within ~1 ms; rattlers
keep the mean speed above 2e-5 m/s, so the holds last their 2 ms).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from ..adapters import by_preference, supporting
from ..matrix import Cell
from ..metrics.protocol import servo_of
from ..metrics.theory.emt import walton
from ..scenarios import Scenario, library_path, scenario_from_dict
from ..scenarios.packing import read_packing, write_packing
from . import Study

#: the library's stresses, tag -> Pa
STRESSES = {"10kpa": 10e3, "22kpa": 22e3, "55kpa": 55e3, "113kpa": 113e3}
SEEDS = (1, 2, 3)


def packing_engines(engines=None) -> list[str]:
    """The engines (of ``engines``, default all) that run the periodic packings: their adapters
    support ``periodic`` (the others' periodic cells would come back "unsupported")."""
    return supporting("periodic", engines)


def shared_packers() -> list[str]:
    """Who makes the shared packing, then who else may: the periodic engines in
    :data:`~demxval.adapters.PREFERENCE` order (the reference engine first)."""
    return by_preference(packing_engines())

#: the preparation stage whose end state the moduli runs load
PREP_STAGE = "compress"
PACKINGS_DIR = "packings"


@dataclass(frozen=True)
class BoxPlan:
    """Which walled-box scenes (``oedo-box-<size>-<tag>``: four side walls instead of periodic x and
    z, which pybullet can run too) a suite prepares, over which seeds."""

    size: str = "smoke"
    tags: tuple[str, ...] = ("55kpa",)
    seeds: tuple[int, ...] = (1,)


# ============================================================================ preparation scenes
def packing_scene(size: str, tag: str, seed: int, path: Path | None = None) -> Scenario:
    """``oedo-<size>-<tag>`` with every particle set generated from ``seed``, named ``...-s<seed>``.

    ``path`` overrides where the scenario file is read from (default: the library).
    """
    path = Path(path) if path is not None else library_path(f"oedo-{size}-{tag}")
    data = tomllib.loads(path.read_text())
    for ps in data.get("particle_sets", ()):
        ps["seed"] = int(seed)
    data["meta"]["name"] = f"{data['meta']['name']}-s{seed}"
    return scenario_from_dict(data, str(path), path.parent)


#: mean packing fraction at the end of the walled boxes' approach (their header comment)
BOX_APPROACH_FRACTION = 0.49
BOX = "oedo-box-smoke-55kpa"


def small_box(count: int = 40, top: float = 6e-3, seed: int = 1) -> Scenario:
    """The library's walled box with ``count`` beads (generated from ``seed``) under a top wall at
    ``top`` [m]: the same walls, contact, timestep and stages, the approach shortened to end at the
    library's mean packing fraction (:data:`BOX_APPROACH_FRACTION`). 40 beads make a column two to
    three beads high: ~1.3e5 steps, ~1 min on pybullet, where the library's 200 beads take 8-17 min
    (docs/protocols.md). Named ``oedo-box-smoke-55kpa-<count>`` (``-s<seed>`` for another seed)."""
    lib = library_path(BOX)
    data = tomllib.loads(lib.read_text())
    data["particle_sets"][0].update(count=int(count), seed=int(seed))
    data["domain"]["hi"][1] = top + 1e-3
    next(w for w in data["walls"] if w["name"] == "top")["point"][1] = top
    full = scenario_from_dict(tomllib.loads(lib.read_text()), str(lib), lib.parent)
    solids = count * float(np.mean(4 / 3 * math.pi * full.radii() ** 3))  # the same mix of radii
    end = solids / (full.cross_section(full.wall("top")) * BOX_APPROACH_FRACTION)
    data["stages"][0]["duration"] = (top - end) / full.stages[0].walls["top"].motion.velocity
    data["meta"]["name"] = f"{BOX}-{count}" + (f"-s{seed}" if seed != 1 else "")
    return scenario_from_dict(data, f"{BOX} with {count} beads", lib.parent)


# ============================================================================ moduli scenes
@dataclass(frozen=True)
class ModuliProtocol:
    """Amplitudes, rates and hold criteria of a moduli scene (see the module docstring)."""

    strain_fraction: float = 0.05
    shear_fraction: float = 0.02
    transits: float = 30.0
    #: assumed coordination for the wave-speed and overlap estimates
    z_estimate: float = 6.0
    hold_duration: float = 2e-3
    hold_stress_error: float = 2e-3
    hold_mean_speed: float = 2e-5
    check_every: int = 500
    records: int = 200


@dataclass(frozen=True)
class ModuliPlan:
    """What a protocol gives for one packing: amplitudes [1], ramp times [s], wall speeds [m/s]."""

    overlap_ratio: float
    strain: float
    shear: float
    strain_time: float
    shear_time: float
    strain_velocity: float
    shear_velocity: float
    gap: float


def plan_moduli(prep: Scenario, packing, protocol: ModuliProtocol = ModuliProtocol()) -> ModuliPlan:
    """Strain and shear amplitudes and rates for a packing (formulas in the module docstring)."""
    from ..metrics.packing import cell_geometry, packing_fraction

    _, servo = servo_of(prep)
    mat = prep.material(packing.material[0])
    y_star = mat.youngs_modulus / (2.0 * (1.0 - mat.poisson_ratio**2))
    phi = packing_fraction(prep, packing).value
    z = protocol.z_estimate
    ratio = (3.0 * math.pi * servo.stress / (2.0 * z * phi * y_star)) ** (2.0 / 3.0)
    emt = walton(phi, z, servo.stress, mat.youngs_modulus, mat.poisson_ratio, "smooth")
    rho = mat.density * phi
    gap = cell_geometry(prep, packing).gap
    eps, gamma = protocol.strain_fraction * ratio, protocol.shear_fraction * ratio
    t_p = protocol.transits * gap / math.sqrt(emt.constrained / rho)
    t_s = protocol.transits * gap / math.sqrt(emt.shear / rho)
    return ModuliPlan(ratio, eps, gamma, t_p, t_s, eps * gap / t_p, gamma * gap / t_s, gap)


def _stages(prep: Scenario, plan: ModuliPlan, protocol: ModuliProtocol) -> list[dict]:
    wall, servo = servo_of(prep)
    w = prep.wall(wall)
    tangent = next(k for k in range(3) if k != w.axis and prep.domain.periodic[k])
    vt = [0.0, 0.0, 0.0]
    vt[tangent] = plan.shear_velocity
    hold = {"servo": servo.model_dump(mode="json")}
    until = {"stress_error": protocol.hold_stress_error, "mean_speed": protocol.hold_mean_speed,
             "check_every": protocol.check_every}

    def every(duration):
        return max(1, prep.steps_for(duration) // protocol.records)

    return [
        {"name": "hold", "kind": "relax", "duration": protocol.hold_duration, "walls": {wall: hold}, "until": until},
        {"name": "strain", "kind": "strain", "duration": plan.strain_time,
         "walls": {wall: {"motion": {"velocity": plan.strain_velocity}}}, "record_every": every(plan.strain_time)},
        {"name": "rehold", "kind": "relax", "duration": protocol.hold_duration, "walls": {wall: hold}, "until": until},
        {"name": "shear", "kind": "shear", "duration": plan.shear_time,
         "walls": {wall: {"motion": {"tangential_velocity": vt}}}, "record_every": every(plan.shear_time)},
    ]


def moduli_name(prep: Scenario) -> str:
    """``oedo-ci-55kpa-s1`` -> ``moduli-ci-55kpa``."""
    return re.sub(r"-s\d+$", "", prep.meta.name).replace("oedo-", "moduli-", 1)


def moduli_scene(prep: Scenario, packing_file: Path, protocol: ModuliProtocol = ModuliProtocol(),
                 name: str | None = None) -> Scenario:
    """The moduli scene of a preparation scene, starting from the packing in ``packing_file``.

    The scene keeps the preparation's domain, materials, walls, contact, drag and timestep, loads
    the packing with zero velocities (``[packing] file = <name>, velocities = "zero"``, relative
    to the packing's folder, so the scene's hash names the file, not where the store is) and runs
    hold -> strain -> rehold -> shear (module docstring).
    """
    packing_file = Path(packing_file)
    plan = plan_moduli(prep, read_packing(packing_file), protocol)
    data = prep.model_dump(mode="json")
    for key in ("particles", "sources", "stages", "probes", "run"):
        data.pop(key, None)
    stages = _stages(prep, plan, protocol)
    meta = data["meta"]
    meta["name"] = name or moduli_name(prep)
    meta["description"] = (f"Moduli of a packing of {prep.meta.name}: strain {plan.strain:.3g} then shear "
                           f"{plan.shear:.3g}, each over {protocol.transits:g} wave transits")
    meta["assumptions"] = [*prep.meta.assumptions,
                           f"moduli protocol: eps = {protocol.strain_fraction:g} delta/d, gamma = "
                           f"{protocol.shear_fraction:g} delta/d, ramps of {protocol.transits:g} wave transits; "
                           "the packing is loaded at rest and without tangential contact history"]
    data.update(packing={"file": packing_file.name, "velocities": "zero"}, stages=stages,
                probes=[{"kind": "walls", "fields": ["force"], "every": min(s.get("record_every", 10**9) for s in stages)}])
    return scenario_from_dict(data, f"moduli scene from {packing_file.name}", packing_file.parent)


def packing_file(outcome, store: Path, stage: str = PREP_STAGE) -> Path:
    """The neutral packing file of ``outcome``'s ``stage`` in the store (written once, atomically)."""
    path = Path(store) / PACKINGS_DIR / f"{outcome.key}-{stage}.json"
    if not path.exists():
        if outcome.results is None or stage not in outcome.results.packings:
            raise KeyError(f"{outcome.engine} {outcome.scenario.meta.name}: no packing for stage {stage!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        write_packing(path, outcome.results.packings[stage])
    return path


# ============================================================================ the suites
def preparation_cells(engines, size: str, tags, seeds, path_for=None) -> list:
    """Cells of the preparation runs: every stress tag x seed x engine."""
    cells = []
    for tag in tags:
        for seed in seeds:
            sc = packing_scene(size, tag, seed, path_for(size, tag) if path_for else None)
            cells += [Cell(sc, e, stage="packing") for e in engines]
    return cells


def shared_outcomes(outcomes, seed: int = SEEDS[0]) -> dict[str, object]:
    """Per periodic preparation scene (seed ``seed``), the outcome whose packing every engine will
    load (the moduli's shear stage moves the wall along a periodic axis: walled boxes have none)."""
    chosen = {}
    for packer in shared_packers():
        for o in outcomes:
            base = re.sub(r"-s\d+$", "", o.scenario.meta.name)
            if o.engine == packer and o.ok and o.scenario.meta.name.endswith(f"-s{seed}") \
                    and any(o.scenario.domain.periodic) \
                    and base not in chosen and PREP_STAGE in o.results.packings:
                chosen[base] = o
    return chosen


def moduli_cells(engines, shared: dict, store: Path, protocol: ModuliProtocol = ModuliProtocol()) -> list:
    """One moduli cell per shared packing and engine, its upstream the packing's run."""
    cells = []
    for o in shared.values():
        sc = moduli_scene(o.scenario, packing_file(o, store), protocol)
        cells += [Cell(sc, e, stage="moduli", upstream=(o.key,)) for e in engines]
    return cells


def run_packings(engines, run, store: Path, *, size: str = "ci", tags=tuple(STRESSES), seeds=SEEDS,
                 box: BoxPlan | None = None, moduli: bool = True, path_for=None,
                 protocol: ModuliProtocol = ModuliProtocol()) -> list:
    """Preparation runs (the periodic cell at ``tags`` over ``seeds``, and the walled boxes of
    ``box``), then moduli runs on the shared periodic packings; every outcome, preparations first.

    ``run(cells)`` executes cells (:func:`demxval.matrix.run_matrix` with the study's options);
    ``path_for(size, tag)`` may name another preparation scenario file than the library's.
    """
    cells = preparation_cells(engines, size, tags, seeds, path_for)
    if box is not None:
        cells += preparation_cells(engines, f"box-{box.size}", box.tags, box.seeds, path_for)
    prep = run(cells)
    if not moduli:
        return prep
    cells = moduli_cells(engines, shared_outcomes(prep, seeds[0]), store, protocol)
    return prep + (run(cells) if cells else [])


def run_study(engines, run, store: Path, **plan):
    """:func:`run_packings`, handed to the report as one typed result
    (:class:`demxval.reports.packings.PackingsResult`)."""
    from ..reports.packings import PackingsResult

    return PackingsResult(tuple(run_packings(engines, run, store, **plan)), tuple(engines))


def write(result, engines, out):
    """The packings report (:func:`demxval.reports.packings.write_packing_report`)."""
    from ..reports.packings import write_packing_report

    return write_packing_report(result, out)


PACKINGS = Study("packings", partial(run_study, size="ci", box=BoxPlan()), write,
                 "ci packings: 4 stresses x 3 seeds x engines, moduli of shared packings, the walled box")
SMOKE = Study("packings-smoke", partial(run_study, size="smoke", tags=("55kpa",), seeds=(1,)), write,
              "one smoke packing per engine at 55 kPa and the moduli of one shared packing")
PAPER = Study("packings-paper", partial(run_study, size="paper", tags=("55kpa", "113kpa"), seeds=(1,)), write,
              "paper-size packings (4100 beads) at 55 and 113 kPa, one seed, with moduli")


__all__ = ["STRESSES", "SEEDS", "ModuliProtocol", "packing_scene", "moduli_scene", "plan_moduli", "run_packings",
           "PACKINGS", "SMOKE", "PAPER", "packing_file"]
