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
    m = sc.material(p.material)
    y = effective_youngs_modulus(m.youngs_modulus, m.poisson_ratio, *sc.wall_moduli(w))
    t_c = hertz_contact_time(y, p.radius, sc.particle_mass(0), v_n)
    meta = sc.meta.model_dump(mode="json")
    meta["name"] = f"{sc.meta.name}-{degrees:g}deg"
    particles = [p.model_dump(mode="json") | {"velocity": vel}]
    return sc.with_changes(meta=meta, particles=particles, run={"duration": (gap / v_n + 1.5 * t_c) * 1.25})

