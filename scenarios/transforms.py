"""Scene transformations the studies share: the same scene at another timestep or incidence angle."""

from __future__ import annotations

import math

from .model import Scenario


def at_fraction(sc: Scenario, fraction: float) -> Scenario:
    """The scene with its timestep set to ``fraction`` of its Hertz contact time."""
    ts = sc.timestep.model_dump(mode="json")
    ts.update(value=None, fraction=fraction, of="hertz")
    return sc.with_changes(timestep=ts)



def at_angle(sc: Scenario, degrees: float) -> Scenario:
    """A one-bead-on-a-plane scene re-aimed at ``degrees`` from the wall normal, same speed.

    The tangential velocity keeps the base scene's direction; the run lasts the approach, 1.5 elastic contact
    times at the new normal speed and a margin of a quarter of that.
    """
    from .physics import effective_youngs_modulus, hertz_contact_time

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
    gap = w.sign * (p.position[w.axis] - w.offset) - p.radius
    m, mw = sc.material(p.material), sc.material(w.material)
    y = effective_youngs_modulus(m.youngs_modulus, m.poisson_ratio, mw.youngs_modulus, mw.poisson_ratio)
    t_c = hertz_contact_time(y, p.radius, sc.particle_mass(0), v_n)
    meta = sc.meta.model_dump(mode="json")
    meta["name"] = f"{sc.meta.name}-{degrees:g}deg"
    particles = [p.model_dump(mode="json") | {"velocity": vel}]
    return sc.with_changes(meta=meta, particles=particles, run={"duration": (gap / v_n + 1.5 * t_c) * 1.25})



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
