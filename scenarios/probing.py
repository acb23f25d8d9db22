"""How a packing is probed for its resonances: a stepped-sine sweep or a broadband chirp, as data.

A :class:`Conditioning` prepares a packing before it is probed (a sine, a ramp-down, a rest).

These descriptions are validated on their own (a frequency step <= 0, a stop below the start...)
and against the scene they probe (:func:`check_probe`: a driven wall and a servo wall, the
samples a period can hold at the scene's timestep, an amplitude below the gap it would close)
before anything runs; ``demxval.studies.resonance`` expands them into scenes.

The paper's sweep (seed NOTES "Probing"): 1 kHz to 103 kHz by 300 Hz, 100 periods per frequency
of which the last 60 are analysed, drive amplitude A from 5e-8 to 6e-5 m, i.e. a drive strain
A / l_y from 4.13e-6 to 4.95e-3, two layers sampled 50 times per period.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from .model import Frozen, Scenario
from .units import Frequency, Length, Time, Velocity


class DriveAmplitude(Frozen):
    """A displacement amplitude, given as metres or as the drive strain ``A / l_y``."""

    amplitude: Annotated[Length, Field(gt=0.0)] | None = None
    drive_strain: Annotated[float, Field(gt=0.0, lt=0.5)] | None = None

    @model_validator(mode="after")
    def _one(self) -> "DriveAmplitude":
        if (self.amplitude is None) == (self.drive_strain is None):
            raise ValueError("give exactly one of amplitude (m) or drive_strain (A / l_y)")
        return self

    def metres(self, height: float) -> float:
        """The amplitude [m] for a sample of height ``height`` [m]."""
        return self.amplitude if self.amplitude is not None else self.drive_strain * height


class Sweep(DriveAmplitude):
    """A stepped-sine sweep: ``start, start + step, ... <= stop`` [Hz], each frequency driven for
    ``periods`` periods of which the first ``discard`` are not analysed, sampled
    ``samples_per_period`` times per period. ``mode``: every frequency its own run from the
    packing ("independent": parallel, cacheable) or one run through them in order ("continuous",
    as the paper did).
    """

    start: Annotated[Frequency, Field(gt=0.0)]
    stop: Annotated[Frequency, Field(gt=0.0)]
    step: Frequency
    periods: Annotated[int, Field(ge=2, le=100_000)] = 100
    discard: Annotated[int, Field(ge=0)] = 40
    samples_per_period: Annotated[int, Field(ge=4, le=10_000)] = 50
    mode: Literal["independent", "continuous"] = "independent"

    @model_validator(mode="after")
    def _range(self) -> "Sweep":
        if not self.step > 0.0:
            raise ValueError(f"step = {self.step!r} Hz: the frequency step must be > 0")
        if self.stop < self.start:
            raise ValueError(f"stop = {self.stop!r} Hz is below start = {self.start!r} Hz")
        if self.discard >= self.periods:
            raise ValueError(f"discard = {self.discard} periods leaves nothing of periods = {self.periods} to analyse")
        if self.count > 100_000:
            raise ValueError(f"{self.count} frequencies from start, stop and step: at most 100000")
        return self

    @property
    def count(self) -> int:
        """Number of frequencies."""
        return int(math.floor((self.stop - self.start) / self.step * (1 + 1e-12))) + 1

    def frequencies(self) -> list[float]:
        """The frequencies [Hz], in order."""
        return [self.start + k * self.step for k in range(self.count)]


class Broadband(Frozen):
    """A broadband drive: a linear chirp from ``start`` to ``stop`` [Hz] over ``duration``, with a
    constant wall-velocity amplitude (so the high frequencies are not starved) or a constant
    displacement amplitude, then ``ringdown`` with the wall held, sampled every ``sample_every`` steps.
    """

    start: Annotated[Frequency, Field(gt=0.0)]
    stop: Annotated[Frequency, Field(gt=0.0)]
    duration: Annotated[Time, Field(gt=0.0)]
    ringdown: Annotated[Time, Field(ge=0.0)] = 1e-3
    velocity_amplitude: Annotated[Velocity, Field(gt=0.0)] | None = None
    amplitude: Annotated[Length, Field(gt=0.0)] | None = None
    drive_strain: Annotated[float, Field(gt=0.0, lt=0.5)] | None = None
    sample_every: Annotated[int, Field(ge=1, le=1_000_000)] = 20

    @model_validator(mode="after")
    def _valid(self) -> "Broadband":
        if not self.stop > self.start:
            raise ValueError(f"stop = {self.stop!r} Hz must be above start = {self.start!r} Hz")
        given = [k for k in ("velocity_amplitude", "amplitude", "drive_strain") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of velocity_amplitude, amplitude, drive_strain (got {given or 'none'})")
        return self

    def largest_displacement(self, height: float) -> float:
        """The largest displacement amplitude [m] the chirp asks of the wall (at its lowest frequency)."""
        if self.velocity_amplitude is not None:
            return self.velocity_amplitude / (2.0 * math.pi * self.start)
        return self.amplitude if self.amplitude is not None else self.drive_strain * height


class Conditioning(Frozen):
    """The paper's preparation of a packing before it is probed, affordable: a sine of the driven wall at
    ``frequency`` [Hz] and drive strain ``strain`` (displacement amplitude / sample height) for ``cycles``
    periods N, then a geometric ramp-down of the amplitude over ``ramp_cycles`` periods M to
    ``final_strain``, then ``rest`` [s] at rest; the servo holds the stress throughout (:meth:`stages`).

    The paper vibrated its packings at 10 kHz and 5e-5 for 0.8 s (8000 cycles) and let them relax for
    7.8 s; the defaults ``cycles = 20``, ``ramp_cycles = 20`` and ``rest = 1e-3`` s are placeholders, to be
    replaced by measured ones (the linearity threshold and the peak against the number of cycles).
    ``final_strain`` must be below the probe's drive strain: the caller checks it with
    :meth:`check_below`.
    """

    frequency: Annotated[Frequency, Field(gt=0.0)] = 10e3
    strain: Annotated[float, Field(gt=0.0, lt=0.5)] = 5e-5
    cycles: Annotated[int, Field(ge=0, le=1_000_000)] = 20
    ramp_cycles: Annotated[int, Field(ge=1, le=1_000_000)] = 20
    final_strain: Annotated[float, Field(gt=0.0)]
    rest: Annotated[Time, Field(gt=0.0)] = 1e-3
    #: the first of the N cycles ramp the amplitude up linearly: a sine started at full amplitude is a
    #: velocity step of 2 pi f A (0.035 m/s at 10 kHz, 5e-5, 11 mm), a stress wave of ~15 kPa
    rise_cycles: Annotated[int, Field(ge=0, le=1_000_000)] = 2

    @model_validator(mode="after")
    def _ramps_down(self) -> "Conditioning":
        if self.rise_cycles > self.cycles:
            raise ValueError(f"rise_cycles = {self.rise_cycles} is more than cycles = {self.cycles}: the rise is "
                             "part of the sine at full strain (0 <= rise_cycles <= cycles)")
        if not self.final_strain < self.strain:
            raise ValueError(f"final_strain = {self.final_strain!r} is not below strain = {self.strain!r}: the "
                             "ramp-down ends below the conditioning strain (0 < final_strain < strain)")
        return self

    @property
    def duration(self) -> float:
        """The condition stage's duration (N + M) / f [s]: the sine, then the ramp-down."""
        return (self.cycles + self.ramp_cycles) / self.frequency

    def describe(self) -> str:
        """One line for a scene's assumptions: the sine, the ramp-down and the rest."""
        return (f"{self.cycles} cycles at {self.frequency:g} Hz and drive strain {self.strain:g} (the first "
                f"{self.rise_cycles} ramped up), ramped down "
                f"geometrically over {self.ramp_cycles} cycles to {self.final_strain:g}, then {self.rest:g} s at rest, "
                "the servo on throughout")

    def check_below(self, drive_strain: float, what: str = "the probe's drive strain") -> None:
        """Raise ``ValueError`` unless the ramp-down ends below ``drive_strain`` (the probe's, A / l_y)."""
        if not self.final_strain < drive_strain:
            raise ValueError(f"conditioning final_strain = {self.final_strain!r} is not below {what} = "
                             f"{drive_strain!r}: the ramp-down must end below the drive that probes the packing")

    def stages(self, height: float, servo: dict, drive_wall: str, servo_wall: str, dt: float,
               record_every: int | None = None, name: str = "condition") -> list[dict]:
        """The scenario-format stages of the conditioning: a ``condition`` stage and a ``relax`` stage.

        Parameters
        ----------
        height : float
            The sample's height l_y [m] (:func:`sample_height`): the amplitude is ``strain * height``.
        servo : dict
            The servo table (``{"stress": ..., "max_velocity": ..., "gain": ...}``) of ``servo_wall``, on in
            both stages.
        drive_wall, servo_wall : str
            The wall that is shaken and the one that holds the stress.
        dt : float
            The scene's timestep [s]: a period must hold at least :data:`MIN_STEPS_PER_PERIOD` steps.
        record_every : int, optional
            Wall records every so many steps in both stages (None: the stage's default).
        name : str
            The condition stage's name; the rest is ``name + "-rest"`` (several conditionings in one
            protocol need their own names).

        Returns
        -------
        list of dict
            The condition stage (duration (N + M) / f, envelope decay M / f to ``final_strain / strain``),
            then ``rest`` seconds of relax with the servo.

        Raises
        ------
        ValueError
            A height or dt that is not > 0, a period of fewer than MIN_STEPS_PER_PERIOD steps, or the same
            wall driven and servoed.
        """
        if not (height > 0.0 and dt > 0.0):
            raise ValueError(f"height = {height!r} m and dt = {dt!r} s must both be > 0")
        if drive_wall == servo_wall:
            raise ValueError(f"drive_wall = servo_wall = {drive_wall!r}: the shaken wall and the servo wall differ")
        steps = 1.0 / (self.frequency * dt)
        if steps < MIN_STEPS_PER_PERIOD:
            raise ValueError(f"conditioning frequency = {self.frequency:g} Hz: a period holds only {steps:.1f} "
                             f"timesteps of dt = {dt:.3g} s; at least {MIN_STEPS_PER_PERIOD}")
        motion = {"amplitude": self.strain * height, "frequency": self.frequency,
                  "envelope": {"decay": self.ramp_cycles / self.frequency, "final": self.final_strain / self.strain,
                               **({"rise": self.rise_cycles / self.frequency} if self.rise_cycles else {})}}
        held = {servo_wall: {"servo": dict(servo)}}
        shake = {"name": name, "kind": "condition", "duration": self.duration,
                 "walls": {drive_wall: {"motion": motion}, **held}}
        rest = {"name": f"{name}-rest", "kind": "relax", "duration": self.rest, "walls": dict(held)}
        if record_every is not None:
            shake["record_every"] = rest["record_every"] = record_every
        return [shake, rest]


#: fewest timesteps per period of a conditioning sine (the sine is sampled, not resolved, below ~20)
MIN_STEPS_PER_PERIOD = 20


def sample_height(sc: Scenario, axis: int = 1) -> float:
    """Distance [m] between the two walls normal to ``axis`` facing each other (the sample's height)."""
    lo = [w for w in sc.walls if w.axis == axis and w.sign > 0]
    hi = [w for w in sc.walls if w.axis == axis and w.sign < 0]
    if not lo or not hi:
        raise ValueError(f"the scene has no pair of facing walls normal to {'xyz'[axis]}: a probe needs a sample "
                         "bounded by a driven wall and a servo wall")
    return min(w.offset for w in hi) - max(w.offset for w in lo)


def check_probe(sc: Scenario, drive_wall: str, servo_wall: str, highest: float, samples_per_period: int,
                displacement: float) -> None:
    """Raise ``ValueError`` unless ``sc`` can be probed as asked.

    ``drive_wall`` must be a wall of the scene facing ``servo_wall`` across the sample; the highest
    frequency's period must hold ``samples_per_period`` timesteps; the largest displacement must
    stay below the gap between the driven wall and the opposite wall (the gap it would close).
    """
    names = [w.name for w in sc.walls]
    for role, name in (("driven", drive_wall), ("servo", servo_wall)):
        if name not in names:
            raise ValueError(f"{role} wall {name!r}: the scene {sc.meta.name!r} has no such wall (walls: {names}); "
                             "a sweep needs a driven wall")
    dw, sw = sc.wall(drive_wall), sc.wall(servo_wall)
    if dw.axis != sw.axis or dw.sign == sw.sign:
        raise ValueError(f"walls {drive_wall!r} and {servo_wall!r} do not face each other across the sample")
    steps = 1.0 / (highest * sc.dt)
    if samples_per_period > steps:
        raise ValueError(f"samples_per_period = {samples_per_period} at {highest:g} Hz: a period holds only "
                         f"{steps:.1f} timesteps of dt = {sc.dt:.3g} s")
    gap = abs(dw.offset - sw.offset)
    if displacement >= gap:
        raise ValueError(f"drive amplitude {displacement:.3g} m is not below the gap {gap:.3g} m between "
                         f"{drive_wall!r} and {servo_wall!r} that it would close")
