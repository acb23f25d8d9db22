"""Health of a run, from the shared results whatever the engine: did it blow up, and what to flag.

Checks (bounds given by the caller; the harness's are :data:`HEALTH_BOUNDS`, each stated
below with its reason):

non-finite values
    any NaN or infinity in the particle or wall tables: blew up, at the first such step.
out of bounds
    a particle centre outside the domain on a non-periodic axis, or behind a wall's plane
    (signed distance < 0: it went through): blew up, at the first such step.
overlap
    the largest particle-particle or particle-wall overlap relative to the contact's smaller
    radius: above ``overlap`` blew up (any state); above ``small_strain`` a warning (Hertz's
    small-strain range) in the states that are results: the recorded steps, and the ends of the
    stages meant to be at rest and of the last one (not the snapshot of a hot approach, whose
    collisions only have to dissipate energy, docs/protocols.md).
energy growth
    on a scene without energy input (no damping, no drag, no stages: walls fixed), the total
    energy (translational + rotational kinetic, Hertz elastic ``8/15 Y* sqrt(R*) delta^2.5``, and
    ``-m g.x`` with gravity) at the last recorded step against the first: a relative growth above
    ``energy_growth`` is a blow-up, at the first step where the energy exceeds that bound. Checked
    only when velocities are recorded (and angular velocities, if anything spins at t = 0).
not at rest
    a compress or relax stage that ends with the beads' kinetic energy (translation and rotation)
    above ``at_rest`` of the elastic energy, or the load-bearing beads' translational kinetic
    energy (rattlers removed as in ``metrics/packing.py``) above ``network_at_rest`` of it: a warning
    that gives both.
engine events
    what the engine said (:class:`demxval.adapters.base.EngineEvent`): blow-ups it detected (lost
    atoms, a runner's watchdog) and its warnings (dangerous builds, WARNING lines).

States are read from the particle table (at most :data:`MAX_STATES` recorded steps, evenly spread,
first and last included) and from the packings at every stage end.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..scenarios import Scenario
from ..scenarios.packing import Packing
from .packing import elastic_energy, find_contacts, kinetic_energy, min_contacts_for, rattlers
from .verdict import Tolerance

# ----------------------------------------------------------------------------- the harness's bounds
HEALTH_ENERGY_GROWTH = Tolerance(
    "health_energy_growth", 0.25,
    "total energy (translational + rotational kinetic + Hertz elastic + gravity) at the end of a run "
    "without energy input (no damping, drag or moving walls) above its start, relative: above this the "
    "run blew up",
    "Velocity Verlet and YADE's leapfrog are symplectic: on a contact they resolve they change the energy "
    "by a phase error that does not grow. Measured on elastic pairs (LIGGGHTS; YADE gives the same bits), "
    "25 timesteps from 5 down to 1.3 steps per contact on four members (glass at 0.2 m/s, at 0.1 % and 5 % "
    "peak overlap, E = 1e12 Pa): between -10 % and +14 % from 5 down to 2.5 steps per contact; below, the "
    "step carries the beads into the stiffening Hertz contact and the energy is multiplied (x1.6-2 from "
    "2.0-2.4 steps per contact, x5-70 below 1.6; the linear limit at the peak stiffness is 2 steps). 25 % "
    "is above every resolved contact's phase error and below that growth.",
)

HEALTH_OVERLAP = Tolerance(
    "health_overlap", 0.5,
    "largest overlap over a run, relative to the smaller radius of the contact (a wall contact: the "
    "particle's): above this the run blew up",
    "A Hertz contact of overlap delta has a contact radius sqrt(R* delta): at delta = R/2 it is ~R/2 to "
    "0.7 R, the spheres are no longer spheres and a further step carries one through the other (the "
    "unstable YADE pair at 10 T_R reached 56 % of R in one step, then passed through). The softest "
    "family member (E = 1e5 Pa at 0.2 m/s) peaks at 12 %: a warning, not a blow-up.",
)

HERTZ_SMALL_STRAIN = Tolerance(
    "hertz_small_strain", 0.02,
    "largest overlap relative to the smaller radius above which the run is flagged (a warning): Hertz's "
    "small-strain assumption no longer holds",
    "Hertz's theory assumes a contact radius a = sqrt(R* delta) small against R (half-space "
    "approximation, linear elasticity): at delta = 2 % of R, a/R is 0.1-0.14, where the force of finite "
    "spheres departs from Hertz by a few per cent (experiments and FEM on elastic spheres); beyond it the "
    "numbers are those of the model, not of the material.",
)

NOT_AT_REST = Tolerance(
    "not_at_rest", 1.0,
    "kinetic energy of all beads (translation and rotation) over the elastic energy of the contacts at the "
    "end of a compress or relax stage: above this the packing is flagged 'not at rest'",
    "Measured at the end of 48 glass smoke packings at 55 kPa (LIGGGHTS, LAMMPS, YADE; seeds 1-3, 0.125-0.5 "
    "T_R): translation 0.002-0.003 of the elastic energy, rotation up to 0.33 (a few free-spinning rattlers: "
    "no rolling resistance in these scenes). A packing holding more motion than deformation is not at rest, "
    "whichever beads carry it: the E = 1e12 Pa smoke packing, stopped by the glass-tuned rule (an absolute "
    "mean speed, while the elastic energy falls as E^(-2/3)), ends at 6.7 on LIGGGHTS (one spinning rattler; "
    "0.07 on LAMMPS).",
)

NETWORK_AT_REST = Tolerance(
    "network_at_rest", 1e-3,
    "translational kinetic energy of the load-bearing beads (rattlers removed) over the elastic energy at "
    "the end of a compress or relax stage: above this the packing is flagged 'not at rest'",
    "The library's stop rule is tuned so that the load-bearing beads' translational energy falls to 2-7e-5 of "
    "the elastic energy at every stress (docs/protocols.md); measured at the end of the 48 glass packings above: "
    "1e-4-2e-4; of the E = 1e12 Pa packing: 3-5e-5. 1e-3 is five times the largest: the network itself moving.",
)

#: the bounds of the health checks, by the names metrics.health takes them
HEALTH_BOUNDS = {"energy_growth": HEALTH_ENERGY_GROWTH.rel, "overlap": HEALTH_OVERLAP.rel,
                 "small_strain": HERTZ_SMALL_STRAIN.rel, "at_rest": NOT_AT_REST.rel,
                 "network_at_rest": NETWORK_AT_REST.rel}
HEALTH = (HEALTH_ENERGY_GROWTH, HEALTH_OVERLAP, HERTZ_SMALL_STRAIN, NOT_AT_REST, NETWORK_AT_REST)

#: most particle-table steps a check looks at (a packing probe may record thousands)
MAX_STATES = 200
#: stage kinds whose end must be a packing at rest
AT_REST_KINDS = ("compress", "relax")
#: the bounds check_health takes, by name
BOUNDS = ("energy_growth", "overlap", "small_strain", "at_rest", "network_at_rest")


@dataclass(frozen=True)
class Finding:
    """One result of one check: ``severity`` "blow-up" (the run cannot be trusted) or "warning"."""

    check: str
    severity: str
    message: str
    step: int | None = None
    value: float | None = None


@dataclass(frozen=True)
class Health:
    """Every finding of the checks, and the checks that ran (a check without data is not run)."""

    findings: tuple[Finding, ...] = ()
    checked: tuple[str, ...] = field(default_factory=tuple)

    @property
    def blew_up(self) -> bool:
        return any(f.severity == "blow-up" for f in self.findings)

    @property
    def first_blow_up(self) -> Finding | None:
        """The blow-up finding with the earliest step (an engine's own first)."""
        bad = [f for f in self.findings if f.severity == "blow-up"]
        return min(bad, key=lambda f: (f.step is None, f.step or 0)) if bad else None

    @property
    def flags(self) -> list[str]:
        """The warnings, one sentence each."""
        return [f.message for f in self.findings if f.severity == "warning"]

    def to_json(self) -> dict:
        return {"blew_up": self.blew_up, "checked": list(self.checked),
                "findings": [asdict(f) for f in self.findings]}


# ============================================================================ states
def _table_states(scenario: Scenario, results) -> list[tuple[int, Packing]]:
    """(step, state) of up to MAX_STATES recorded steps of the particle table that has positions."""
    df = results.particles
    if df is None or df.empty or not {"x", "y", "z"} <= set(df.columns):
        return []
    n = len(scenario.particles)
    counts = df.groupby("step", sort=True).size()
    steps = counts.index.to_numpy()[counts.to_numpy() == n]  # steps that hold every particle
    if len(steps) > MAX_STATES:
        steps = np.unique(steps[np.linspace(0, len(steps) - 1, MAX_STATES).round().astype(int)])
    sel = df[df["step"].isin(steps)].sort_values(["step", "id"])

    def block(names):
        return sel[list(names)].to_numpy(float).reshape(len(steps), n, 3) if set(names) <= set(sel.columns) else None

    pos, vel, ang = block(("x", "y", "z")), block(("vx", "vy", "vz")), block(("wx", "wy", "wz"))
    return [(int(step), _state(scenario, pos[k], None if vel is None else vel[k], None if ang is None else ang[k]))
            for k, step in enumerate(steps)]


def _state(scenario: Scenario, pos, vel, ang, walls: list[dict] | None = None) -> Packing:
    """A state as a :class:`Packing` (walls where the scenario put them unless given)."""
    n = len(scenario.particles)
    walls = walls if walls is not None else [{"name": w.name, "point": list(w.point)} for w in scenario.walls]
    return Packing(np.array(scenario.domain.lo, float), np.array(scenario.domain.hi, float),
                   tuple(scenario.domain.periodic), [p.material for p in scenario.particles], scenario.radii(),
                   pos, vel if vel is not None else np.full((n, 3), np.nan),
                   ang if ang is not None else np.full((n, 3), np.nan), walls, {"recorded": vel is not None,
                                                                                 "spin": ang is not None})


def _packing_states(results) -> list[tuple[int, str, Packing]]:
    out = []
    for stage, pk in (results.packings or {}).items():
        out.append((int(pk.meta.get("step", 0)), stage, pk))
    return sorted(out, key=lambda s: s[0])


# ============================================================================ checks
def non_finite(results) -> list[Finding]:
    """NaN or infinity anywhere in the particle or wall tables."""
    for name, df in (("particle", results.particles), ("wall", results.walls)):
        if df is None or df.empty:
            continue
        num = df.select_dtypes("number")
        bad = ~np.isfinite(num.to_numpy(float)).all(axis=1)
        if bad.any():
            step = int(df["step"].to_numpy()[bad][0]) if "step" in df else None
            return [Finding("non-finite", "blow-up", f"non-finite values in the {name} output from step {step}", step)]
    return []


def out_of_bounds(scenario: Scenario, step: int, state: Packing) -> list[Finding]:
    """Particle centres outside the domain (non-periodic axes) or behind a wall's plane."""
    pos = state.position
    lo, hi = np.array(scenario.domain.lo), np.array(scenario.domain.hi)
    for k, per in enumerate(scenario.domain.periodic):
        out = ~per & ((pos[:, k] < lo[k]) | (pos[:, k] > hi[k]))
        if out.any():
            i = int(np.flatnonzero(out)[0])
            return [Finding("left the domain", "blow-up", f"particle {i} left the domain along {'xyz'[k]} "
                            f"({pos[i, k]:.6g} m outside [{lo[k]:g}, {hi[k]:g}]) by step {step}", step)]
    moved = {w["name"]: w["point"] for w in state.walls if "point" in w}
    for w in scenario.walls:
        plane = float(moved.get(w.name, w.point)[w.axis])
        behind = w.sign * (pos[:, w.axis] - plane) < 0.0
        if behind.any():
            i = int(np.flatnonzero(behind)[0])
            return [Finding("crossed a wall", "blow-up", f"particle {i} is behind wall {w.name!r} (its centre went "
                            f"through the plane) by step {step}", step)]
    return []


def largest_overlap(scenario: Scenario, state: Packing) -> float:
    """The largest overlap of any contact relative to its smaller radius (0 without contacts)."""
    c = find_contacts(scenario, state)
    r = state.radius
    rel = [c.overlap / np.minimum(r[c.i], r[c.j]), c.wall_overlap / r[c.wall_particle]]
    rel = np.concatenate([x for x in rel if len(x)]) if any(len(x) for x in rel) else np.zeros(0)
    return float(rel.max()) if len(rel) else 0.0


def overlaps(scenario: Scenario, states: list[tuple[int, Packing, bool]], bounds) -> list[Finding]:
    """Blow-up above ``bounds["overlap"]``; a warning above ``bounds["small_strain"]`` in the states that
    are results (the third item true: recorded steps, the ends of stages meant to be at rest)."""
    worst, at = 0.0, None
    for step, st, result in states:
        rel = largest_overlap(scenario, st)
        if rel > bounds["overlap"]:
            return [Finding("overlap", "blow-up", f"overlap {rel:.3g} of the smaller radius at step {step} (beyond "
                            f"{bounds['overlap']:g}: one particle is going through another)", step, rel)]
        if result and rel > worst:
            worst, at = rel, step
    if worst > bounds["small_strain"]:
        return [Finding("small strain", "warning", f"overlap up to {worst:.3g} of the smaller radius (step {at}): "
                        f"beyond Hertz's small-strain range ({bounds['small_strain']:g})", at, worst)]
    return []


def conservative(scenario: Scenario) -> bool:
    """No energy input or dissipation by the scene's own terms: no damping, drag or stages."""
    return scenario.contact.damping is None and scenario.drag is None and not scenario.stages


def total_energy(scenario: Scenario, state: Packing) -> float:
    """Kinetic (rotation when recorded) + Hertz elastic + gravity potential energy [J]."""
    trans, rot = kinetic_energy(scenario, state)
    e = trans + (rot if state.meta.get("spin") else 0.0) + elastic_energy(scenario, state, find_contacts(scenario, state))
    if scenario.gravity is not None:
        m = np.array([scenario.particle_mass(i) for i in range(len(scenario.particles))])
        e -= float(np.sum(m * (state.position @ np.array(scenario.gravity.acceleration, float))))
    return e


def energy_growth(scenario: Scenario, states: list[tuple[int, Packing]], bound: float) -> list[Finding]:
    """Blow-up if the energy at the end exceeds the start by more than ``bound`` (relative)."""
    e0, e1 = total_energy(scenario, states[0][1]), total_energy(scenario, states[-1][1])
    if not e0 > 0.0 or e1 <= e0 * (1.0 + bound):
        return []
    first = next(step for step, st in states if total_energy(scenario, st) > e0 * (1.0 + bound))
    return [Finding("energy growth", "blow-up", f"total energy grew by a factor {e1 / e0:.4g} without input "
                    f"(beyond {1 + bound:g} from step {first})", first, e1 / e0 - 1.0)]


def energy_checkable(scenario: Scenario, states) -> bool:
    """Energy is checked on conservative scenes with velocities recorded (spins too, if any at t = 0)."""
    if not conservative(scenario) or len(states) < 2 or not states[0][1].meta.get("recorded"):
        return False
    return states[0][1].meta.get("spin") or "initial_spin" not in scenario.features()


def rest_energies(scenario: Scenario, packing: Packing) -> dict[str, float]:
    """Kinetic energies of a packing over its elastic energy: all beads (translation + rotation), and the
    translation of the load-bearing beads (rattlers removed as in the packing metrics)."""
    c = find_contacts(scenario, packing)
    ee = elastic_energy(scenario, packing, c)
    trans, rot = kinetic_energy(scenario, packing)
    load = ~rattlers(c, min_contacts_for(scenario))
    m = np.array([scenario.particle_mass(i) for i in range(len(packing.radius))])
    network = 0.5 * float(np.sum((m * np.einsum("ij,ij->i", packing.velocity, packing.velocity))[load]))
    ratio = (lambda x: x / ee if ee > 0 else np.inf)  # noqa: E731
    return {"all": ratio(trans + rot), "translation": ratio(trans), "network": ratio(network)}


def not_at_rest(scenario: Scenario, results, bound: float, network_bound: float) -> list[Finding]:
    """A warning per compress/relax stage that ends with the beads' kinetic energy above ``bound`` of the
    elastic energy, or the load-bearing beads' translation above ``network_bound``."""
    kinds = {st.name: st.kind for st in scenario.stages}
    out = []
    for step, stage, pk in _packing_states(results):
        if kinds.get(stage) not in AT_REST_KINDS:
            continue
        e = rest_energies(scenario, pk)
        if e["all"] > bound or e["network"] > network_bound:
            out.append(Finding("not at rest", "warning", f"not at rest: stage {stage!r} ended (step {step}) with "
                               f"kinetic / elastic energy {e['all']:.3g} (bound {bound:g}; translation "
                               f"{e['translation']:.3g}, load-bearing beads' translation {e['network']:.2g}, bound "
                               f"{network_bound:g})", step, float(e["all"])))
    return out


def from_events(events) -> list[Finding]:
    """The engine's own blow-ups and warnings."""
    return [Finding(e.kind, "blow-up" if e.blow_up else "warning", e.message, e.step) for e in events]


def check_health(scenario: Scenario, results, events=(), bounds: dict | None = None) -> Health:
    """Run every check that has data (see the module docstring); ``bounds`` by name, all four needed."""
    if bounds is None or not set(BOUNDS) <= set(bounds):
        raise ValueError(f"check_health needs bounds {', '.join(BOUNDS)}; got {bounds!r}")
    found, checked = from_events(events) + non_finite(results), ["engine events", "non-finite"]
    if any(f.severity == "blow-up" for f in found):
        return Health(tuple(found), tuple(checked))
    table = _table_states(scenario, results)
    kinds = {st.name: st.kind for st in scenario.stages}
    last = scenario.stages[-1].name if scenario.stages else None
    states = [(step, st, True) for step, st in table]
    states += [(step, pk, kinds[stage] in AT_REST_KINDS or stage == last) for step, stage, pk in _packing_states(results)]
    if states:
        checked += ["out of bounds", "overlap"]
        for step, st, _ in states:
            found += out_of_bounds(scenario, step, st)
            if found and found[-1].severity == "blow-up":
                break
        found += overlaps(scenario, sorted(states, key=lambda s: s[0]), bounds)
    if energy_checkable(scenario, table):
        checked.append("energy growth")
        found += energy_growth(scenario, table, bounds["energy_growth"])
    if scenario.stages:
        checked.append("at rest")
        found += not_at_rest(scenario, results, bounds["at_rest"], bounds["network_at_rest"])
    return Health(tuple(found), tuple(checked))
