"""Whole-scene checks: references, geometry at t = 0, and the timestep against stability limits.

Each failure is a ``ValueError`` whose message starts with the field path and the value, so that
the user sees what to change before any engine starts.
"""

from __future__ import annotations

from collections.abc import Collection
import itertools
import math

import numpy as np

from . import physics
from .limits import MAX_RECORDS, MAX_ROWS, MAX_STEPS

# the annotations name the model's Scenario (scenarios/model.py) without importing it: the model runs
# these checks while it validates, so importing it here, even for types only, would be a cycle


def check_scenario(sc: "Scenario", changed: Collection[str] | None = None) -> None:
    """Run every cross-field check (or, given the top-level sections that ``changed`` from a scene that
    passed them all, those of :data:`CHECKS` that read one of them); ``ValueError`` on the first
    problem found."""
    for check, reads in CHECKS:
        if changed is None or reads & set(changed):
            check(sc)


def _check_names(sc: "Scenario") -> None:
    names = [m.name for m in sc.materials]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ValueError(f"materials: name {sorted(dup)[0]!r} is defined more than once")
    for i, p in enumerate(sc.particles):
        if p.material not in names:
            raise ValueError(f"particles[{i}].material = {p.material!r}: no such material; defined: {names}")
    wall_names = [w.name for w in sc.walls]
    for i, w in enumerate(sc.walls):
        if w.material is not None and w.material not in names:
            raise ValueError(f"walls[{i}].material = {w.material!r}: no such material; defined: {names}")
        if wall_names.count(w.name) > 1:
            raise ValueError(f"walls[{i}].name = {w.name!r} is used by more than one wall")


def _check_walls(sc: "Scenario") -> None:
    for i, w in enumerate(sc.walls):
        if sc.domain.periodic[w.axis]:
            raise ValueError(
                f"walls[{i}].normal = {list(w.normal)}: the domain is periodic along "
                f"{'xyz'[w.axis]}; a plane normal to a periodic axis is not allowed"
            )
        if not sc.domain.lo[w.axis] <= w.offset <= sc.domain.hi[w.axis]:
            raise ValueError(f"walls[{i}].point = {list(w.point)}: the plane lies outside the domain")


#: a scene loaded from a packing file starts with that packing's contact overlaps (~1e-4 of a
#: diameter under 100 kPa for glass); only overlaps beyond this fraction of the radius are refused
PACKED_OVERLAP = 0.05


def _allowed_overlap(sc: "Scenario") -> float:
    """Overlap allowed at t = 0, as a fraction of the (smaller) radius: 0 unless loaded from a packing."""
    return PACKED_OVERLAP if any(s.get("kind") == "packing" for s in sc.sources) else 0.0


def _check_inside(sc: "Scenario") -> None:
    lo, hi, per = sc.domain.lo, sc.domain.hi, sc.domain.periodic
    allowed = _allowed_overlap(sc)
    for i, p in enumerate(sc.particles):
        for k in range(3):
            x, r = p.position[k], p.radius
            # a packed bead may press into a wall standing on the domain's face (a walled box) by
            # as much as into any wall
            reach = r * (1.0 - allowed)
            inside = lo[k] <= x < hi[k] if per[k] else lo[k] <= x - reach and x + reach <= hi[k]
            if not inside:
                raise ValueError(
                    f"particles[{i}].position = {list(p.position)} (radius {r} m) is outside the "
                    f"domain along {'xyz'[k]}: [{lo[k]}, {hi[k]}]"
                )
        for j, w in enumerate(sc.walls):
            gap = w.sign * (p.position[w.axis] - w.offset) - p.radius
            if gap < -allowed * p.radius:
                raise ValueError(
                    f"particles[{i}].position = {list(p.position)} overlaps (or is behind) "
                    f"walls[{j}] {w.name!r} by {-gap:.3e} m at t = 0"
                )


def _check_overlaps(sc: "Scenario") -> None:
    pos = sc.positions() - np.array(sc.domain.lo)
    rad = sc.radii()
    if len(rad) < 2:
        return
    extent = np.array(sc.domain.hi) - np.array(sc.domain.lo)
    box = np.where(sc.domain.periodic, extent, 4 * extent + 4 * rad.max())
    pos = np.where(sc.domain.periodic, np.mod(pos, extent), pos + 1.5 * extent)
    allowed = _allowed_overlap(sc)
    for i, j in _near_pairs(pos, rad, box):
        d = pos[i] - pos[j]
        d -= np.where(sc.domain.periodic, extent * np.round(d / extent), 0.0)
        dist = float(np.linalg.norm(d))
        if dist < rad[i] + rad[j] - allowed * min(rad[i], rad[j]):
            raise ValueError(
                f"particles[{i}] and particles[{j}] overlap at t = 0 by "
                f"{rad[i] + rad[j] - dist:.3e} m (centres {dist:.6e} m apart, radii {rad[i]} and {rad[j]} m)"
            )


#: scenes of at most this many particles are checked pair by pair, without a k-d tree: importing
#: scipy.spatial takes longer (0.2 s) than validating a pair scene whole
BRUTE_FORCE_PARTICLES = 64


def _near_pairs(pos: np.ndarray, rad: np.ndarray, box: np.ndarray) -> list[tuple[int, int]]:
    """The index pairs i < j, in sorted order, that may overlap: every pair of a small scene, else those
    within 2 r_max in the (periodic) ``box`` (an overlapping pair is always among them)."""
    if len(rad) <= BRUTE_FORCE_PARTICLES:
        return list(itertools.combinations(range(len(rad)), 2))
    from scipy.spatial import cKDTree

    return sorted(cKDTree(pos, boxsize=box).query_pairs(2 * rad.max()))


def _check_timestep(sc: "Scenario") -> None:
    ts = sc.timestep
    if ts.of == "hertz" and ts.impact_velocity is None and closing_speed(sc) == 0.0:
        raise ValueError(
            "timestep.of = 'hertz' needs a closing speed: no two bodies approach at t = 0; "
            "set timestep.impact_velocity"
        )
    t_r = sc.rayleigh_time()
    dt = sc.dt
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"timestep: dt = {dt!r} s is not a positive finite time (the scene's values give "
                         f"Rayleigh time {t_r!r} s, Hertz time {sc.hertz_time() if ts.of == 'hertz' else None!r} s)")
    if dt > t_r and not ts.stability_study:
        raise ValueError(
            f"timestep = {dt:.4g} s exceeds the Rayleigh time {t_r:.4g} s of the smallest particle; "
            "use a smaller timestep or set timestep.stability_study = true to run it on purpose"
        )


def closing_speed(sc: "Scenario") -> float:
    """Largest initial approach speed between two particles or a particle and a wall [m/s].

    Computed once per scene and kept on it (the scene is frozen): the pair loop of a 200-bead scene
    takes 50 ms, and a report asked it 678 times (every timestep, capability check and reference of
    the same scenes), a third of an unchanged second ``demxval report``.
    """
    if "_closing_speed" not in sc.__dict__:
        sc.__dict__["_closing_speed"] = _closing_speed(sc)
    return sc.__dict__["_closing_speed"]


def _closing_speed(sc: "Scenario") -> float:
    best = 0.0
    pos, vel = sc.positions(), np.array([p.velocity for p in sc.particles])
    n = len(pos)
    if n <= 200:  # pair scenes; many-particle scenes give impact_velocity explicitly
        for i in range(n):
            for j in range(i + 1, n):
                d = pos[j] - pos[i]
                u = d / np.linalg.norm(d)
                best = max(best, float(np.dot(vel[i] - vel[j], u)))
    for w in sc.walls:
        best = max(best, float(np.max(-w.sign * vel[:, w.axis])))
    return best


def hertz_time(sc: "Scenario") -> float:
    """Shortest elastic Hertz contact duration among the scene's contact kinds [s].

    Contact kinds are the distinct (radius, material) pairs of particles, and each particle kind
    against each wall material, all taken at ``timestep.impact_velocity`` (default: the largest
    initial closing speed).
    """
    v = sc.timestep.impact_velocity or closing_speed(sc)
    counts = kind_counts(sc)
    kinds = _smallest_kinds(counts)
    times = []
    for a, (ra, ma) in enumerate(kinds):
        mat_a = sc.material(ma)
        m_a = physics.sphere_mass(ra, mat_a.density)
        for rb, mb in kinds[a:]:
            if (rb, mb) == (ra, ma) and counts[(ra, ma)] < 2:
                continue  # a lone particle of a kind never touches its own kind
            mat_b = sc.material(mb)
            y = physics.effective_youngs_modulus(
                mat_a.youngs_modulus, mat_a.poisson_ratio, mat_b.youngs_modulus, mat_b.poisson_ratio
            )
            m_b = physics.sphere_mass(rb, mat_b.density)
            times.append(physics.hertz_contact_time(
                y, physics.effective_radius(ra, rb), physics.effective_mass(m_a, m_b), v))
        for w in sc.walls:
            y = physics.effective_youngs_modulus(mat_a.youngs_modulus, mat_a.poisson_ratio, *sc.wall_moduli(w))
            times.append(physics.hertz_contact_time(y, ra, m_a, v))
    return min(times)


def kind_counts(sc: "Scenario") -> dict[tuple[float, str], int]:
    """How many particles of each (radius, material) the scene has; kept on the scene, as
    :func:`closing_speed` (family members that keep the particles share it)."""
    if "_kind_counts" not in sc.__dict__:
        counts: dict[tuple[float, str], int] = {}
        for p in sc.particles:
            counts[(p.radius, p.material)] = counts.get((p.radius, p.material), 0) + 1
        sc.__dict__["_kind_counts"] = counts
    return sc.__dict__["_kind_counts"]


def _smallest_kinds(counts: dict[tuple[float, str], int]) -> list[tuple[float, str]]:
    """The two smallest radii of each material: the shortest contact time is among their pairs.

    t_c = 2.9432 (15 m* v^2 / (16 Y* sqrt(R*)))^(2/5) / v grows with either radius (m* and R*
    do, at a fixed density), so for each pair of materials the shortest time is that of their
    smallest beads, or of the second smallest when the smallest is alone of its kind. Keeping
    only those makes the search O(materials^2) instead of O(kinds^2) (a packing of 10^5 distinct
    radii: 10^10 pairs).
    """
    by_material: dict[str, list[tuple[float, str]]] = {}
    for kind in sorted(counts):
        by_material.setdefault(kind[1], []).append(kind)
    return sorted(k for kinds in by_material.values() for k in kinds[:2])


def _check_counts(sc: "Scenario") -> None:
    """Steps of the run and of every stage, and records of every probe, within their bounds."""

    spans = [("run.duration", sc.run.duration)] if sc.run is not None else []
    spans += [(f"stages[{i}].duration", st.duration) for i, st in enumerate(sc.stages)]
    for field, duration in spans:
        steps = duration / sc.dt
        if not steps <= MAX_STEPS:
            raise ValueError(f"{field} = {duration!r} s is {steps:.3g} steps of dt = {sc.dt:.4g} s; at most "
                             f"{MAX_STEPS} (2^31 - 1, the largest `run` LAMMPS and LIGGGHTS take)")
    if sum(duration / sc.dt for _, duration in spans) > MAX_STEPS:
        raise ValueError(f"stages: {sum(d for _, d in spans)!r} s in all is more than {MAX_STEPS} steps of "
                         f"dt = {sc.dt:.4g} s (the step counter of one engine run)")
    for i, st in enumerate(sc.stages):
        if st.record_every and sc.stage_steps(st) // st.record_every > MAX_RECORDS:
            raise ValueError(f"stages[{i}].record_every = {st.record_every}: {sc.stage_steps(st) // st.record_every} "
                             f"records of the stage's {sc.stage_steps(st)} steps; at most {MAX_RECORDS}")
    for i, pr in enumerate(sc.probes):
        records = sc.n_steps // pr.every + 1
        rows = records * (len(sc.particles) if pr.kind == "particles" else max(1, len(sc.walls)))
        if records > MAX_RECORDS or rows > MAX_ROWS:
            raise ValueError(f"probes[{i}].every = {pr.every}: {records} records of {sc.n_steps} steps ({rows} rows); "
                             f"at most {MAX_RECORDS} records and {MAX_ROWS} rows: record less often")


def _check_stages(sc: "Scenario") -> None:
    if (sc.run is None) == (not sc.stages):
        raise ValueError("run, stages: a scenario needs exactly one of [run] (a single fixed-wall run) or [[stages]] "
                         "(a protocol)")
    names = [w.name for w in sc.walls]
    seen = set()
    for i, st in enumerate(sc.stages):
        if st.name in seen:
            raise ValueError(f"stages[{i}].name = {st.name!r} is used by more than one stage")
        seen.add(st.name)
        for wname, ctl in st.walls.items():
            if wname not in names:
                raise ValueError(f"stages[{i}].walls.{wname}: no such wall; walls: {names}")
            w = sc.wall(wname)
            if ctl.motion is not None and ctl.motion.tangential_velocity[w.axis] != 0.0:
                raise ValueError(
                    f"stages[{i}].walls.{wname}.motion.tangential_velocity = {list(ctl.motion.tangential_velocity)} "
                    f"has a component along the wall normal ({'xyz'[w.axis]}); use motion.velocity for that")
            if ctl.motion is not None and ctl.motion.oscillates:
                _check_drive_gap(sc, f"stages[{i}].walls.{wname}.motion", w, ctl.motion.largest_amplitude)


def _check_drive_gap(sc: "Scenario", where: str, w, amplitude: float) -> None:
    """An oscillation must stay below the gap between the driven wall and the wall it faces (at step 0)."""
    gaps = [(w.sign * (o.offset - w.offset), o.name) for o in sc.walls
            if o.axis == w.axis and o.sign == -w.sign and w.sign * (o.offset - w.offset) > 0.0]
    if gaps and amplitude >= min(gaps)[0]:
        gap, name = min(gaps)
        raise ValueError(f"{where}: largest displacement amplitude {amplitude!r} m is not below the gap {gap!r} m "
                         f"between wall {w.name!r} and wall {name!r} that it faces (it would close it)")


def _check_probes(sc: "Scenario") -> None:
    from .layers import check_probe

    axes = []
    for k, probe in enumerate(sc.probes):
        if probe.kind == "layers":
            check_probe(sc, k, probe)
            axes.append(probe.axis)
            if axes[0] != probe.axis:
                raise ValueError(f"probes[{k}].axis = {probe.axis!r}: every layers probe of a scene is along one "
                                 f"axis (the engines sum one partition of the particles), here {axes[0]!r}")
            first = next(p for p in sc.probes if p.kind == "layers")
            if set(probe.exclude) != set(first.exclude):
                raise ValueError(f"probes[{k}].exclude: every layers probe of a scene leaves out the same particles "
                                 "(the engines sum one partition of the particles)")


#: what the timestep (``sc.dt``) is computed from: the Rayleigh and Hertz times of the particles'
#: materials and radii, against the walls, at the closing speed of the particles' velocities
_DT = frozenset({"timestep", "particles", "materials", "walls"})
#: every whole-scene check, in the order they run, and the top-level sections it reads (directly or
#: through ``sc.dt``, ``sc.n_steps``, :func:`.layers.check_probe`): a scene changed only in other
#: sections than a check's passes it as the scene it was changed from did (scenarios/families.py
#: validates a family's members so, each in the sections it varies)
CHECKS = (
    (_check_names, frozenset({"materials", "particles", "walls"})),
    (_check_walls, frozenset({"walls", "domain"})),
    (_check_inside, frozenset({"domain", "particles", "walls", "sources"})),
    (_check_overlaps, frozenset({"domain", "particles", "sources"})),
    (_check_timestep, _DT),
    (_check_stages, frozenset({"run", "stages", "walls"})),
    (_check_counts, _DT | {"run", "stages", "probes"}),
    (_check_probes, frozenset({"probes", "domain", "walls", "particles"})),
)
