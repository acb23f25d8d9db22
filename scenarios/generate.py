"""Particle generation (deterministic from a seed) and the input forms that resolve to particles.

A scenario file may give particles three ways; all end as the explicit ``particles`` list the
model holds, so that the hash identifies exactly what every engine is given:

``[[particles]]``
    explicit spheres;
``[[particle_sets]]``
    generated: a size distribution (by number or by volume fraction) placed at random without
    overlap in a region (random sequential addition, numpy ``default_rng(seed)``);
``[packing]``
    loaded from a neutral packing file (``scenarios/packing.py``), with the walls moved to where
    the packing left them.

What was generated or loaded is recorded in ``sources`` (provenance; not re-applied on reload).
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import FieldErrors, format_validation_error
from .model import MAX_ITEMS, MAX_PARTICLES, Domain, Int, Name, Particle, Real, Wall
from .show import shown
from .units import Length, Velocity

#: bump when the placement algorithm changes (the generated particles would change)
GENERATOR_VERSION = "rsa/1"


class Region(BaseModel):
    """An axis-aligned box inside the domain."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
    lo: tuple[Length, Length, Length]
    hi: tuple[Length, Length, Length]


#: most tries per sphere (default 1000): a crowded set fails after at most count x this many
MAX_ATTEMPTS = 10_000


class ParticleSet(BaseModel):
    """A generated set of spheres of one material."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
    material: Name
    count: Annotated[Int, Field(ge=1, le=MAX_PARTICLES)]
    seed: Annotated[Int, Field(ge=0, le=2**63 - 1)]
    radii: Annotated[tuple[Annotated[Length, Field(gt=0.0)], ...], Field(min_length=1, max_length=MAX_ITEMS)]
    fractions: Annotated[tuple[Annotated[Real, Field(gt=0.0, le=1.0)], ...], Field(min_length=1, max_length=MAX_ITEMS)]
    fraction_of: Literal["number", "volume"]
    region: Region | None = None
    velocity: tuple[Velocity, Velocity, Velocity] = (0.0, 0.0, 0.0)
    max_attempts: Annotated[Int, Field(ge=1, le=MAX_ATTEMPTS)] = 1000

    @model_validator(mode="after")
    def _fractions(self) -> "ParticleSet":
        if len(self.fractions) != len(self.radii):
            raise ValueError(f"fractions = {list(self.fractions)}: {len(self.fractions)} values for {len(self.radii)} radii")
        if abs(sum(self.fractions) - 1.0) > 1e-9:
            raise ValueError(f"fractions = {list(self.fractions)}: they sum to {sum(self.fractions)!r}, not 1")
        return self


def counts(ps: ParticleSet) -> list[int]:
    """Number of spheres of each radius: number fractions as given, or ``n_i ~ f_i / r_i^3``
    for volume fractions; rounded by largest remainder so that they sum to ``count``."""
    w = np.array(ps.fractions, dtype=float)
    if ps.fraction_of == "volume":
        w = w / np.array(ps.radii) ** 3
    exact = ps.count * w / w.sum()
    n = np.floor(exact).astype(int)
    for k in np.argsort(-(exact - n))[: ps.count - n.sum()]:
        n[k] += 1
    return [int(x) for x in n]


def _region(ps: ParticleSet, domain: dict, walls: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.array(domain["lo"], float), np.array(domain["hi"], float)
    if ps.region is not None:
        lo, hi = np.maximum(lo, ps.region.lo), np.minimum(hi, ps.region.hi)
    for w in walls:  # stay on the particles' side of every plane
        k = int(np.flatnonzero(w["normal"])[0])
        if w["normal"][k] > 0:
            lo[k] = max(lo[k], w["point"][k])
        else:
            hi[k] = min(hi[k], w["point"][k])
    return lo, hi


def place(ps: ParticleSet, domain: dict, walls: list[dict], existing: np.ndarray, existing_r: np.ndarray) -> list[dict]:
    """Random sequential addition of the set, largest spheres first, none overlapping another,
    a wall or (on non-periodic axes) the box.

    Raises
    ------
    ValueError
        If a sphere finds no free place in ``max_attempts`` tries (the region is too full).
    """
    rng = np.random.default_rng(ps.seed)
    lo, hi = _region(ps, domain, walls)
    per = np.array(domain.get("periodic", (False, False, False)), bool)
    ext = np.array(domain["hi"], float) - np.array(domain["lo"], float)
    radii = [r for r, n in sorted(zip(ps.radii, counts(ps)), reverse=True) for _ in range(n)]
    n0 = len(existing_r)
    P = np.zeros((n0 + len(radii), 3))
    R = np.zeros(n0 + len(radii))
    P[:n0], R[:n0] = existing, existing_r
    wrap = np.where(per, ext, np.inf)  # minimum image on periodic axes only
    out = []
    for i, r in enumerate(radii):
        a, b = np.where(per, lo, lo + r), np.where(per, hi, hi - r)
        if np.any(b <= a):
            raise ValueError(f"radius {r} m does not fit in the region {lo.tolist()} .. {hi.tolist()}")
        n = n0 + i
        for _ in range(ps.max_attempts):
            x = a + rng.random(3) * (b - a)
            d = np.abs(P[:n] - x)
            d = np.minimum(d, wrap - d)
            if n == 0 or np.all(np.einsum("ij,ij->i", d, d) >= (R[:n] + r) ** 2):
                break
        else:
            raise ValueError(f"could place only {i} of {len(radii)} spheres in {ps.max_attempts} attempts each: "
                             f"the region is too full for random placement (lower count or enlarge the region)")
        P[n], R[n] = x, r
        out.append({"position": [float(c) for c in x], "radius": float(r), "velocity": list(ps.velocity),
                    "material": ps.material})
    return out


def resolve(data: dict, base_dir=None) -> dict:
    """Turn ``particle_sets`` and ``packing`` into explicit particles; returns a new dict.

    What generation reads (the domain, the walls, the explicit particles, each set) is validated
    by the scenario's own models first, so every problem is a message with its field path.

    Raises
    ------
    FieldErrors
        With the field paths, for an invalid set, packing or part they need.
    """
    data = dict(data)
    sets, packing = data.pop("particle_sets", None), data.pop("packing", None)
    if sets is None and packing is None:
        return data
    if not isinstance(sets, (list, tuple, type(None))) or len(sets or ()) > MAX_ITEMS:
        raise FieldErrors([f"particle_sets = {shown(sets)}: a list of at most {MAX_ITEMS} tables"])
    domain = _checked(Domain, data.get("domain"), "domain")
    walls = [_checked(Wall, w, f"walls[{i}]") for i, w in enumerate(_items(data, "walls"))]
    particles = list(_items(data, "particles"))
    existing = [_checked(Particle, p, f"particles[{i}]") for i, p in enumerate(particles)]
    sources = list(_items(data, "sources"))
    if packing is not None:
        from .packing import apply_packing

        try:
            particles, data["walls"], src = apply_packing(packing, data, base_dir)
        except ValueError as err:
            raise FieldErrors([str(err)]) from None
        existing = [_checked(Particle, p, f"particles[{i}] (from packing.file)") for i, p in enumerate(particles)]
        sources.append(src)
    dom = {"lo": list(domain.lo), "hi": list(domain.hi), "periodic": domain.periodic}
    si_walls = [{"point": list(w.point), "normal": list(w.normal)} for w in walls]
    for k, raw in enumerate(sets or ()):
        ps = _checked(ParticleSet, raw, f"particle_sets[{k}]")
        if len(existing) + ps.count > MAX_PARTICLES:
            raise FieldErrors([f"particle_sets[{k}].count = {ps.count}: {len(existing) + ps.count} particles in all; "
                               f"at most {MAX_PARTICLES}"])
        ex = np.array([p.position for p in existing], float).reshape(-1, 3)
        try:
            new = place(ps, dom, si_walls, ex, np.array([p.radius for p in existing], float))
        except ValueError as err:
            raise FieldErrors([f"particle_sets[{k}]: {err}"]) from None
        particles += new
        existing += [Particle.model_validate(p) for p in new]
        sources.append({"kind": "particle_set", "generator": GENERATOR_VERSION, **ps.model_dump(mode="json"),
                        "counts": counts(ps)})
    data["particles"], data["sources"] = particles, sources
    return data


def _checked(model, raw, path: str):
    """``model.model_validate(raw)``, its errors as :class:`FieldErrors` under ``path``."""
    if not isinstance(raw, dict):
        raise FieldErrors([f"{path} = {shown(raw)}: expected a table of fields" if raw is not None
                           else f"{path}: required field is missing"])
    try:
        return model.model_validate(raw)
    except ValidationError as err:
        raise FieldErrors(format_validation_error(err, path)) from None


def _items(data: dict, name: str) -> list:
    """The list under ``name`` (empty if absent); :class:`FieldErrors` if it is not a list."""
    value = data.get(name, [])
    if not isinstance(value, (list, tuple)):
        raise FieldErrors([f"{name} = {shown(value)}: expected a list"])
    return list(value)
