"""Stiff and extreme scenes generated from parameters: the families of the stability study, in one place.

A *family* is a base scene and one parameter swept over a list of values; each value gives one
member scene. Everything is generated here in code (the scenario format has no family mechanism
yet); each family is a base, a parameter and a value list, so it can later be written as a
scenario family without changing what it builds.

Pair families (two spheres, or one sphere and a plane, head-on unless said otherwise; glass
defaults: R = 0.4 mm, E = 65 GPa, nu = 0.25, rho = 2500 kg/m^3, closing speed 0.2 m/s, mu = 0.22,
no damping):

``stiffness``      Young's modulus 1e5 .. 1e12 Pa (at 1e5 Pa the overlap is ~12 % of R: far outside
                   Hertz's small-strain range, which the health checks flag)
``size-ratio``     R1 / R2 = 1 .. 10 (R1 = 0.4 mm)
``density-ratio``  rho2 / rho1 = 1 .. 1000 (the partner is denser; the lighter bead sets T_R)
``high-speed``     closing speed chosen for a peak overlap of 0.1 .. 5 % of R (5 % is ~53 m/s)
``friction``       mu = 0 .. 1, a bead striking a plane at 45 degrees, 0.2 m/s

Packing families (the library's smoke oedometric cell, oedo-smoke-55kpa, seed 1):

``packing-stiffness``   E = 6.5e9 .. 1e12 Pa
``packing-size-ratio``  large / small radius 4/3 (the library's) .. 10, equal numbers
``packing-timestep``    the library scene itself; its members differ only in dt

Every member's timestep is set by the study (:func:`at_rayleigh`); the Hertz contact time at the
member's impact speed is what :func:`hertz_time` gives, so a timestep can be read relative to both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from . import physics
from .loader import library_path, scenario_from_dict
from .model import Scenario

#: glass, the library's bead (R = 0.4 mm) and the pair scenes' closing speed
GLASS = {"youngs_modulus": 65e9, "poisson_ratio": 0.25, "density": 2500.0}
RADIUS = 4e-4
SPEED = 0.2
FRICTION = 0.22
#: surface gap at t = 0, as a fraction of the smaller radius (the library's pairs: 2e-7 m at R = 0.4 mm)
GAP = 5e-4
#: a pair run lasts the approach and this many elastic contact times (a coarse dt lengthens a contact)
CONTACT_TIMES = 3.0
#: the packing family's base scene and the cap on its servo stage [s] (the approach always runs whole)
PACKING_BASE = "oedo-smoke-55kpa"
#: packing fraction the approach stage drives the beads to (docs/protocols.md: the library's 0.58)
APPROACH_FRACTION = 0.58


def at_rayleigh(sc: Scenario, fraction: float) -> Scenario:
    """The scene with dt = ``fraction`` x its Rayleigh time (``stability_study`` set above 1)."""
    if not (isinstance(fraction, (int, float)) and math.isfinite(fraction) and fraction > 0):
        raise ValueError(f"timestep fraction of the Rayleigh time = {fraction!r}: must be a positive number")
    ts = {"fraction": float(fraction), "of": "rayleigh", "stability_study": bool(fraction > 1.0)}
    if sc.timestep.impact_velocity is not None:
        ts["impact_velocity"] = sc.timestep.impact_velocity
    return sc.with_changes(timestep=ts)


def speed_for_overlap(overlap_fraction: float, radius: float = RADIUS, material: dict = GLASS) -> float:
    """Closing speed of two identical beads whose elastic Hertz impact peaks at ``overlap_fraction`` R.

    Inverts ``delta_max = (15 m* v^2 / (16 Y* sqrt(R*)))^(2/5)`` (:func:`physics.hertz_max_overlap`).
    """
    y = physics.effective_youngs_modulus(material["youngs_modulus"], material["poisson_ratio"],
                                         material["youngs_modulus"], material["poisson_ratio"])
    m_star = physics.sphere_mass(radius, material["density"]) / 2.0
    delta = overlap_fraction * radius
    return math.sqrt(delta**2.5 * 16.0 * y * math.sqrt(radius / 2.0) / (15.0 * m_star))


# ============================================================================ pair scenes
@dataclass(frozen=True)
class PairSpec:
    """A head-on pair of spheres (or a sphere and a plane at ``angle``): what a pair family varies."""

    name: str
    radius: float = RADIUS
    size_ratio: float = 1.0
    youngs_modulus: float = GLASS["youngs_modulus"]
    poisson_ratio: float = GLASS["poisson_ratio"]
    density: float = GLASS["density"]
    density_ratio: float = 1.0
    speed: float = SPEED
    friction: float = FRICTION
    #: incidence on a plane [deg from its normal]; None: two spheres head-on
    angle: float | None = None

    def materials(self) -> list[dict]:
        base = {"youngs_modulus": self.youngs_modulus, "poisson_ratio": self.poisson_ratio}
        mats = [{"name": "a", **base, "density": self.density}]
        if self.density_ratio != 1.0:
            mats.append({"name": "b", **base, "density": self.density * self.density_ratio})
        return mats


def _contact_time(spec: PairSpec, r2: float | None, m1: float, m2: float | None) -> float:
    y = physics.effective_youngs_modulus(spec.youngs_modulus, spec.poisson_ratio, spec.youngs_modulus,
                                         spec.poisson_ratio)
    r_star, m_star = physics.effective_radius(spec.radius, r2), physics.effective_mass(m1, m2)
    normal = spec.speed * (1.0 if spec.angle is None else math.cos(math.radians(spec.angle)))
    return physics.hertz_contact_time(y, r_star, m_star, normal)


def _two_spheres(spec: PairSpec) -> tuple[list[dict], list[dict], float]:
    r1, r2 = spec.radius, spec.radius / spec.size_ratio
    mats = spec.materials()
    m1 = physics.sphere_mass(r1, mats[0]["density"])
    m2 = physics.sphere_mass(r2, mats[-1]["density"])
    gap = GAP * min(r1, r2)
    v1, v2 = spec.speed * m2 / (m1 + m2), -spec.speed * m1 / (m1 + m2)  # centre of mass at rest
    parts = [{"position": [-r1 - gap / 2, 0.0, 0.0], "radius": r1, "velocity": [v1, 0.0, 0.0], "material": "a"},
             {"position": [r2 + gap / 2, 0.0, 0.0], "radius": r2, "velocity": [v2, 0.0, 0.0],
              "material": mats[-1]["name"]}]
    return parts, [], gap / spec.speed + CONTACT_TIMES * _contact_time(spec, r2, m1, m2)


def _on_plane(spec: PairSpec) -> tuple[list[dict], list[dict], float]:
    r = spec.radius
    th = math.radians(spec.angle)
    vn, vt = spec.speed * math.cos(th), spec.speed * math.sin(th)
    gap = GAP * r
    parts = [{"position": [0.0, r + gap, 0.0], "radius": r, "velocity": [vt, -vn, 0.0], "material": "a"}]
    walls = [{"name": "floor", "point": [0.0, 0.0, 0.0], "normal": [0, 1, 0], "material": "a"}]
    m = physics.sphere_mass(r, spec.density)
    return parts, walls, gap / vn + CONTACT_TIMES * _contact_time(spec, None, m, None)


def pair_scene(spec: PairSpec, fraction: float = 0.25) -> Scenario:
    """The pair of ``spec`` at dt = ``fraction`` T_R, lasting the approach and 3 contact times."""
    parts, walls, duration = (_two_spheres if spec.angle is None else _on_plane)(spec)
    reach = 4.0 * spec.radius + spec.speed * duration
    lo = [-reach, -reach, -reach] if not walls else [-reach, -spec.radius, -reach]
    data = {
        "meta": {"name": spec.name, "description": f"stability family member: {spec}",
                 "assumptions": ["generated by demxval.scenarios.extremes (a stiff or extreme case)"]},
        "domain": {"lo": lo, "hi": [reach, reach, reach]},
        "materials": spec.materials(), "particles": parts, "walls": walls,
        "contact": {"model": "hertz_mindlin", "friction": spec.friction},
        "timestep": {"fraction": float(fraction), "of": "rayleigh", "stability_study": bool(fraction > 1.0)},
        "run": {"duration": duration},
        "probes": [{"kind": "particles", "fields": ["position", "velocity", "angular_velocity", "force"], "every": 1}],
    }
    return scenario_from_dict(data, f"extremes.pair_scene({spec.name})")


# ============================================================================ packing scenes
def _approach_duration(data: dict) -> float:
    """Time the approach stage needs to bring the top wall to APPROACH_FRACTION (docs/protocols.md)."""
    ps = data["particle_sets"][0]
    counts = [ps["count"] * f for f in ps["fractions"]]
    solid = sum(n * 4.0 / 3.0 * math.pi * r**3 for n, r in zip(counts, ps["radii"]))
    lo, hi = data["domain"]["lo"], data["domain"]["hi"]
    area = (hi[0] - lo[0]) * (hi[2] - lo[2])
    top = next(w for w in data["walls"] if w["name"] == "top")["point"][1]
    speed = data["stages"][0]["walls"]["top"]["motion"]["velocity"]
    return (top - solid / (area * APPROACH_FRACTION)) / speed


def _particle_set(source: dict) -> dict:
    """The ``[[particle_sets]]`` entry that generated a scene's particles (from its ``sources``)."""
    keep = ("material", "count", "seed", "radii", "fractions", "fraction_of", "region", "velocity", "max_attempts")
    return {k: source[k] for k in keep if source.get(k) is not None}


def packing_member(name: str, *, youngs_modulus: float | None = None, size_ratio: float | None = None,
                   seed: int = 1, compress_cap: float | None = None, base: str = PACKING_BASE) -> Scenario:
    """The library's smoke cell with E and/or the large/small radius ratio changed (equal numbers).

    The approach lasts what brings the top wall to the library's packing fraction 0.58 for the
    member's bead volume; ``compress_cap`` [s] shortens the servo stage (a stability run needs the
    collisions, not a packing at rest).
    """
    from .loader import load_scenario

    data = load_scenario(library_path(base)).model_dump(mode="json")
    ps = _particle_set(data.pop("sources")[0])
    data.pop("particles")
    data["meta"]["name"] = name
    ps["seed"] = int(seed)
    if youngs_modulus is not None:
        data["materials"][0]["youngs_modulus"] = float(youngs_modulus)
    if size_ratio is not None:
        big = max(ps["radii"])
        ps["radii"] = [big / float(size_ratio), big]
    data["particle_sets"] = [ps]
    data["stages"][0]["duration"] = _approach_duration(data)
    if compress_cap is not None:
        data["stages"][1]["duration"] = min(data["stages"][1]["duration"], float(compress_cap))
    return scenario_from_dict(data, f"extremes.packing_member({name})")


# ============================================================================ families
@dataclass(frozen=True)
class Family:
    """A base scene and one parameter swept over ``values``: each value is a member scene.

    Attributes
    ----------
    name : str
        The family's name (``stiffness``, ``packing-size-ratio``, ...).
    kind : str
        "pair" or "packing".
    parameter, unit : str
        What the values are (for tables and plot axes).
    values : tuple of float
        The members' parameter values, in order.
    build : callable
        ``build(value, name)`` -> the member scene (at dt = 0.25 T_R; the study sets dt).
    log_axis : bool
        Whether the parameter is plotted on a log axis.
    """

    name: str
    kind: str
    parameter: str
    unit: str
    values: tuple[float, ...]
    build: Callable[[float, str], Scenario] = field(repr=False)
    log_axis: bool = True

    def member_name(self, value: float) -> str:
        """A scene name for the member: ``<family>-<value>`` (3 significant digits)."""
        return f"{self.name}-{value:.3g}".replace("+", "")

    def members(self) -> list[tuple[float, Scenario]]:
        """(value, scene) of every member; ``ValueError`` for a family without members."""
        if not self.values:
            raise ValueError(f"family {self.name!r} has no members: give at least one value of {self.parameter}")
        return [(float(v), self.build(float(v), self.member_name(float(v)))) for v in self.values]

    def with_values(self, values) -> "Family":
        """The same family over other values (checked when the members are built)."""
        return Family(self.name, self.kind, self.parameter, self.unit, tuple(values), self.build, self.log_axis)


def _pair_family(name, parameter, unit, values, field_name, log_axis=True, **fixed) -> Family:
    def build(v, member):
        return pair_scene(PairSpec(member, **fixed, **{field_name: v}))

    return Family(name, "pair", parameter, unit, tuple(values), build, log_axis)


def _overlap_member(v: float, member: str) -> Scenario:
    return pair_scene(PairSpec(member, speed=speed_for_overlap(v)))


#: compress stage cap of the packing families' runs [s]: long enough for the gas to meet the servo
#: (the collisions that blow up come in the approach and the first ms), short enough for bisection
PACKING_CAP = 1e-3

FAMILIES = {
    "stiffness": _pair_family("stiffness", "Young's modulus", "Pa", (1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12),
                              "youngs_modulus"),
    "size-ratio": _pair_family("size-ratio", "radius ratio R1/R2", "1", (1.0, 2.0, 5.0, 10.0), "size_ratio"),
    "density-ratio": _pair_family("density-ratio", "density ratio rho2/rho1", "1", (1.0, 10.0, 100.0, 1000.0),
                                  "density_ratio"),
    "high-speed": Family("high-speed", "pair", "peak overlap / R (elastic Hertz)", "1",
                         (0.001, 0.005, 0.01, 0.02, 0.05), _overlap_member),
    "friction": _pair_family("friction", "friction coefficient", "1", (0.0, 0.25, 0.5, 0.75, 1.0), "friction",
                             log_axis=False, angle=45.0),
    "packing-stiffness": Family("packing-stiffness", "packing", "Young's modulus", "Pa", (6.5e9, 6.5e10, 1e12),
                                lambda v, m: packing_member(m, youngs_modulus=v, compress_cap=PACKING_CAP)),
    "packing-size-ratio": Family("packing-size-ratio", "packing", "radius ratio large/small", "1",
                                 (4.0 / 3.0, 3.0, 10.0),
                                 lambda v, m: packing_member(m, size_ratio=v, compress_cap=PACKING_CAP)),
}


def get_family(name: str, values=None) -> Family:
    """A family by name (over ``values`` if given); ``ValueError`` naming the known ones."""
    if name not in FAMILIES:
        raise ValueError(f"unknown family {name!r}; known: {', '.join(FAMILIES)}")
    fam = FAMILIES[name]
    return fam if values is None else fam.with_values(values)


def impact_speed(sc: Scenario) -> float:
    """The speed a scene's contacts are made at: the initial closing speed, or, in a packing, twice the
    approach wall's speed (beads swept by the wall meet at up to ~2 v_a, docs/protocols.md)."""
    from .checks import closing_speed

    v = sc.timestep.impact_velocity or closing_speed(sc)
    if v > 0:
        return float(v)
    walls = [abs(c.motion.velocity) for st in sc.stages for c in st.walls.values() if c.motion is not None]
    if not walls:
        raise ValueError(f"{sc.meta.name}: nothing approaches at t = 0 and no wall moves: no impact speed")
    return 2.0 * max(walls)


def hertz_time(sc: Scenario) -> float:
    """Shortest elastic Hertz contact time of the scene's contact kinds at :func:`impact_speed` [s]."""
    from .checks import hertz_time as contact_time

    ts = sc.timestep.model_dump(mode="json") | {"impact_velocity": impact_speed(sc)}
    return contact_time(sc.with_changes(timestep=ts))


def dt_fractions(lo: float, hi: float, n: int) -> tuple[float, ...]:
    """``n`` timesteps from ``lo`` to ``hi`` (fractions of T_R), evenly spaced in log; ``ValueError``
    for an empty or negative range."""
    check_range("dt range", lo, hi)
    if not (isinstance(n, int) and n >= 2):
        raise ValueError(f"dt series: {n!r} points; at least 2 are needed")
    return tuple(float(lo * (hi / lo) ** (k / (n - 1))) for k in range(n))


def check_range(what: str, lo: float, hi: float) -> None:
    """``ValueError`` unless 0 < lo < hi (finite), naming ``what`` and the values."""
    ok = all(isinstance(x, (int, float)) and math.isfinite(x) for x in (lo, hi)) and 0 < lo < hi
    if not ok:
        raise ValueError(f"{what} = [{lo!r}, {hi!r}] (x T_Rayleigh): needs 0 < low < high "
                         f"(an empty or negative range has no timestep in it)")
