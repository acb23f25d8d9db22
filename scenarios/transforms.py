"""Scene transformations: the same scene at another timestep, incidence angle, impact speed or radius.

Each is also a *named parameter* a family can vary (:data:`PARAMETERS`): a derived quantity that
sets several fields at once (an incidence angle sets the velocity components), where a field path
sets one. Transformations of the impact (angle, speed, radius) keep the gap and the direction of
approach, and re-time the run: the approach at the new normal speed, then as many contact times
after first touch as the base scene recorded (at least 1.5 times 1.25, if the base never touches).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .model import Scenario


def at_fraction(sc: Scenario, fraction: float) -> Scenario:
    """The scene with its timestep set to ``fraction`` of its Hertz contact time."""
    ts = sc.timestep.model_dump(mode="json")
    ts.update(value=None, fraction=fraction, of="hertz")
    return sc.with_changes(timestep=ts)


def _two_bodies(sc: Scenario, what: str) -> None:
    n, w = len(sc.particles), len(sc.walls)
    if not ((n == 2 and w == 0) or (n == 1 and w == 1)):
        raise ValueError(f"{what} needs a two-body scene (two particles, or one particle and one wall); "
                         f"this one has {n} particle(s) and {w} wall(s)")


def _gap_and_normal_speed(sc: Scenario) -> tuple[float, float]:
    """Surface gap [m] and normal approach speed [m/s] of a two-body scene at t = 0."""
    p = sc.particles
    if sc.walls:
        w = sc.walls[0]
        return w.sign * (p[0].position[w.axis] - w.offset) - p[0].radius, -w.sign * p[0].velocity[w.axis]
    d = np.array(p[1].position) - np.array(p[0].position)
    n = d / np.linalg.norm(d)
    return float(np.linalg.norm(d)) - p[0].radius - p[1].radius, float((np.array(p[0].velocity) - p[1].velocity) @ n)


def _retimed(base: Scenario, new: Scenario) -> Scenario:
    """``new`` with a run that covers its approach and as many contact times after touch as ``base`` had."""
    if new.run is None:
        return new
    gap0, vn0 = _gap_and_normal_speed(base)
    gap, vn = _gap_and_normal_speed(new)
    if not vn > 0.0:
        raise ValueError(f"the bodies do not approach (normal speed {vn:.4g} m/s)")
    after = (base.run.duration - gap0 / vn0) / base.hertz_time() if vn0 > 0.0 else 0.0
    duration = gap / vn + max(after, 1.875) * new.hertz_time()
    return new.with_changes(run={"duration": duration})


def at_angle(sc: Scenario, degrees: float) -> Scenario:
    """A one-bead-on-a-plane scene re-aimed at ``degrees`` from the wall normal, same speed.

    The tangential velocity keeps the base scene's direction (the wall's second in-plane axis if it
    has none); the run is re-timed (module docstring).
    """
    if not (len(sc.particles) == 1 and len(sc.walls) == 1):
        raise ValueError("incidence_angle needs one particle and one wall (a bead on a plane)")
    if not 0.0 <= degrees < 90.0:
        raise ValueError("allowed 0 <= angle < 90 deg (from the wall normal)")
    p, w = sc.particles[0], sc.walls[0]
    speed = math.sqrt(sum(v * v for v in p.velocity))
    th = math.radians(degrees)
    v_t, v_n = speed * math.sin(th), speed * math.cos(th)
    tang = [0.0 if k == w.axis else p.velocity[k] for k in range(3)]
    norm_t = math.sqrt(sum(c * c for c in tang))
    if norm_t == 0.0:
        tang, norm_t = [1.0 if k == (w.axis + 2) % 3 else 0.0 for k in range(3)], 1.0
    vel = [v_t * c / norm_t for c in tang]
    vel[w.axis] = -w.sign * v_n
    return _retimed(sc, sc.with_changes(particles=[p.model_dump(mode="json") | {"velocity": vel}]))


def at_speed(sc: Scenario, speed: float) -> Scenario:
    """A two-body scene with every velocity scaled so that the relative speed at t = 0 is ``speed`` [m/s]."""
    _two_bodies(sc, "impact_speed")
    if not speed > 0.0:
        raise ValueError("allowed > 0 m/s")
    v = [np.array(p.velocity, dtype=float) for p in sc.particles]
    rel = float(np.linalg.norm(v[0] - v[1] if len(v) == 2 else v[0]))
    if rel == 0.0:
        raise ValueError("impact_speed: the bodies have no relative velocity to scale")
    particles = [p.model_dump(mode="json") | {"velocity": [float(c) * speed / rel for c in p.velocity]}
                 for p in sc.particles]
    ts = sc.timestep.model_dump(mode="json")
    if ts.get("impact_velocity") is not None:
        ts["impact_velocity"] = ts["impact_velocity"] * speed / rel
    return _retimed(sc, sc.with_changes(particles=particles, timestep=ts))


def at_radius(sc: Scenario, radius: float) -> Scenario:
    """A two-body scene whose particle 0 has ``radius`` [m] (the other scaled alike), surface gaps kept."""
    _two_bodies(sc, "radius")
    if not radius > 0.0:
        raise ValueError("allowed > 0 m")
    scale = radius / sc.particles[0].radius
    ps = [p.model_dump(mode="json") for p in sc.particles]
    if sc.walls:
        w = sc.walls[0]
        ps[0]["position"][w.axis] += w.sign * (radius - sc.particles[0].radius)
    else:
        x0, x1 = (np.array(p.position, dtype=float) for p in sc.particles)
        n = (x1 - x0) / np.linalg.norm(x1 - x0)
        ps[0]["position"] = (x0 - n * (scale - 1.0) * sc.particles[0].radius).tolist()
        ps[1]["position"] = (x1 + n * (scale - 1.0) * sc.particles[1].radius).tolist()
    for p, old in zip(ps, sc.particles):
        p["radius"] = old.radius * scale
    return _retimed(sc, sc.with_changes(particles=ps))


@dataclass(frozen=True)
class Parameter:
    """A named parameter a family can vary: its unit, short label, and the transformation it applies."""

    name: str
    unit: str
    label: str
    apply: Callable[[Scenario, float], Scenario]
    doc: str


#: the named parameters of families (docs/scenario-format.md lists them)
PARAMETERS = {p.name: p for p in (
    Parameter("incidence_angle", "deg", "angle", at_angle,
              "angle of the bead's velocity from the wall normal, speed kept (one bead on one plane)"),
    Parameter("impact_speed", "m/s", "v", at_speed,
              "relative speed of the two bodies at t = 0, direction kept (two-body scenes)"),
    Parameter("radius", "m", "r", at_radius,
              "radius of particle 0, the other scaled alike, surface gaps kept (two-body scenes)"),
    Parameter("hertz_fraction", "", "dt", at_fraction,
              "timestep as a fraction of the Hertz contact time"),
)}

# ----------------------------------------------------------------------------- invariance transforms
#: the invariance checks' translation [m]: centimetres (50-100 bead radii), no component a round number
#: or a multiple of a library domain length, so the moved domain holds neither the origin nor a
#: periodic image of its old place
SHIFT = (0.0371, -0.0529, 0.0213)
#: the seed of the particle order of :func:`permuted` for scenes of more than two particles
PERMUTATION_SEED = 20261213
#: the unused material :func:`relabelled` puts first (steel: nothing in the scene is made of it)
DECOY = {"name": "decoy", "youngs_modulus": 210e9, "poisson_ratio": 0.3, "density": 7850.0}


def _renamed(sc: Scenario, suffix: str) -> dict:
    meta = sc.meta.model_dump(mode="json")
    meta["name"] = f"{sc.meta.name}-{suffix}"[:80]
    return meta


def translated(sc: Scenario, shift=SHIFT) -> Scenario:
    """The scene moved by ``shift`` [m]: domain, particles and wall points (velocities, normals and
    stage controls are relative, and stay)."""
    move = lambda v: [float(a) + float(b) for a, b in zip(v, shift, strict=True)]  # noqa: E731
    domain = sc.domain.model_dump(mode="json")
    domain.update(lo=move(domain["lo"]), hi=move(domain["hi"]))
    particles = [p.model_dump(mode="json") | {"position": move(p.position)} for p in sc.particles]
    walls = [w.model_dump(mode="json") | {"point": move(w.point)} for w in sc.walls]
    return sc.with_changes(meta=_renamed(sc, "translated"), domain=domain, particles=particles, walls=walls)


def permutation(n: int, seed: int = PERMUTATION_SEED) -> list[int]:
    """The particle order of :func:`permuted`: reversed for two particles, else a seeded shuffle."""
    import numpy as np

    return list(range(n))[::-1] if n <= 2 else [int(i) for i in np.random.default_rng(seed).permutation(n)]


def permuted(sc: Scenario, order: list[int] | None = None) -> Scenario:
    """The scene with its particles listed in ``order`` (new particle i is old ``order[i]``; default
    :func:`permutation`)."""
    order = permutation(len(sc.particles)) if order is None else list(order)
    if sorted(order) != list(range(len(sc.particles))):
        raise ValueError(f"order must be a permutation of 0..{len(sc.particles) - 1}")
    particles = [sc.particles[i].model_dump(mode="json") for i in order]
    return sc.with_changes(meta=_renamed(sc, "permuted"), particles=particles)


def relabelled(sc: Scenario) -> Scenario:
    """The same scene with other material labels: every material renamed, listed after an unused one
    (:data:`DECOY`) and in reverse order, so each used material gets another name and another index
    (the engines' type numbers); particles and walls follow their material."""
    names = {m.name: f"relabelled{k}" for k, m in enumerate(sc.materials)}
    materials = [DECOY] + [m.model_dump(mode="json") | {"name": names[m.name]} for m in reversed(sc.materials)]
    particles = [p.model_dump(mode="json") | {"material": names[p.material]} for p in sc.particles]
    walls = [w.model_dump(mode="json") | {"material": names[w.material]} for w in sc.walls]
    return sc.with_changes(meta=_renamed(sc, "relabelled"), materials=materials, particles=particles, walls=walls)


def cycle(v, turns: int = 1) -> list:
    """A vector's components after the axes turn ``turns`` times x -> y -> z -> x (a proper rotation by
    120 degrees about (1, 1, 1), so angular velocities turn like positions): ``out[(k + 1) % 3] = v[k]``."""
    t = turns % 3
    return [v[(k - t) % 3] for k in range(3)]


def axes_cycled(sc: Scenario, turns: int = 1) -> Scenario:
    """The whole scene turned so that x becomes y, y becomes z, z becomes x (``turns`` times): domain
    and periodic axes, positions, velocities, spins, wall points and normals, gravity, tangential wall
    motions. The vertical of the library's scenes (y) becomes z; a pair along x lies along y."""
    c = lambda v: cycle(list(v), turns)  # noqa: E731
    domain = {"lo": c(sc.domain.lo), "hi": c(sc.domain.hi), "periodic": c(sc.domain.periodic)}
    particles = [p.model_dump(mode="json") | {"position": c(p.position), "velocity": c(p.velocity),
                                               "angular_velocity": c(p.angular_velocity)} for p in sc.particles]
    walls = [w.model_dump(mode="json") | {"point": c(w.point), "normal": c(w.normal)} for w in sc.walls]
    changes = {"meta": _renamed(sc, "axes-cycled"), "domain": domain, "particles": particles, "walls": walls,
               "stages": [_cycled_stage(st.model_dump(mode="json"), c) for st in sc.stages]}
    if sc.gravity is not None:
        changes["gravity"] = {"acceleration": c(sc.gravity.acceleration)}
    return sc.with_changes(**changes)


def _cycled_stage(stage: dict, c) -> dict:
    for ctl in stage.get("walls", {}).values():
        if ctl.get("motion"):
            ctl["motion"]["tangential_velocity"] = c(ctl["motion"]["tangential_velocity"])
    return stage
