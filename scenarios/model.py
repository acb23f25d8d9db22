"""The scenario: frozen, validated, SI-only description of one DEM experiment.

A scenario knows nothing of engines. Optional parts (walls, damping, rolling resistance, drag,
gravity) are absent rather than zero, and :meth:`Scenario.features` lists what a scene uses so
that adapters emit only that. See ``docs/scenario-format.md`` for the field reference.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
from functools import cached_property
from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import (
    BaseModel, BeforeValidator, ConfigDict, Discriminator, Field, Strict, StrictBool, Tag, TypeAdapter, field_validator,
    model_serializer, model_validator,
)

from . import physics
from .fields import MAX_PATH
from .limits import MAX_ITEMS, MAX_PARTICLES, MAX_SOURCE, MAX_STEPS, MAX_SWEPT, MAX_TEXT
from .units import (
    AngularVelocity, DampingCoefficient, Density, Frequency, Length, Pressure, Time, Velocity, Acceleration,
    finite_number,
)

#: every feature a scene can use (see Scenario.features) -> what it means
FEATURES = {
    "sphere": "spherical particles",
    "hertz_mindlin": "Hertz normal + simplified Mindlin tangential contact, Coulomb limit",
    "wall.plane": "fixed rigid plane walls (R* = R, infinite mass)",
    "wall.rigid": "a wall that does not deform: Y* from the particle alone, 1/Y* = (1 - nu^2)/Y",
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
    "stage.drag": "a stage with its own global viscous drag F = -gamma u (instead of the scene's)",
    "wall.chirp": "a wall displaced along its normal by a linear chirp (constant velocity or displacement amplitude)",
    "wall.envelope": "a wall's sinusoid shaped by an amplitude envelope (linear rise, geometric decay)",
    "probe.layers": "mean positions of groups of particles (chosen at step 0) along an axis, sampled in the engine",
    "stage.contacts": "a contact table (i, j, |Fn|, |Ft| of every particle-particle and particle-wall contact) "
                      "in the end packing of a stage that asks for it",
}

Name = Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,39}$")]
#: a plain number: an int or a finite float, never a bool or a string (no coercion)
Real = Annotated[float, BeforeValidator(lambda v: finite_number(v))]
#: a whole number: an int, never a bool or a float (``every = 1.0`` is refused, not rounded)
Int = Annotated[int, Strict()]
Vec3 = tuple[Real, Real, Real]
AXES = "xyz"

#: a count of steps: 1 .. MAX_STEPS
Steps = Annotated[Int, Field(ge=1, le=MAX_STEPS)]


class Frozen(BaseModel):
    """Base of every scenario model: immutable, unknown fields rejected."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, str_max_length=MAX_TEXT)


class Growing(Frozen):
    """A model that gained optional fields after scenes were hashed: each field of
    ``_absent_when_none`` is left out of its dumps while it is None, so that a scene which does not
    use it keeps its canonical JSON, content hash and run keys (optional parts are absent, not null)."""

    _absent_when_none: ClassVar[tuple[str, ...]] = ()

    @model_serializer(mode="wrap")
    def _drop_absent(self, handler):
        data = handler(self)
        for key in self._absent_when_none:
            if data.get(key, 0) is None:
                del data[key]
        return data


class Swept(Frozen):
    """One quantity a family varies, as one member has it: ``name`` is the field path or the named
    parameter, ``label`` its short name, ``value`` the member's value in ``unit`` (SI; degrees for angles)."""

    name: Annotated[str, Field(max_length=MAX_PATH)]
    label: Annotated[str, Field(pattern=r"^[a-z_][a-z0-9_]{0,39}$")]
    value: Real
    unit: Annotated[str, Field(max_length=20)] = ""


class FamilyTag(Frozen):
    """Which family a scene is a member of (``[family]`` of its file, see ``scenarios/families.py``)."""

    name: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_.-]{0,79}$")]
    swept: Annotated[tuple[Swept, ...], Field(min_length=1, max_length=MAX_SWEPT)]


class Meta(Growing):
    """Identity and provenance of a scenario."""

    _absent_when_none: ClassVar[tuple[str, ...]] = ("family",)

    name: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_.-]{0,79}$")]
    description: str = ""
    #: choices the scene makes where the reference is silent (see seed NOTES.md "assumed")
    assumptions: Annotated[tuple[str, ...], Field(max_length=MAX_ITEMS)] = ()
    #: set by a family's expansion, never written by hand (absent from the dump otherwise, so a scene
    #: of no family dumps and hashes as before families existed)
    family: FamilyTag | None = None


class Domain(Frozen):
    """Axis-aligned simulation box; ``periodic`` per axis (x, y, z)."""

    lo: tuple[Length, Length, Length]
    hi: tuple[Length, Length, Length]
    periodic: tuple[StrictBool, StrictBool, StrictBool] = (False, False, False)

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
    poisson_ratio: Annotated[Real, Field(gt=-1.0, lt=0.5)]
    density: Annotated[Density, Field(gt=0)]


class Particle(Frozen):
    """One sphere, given explicitly."""

    position: tuple[Length, Length, Length]
    radius: Annotated[Length, Field(gt=0)]
    velocity: tuple[Velocity, Velocity, Velocity] = (0.0, 0.0, 0.0)
    angular_velocity: tuple[AngularVelocity, AngularVelocity, AngularVelocity] = (0.0, 0.0, 0.0)
    material: Name


class Wall(Frozen):
    """A fixed plane of infinite extent, radius and mass; ``normal`` points into the particles.

    Its elastic constants are those of ``material`` (they enter Y* with the particle's), or, with
    ``rigid = true`` and no material, it does not deform: Y* and G* are the particle's alone
    (:func:`physics.effective_youngs_modulus` with no second body).
    """

    name: Name
    kind: Literal["plane"] = "plane"
    point: tuple[Length, Length, Length]
    normal: Vec3
    material: Name | None = None
    rigid: StrictBool = False

    @model_validator(mode="after")
    def _material_or_rigid(self) -> "Wall":
        if self.rigid and self.material is not None:
            raise ValueError(f"wall {self.name!r} is rigid = true and has material = {self.material!r}: a rigid "
                             "wall does not deform, so no material of its own enters Y*; give one or the other")
        if not self.rigid and self.material is None:
            raise ValueError(f"wall {self.name!r} needs a material (its elastic constants enter Y*) or rigid = true")
        return self

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        """The absent choice is left out, so a wall with a material dumps (and hashes) as before rigid walls."""
        data = handler(self)
        data.pop("rigid" if not self.rigid else "material", None)
        return data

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
    beta = -ln e / sqrt(ln^2 e + pi^2) (see :func:`physics.beta_from_restitution`); e = 0, perfectly
    plastic, is beta = 1 (critical damping), which not every engine can do (its limits say).
    ``tensile`` says whether the damped normal force may turn attractive at the end of a
    contact ("allowed", the LIGGGHTS default and the paper's model) or is clamped at zero.
    """

    restitution: Annotated[Real, Field(ge=0.0, le=1.0)]
    tensile: Literal["allowed", "clamped"] = "allowed"


class Rolling(Frozen):
    """Rolling resistance: constant directional torque T = mu_r |Fn| R dw/|dw|."""

    model: Literal["constant_directional_torque"] = "constant_directional_torque"
    coefficient: Annotated[Real, Field(ge=0.0)]


class Contact(Frozen):
    """Hertz normal + simplified Mindlin tangential contact with a Coulomb limit."""

    model: Literal["hertz_mindlin"] = "hertz_mindlin"
    friction: Annotated[Real, Field(ge=0.0)]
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
    fraction: Annotated[Real, Field(gt=0.0, le=10.0)] | None = None
    of: Literal["rayleigh", "hertz"] | None = None
    impact_velocity: Annotated[Velocity, Field(gt=0.0)] | None = None
    stability_study: StrictBool = False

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
    gain: Annotated[Real, Field(gt=0.0)] | None = None

    @property
    def k(self) -> float:
        """The gain in m/(s Pa)."""
        return self.gain if self.gain is not None else self.max_velocity / self.stress


class Chirp(Frozen):
    """A linear chirp along a wall's normal over the stage time t in [0, T], T the stage's duration:
    ``d(t) = a(t) sin(phi(t))``, ``phi(t) = 2 pi (f0 t + (f1 - f0) t^2 / (2 T))``, whose frequency
    ``f(t) = f0 + (f1 - f0) t / T`` rises from ``start`` (f0) to ``stop`` (f1); ``a(t) =
    velocity_amplitude / (2 pi f(t))`` (a constant velocity amplitude V0: a fixed displacement strains
    a column by omega A / c, so it would starve the low frequencies of strain and swamp the high
    ones) or the constant displacement ``amplitude`` A. The formula: ``adapters/mapping.py``
    (:func:`chirp_expression`, decks) and ``stage_rules.motion_offset`` (Python runners).
    """

    start: Annotated[Frequency, Field(gt=0.0)]
    stop: Annotated[Frequency, Field(gt=0.0)]
    velocity_amplitude: Annotated[Velocity, Field(gt=0.0)] | None = None
    amplitude: Annotated[Length, Field(gt=0.0)] | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "Chirp":
        if (self.velocity_amplitude is None) == (self.amplitude is None):
            raise ValueError("chirp needs exactly one of velocity_amplitude [m/s] (constant wall-velocity "
                             "amplitude) or amplitude [m] (constant displacement amplitude)")
        if not self.stop > self.start:
            raise ValueError(f"stop = {self.stop!r} Hz is not above start = {self.start!r} Hz; "
                             "a chirp sweeps from start up to stop")
        return self

    @property
    def largest_amplitude(self) -> float:
        """Largest displacement amplitude [m]: A, or V0 / (2 pi f0) at the lowest frequency."""
        if self.amplitude is not None:
            return self.amplitude
        return self.velocity_amplitude / (2.0 * math.pi * self.start)


class Envelope(Frozen):
    """An amplitude envelope ``e(t)`` on a wall's sinusoid over the stage time t in [0, T], T the
    stage's duration: the displacement is ``velocity t + amplitude e(t) sin(2 pi frequency t)`` with

    ``e(t) = min(t / rise, 1) * (final ** ((t - (T - decay)) / decay) if t > T - decay else 1)``

    a linear rise from 0 to 1 over the first ``rise`` seconds (rise = 0: no rise), and over the
    last ``decay`` seconds a geometric fall to ``final`` at the stage's end (decay = 0: none). A
    stepped sine's ramped onset is a rise; a conditioning stage's ramp-down is a decay. The formula:
    ``adapters/mapping.py`` (:func:`envelope_expression`, decks) and ``stage_rules.envelope`` (Python
    runners).
    """

    rise: Annotated[Time, Field(ge=0.0)] = 0.0
    decay: Annotated[Time, Field(ge=0.0)] = 0.0
    final: Annotated[Real, Field(gt=0.0, le=1.0)] | None = None

    @model_validator(mode="after")
    def _final_with_decay(self) -> "Envelope":
        if self.decay > 0.0 and self.final is None:
            raise ValueError(f"envelope.decay = {self.decay!r} s needs final (the factor reached at the stage's "
                             "end, 0 < final <= 1)")
        if self.decay == 0.0 and self.final is not None:
            raise ValueError(f"envelope.final = {self.final!r} without a decay: give decay > 0 [s] (the time "
                             "over which the amplitude falls to final), or leave final out")
        return self


class Motion(Growing):
    """Prescribed wall motion from the start of the stage: along the normal (positive: into the
    particles) ``velocity * t + amplitude * sin(2 pi frequency t)`` (the sinusoid optionally shaped by
    an :class:`Envelope`) or ``velocity * t`` plus a :class:`Chirp`, and in the plane of the wall at
    ``tangential_velocity`` (a vector with no component along the normal)."""

    _absent_when_none: ClassVar[tuple[str, ...]] = ("chirp", "envelope")

    velocity: Velocity = 0.0
    amplitude: Annotated[Length, Field(ge=0.0)] = 0.0
    frequency: Annotated[Frequency, Field(gt=0.0)] | None = None
    tangential_velocity: tuple[Velocity, Velocity, Velocity] = (0.0, 0.0, 0.0)
    chirp: Chirp | None = None
    envelope: Envelope | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "Motion":
        if (self.amplitude > 0.0) != (self.frequency is not None):
            raise ValueError("motion: amplitude and frequency go together (a sinusoid needs both)")
        if self.chirp is not None and self.amplitude > 0.0:
            raise ValueError("motion: a chirp replaces the sinusoid; give either chirp or amplitude and frequency")
        if self.envelope is not None and self.chirp is not None:
            raise ValueError("motion.envelope with motion.chirp: an envelope shapes a sinusoid only (amplitude and "
                             "frequency), not a chirp")
        if self.envelope is not None and not self.amplitude > 0.0:
            raise ValueError(f"motion.envelope with amplitude = {self.amplitude!r} m and frequency = "
                             f"{self.frequency!r}: an envelope shapes a sinusoid, give amplitude > 0 and frequency")
        return self

    @property
    def oscillates(self) -> bool:
        """A sinusoid or a chirp along the normal."""
        return self.amplitude > 0.0 or self.chirp is not None

    @property
    def largest_amplitude(self) -> float:
        """Largest displacement amplitude of the oscillation along the normal [m] (0 without one)."""
        return self.chirp.largest_amplitude if self.chirp is not None else self.amplitude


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
    stress_error: Annotated[Real, Field(gt=0.0, lt=1.0)] | None = None
    min_stress: Annotated[Pressure, Field(gt=0.0)] | None = None
    check_every: Steps = 1000

    @model_validator(mode="after")
    def _some(self) -> "Until":
        if self.mean_speed is None and self.stress_error is None and self.min_stress is None:
            raise ValueError("until needs at least one of mean_speed, stress_error, min_stress")
        return self


def _true_or_none(v):
    """``contacts``: true, or false / absent (None); anything else (1, "yes") is refused, not coerced."""
    if v is None or isinstance(v, bool):
        return v or None
    raise ValueError(f"contacts = {v!r}: allowed true or false")


STAGE_KINDS = ("settle", "compress", "relax", "strain", "shear", "drive", "condition")


class Stage(Growing):
    """One step of a protocol. Walls not named in ``walls`` stay where they are.

    ``kind`` says what the stage is for and is checked against its wall controls: compress needs a
    servo, strain a normal motion, shear a tangential motion, drive an oscillation, condition a
    sinusoid whose envelope decays (a ramp-down, :class:`Envelope` ``decay > 0``); relax and settle
    take anything. A wall's envelope must fit the stage: ``rise + decay <= duration``. The stage lasts ``duration`` unless ``until`` ends it earlier; its end state is
    written as a neutral packing file. ``record_every``: wall forces and positions are recorded
    every so many steps (default: 100 records over the stage). ``drag``: the global viscous drag
    F = -gamma u on every particle during this stage, instead of the scene's ``[drag]`` (absent: the
    scene's, or none). ``contacts = true``: the stage's end packing also holds the contact table (per
    contact i, j, |Fn|, |Ft| at the last step; :mod:`demxval.scenarios.packing`), from engines that
    declare ``stage.contacts`` (absent or false: no table, and the scene's JSON is as before).
    """

    _absent_when_none: ClassVar[tuple[str, ...]] = ("drag", "contacts")

    name: Name
    kind: str
    duration: Annotated[Time, Field(gt=0.0)]
    walls: Annotated[dict[Name, WallControl], Field(max_length=MAX_ITEMS)] = {}
    until: Until | None = None
    record_every: Steps | None = None
    drag: Annotated[DampingCoefficient, Field(gt=0.0)] | None = None
    #: True: write the contact table at the stage end; false is stored as None (absent), so asking for
    #: no table leaves the scene's canonical JSON, hash and run keys as they were
    contacts: Annotated[Literal[True] | None, BeforeValidator(_true_or_none)] = None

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
            "drive": (any(c.motion and c.motion.oscillates for c in ctl), "an oscillating wall (sinusoid or chirp)"),
            "condition": (any(c.motion and c.motion.envelope and c.motion.envelope.decay > 0.0 for c in ctl),
                          "an oscillating wall with an envelope that decays (motion.envelope.decay > 0)"),
        }.get(self.kind, (True, ""))
        if not need[0]:
            raise ValueError(f"stage {self.name!r} of kind {self.kind!r} needs {need[1]}")
        for name, c in self.walls.items():
            env = c.motion.envelope if c.motion is not None else None
            # the rise must end before the decay starts: e(t) is defined piecewise on that order
            if env is not None and env.rise + env.decay > self.duration * (1.0 + 1e-12):
                raise ValueError(f"stage {self.name!r}: walls.{name}.motion.envelope rise = {env.rise!r} s + decay = "
                                 f"{env.decay!r} s exceeds the stage's duration = {self.duration!r} s; allowed: "
                                 "rise + decay <= duration")
        return self


PARTICLE_FIELDS = ("position", "velocity", "angular_velocity", "force", "torque")
WALL_FIELDS = ("force",)


PROBE_KINDS = ("particles", "walls", "layers")


class Probe(Frozen):
    """What to record and how often (every ``every`` steps, step 0 included)."""

    kind: str
    fields: Annotated[tuple[str, ...], Field(max_length=len(PARTICLE_FIELDS))]
    every: Steps = 1

    @field_validator("kind")
    @classmethod
    def _known_kind(cls, v: str) -> str:
        if v not in PROBE_KINDS[:2]:  # "layers" is a LayersProbe (see Scenario.probes)
            raise ValueError(f"unknown probe kind; allowed: {list(PROBE_KINDS)}")
        return v

    @model_validator(mode="after")
    def _known_fields(self) -> "Probe":
        allowed = PARTICLE_FIELDS if self.kind == "particles" else WALL_FIELDS
        bad = [f for f in self.fields if f not in allowed]
        if bad or not self.fields:
            raise ValueError(
                f"probe of kind {self.kind!r} has fields {list(self.fields)}; allowed: {list(allowed)}"
            )
        return self


class Layer(Frozen):
    """One layer: the particles whose centre at step 0 lies in (center - half_width, center + half_width].

    ``center`` [m] is measured from the sample's bottom wall (the wall facing +axis), or
    ``center_fraction`` of the sample height (bottom wall to top wall at step 0); ``half_width`` [m]
    or ``half_width_fraction`` of that height. Each pair: exactly one.
    """

    center: Length | None = None
    center_fraction: Real | None = None
    half_width: Annotated[Length, Field(gt=0.0)] | None = None
    half_width_fraction: Annotated[Real, Field(gt=0.0)] | None = None

    @model_validator(mode="after")
    def _one_of_each(self) -> "Layer":
        for a, b, unit in (("center", "center_fraction", "m"), ("half_width", "half_width_fraction", "m")):
            if (getattr(self, a) is None) == (getattr(self, b) is None):
                raise ValueError(f"a layer needs exactly one of {a} [{unit}, from the bottom wall] or {b} "
                                 "(of the sample height)")
        return self


class Slabs(Frozen):
    """Consecutive layers of ``width`` [m] tiling the sample from its bottom wall to its top wall (the
    last one ends at the top wall); slabs that hold no particle centre are left out."""

    width: Annotated[Length, Field(gt=0.0)]


class LayersProbe(Frozen):
    """Mean position along ``axis`` of each of several groups of particles, chosen by their centre
    at step 0 (:class:`Layer` list, or :class:`Slabs`), sampled inside the engine every ``every``
    steps (step 0 included). The axis must be bounded by two walls normal to it (not periodic).
    Membership: :mod:`demxval.scenarios.layers`; results: ``Results.layers``.
    """

    kind: Literal["layers"]
    axis: Literal["x", "y", "z"]
    every: Steps = 1
    layers: Annotated[tuple[Layer, ...], Field(min_length=1, max_length=MAX_ITEMS)] | None = None
    slabs: Slabs | None = None
    #: particle indices left out of every layer (e.g. rattlers: a free bead's motion is not the
    #: continuum's); the harness drops them from the membership it hands to the engines
    exclude: Annotated[tuple[Annotated[Int, Field(ge=0)], ...], Field(max_length=MAX_PARTICLES)] = ()

    @model_validator(mode="after")
    def _one_form(self) -> "LayersProbe":
        if (self.layers is None) == (self.slabs is None):
            raise ValueError("a layers probe needs exactly one of layers = [{...}, ...] or slabs = {width = ...}")
        return self

    @property
    def axis_index(self) -> int:
        """0, 1, 2 for x, y, z."""
        return AXES.index(self.axis)


#: the metrics a scene may state its own tolerance for (``[[tolerances]]``): the ones the pair report judges
#: against theory (``metrics.contact``'s names; tests/test_verdicts.py keeps the two lists the same)
TOLERANCE_METRICS = ("contact_duration", "max_overlap", "max_normal_force", "normal_restitution",
                     "tangential_restitution", "rebound_angle", "rebound_angular_velocity", "rebound_angular_velocity_1")


class StatedTolerance(Frozen):
    """A tolerance the scene states for one metric, and where it comes from (``[[tolerances]]``): reports judge
    by it beside the harness's own tolerance, never instead of it. Not part of the scene's identity: it
    changes no hash and no run key (a published benchmark's tolerance is a way to read the runs)."""

    metric: Literal[TOLERANCE_METRICS]
    #: in the metric's SI unit (1 for restitutions, rad for angles, rad/s, s, m, N)
    absolute: Annotated[Real, Field(gt=0)] | None = None
    relative: Annotated[Real, Field(gt=0, le=10)] | None = None
    source: Annotated[str, Field(min_length=1, max_length=MAX_TEXT)]

    @model_validator(mode="after")
    def _one_value(self) -> "StatedTolerance":
        if (self.absolute is None) == (self.relative is None):
            raise ValueError("a tolerance needs exactly one of absolute = ... or relative = ...")
        return self


def _probe_tag(v) -> str:
    kind = v.get("kind") if isinstance(v, dict) else getattr(v, "kind", None)
    return "probe:layers" if kind == "layers" else "probe:record"


#: a probe of any kind: particles or walls (:class:`Probe`), or layers (:class:`LayersProbe`)
AnyProbe = Annotated[Annotated[Probe, Tag("probe:record")] | Annotated[LayersProbe, Tag("probe:layers")],
                     Discriminator(_probe_tag)]


class Scenario(Frozen):
    """A complete scene; validated as a whole (references, geometry, timestep)."""

    meta: Meta
    domain: Domain
    materials: Annotated[tuple[Material, ...], Field(min_length=1, max_length=MAX_ITEMS)]
    particles: Annotated[tuple[Particle, ...], Field(min_length=1, max_length=MAX_PARTICLES)]
    walls: Annotated[tuple[Wall, ...], Field(max_length=MAX_ITEMS)] = ()
    contact: Contact
    drag: Drag | None = None
    gravity: Gravity | None = None
    timestep: Timestep
    run: Run | None = None
    stages: Annotated[tuple[Stage, ...], Field(max_length=MAX_ITEMS)] = ()
    probes: Annotated[tuple[AnyProbe, ...], Field(min_length=1, max_length=MAX_ITEMS)]
    #: how generated or loaded particles came to be (particle sets, packing files): provenance only
    sources: Annotated[tuple[dict, ...], Field(max_length=MAX_ITEMS)] = ()
    #: tolerances the scene states (a published benchmark's), outside its identity (:meth:`canonical_json`)
    tolerances: Annotated[tuple[StatedTolerance, ...], Field(max_length=MAX_ITEMS)] = ()

    # ----------------------------------------------------------------- validation
    @field_validator("sources")
    @classmethod
    def _plain_sources(cls, v: tuple[dict, ...]) -> tuple[dict, ...]:
        for i, src in enumerate(v):
            try:
                text = json.dumps(src, allow_nan=False)
            except (TypeError, ValueError, RecursionError):
                raise ValueError(f"sources[{i}] is not plain JSON with finite numbers") from None
            if len(text) > MAX_SOURCE:
                raise ValueError(f"sources[{i}] is {len(text)} characters of JSON; at most {MAX_SOURCE}")
        return v

    @field_validator("tolerances")
    @classmethod
    def _one_per_metric(cls, v: tuple[StatedTolerance, ...]) -> tuple[StatedTolerance, ...]:
        seen = [t.metric for t in v]
        twice = sorted({m for m in seen if seen.count(m) > 1})
        if twice:
            raise ValueError(f"one tolerance per metric; stated twice: {', '.join(twice)}")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "Scenario":
        from .checks import check_scenario  # geometry checks live apart to keep this short

        check_scenario(self)
        return self

    # ----------------------------------------------------------------- lookups
    def material(self, name: str) -> Material:
        """The material called ``name``."""
        return next(m for m in self.materials if m.name == name)

    def wall_moduli(self, wall: Wall) -> tuple[float | None, float | None]:
        """Young's modulus and Poisson ratio of a wall's material; ``(None, None)`` for a rigid wall
        (the second body of :func:`physics.effective_youngs_modulus`)."""
        if wall.rigid:
            return None, None
        m = self.material(wall.material)
        return m.youngs_modulus, m.poisson_ratio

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
        if any(w.rigid for w in self.walls):
            f.add("wall.rigid")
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
        several_radii, spin = self._particle_traits
        if several_radii or len(self.materials) > 1:
            f.add("polydisperse")
        if spin:
            f.add("initial_spin")
        f.update(k for k, on in (("probe.walls", any(pr.kind == "walls" for pr in self.probes)),
                                 ("probe.layers", any(pr.kind == "layers" for pr in self.probes))) if on)
        if self.stages:
            f.add("stages")
        for st in self.stages:
            f.update(k for k, on in (("stage.until", st.until is not None), ("stage.drag", st.drag is not None),
                                     ("stage.contacts", st.contacts is not None)) if on)
            for c in st.walls.values():
                if c.servo is not None:
                    f.add("wall.servo")
                if c.motion is not None:
                    m = c.motion
                    f.update(k for k, on in (("wall.motion", m.velocity != 0.0), ("wall.oscillation", m.amplitude > 0.0),
                                             ("wall.chirp", m.chirp is not None),
                                             ("wall.envelope", m.envelope is not None),
                                             ("wall.shear", any(m.tangential_velocity))) if on)
        return frozenset(f)

    @cached_property
    def _particle_traits(self) -> tuple[bool, bool]:
        """(more than one radius, some initial spin): what :meth:`features` reads of the particles."""
        return (len({p.radius for p in self.particles}) > 1,
                any(p.angular_velocity != (0.0, 0.0, 0.0) for p in self.particles))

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

    def stage_drag(self, stage: "Stage") -> float | None:
        """The drag coefficient gamma acting during a stage [kg/s]: its own, else the scene's (None: no drag)."""
        if stage.drag is not None:
            return stage.drag
        return self.drag.coefficient if self.drag is not None else None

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
        return "".join(self._canonical_parts())

    def _canonical_parts(self) -> list[str]:
        """:meth:`canonical_json` in pieces, the particles' JSON (:attr:`_particles_json`, shared by
        the members of a family that keep their base's particles) one of them: the same text as
        ``json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))``, since a
        sorted dump of a table is its sorted keys, each followed by its value's own sorted dump."""
        # the stated tolerances are a way to read the runs, not part of the scene (no hash or run key moves)
        data = self.model_dump(mode="json", exclude={"particles", "tolerances"})
        parts = {k: json.dumps(v, sort_keys=True, separators=(",", ":")) for k, v in data.items()}
        parts["particles"] = self._particles_json
        out = []
        for k in sorted(parts):
            out += [("{" if not out else ",") + json.dumps(k) + ":", parts[k]]
        return out + ["}"]

    @cached_property
    def _particles_json(self) -> str:
        return json.dumps(self.model_dump(mode="json", include={"particles"})["particles"], sort_keys=True,
                          separators=(",", ":"))

    def content_hash(self) -> str:
        """First 16 hex digits of the SHA-256 of :meth:`canonical_json`."""
        return self._content_hash

    @cached_property
    def _content_hash(self) -> str:
        if "_canonical_json" in self.__dict__:
            return hashlib.sha256(self.canonical_json().encode()).hexdigest()[:16]
        h = hashlib.sha256()  # piece by piece: 500 members of 20,000 particles never hold 1 GB of JSON
        for part in self._canonical_parts():
            h.update(part.encode())
        return h.hexdigest()[:16]

    def series_key(self) -> str:
        """The content hash of the scene without its timestep: the same scene at several dt shares it."""
        data = self.model_dump(mode="json", exclude={"tolerances"})
        data.pop("timestep")
        return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]

    def with_sections(self, sections: dict) -> "Scenario":
        """A copy with top-level sections replaced by raw tables, validated in what changed only.

        Each section in ``sections`` is validated by its own field's type, and of the whole-scene
        checks only those that read a changed section run again (:data:`.checks.CHECKS` says which
        section each reads; ``meta`` is read by none); the other sections are this scene's objects,
        and the derived values computed from unchanged sections only (:data:`INHERITED`) are carried
        over. For what ``sections`` may not hold, see :func:`.families.validated_member`, which uses
        it for family members and falls back on whole validation (the same errors) on any failure.

        Raises
        ------
        pydantic.ValidationError
            For an invalid section (its locations are relative to the section).
        ValueError
            For a failed whole-scene check, as its message.
        """
        from .checks import check_scenario

        values = {k: getattr(self, k) for k in type(self).model_fields}
        for key, raw in sections.items():
            values[key] = _section_adapter(key).validate_python(raw)
        new = type(self).model_construct(_fields_set=self.model_fields_set | set(sections), **values)
        changed = set(sections) - {"meta"}
        check_scenario(new, changed)
        for name, reads in INHERITED.items():
            if not reads & changed:
                try:  # computed once, on the original, for all its copies
                    new.__dict__[name] = _derived(self, name)
                except Exception:  # noqa: BLE001 - not computable here (a Hertz time without a closing
                    pass  # speed): the copy computes it itself, and fails alike, if ever asked
        return new

    def with_changes(self, **sections) -> "Scenario":
        """A re-validated copy with top-level sections replaced (dicts or models)."""
        data = self.model_dump(mode="json")
        for key, value in sections.items():
            data[key] = value.model_dump(mode="json") if isinstance(value, BaseModel) else value
        return Scenario.model_validate(data)


#: the derived values a scene caches, and the sections each is computed from: a copy that changes
#: none of them takes its original's (:meth:`Scenario.with_sections`)
INHERITED = {
    "_particle_traits": {"particles"},
    "_particles_json": {"particles"},
    "_rayleigh_time": {"particles", "materials"},
    "_closing_speed": {"particles", "walls"},  # scenarios/checks.py: closing_speed
    "_kind_counts": {"particles"},  # scenarios/checks.py: kind_counts
    "_hertz_time": {"particles", "materials", "walls", "timestep"},
    "dt": {"particles", "materials", "walls", "timestep"},
}


def _derived(sc: Scenario, name: str):
    """One of the :data:`INHERITED` values of a scene (computed now if it was not)."""
    from . import checks

    computed = {"_closing_speed": checks.closing_speed, "_kind_counts": checks.kind_counts}.get(name)
    return computed(sc) if computed is not None else getattr(sc, name)


@functools.lru_cache(maxsize=None)
def _section_adapter(key: str) -> TypeAdapter:
    """The validator of one top-level section of a scene (its field's type and constraints)."""
    return TypeAdapter(Scenario.model_fields[key].rebuild_annotation())


def pairs(n: int):
    """All index pairs i < j of n items."""
    return itertools.combinations(range(n), 2)
