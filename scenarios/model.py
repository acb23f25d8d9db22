"""The scenario: frozen, validated, SI-only description of one DEM experiment.

A scenario knows nothing of engines. Optional parts (walls, damping, rolling resistance, drag,
gravity) are absent rather than zero, and :meth:`Scenario.features` lists what a scene uses so
that adapters emit only that. See ``docs/scenario-format.md`` for the field reference.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from functools import cached_property
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from . import physics
from .units import (
    AngularVelocity, DampingCoefficient, Density, Frequency, Length, Pressure, Time, Velocity, Acceleration,
)

#: every feature a scene can use (see Scenario.features) -> what it means
FEATURES = {
    "sphere": "spherical particles",
    "hertz_mindlin": "Hertz normal + simplified Mindlin tangential contact, Coulomb limit",
    "wall.plane": "fixed rigid plane walls (R* = R, infinite mass)",
    "periodic": "periodic boundaries on at least one axis",
    "damping.tensile_allowed": "viscous contact damping, normal force may turn attractive",
    "damping.tensile_clamped": "viscous contact damping, normal force clamped at zero",
    "rolling.constant_directional_torque": "rolling resistance T = mu_r |Fn| R dw/|dw|",
    "drag": "global viscous drag F = -gamma u",
    "gravity": "uniform gravity",
    "polydisperse": "several radii or materials",
    "initial_spin": "non-zero initial angular velocities",
    "probe.walls": "recording wall forces",
    "stages": "a protocol of ordered stages, each ending in a neutral packing file",
    "wall.servo": "a wall servo-controlled to a target normal stress, with a velocity limit",
    "wall.motion": "a wall moving along its normal at a constant velocity",
    "wall.oscillation": "a wall displaced sinusoidally along its normal",
    "wall.shear": "a wall translating in its own plane (simple shear)",
    "stage.until": "a stage that ends early when the packing is at rest / at the target stress",
}

Name = Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,39}$")]
Vec3 = tuple[float, float, float]
AXES = "xyz"


class Frozen(BaseModel):
    """Base of every scenario model: immutable, unknown fields rejected."""

    model_config = ConfigDict(frozen=True, extra="forbid")


class Meta(Frozen):
    """Identity and provenance of a scenario."""

    name: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_.-]{0,79}$")]
    description: str = ""
    #: choices the scene makes where the reference is silent (see seed NOTES.md "assumed")
    assumptions: tuple[str, ...] = ()


class Domain(Frozen):
    """Axis-aligned simulation box; ``periodic`` per axis (x, y, z)."""

    lo: tuple[Length, Length, Length]
    hi: tuple[Length, Length, Length]
    periodic: tuple[bool, bool, bool] = (False, False, False)

    @model_validator(mode="after")
    def _ordered(self) -> "Domain":
        for k in range(3):
            if not self.hi[k] > self.lo[k]:
                raise ValueError(
                    f"domain.hi[{k}] = {self.hi[k]!r} m must exceed domain.lo[{k}] = {self.lo[k]!r} m"
                )
        return self


class Material(Frozen):
    """An isotropic elastic solid."""

    name: Name
    youngs_modulus: Annotated[Pressure, Field(gt=0)]
    poisson_ratio: Annotated[float, Field(gt=-1.0, lt=0.5)]
    density: Annotated[Density, Field(gt=0)]


class Particle(Frozen):
    """One sphere, given explicitly."""

    position: tuple[Length, Length, Length]
    radius: Annotated[Length, Field(gt=0)]
    velocity: tuple[Velocity, Velocity, Velocity] = (0.0, 0.0, 0.0)
    angular_velocity: tuple[AngularVelocity, AngularVelocity, AngularVelocity] = (0.0, 0.0, 0.0)
    material: Name


class Wall(Frozen):
    """A fixed rigid plane of infinite extent and mass; ``normal`` points into the particles."""

    name: Name
    kind: Literal["plane"] = "plane"
    point: tuple[Length, Length, Length]
    normal: Vec3
    material: Name

    @field_validator("normal")
    @classmethod
    def _axis_aligned(cls, v: Vec3) -> Vec3:
        nonzero = [k for k in range(3) if v[k] != 0.0]
        if len(nonzero) != 1:
            raise ValueError(
                f"normal {list(v)} is not along one axis; planes must be axis-aligned, "
                "e.g. [0, 1, 0] or [0, -1, 0]"
            )
        k = nonzero[0]
        out = [0.0, 0.0, 0.0]
        out[k] = math.copysign(1.0, v[k])
        return tuple(out)

    @property
    def axis(self) -> int:
        """Index (0, 1, 2) of the axis the plane is normal to."""
        return next(k for k in range(3) if self.normal[k] != 0.0)

    @property
    def sign(self) -> float:
        """+1 if the normal points along +axis, -1 otherwise."""
        return self.normal[self.axis]

    @property
    def offset(self) -> float:
        """Coordinate of the plane along its axis."""
        return self.point[self.axis]


class Damping(Frozen):
    """Normal and tangential viscous damping of the Hertz-Mindlin contact.

    ``restitution`` is the coefficient of restitution e that sets the damping ratio
    beta = -ln e / sqrt(ln^2 e + pi^2) (see :func:`physics.beta_from_restitution`).
    ``tensile`` says whether the damped normal force may turn attractive at the end of a
    contact ("allowed", the LIGGGHTS default and the paper's model) or is clamped at zero.
    """

    restitution: Annotated[float, Field(gt=0.0, le=1.0)]
    tensile: Literal["allowed", "clamped"] = "allowed"


class Rolling(Frozen):
    """Rolling resistance: constant directional torque T = mu_r |Fn| R dw/|dw|."""

    model: Literal["constant_directional_torque"] = "constant_directional_torque"
    coefficient: Annotated[float, Field(ge=0.0)]


class Contact(Frozen):
    """Hertz normal + simplified Mindlin tangential contact with a Coulomb limit."""

    model: Literal["hertz_mindlin"] = "hertz_mindlin"
    friction: Annotated[float, Field(ge=0.0)]
    damping: Damping | None = None
    rolling: Rolling | None = None


class Drag(Frozen):
    """Global viscous drag on every particle, F = -gamma u."""

    coefficient: Annotated[DampingCoefficient, Field(gt=0.0)]


class Gravity(Frozen):
    """Uniform body acceleration."""

    acceleration: tuple[Acceleration, Acceleration, Acceleration]


class Timestep(Frozen):
    """Either ``value`` [s], or ``fraction`` of the Rayleigh or Hertz contact time (``of``).

    The Hertz contact time is the shortest elastic contact duration among the scene's contact
    kinds at ``impact_velocity`` (default: the largest initial closing speed). A timestep above
    the Rayleigh time is refused unless ``stability_study`` is true.
    """

    value: Annotated[Time, Field(gt=0.0)] | None = None
    fraction: Annotated[float, Field(gt=0.0, le=10.0)] | None = None
    of: Literal["rayleigh", "hertz"] | None = None
    impact_velocity: Annotated[Velocity, Field(gt=0.0)] | None = None
    stability_study: bool = False

    @model_validator(mode="after")
    def _one_form(self) -> "Timestep":
        if (self.value is None) == (self.fraction is None):
            raise ValueError("timestep needs exactly one of 'value' or 'fraction' (with 'of')")
        if self.fraction is not None and self.of is None:
            raise ValueError("timestep.fraction needs timestep.of = 'rayleigh' or 'hertz'")
        if self.value is not None and self.of is not None:
            raise ValueError("timestep.of only goes with timestep.fraction, not with value")
        return self


class Run(Frozen):
    """How long to integrate."""

    duration: Annotated[Time, Field(gt=0.0)]


class Servo(Frozen):
    """Normal-stress control of a wall: each step the wall moves along its normal at
    ``v = clamp(gain * (stress - sigma_wall), -max_velocity, max_velocity)`` (positive: into the
    particles), where ``sigma_wall`` is the normal force the particles exert on the wall divided by
    the cross-section of the box normal to the wall. ``gain`` defaults to ``max_velocity / stress``
    (full speed at 100 % stress error).
    """

    stress: Annotated[Pressure, Field(gt=0.0)]
    max_velocity: Annotated[Velocity, Field(gt=0.0)]
    gain: Annotated[float, Field(gt=0.0)] | None = None

    @property
    def k(self) -> float:
        """The gain in m/(s Pa)."""
        return self.gain if self.gain is not None else self.max_velocity / self.stress


class Motion(Frozen):
    """Prescribed wall motion from the start of the stage: along the normal (positive: into the
    particles) ``velocity * t + amplitude * sin(2 pi frequency t)``, and in the plane of the wall
    at ``tangential_velocity`` (a vector with no component along the normal)."""

    velocity: Velocity = 0.0
    amplitude: Annotated[Length, Field(ge=0.0)] = 0.0
    frequency: Annotated[Frequency, Field(gt=0.0)] | None = None
    tangential_velocity: tuple[Velocity, Velocity, Velocity] = (0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _consistent(self) -> "Motion":
        if (self.amplitude > 0.0) != (self.frequency is not None):
            raise ValueError("motion: amplitude and frequency go together (a sinusoid needs both)")
        return self


class WallControl(Frozen):
    """What a wall does during a stage: a servo, a prescribed motion, or (neither) stay fixed."""

    servo: Servo | None = None
    motion: Motion | None = None

    @model_validator(mode="after")
    def _one(self) -> "WallControl":
        if self.servo is not None and self.motion is not None:
            raise ValueError("a wall control has either servo or motion, not both")
        return self


class Until(Frozen):
    """Early end of a stage, checked every ``check_every`` steps: all given conditions hold.

    ``mean_speed``: sqrt(2 KE / M) of the particles below this [m/s]; ``stress_error``: every
    servo wall's stress within this relative error of its target; ``min_stress``: every wall the
    stage moves or servoes carries at least this normal stress [Pa] (an approach stage).
    """

    mean_speed: Annotated[Velocity, Field(gt=0.0)] | None = None
    stress_error: Annotated[float, Field(gt=0.0, lt=1.0)] | None = None
    min_stress: Annotated[Pressure, Field(gt=0.0)] | None = None
    check_every: Annotated[int, Field(ge=1)] = 1000

    @model_validator(mode="after")
    def _some(self) -> "Until":
        if self.mean_speed is None and self.stress_error is None and self.min_stress is None:
            raise ValueError("until needs at least one of mean_speed, stress_error, min_stress")
        return self


STAGE_KINDS = ("settle", "compress", "relax", "strain", "shear", "drive")


class Stage(Frozen):
    """One step of a protocol. Walls not named in ``walls`` stay where they are.

    ``kind`` says what the stage is for and is checked against its wall controls: compress needs a
    servo, strain a normal motion, shear a tangential motion, drive an oscillation; relax and settle
    take anything. The stage lasts ``duration`` unless ``until`` ends it earlier; its end state is
    written as a neutral packing file. ``record_every``: wall forces and positions are recorded
    every so many steps (default: 100 records over the stage).
    """

    name: Name
    kind: str
    duration: Annotated[Time, Field(gt=0.0)]
    walls: dict[str, WallControl] = {}
    until: Until | None = None
    record_every: Annotated[int, Field(ge=1)] | None = None

    @field_validator("kind")
    @classmethod
    def _known_kind(cls, v: str) -> str:
        if v not in STAGE_KINDS:
            raise ValueError(f"unknown stage kind; allowed: {list(STAGE_KINDS)}")
        return v

    @model_validator(mode="after")
    def _kind(self) -> "Stage":
        ctl = list(self.walls.values())
        need = {
            "compress": (any(c.servo for c in ctl), "a servo wall"),
            "strain": (any(c.motion and c.motion.velocity != 0.0 for c in ctl), "a wall moving along its normal"),
            "shear": (any(c.motion and any(c.motion.tangential_velocity) for c in ctl), "a wall moving in its plane"),
            "drive": (any(c.motion and c.motion.amplitude > 0.0 for c in ctl), "an oscillating wall"),
        }.get(self.kind, (True, ""))
        if not need[0]:
            raise ValueError(f"stage {self.name!r} of kind {self.kind!r} needs {need[1]}")
        return self


PARTICLE_FIELDS = ("position", "velocity", "angular_velocity", "force", "torque")
WALL_FIELDS = ("force",)


class Probe(Frozen):
    """What to record and how often (every ``every`` steps, step 0 included)."""

    kind: Literal["particles", "walls"]
    fields: tuple[str, ...]
    every: Annotated[int, Field(ge=1)] = 1

    @model_validator(mode="after")
    def _known_fields(self) -> "Probe":
        allowed = PARTICLE_FIELDS if self.kind == "particles" else WALL_FIELDS
        bad = [f for f in self.fields if f not in allowed]
        if bad or not self.fields:
            raise ValueError(
                f"probe of kind {self.kind!r} has fields {list(self.fields)}; allowed: {list(allowed)}"
            )
        return self


class Scenario(Frozen):
    """A complete scene; validated as a whole (references, geometry, timestep)."""

    meta: Meta
    domain: Domain
    materials: Annotated[tuple[Material, ...], Field(min_length=1)]
    particles: Annotated[tuple[Particle, ...], Field(min_length=1)]
    walls: tuple[Wall, ...] = ()
    contact: Contact
    drag: Drag | None = None
    gravity: Gravity | None = None
    timestep: Timestep
    run: Run | None = None
    stages: tuple[Stage, ...] = ()
    probes: Annotated[tuple[Probe, ...], Field(min_length=1)]
    #: how generated or loaded particles came to be (particle sets, packing files): provenance only
    sources: tuple[dict, ...] = ()

    # ----------------------------------------------------------------- validation
    @model_validator(mode="after")
    def _consistent(self) -> "Scenario":
        from .checks import check_scenario  # geometry checks live apart to keep this short

        check_scenario(self)
        return self

    # ----------------------------------------------------------------- lookups
    def material(self, name: str) -> Material:
        """The material called ``name``."""
        return next(m for m in self.materials if m.name == name)

    def particle_mass(self, i: int) -> float:
        """Mass of particle ``i`` [kg]."""
        p = self.particles[i]
        return physics.sphere_mass(p.radius, self.material(p.material).density)

    # ----------------------------------------------------------------- derived
    def features(self) -> frozenset[str]:
        """The capabilities this scene needs from an engine (see adapters' declarations)."""
        f = {"sphere", "hertz_mindlin"}
        if self.walls:
            f.add("wall.plane")
        if any(self.domain.periodic):
            f.add("periodic")
        if self.contact.damping is not None:
            f.add(f"damping.tensile_{self.contact.damping.tensile}")
        if self.contact.rolling is not None:
            f.add("rolling.constant_directional_torque")
        if self.drag is not None:
            f.add("drag")
        if self.gravity is not None:
            f.add("gravity")
        if len({p.radius for p in self.particles}) > 1 or len(self.materials) > 1:
            f.add("polydisperse")
        if any(p.angular_velocity != (0.0, 0.0, 0.0) for p in self.particles):
            f.add("initial_spin")
        if any(pr.kind == "walls" for pr in self.probes):
            f.add("probe.walls")
        if self.stages:
            f.add("stages")
        for st in self.stages:
            if st.until is not None:
                f.add("stage.until")
            for c in st.walls.values():
                if c.servo is not None:
                    f.add("wall.servo")
                if c.motion is not None:
                    m = c.motion
                    f.update(k for k, on in (("wall.motion", m.velocity != 0.0), ("wall.oscillation", m.amplitude > 0.0),
                                             ("wall.shear", any(m.tangential_velocity))) if on)
        return frozenset(f)

    # Derived values are cached on the instance (the model is frozen; cached_property values live
    # in the instance __dict__, outside the fields, so dumps, equality and hashes ignore them): a
    # scene of 900 beads took 4 ms per ``dt``, asked for hundreds of times while reading a run.
    def rayleigh_time(self) -> float:
        """Shortest Rayleigh time over the scene's particles [s]."""
        return self._rayleigh_time

    @cached_property
    def _rayleigh_time(self) -> float:
        kinds = {(p.radius, p.material) for p in self.particles}
        return min(physics.rayleigh_time(r, m.density, m.youngs_modulus, m.poisson_ratio)
                   for r, name in kinds for m in [self.material(name)])

    def hertz_time(self) -> float:
        """Shortest elastic Hertz contact time among the scene's contact kinds [s]."""
        return self._hertz_time

    @cached_property
    def _hertz_time(self) -> float:
        from .checks import hertz_time

        return hertz_time(self)

    @cached_property
    def dt(self) -> float:
        """The timestep in seconds, resolved from value or fraction."""
        ts = self.timestep
        if ts.value is not None:
            return ts.value
        base = self.rayleigh_time() if ts.of == "rayleigh" else self.hertz_time()
        return ts.fraction * base

    @property
    def n_steps(self) -> int:
        """Number of timesteps to cover ``run.duration``, or all stages at their full duration."""
        if self.run is not None:
            return self.steps_for(self.run.duration)
        return sum(self.stage_steps(st) for st in self.stages)

    def steps_for(self, duration: float) -> int:
        """Timesteps that cover ``duration`` (rounded up, at least one)."""
        return max(1, math.ceil(duration / self.dt - 1e-9))

    def stage_steps(self, stage: "Stage") -> int:
        """Most timesteps a stage can take."""
        return self.steps_for(stage.duration)

    def cross_section(self, wall: "Wall") -> float:
        """Area of the box normal to a wall's axis [m^2] (the area its stress is over)."""
        ext = [h - l for h, l in zip(self.domain.hi, self.domain.lo)]
        return math.prod(e for k, e in enumerate(ext) if k != wall.axis)

    def wall(self, name: str) -> "Wall":
        """The wall called ``name``."""
        return next(w for w in self.walls if w.name == name)

    def positions(self) -> np.ndarray:
        """Initial positions, shape (N, 3)."""
        return np.array([p.position for p in self.particles], dtype=float)

    def radii(self) -> np.ndarray:
        """Radii, shape (N,)."""
        return np.array([p.radius for p in self.particles], dtype=float)

    # ----------------------------------------------------------------- identity
    def canonical_json(self) -> str:
        """Sorted-key compact JSON of the validated (SI) scene: the basis of its hash."""
        return self._canonical_json

    @cached_property
    def _canonical_json(self) -> str:
        return json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))

    def content_hash(self) -> str:
        """First 16 hex digits of the SHA-256 of :meth:`canonical_json`."""
        return self._content_hash

    @cached_property
    def _content_hash(self) -> str:
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()[:16]

    def with_changes(self, **sections) -> "Scenario":
        """A re-validated copy with top-level sections replaced (dicts or models)."""
        data = self.model_dump(mode="json")
        for key, value in sections.items():
            data[key] = value.model_dump(mode="json") if isinstance(value, BaseModel) else value
        return Scenario.model_validate(data)


def pairs(n: int):
    """All index pairs i < j of n items."""
    return itertools.combinations(range(n), 2)
