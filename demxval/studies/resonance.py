"""The resonance study: the seed paper's Fig. 2-4 on every engine, from shared packings.

What runs (``demxval report --suite resonance``; smaller variants below):

1. **Packings** at each stress, made once by the shared packer (LIGGGHTS if asked for, else the
   next of :func:`demxval.studies.packings.shared_packers`), exactly the packings study's cells
   (so a store that ran ``packings`` reuses them), and the **moduli** of those packings on every
   engine (the P-wave modulus M predicts f(lambda/4) = sqrt(M / rho_bulk) / (4 l_y)).
2. **Probe scenes** built from a packing file (:func:`probe_scene`): the packing loaded at rest,
   the bottom wall servo-controlled at the packing's stress (the paper's set-up), the top wall
   held, then
   - ``equilibrate``: a damped re-equilibration under the servo (stage drag, see
     :class:`ProbeProtocol`): a reloaded packing has lost its tangential contact history and its
     rattlers still move, which would show as layer noise;
   - ``settle``: the same without the extra drag, so nothing of it is left when the drive starts;
   - the drive: a stepped sine (one ``drive`` stage per frequency, :func:`sweep_scenes`), a
     broadband chirp and a ring-down (:func:`broadband_scene`), or one long sine for the mode
     profile (:func:`mode_scene`, many thin slabs).
   Two layers probes, sampled inside the engine (``kind = "layers"``): the paper's pair (0.2 l_y and
   0.4 l_y +- 0.2 mm: the text's "+- 2e-2 m" is a typo, NOTES), whose local strain gives H1, and the
   shape layers (:func:`shape_probe`: equal layers wall to wall), whose displacements give each peak's
   operating shape and so its name; the packing's rattlers (:func:`rattler_indices`) are left out of both.
3. The **one-packing** way to the sigma exponent: the lowest stress's packing re-servoed to each
   other stress in its damped equilibration, so the contact law is separated from packing-to-
   packing scatter.
4. The **paired stress path** (``resonance-paired``; :func:`paired_scene`): per seed ONE probe scene
   that takes the packing made at 10 kPa through 22, 55, 113 and back to 10 kPa (the control), since
   a packing reloaded from a file has lost its tangential contact history, so chaining per-stress scenes
   through packing files would throw away what each step built. At each stress: a ramped re-servo
   (``ramp-<stress>``: the servo's speed limit set so that the stress wave it can launch, ``rho_bulk c
   v_max``, is ``ProbeProtocol.ramp_wave`` = 3 % of the target, gain ``v_max / sigma``; the scenario
   format's servo has no ramped target, and a proportional servo at a wave-limited speed is the ramp: its
   stress approaches the target exponentially, :func:`ramp_plan` estimates each step's time from the
   packing's stiffness and refuses a ramp too short for it), the same equilibration at every stress under
   the servo its own preparation would have had there (:func:`servo_at`), the optional conditioning, then
   the chirp and ring-down (``chirp-<stress>``, ``ringdown-<stress>``), each analysed in its own window.

Why the bottom wall's servo matters: a servo moving the wall at ``v = k (sigma - sigma_wall)``
is, for the dynamic part, a boundary of impedance ``1 / k`` [Pa s/m]. With the preparation's gain
``k = v_max / sigma`` it is a small fraction of the column's ``rho c`` (~6e5 Pa s/m): a nearly free
end (strain node, the paper's "node at the bottom wall"), with some loss at each reflection, which
sets part of the peaks' width. Every engine runs the same servo law, so the comparison is fair.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..adapters import REFERENCE
from ..matrix import Cell
from ..scenarios import Scenario, scenario_from_dict
from ..scenarios.probing import Broadband, Conditioning, Sweep, check_probe, sample_height
from ..scenarios.packing import read_packing
from . import Study
from .packings import STRESSES, moduli_cells, packing_file, preparation_cells, servo_of, shared_packers

DRIVE_WALL, SERVO_WALL = "top", "bottom"


@dataclass(frozen=True)
class ProbeProtocol:
    """How a reloaded packing is brought to rest before probing, and what is recorded.

    ``equilibrate_drag`` [kg/s] relaxes a bead's velocity in ``m / gamma``: 90 us for a 0.35 mm
    glass bead (4.5e-7 kg) at 5e-3 kg/s, so 1.5 ms is 17 relaxation times. Measured (LIGGGHTS, ci
    packing at 10 kPa, the paper's layer pair watched for 2 ms after the settle): the layer gap
    drifts by 3.7e-6 strain/ms with no extra drag (0.5 ms hold), 1.0e-7 after 1.5 ms at 1.5e-3
    kg/s, 6.5e-9 after 3 ms at 1.5e-3, 2.0e-8 after 1.5 ms at 5e-3 kg/s, the last with the least
    noise about that drift (5.6e-10 rms strain, against 1.4e-9): the drive's strain is ~1e-7.
    ``settle`` runs with the scene's own drag before the drive starts. ``restress`` is the longer
    equilibration of a packing re-servoed to another stress (the one-packing way).
    """

    equilibrate: float = 1.5e-3
    equilibrate_drag: float = 5e-3
    settle: float = 0.25e-3
    restress: float = 3.0e-3
    #: the paper's two layers: (centre as a fraction of l_y, half width [m])
    pair: tuple[tuple[float, float], ...] = ((0.2, 2e-4), (0.4, 2e-4))
    #: the mode-shape layers: this many equal layers tiling the height from wall to wall (~1 mm at ci
    #: size: 11 x 1.03 mm of a 11.3 mm column, ~80 beads each), rattlers left out; every probe records
    #: them beside the pair, and the peaks are named by the shape they trace (metrics/modes.py)
    shape_layers: int = 11
    #: fewest beads a shape layer may hold: its mean displacement must be a continuum field, not the
    #: rattle of one or two beads (the 0.2 mm slabs of the former mode profile held 1-2: R^2 = 0.05)
    min_layer_particles: int = 20
    #: wall records per drive stage (the drive is known; the records check it)
    wall_records: int = 50
    #: the paired path's ramped re-servo (:func:`ramp_plan`): the servo's speed limit is set so that the stress
    #: wave it can launch, rho_bulk c v_max, is at most this fraction of the step's target stress
    ramp_wave: float = 0.03
    #: the stress error [fraction of the target] the ramp must have reached when it ends: the probe's servo
    #: (the preparation's gain, a stiff end) then launches a wave of at most about that
    ramp_residual: float = 0.01
    #: the ramp stage's duration [s]; None: each step's own estimate (:func:`ramp_plan`) times RAMP_MARGIN
    ramp: float | None = None
    #: the paper's preparation before any drive (:class:`demxval.scenarios.probing.Conditioning`: a sine of the
    #: drive wall under the servo, its amplitude ramped down, then a rest), or None for none; it runs inside
    #: every probe scene after the settle because a packing reloaded from a file has lost what it built
    condition: object | None = None
    #: the fixed-servo probe (issue 19 item 3): the servo wall held where the settle left it during the chirp and
    #: ring-down (no servo in those stages; a wall a stage does not name stays put), so the column is fixed-fixed
    #: and its Q carries no dashpot; False (the paper's set-up): the servo runs throughout
    hold_servo: bool = False


# ============================================================================ probe scenes
def _servo(prep: Scenario, stress: float | None = None) -> dict:
    """The preparation's servo (gain and speed limit) at ``stress`` (default: the preparation's)."""
    servo = servo_of(prep)[1].model_dump(mode="json", exclude_none=True)
    if stress is not None:
        gain = servo_of(prep)[1].k
        servo.update(stress=float(stress), gain=gain)
    return servo


def _hold(name: str, duration: float, servo: dict, drag: float | None = None) -> dict:
    st = {"name": name, "kind": "relax", "duration": duration, "walls": {SERVO_WALL: {"servo": servo}}}
    if drag is not None:
        st["drag"] = drag
    return st


def probe_scene(prep: Scenario, packing: Path, name: str, drive: list[dict], probe: dict,
                protocol: ProbeProtocol = ProbeProtocol(), stress: float | None = None, suffix: str = "") -> Scenario:
    """A scene that loads ``packing`` (at rest), equilibrates it under the bottom servo, then ``drive``.

    ``drive``: the drive stages (dicts in the scenario format; each must keep the servo itself),
    ``probe``: the layers probe (dict), ``stress``: re-servo to this stress [Pa] (default: the
    preparation's), with the longer ``protocol.restress`` equilibration; ``suffix``: appended to the
    equilibration stages' names (a paired path names every stage by its stress).
    """
    data = prep.model_dump(mode="json")
    for key in ("particles", "sources", "stages", "probes", "run"):
        data.pop(key, None)
    servo = _servo(prep, stress)
    hold = protocol.equilibrate if stress is None else protocol.restress
    data["meta"] = {**data["meta"], "name": name,
                    "description": f"Resonance probe of a packing of {prep.meta.name} at {servo['stress']:g} Pa",
                    "assumptions": [*prep.meta.assumptions,
                                    "probe: packing reloaded at rest without tangential history, equilibrated "
                                    f"{hold * 1e3:g} ms with drag {protocol.equilibrate_drag:g} kg/s under the "
                                    "bottom servo (the paper drives the top wall, servo at the bottom)"]}
    rattlers = rattler_indices(prep, Path(packing))
    probe = {**probe, "exclude": list(rattlers)}  # one partition for every layers probe (the pair too)
    shape = shape_probe(int(probe.get("every", 1)), protocol, rattlers)
    data.update(packing={"file": Path(packing).name, "velocities": "zero"},
                stages=[_hold(f"equilibrate{suffix}", hold, servo, protocol.equilibrate_drag),
                        _hold(f"settle{suffix}", protocol.settle, servo), *drive],
                probes=[probe, shape])
    where = f"probe scene {name} from {Path(packing).name}"
    sc = scenario_from_dict(data, where, Path(packing).parent)
    check_shape_layers(sc, protocol)
    if protocol.condition is None:
        return sc
    height = sample_height(sc)
    check_conditioning(protocol.condition, prep, Path(packing), servo["stress"], _smallest_drive(drive) / height)
    condition = protocol.condition.stages(height, servo, DRIVE_WALL, SERVO_WALL, sc.dt)
    # the engines' contact tables before (the settle's end) and after (the rest's end): the near-cone fraction
    settle = {**data["stages"][1], "contacts": True}
    condition[-1] = {**condition[-1], "contacts": True}
    data["stages"] = [data["stages"][0], settle, *condition, *drive]
    data["meta"]["assumptions"].append(f"probe: conditioned before the drive ({protocol.condition.describe()})")
    return scenario_from_dict(data, where, Path(packing).parent)


def _smallest_drive(drive: list[dict]) -> float:
    """The smallest displacement amplitude [m] the drive stages reach (a chirp at constant velocity amplitude:
    at its top frequency), inf without a drive."""
    out = math.inf
    for st in drive:
        for c in st.get("walls", {}).values():
            m = c.get("motion") or {}
            ch = m.get("chirp")
            if ch:
                amp = ch.get("amplitude") or ch["velocity_amplitude"] / (2.0 * math.pi * ch["stop"])
                out = min(out, amp)
            elif m.get("amplitude"):
                out = min(out, m["amplitude"])
    return out


def check_conditioning(condition, prep: Scenario, packing: Path, stress: float, drive_strain: float) -> None:
    """Refuse, before any engine starts, a conditioning whose sine would open a gap at the wall (its strain not
    below the packing's static strain, :func:`demxval.metrics.packing.affine_strain`) or whose ramp-down ends
    at or above the probe's smallest drive strain (``drive_strain``; inf: no drive to compare with)."""
    from ..metrics.packing import affine_strain, find_contacts

    static = affine_strain(find_contacts(prep, read_packing(packing)))
    if not condition.strain < static:
        raise ValueError(f"conditioning strain = {condition.strain:g}: not below the packing's static strain "
                         f"{static:.3g} at {stress:g} Pa (the overlaps' affine strain), so the wall would open a "
                         f"gap; allowed: below {static:.3g}")
    condition.check_below(drive_strain, "the probe's smallest drive strain")


def pair_probe(every: int, protocol: ProbeProtocol = ProbeProtocol()) -> dict:
    """The paper's two layers (0.2 and 0.4 l_y, +- 0.2 mm), sampled every ``every`` steps."""
    return {"kind": "layers", "axis": "y", "every": int(every),
            "layers": [{"center_fraction": c, "half_width": h} for c, h in protocol.pair]}


def shape_probe(every: int, protocol: ProbeProtocol = ProbeProtocol(), exclude=()) -> dict:
    """``protocol.shape_layers`` equal layers tiling the height wall to wall, ``exclude`` (rattlers) left out.

    Layer ``k`` is centred at ``(k + 1/2) / K`` of the height with half width ``1 / (2K)``: with
    heights from the servo wall, the ideal column's quarter-wave displacement shapes sampled at
    these centres are the columns of a DCT-IV matrix, exactly orthogonal (MAC 0 between any two).
    """
    k = int(protocol.shape_layers)
    if k < 3:
        raise ValueError(f"shape_layers = {k}: a mode shape needs >= 3 layers")
    return {"kind": "layers", "axis": "y", "every": int(every), "exclude": [int(i) for i in exclude],
            "layers": [{"center_fraction": (j + 0.5) / k, "half_width_fraction": 0.5 / k} for j in range(k)]}


def check_shape_layers(sc: Scenario, protocol: ProbeProtocol = ProbeProtocol()) -> None:
    """Raise ``ValueError`` unless every shape layer of ``sc`` (its second layers probe) holds at least
    ``protocol.min_layer_particles`` beads after the rattlers are left out."""
    from ..scenarios.layers import resolve

    _, members = resolve(sc, sc.probes[1])
    counts = [m.size for m in members]
    if min(counts) < protocol.min_layer_particles:
        j = int(min(range(len(counts)), key=counts.__getitem__))
        raise ValueError(f"shape_layers = {protocol.shape_layers}: layer {j} of {sc.meta.name!r} holds "
                         f"{counts[j]} beads without rattlers, fewer than min_layer_particles = "
                         f"{protocol.min_layer_particles} (a layer's mean must be a continuum field); "
                         f"use fewer layers (counts: {counts})")


_RATTLERS: dict = {}


def rattler_indices(prep: Scenario, packing: Path) -> tuple[int, ...]:
    """The packing's rattlers as the probe starts (the packing file at rest): particles left with fewer
    than 2 contacts (walls count) once every such particle is removed, iteratively
    (:func:`demxval.metrics.packing.rattlers`, the packing metrics' rule for frictional beads)."""
    from ..metrics.packing import find_contacts, min_contacts_for, rattlers

    p = Path(packing)
    key = (prep.content_hash(), str(p.resolve()), p.stat().st_mtime_ns)
    if key not in _RATTLERS:
        c = find_contacts(prep, read_packing(p))
        _RATTLERS[key] = tuple(int(i) for i in np.flatnonzero(rattlers(c, min_contacts_for(prep))))
    return _RATTLERS[key]


def every_for(dt: float, frequency: float, samples_per_period: int) -> int:
    """Steps between samples so that a period of ``frequency`` holds at least ``samples_per_period``."""
    return max(1, int(math.floor(1.0 / (frequency * dt * samples_per_period))))


def _record_every(dt: float, duration: float, records: int) -> int:
    return max(1, int(duration / dt) // max(1, records))


def sine_stage(name: str, frequency: float, amplitude: float, periods: int, dt: float, servo: dict,
               records: int, rise: float = 0.0) -> dict:
    """A drive stage: the top wall at ``amplitude sin(2 pi f t)`` for ``periods`` periods, servo kept;
    ``rise`` [s]: the onset ramped over that time (0: a sudden start, the former scenes exactly)."""
    duration = periods / frequency
    motion = {"amplitude": amplitude, "frequency": frequency}
    if rise > 0.0:  # a linear rise of the amplitude (Motion.envelope); absent otherwise, so older scenes hash as before
        motion["envelope"] = {"rise": rise}
    return {"name": name, "kind": "drive", "duration": duration, "record_every": _record_every(dt, duration, records),
            "walls": {DRIVE_WALL: {"motion": motion}, SERVO_WALL: {"servo": servo}}}


def frequency_tag(f: float) -> str:
    """``23456.7`` -> ``f23457hz`` (names of sweep points)."""
    return f"f{round(f):d}hz"


# ============================================================================ expansions
def sweep_scenes(prep: Scenario, packing: Path, sweep: Sweep, name: str,
                 protocol: ProbeProtocol = ProbeProtocol()) -> list[Scenario]:
    """The stepped sine: one scene per frequency (independent) or one scene through them (continuous)."""
    base = probe_scene(prep, packing, f"{name}-check", [], pair_probe(1, protocol), protocol)
    height = sample_height(base)
    amplitude = sweep.metres(height)
    freqs = sweep.frequencies()
    check_probe(base, DRIVE_WALL, SERVO_WALL, max(freqs), sweep.samples_per_period, amplitude)
    servo, dt = _servo(prep), base.dt
    every = every_for(dt, max(freqs), sweep.samples_per_period)
    if sweep.mode == "continuous":
        stages = [sine_stage(f"drive-{frequency_tag(f)}", f, amplitude, sweep.periods, dt, servo, protocol.wall_records)
                  for f in freqs]
        return [probe_scene(prep, packing, f"{name}-sweep", stages, pair_probe(every, protocol), protocol)]
    return [probe_scene(prep, packing, f"{name}-{frequency_tag(f)}",
                        [sine_stage("drive", f, amplitude, sweep.periods, dt, servo, protocol.wall_records)],
                        pair_probe(every_for(dt, f, sweep.samples_per_period), protocol), protocol)
            for f in freqs]


@dataclass(frozen=True)
class RingUp:
    """The stepped sine in the linear regime (issue 20 item 4): every window scaled by the peak's ring-up time.

    A mode of quality ``Q`` at ``f`` reaches its steady amplitude in ``tau = Q / (pi f)`` (its amplitude's
    time constant), i.e. ``Q / pi`` periods at any frequency; after ``5 tau`` what is left of the start-up
    transient is ``e^-5 = 0.7 %`` of the response, and it decays further over the window. Each point drives
    ``rise`` periods (the ramped onset), then discards ``discard`` ring-up times and analyses the last
    ``max(min_analysed, analysed Q / pi)`` periods (>= 3 ring-up times), and the last ``check_periods`` too
    (the window check: the result must not move between 40 and 100 analysed periods). ``points`` points
    over ``f0 (1 +- band / Q)`` (``band = 2``: +-4 half-power half-widths, phase within +-76 deg of the
    resonance's: the part of the circle a single-mode fit is well conditioned on), fitted by the complex
    single-mode model (:func:`demxval.metrics.peaks.fit_single_mode`). ``factor``: the drive's amplitude
    as a multiple of the chirp's displacement amplitude at that frequency (<= 1: never above the chirp,
    which is already at the measured linearity threshold at 10 kPa).
    """

    discard: float = 5.0
    analysed: float = 3.0
    min_analysed: int = 100
    check_periods: int = 40
    band: float = 2.0
    points: int = 5
    rise: int = 3
    factor: float = 0.3
    samples_per_period: int = 50
    #: the single-mode fit's complex background over the points (:data:`demxval.metrics.peaks.BACKGROUNDS`):
    #: linear, since a constant one is not enough where the mode is one of a split family (smoke 10 kPa: 3 lambda/4
    #: at 22.8 kHz beside a 21.6 kHz twin and the pair strain's zero between them at 22.35 kHz, inside +-2 / Q):
    #: measured on LIGGGHTS / LAMMPS at 0.3x, 9 points, the constant background's f0 is 0.40 / 0.33 % above the
    #: broadband peak, the linear one's 0.06 / 0.03 % (docs/findings/resonance-stepped.md)
    background: str = "linear"

    def __post_init__(self):
        if not 0.0 < self.factor <= 1.0:
            raise ValueError(f"ring-up factor = {self.factor}: the stepped drive must be > 0 and at most the "
                             "chirp's amplitude (factor <= 1)")
        from ..metrics.peaks import BACKGROUNDS

        if self.points < 5:
            raise ValueError(f"ring-up points = {self.points}: the complex single-mode fit needs >= 5")
        if self.background not in BACKGROUNDS[1:3]:
            raise ValueError(f"ring-up background = {self.background!r}: allowed 'constant' or 'linear'")
        if 2 * self.points <= 4 + 2 * BACKGROUNDS.index(self.background):
            raise ValueError(f"ring-up points = {self.points}: too few for a {self.background} background")
        if self.discard < 5.0 or self.analysed < 3.0:
            raise ValueError(f"ring-up discard = {self.discard}, analysed = {self.analysed} ring-up times: "
                             "issue 20 asks >= 5 discarded and >= 3 analysed")
        if not 0 < self.check_periods <= self.min_analysed:
            raise ValueError(f"check_periods = {self.check_periods} must be in (0, min_analysed = {self.min_analysed}]")

    def periods(self, q: float) -> tuple[int, int]:
        """(discarded, analysed) periods after the rise for a peak of quality ``q``."""
        if not q > 0:
            raise ValueError(f"Q = {q}: a ring-up window needs the peak's Q > 0")
        tau = q / math.pi  # the ring-up time in periods
        return math.ceil(self.discard * tau), max(self.min_analysed, math.ceil(self.analysed * tau))

    def analysed_of(self, periods: float) -> int:
        """The analysed periods of a stage of ``periods`` periods (rise included): :meth:`periods` inverted,
        the analysed part at most one period short of ``analysed`` ring-up times where that is longer than
        ``min_analysed``."""
        after = periods - self.rise
        return max(self.min_analysed, int(math.floor(after * self.analysed / (self.analysed + self.discard) + 1e-9)))

    def frequencies(self, f0: float, q: float) -> list[float]:
        """The points: ``f0 (1 + band / Q x k / m)``, ``k = -m .. m`` (``points`` of them, evenly spaced)."""
        return [float(f0 * (1.0 + self.band / q * x)) for x in np.linspace(-1.0, 1.0, self.points)]


def ringup_scenes(prep: Scenario, packing: Path, f0: float, q: float, amplitude: float, name: str, ringup: RingUp,
                  protocol: ProbeProtocol = ProbeProtocol()) -> list[Scenario]:
    """The ring-up stepped sine around a peak at ``f0`` of quality ``q``: one scene per point, each from the
    relaxed packing, the top wall at ``amplitude`` [m] for ``rise + discard + analysed`` periods."""
    base = probe_scene(prep, packing, f"{name}-check", [], pair_probe(1, protocol), protocol)
    freqs = ringup.frequencies(f0, q)
    check_probe(base, DRIVE_WALL, SERVO_WALL, max(freqs), ringup.samples_per_period, amplitude)
    discard, analysed = ringup.periods(q)
    servo, dt, out = _servo(prep), base.dt, []
    for f in freqs:
        stage = sine_stage("drive", f, amplitude, ringup.rise + discard + analysed, dt, servo, protocol.wall_records,
                           rise=ringup.rise / f)
        out.append(probe_scene(prep, packing, f"{name}-{frequency_tag(f)}", [stage],
                               pair_probe(every_for(dt, f, ringup.samples_per_period), protocol), protocol))
    return out


def broadband_scene(prep: Scenario, packing: Path, chirp: Broadband, name: str,
                    protocol: ProbeProtocol = ProbeProtocol(), stress: float | None = None) -> Scenario:
    """The fast path: a linear chirp of the top wall, then a ring-down with the wall held."""
    servo = _servo(prep, stress)
    base = probe_scene(prep, packing, f"{name}-check", [], pair_probe(1, protocol), protocol, stress)
    height = sample_height(base)
    motion = chirp_motion(chirp, height)
    check_probe(base, DRIVE_WALL, SERVO_WALL, chirp.stop, 4, chirp.largest_displacement(height))
    stages = chirp_stages(motion, chirp, None if protocol.hold_servo else servo)
    return probe_scene(prep, packing, name, stages, pair_probe(chirp.sample_every, protocol), protocol, stress)


def chirp_motion(chirp: Broadband, height: float) -> dict:
    """The chirp's wall motion (scenario format) for a sample of height ``height`` [m]."""
    motion = {"start": chirp.start, "stop": chirp.stop}
    if chirp.velocity_amplitude is not None:
        motion["velocity_amplitude"] = chirp.velocity_amplitude
    else:
        motion["amplitude"] = chirp.amplitude if chirp.amplitude is not None else chirp.drive_strain * height
    return motion


def chirp_stages(motion: dict, chirp: Broadband, servo: dict | None, suffix: str = "") -> list[dict]:
    """The chirp of the top wall (servo kept) and its ring-down, named ``chirp<suffix>``, ``ringdown<suffix>``;
    ``servo`` None: the servo wall held in both (named by neither stage, it stays where the settle left it)."""
    walls = {DRIVE_WALL: {"motion": {"chirp": motion}}}
    if servo is not None:
        walls[SERVO_WALL] = {"servo": servo}
    stages = [{"name": f"chirp{suffix}", "kind": "drive", "duration": chirp.duration,
               "record_every": chirp.sample_every, "walls": walls}]
    if chirp.ringdown > 0.0:
        ring = (_hold(f"ringdown{suffix}", chirp.ringdown, servo) if servo is not None else
                {"name": f"ringdown{suffix}", "kind": "relax", "duration": chirp.ringdown, "walls": {}})
        stages.append({**ring, "record_every": chirp.sample_every})
    return stages


def mode_scene(prep: Scenario, packing: Path, frequency: float, amplitude: float, periods: int, name: str,
               samples_per_period: int = 50, protocol: ProbeProtocol = ProbeProtocol()) -> Scenario:
    """A long sine at one (A, f): the mode profile, from the shape layers every probe records."""
    base = probe_scene(prep, packing, f"{name}-check", [], pair_probe(1, protocol), protocol)
    check_probe(base, DRIVE_WALL, SERVO_WALL, frequency, samples_per_period, amplitude)
    stage = sine_stage("drive", frequency, amplitude, periods, base.dt, _servo(prep), protocol.wall_records)
    return probe_scene(prep, packing, name, [stage], pair_probe(every_for(base.dt, frequency, samples_per_period),
                                                                protocol), protocol)


def at_timestep_fraction(sc: Scenario, factor: float) -> Scenario:
    """The scene with its timestep multiplied by ``factor`` (the dt/2 convergence check), renamed."""
    ts = sc.timestep.model_dump(mode="json", exclude_none=True)
    if ts.get("value") is not None:
        ts["value"] = ts["value"] * factor
    else:
        ts["fraction"] = ts["fraction"] * factor
    probes = []
    for p in sc.probes:
        d = p.model_dump(mode="json", exclude_none=True)
        d["every"] = max(1, round(d.get("every", 1) / factor))
        probes.append(d)
    stages = []
    for st in sc.stages:
        d = st.model_dump(mode="json", exclude_none=True)
        if d.get("record_every"):
            d["record_every"] = max(1, round(d["record_every"] / factor))
        stages.append(d)
    meta = sc.meta.model_dump(mode="json") | {"name": f"{sc.meta.name}-dt{factor:g}"}
    return sc.with_changes(timestep=ts, probes=probes, stages=stages, meta=meta)


# ============================================================================ the paired stress path
#: the ramp stage's duration when the protocol gives none: the step's estimated time times this (the estimate's
#: stiffness is the 10 kPa network's scaled by Hertz, sigma^(1/3) in M, where the measured peaks rise faster)
RAMP_MARGIN = 1.5
#: the exponent of the wave speed with stress in the ramp's estimate: Hertz at fixed fabric (c ~ sigma^(1/6))
WAVE_SPEED_EXPONENT = 1.0 / 6.0


def servo_at(prep: Scenario, stress: float) -> dict:
    """The preparation's servo at ``stress`` [Pa]: its speed limit, its gain scaled with the stress as the
    preparation defines it (``k = v_max / sigma``: ``k_prep sigma_prep / sigma``), so every stress of a path
    sees the servo end its own preparation would have had."""
    sv = servo_of(prep)[1]
    return {"stress": float(stress), "max_velocity": sv.max_velocity, "gain": sv.k * sv.stress / float(stress)}


@dataclass(frozen=True)
class RampStep:
    """One re-servo step of a paired path, as :func:`ramp_plan` estimates it.

    ``max_velocity`` [m/s]: the wave-limited speed, ``rho_bulk c_max max_velocity = ramp_wave target``
    (``c_max`` the larger wave speed of the two stresses); ``gain = max_velocity / target`` (the preparation's
    definition at that speed); ``travel`` [m]: ``l_y |delta sigma| / M`` with the softer of the two moduli;
    ``needed`` [s]: the proportional servo's time to come within ``ramp_residual`` of the target (a phase at the
    speed limit while the error exceeds the target, then the exponential approach, time constant
    ``l_y / (M gain)``); ``duration`` [s]: the stage's.
    """

    label: str
    start: float
    target: float
    max_velocity: float
    gain: float
    travel: float
    needed: float
    duration: float

    def servo(self) -> dict:
        """The ramp stage's servo (scenario format)."""
        return {"stress": self.target, "max_velocity": self.max_velocity, "gain": self.gain}


_WAVE_SPEED: dict = {}


def wave_speed(prep: Scenario, packing: Path, protocol: ProbeProtocol = ProbeProtocol()) -> tuple[float, float, float]:
    """(bulk density [kg/m^3], P-wave speed c [m/s], height l_y [m]) of ``packing`` at the preparation's stress:
    ``c = 4 l_y f(lambda/4)`` of the network's static axial stiffness (:func:`demxval.metrics.network.column_estimate`,
    no engine), ``rho_bulk`` from :func:`demxval.metrics.probe.bulk_density`."""
    from ..metrics import network as nw
    from ..metrics.probe import bulk_density

    p = Path(packing)
    key = (prep.content_hash(), str(p.resolve()), p.stat().st_mtime_ns)
    if key not in _WAVE_SPEED:
        base = probe_scene(prep, p, "wave-speed", [], pair_probe(1, protocol), protocol)
        height = sample_height(base)
        net = nw.network(read_packing(p), nw.contact_model(base, DRIVE_WALL, SERVO_WALL), check_rest=False)
        _WAVE_SPEED[key] = (bulk_density(base), 4.0 * height * nw.column_estimate(net), height)
    return _WAVE_SPEED[key]


def ramp_step(label: str, start: float, target: float, rho: float, c0: float, sigma0: float, height: float,
              protocol: ProbeProtocol) -> RampStep:
    """One step's wave-limited servo and its estimated time (:class:`RampStep`); the stiffness at a stress
    is the packing's ``c0`` at ``sigma0`` scaled by ``(sigma / sigma0)^WAVE_SPEED_EXPONENT``."""
    def c(sig: float) -> float:
        return c0 * (sig / sigma0) ** WAVE_SPEED_EXPONENT

    def modulus(sig: float) -> float:
        return rho * c(sig) ** 2

    v = protocol.ramp_wave * target / (rho * max(c(start), c(target)))
    gain = v / target
    clamped, error, t = 0.0, abs(start - target), 0.0
    if start > 2.0 * target:  # unloading by more than the target: the speed limit binds until the error is the target
        clamped = height * (start - 2.0 * target) / modulus(2.0 * target)
        t, error = clamped / v, target
    soft = modulus(min(start, target))
    if error > protocol.ramp_residual * target:
        t += height / (soft * gain) * math.log(error / (protocol.ramp_residual * target))
    travel = height * abs(start - target) / soft
    duration = protocol.ramp if protocol.ramp is not None else math.ceil(t * RAMP_MARGIN / 1e-4) * 1e-4
    return RampStep(label, float(start), float(target), v, gain, travel, t, duration)


def path_labels(tags) -> list[str]:
    """Stage labels of a stress path: the tag, ``<tag>-back`` where the path returns to a stress
    (``<tag>-back2`` the next time)."""
    out, seen = [], {}
    for t in tags:
        n = seen.get(t, 0)
        seen[t] = n + 1
        out.append(t if n == 0 else f"{t}-back" + (str(n) if n > 1 else ""))
    return out


def ramp_plan(prep: Scenario, packing: Path, tags, protocol: ProbeProtocol = ProbeProtocol(),
              stresses: dict | None = None) -> list[RampStep]:
    """The re-servo steps of the path ``tags`` (stress tags, the first the preparation's stress).

    Raises ``ValueError`` before any engine starts: an unknown tag, a path that does not start at the
    packing's stress, a ramp (``protocol.ramp``) shorter than a step's estimated time.
    """
    stresses = STRESSES if stresses is None else stresses
    unknown = [t for t in tags if t not in stresses]
    if unknown or len(tags) < 2:
        raise ValueError(f"paired path {list(tags)}: needs >= 2 stress tags of {list(stresses)}"
                         + (f" (unknown: {unknown})" if unknown else ""))
    sigma0 = servo_of(prep)[1].stress
    if not math.isclose(stresses[tags[0]], sigma0, rel_tol=1e-9):
        raise ValueError(f"paired path {list(tags)}: starts at {stresses[tags[0]]:g} Pa, but the packing of "
                         f"{prep.meta.name!r} was made at {sigma0:g} Pa; a path starts at its packing's stress")
    for f, name in ((protocol.ramp_wave, "ramp_wave"), (protocol.ramp_residual, "ramp_residual")):
        if not 0.0 < f < 1.0:
            raise ValueError(f"{name} = {f!r}: a fraction of the target stress in (0, 1)")
    rho, c0, height = wave_speed(prep, packing, protocol)
    steps = []
    for label, a, b in zip(path_labels(tags)[1:], tags, tags[1:]):
        step = ramp_step(label, stresses[a], stresses[b], rho, c0, sigma0, height, protocol)
        if step.needed > step.duration:
            raise ValueError(
                f"ramp = {step.duration:.3g} s: the step to {label} ({step.start:g} -> {step.target:g} Pa) needs "
                f"~{step.needed:.3g} s at the wave-limited servo (v_max = {step.max_velocity:.3g} m/s so that "
                f"rho c v_max = {protocol.ramp_wave:g} x {step.target:g} Pa; wall travel ~ l_y |d sigma| / M = "
                f"{step.travel:.3g} m, time constant l_y / (M k)) to come within {protocol.ramp_residual:g} of the "
                f"target; allowed: ramp >= {step.needed:.3g} s, or ramp = None (each step its own estimate)")
        steps.append(step)
    return steps


def check_sweep(amplitudes, chirp: Broadband, prep: Scenario, packing: Path, height: float) -> tuple[float, ...]:
    """The softening sweep's multiples of the chirp's amplitude, ascending, or ``ValueError`` before any engine
    starts: a multiple not above 1 (the path's own chirp is the 1x point) or repeated, or a largest chirp whose
    displacement (at its lowest frequency) over the height is not below the packing's static strain at the
    path's first stress (:func:`demxval.metrics.packing.affine_strain`: the wall would open a gap; the static
    strain only grows up the path)."""
    from ..metrics.packing import affine_strain, find_contacts

    amps = tuple(float(m) for m in amplitudes)
    if not amps:
        return amps
    if any(not m > 1.0 for m in amps) or len(set(amps)) != len(amps) or list(amps) != sorted(amps):
        raise ValueError(f"paired_amplitudes = {list(amps)}: multiples of the chirp's amplitude, each > 1 (the "
                         "path's own chirp is the 1x point), distinct and ascending (the paper's progressively "
                         "increasing amplitudes)")
    strain = chirp.largest_displacement(height) * amps[-1] / height
    static = affine_strain(find_contacts(prep, read_packing(packing)))
    if not strain < static:
        raise ValueError(f"paired_amplitudes = {list(amps)}: the largest chirp's strain {strain:.3g} (x{amps[-1]:g} "
                         f"at its lowest frequency) is not below the packing's static strain {static:.3g}, so the wall "
                         f"would open a gap; allowed: multiples up to {static / strain * amps[-1]:.3g}")
    return amps


def paired_scene(prep: Scenario, packing: Path, chirp: Broadband, tags, name: str,
                 protocol: ProbeProtocol = ProbeProtocol(), stresses: dict | None = None,
                 amplitudes: tuple[float, ...] = (), sweep_exponent: float = 0.0) -> Scenario:
    """One probe scene taking one packing through the stress path ``tags`` (a paired path).

    The packing (made at ``tags[0]``'s stress) is loaded and equilibrated as :func:`probe_scene` does; then at
    each stress of the path: a ramped re-servo (``ramp-<label>``: :func:`ramp_plan`'s wave-limited servo; none at
    the first), the same equilibration (``equilibrate-<label>``, ``settle-<label>``) under the servo the
    preparation would have had there (:func:`servo_at`), ``protocol.condition``'s stages if it has one (each
    named ``<its name>-<label>``: the same conditioning at every stress), then the chirp and ring-down
    (``chirp-<label>``, ``ringdown-<label>``) of :func:`broadband_scene`. One scene, so every stress step keeps
    what the previous built (a packing file has no tangential contact history).

    ``amplitudes``: the softening sweep (the paper's Fig. 3; :func:`check_sweep`): at each stress up the path
    (not at a return), after its own chirp, one more chirp and ring-down per multiple of the chirp's velocity
    amplitude, ascending (``chirp-<label>-x<multiple>``). The paper swept every amplitude from the same
    packing; here each sweep follows the smaller ones and the next stress follows the largest, so the path's
    later stresses see a packing the sweep has driven (compare its exponent with a path without a sweep).
    ``sweep_exponent`` n: at stress sigma the multiples are ``m (sigma / sigma_0)^n`` (sigma_0 the path's first
    stress; the label keeps ``m``): n = 2/3 drives every stress to the same Hertz-rescaled strain
    eps / (sigma / Y)^(2/3), the paper's collapse variable, so the curves overlap on Fig. 3's bottom axis. The
    gap check is made at the first stress; the static strain it compares with grows as sigma^(2/3) too.

    ``protocol.condition``: anything with ``stages(height, servo, drive_wall, servo_wall, dt) -> list[dict]``
    (``scenarios.probing.Conditioning``), checked once against the packing as loaded (:func:`check_conditioning`:
    the static strain, which the gap check compares with, only grows with the stress), or None.
    """
    from dataclasses import replace

    from ..metrics.resonance import SWEEP_MARK

    stresses = STRESSES if stresses is None else stresses
    steps = ramp_plan(prep, packing, tags, protocol, stresses)
    labels = path_labels(tags)
    condition, plain = protocol.condition, replace(protocol, condition=None)
    base = probe_scene(prep, packing, f"{name}-check", [], pair_probe(1, protocol), plain)
    height, dt = sample_height(base), base.dt
    amps = check_sweep(amplitudes, chirp, prep, Path(packing), height)
    if not (math.isfinite(sweep_exponent) and sweep_exponent >= 0.0):
        raise ValueError(f"paired_sweep_exponent = {sweep_exponent!r}: a finite exponent >= 0 (0: the same multiples "
                         "at every stress; 2/3: the same Hertz-rescaled strain eps / (sigma / Y)^(2/3))")
    loudest = max(amps, default=1.0) * max((stresses[t] / stresses[tags[0]]) ** sweep_exponent for t in tags)
    check_probe(base, DRIVE_WALL, SERVO_WALL, chirp.stop, 4, chirp.largest_displacement(height) * loudest)
    motion = chirp_motion(chirp, height)
    stages: list[dict] = []
    for i, (label, tag) in enumerate(zip(labels, tags)):
        servo, sfx = servo_at(prep, stresses[tag]), f"-{label}"
        if i > 0:
            step = steps[i - 1]
            stages += [_hold(f"ramp{sfx}", step.duration, step.servo()),
                       _hold(f"equilibrate{sfx}", protocol.equilibrate, servo, protocol.equilibrate_drag),
                       _hold(f"settle{sfx}", protocol.settle, servo)]
        if condition is not None:
            stages += [{**st, "name": f"{st['name']}{sfx}"}
                       for st in condition.stages(height, servo, DRIVE_WALL, SERVO_WALL, dt)]
        stages += chirp_stages(motion, chirp, servo, sfx)
        if tag not in tags[:i]:  # the softening sweep at each stress up the path
            scale = (stresses[tag] / stresses[tags[0]]) ** sweep_exponent
            for m in amps:
                louder = {k: v * m * scale if k in ("velocity_amplitude", "amplitude") else v for k, v in motion.items()}
                stages += chirp_stages(louder, chirp, servo, f"{sfx}{SWEEP_MARK}{m:g}")
    if condition is not None:
        check_conditioning(condition, prep, Path(packing), stresses[tags[0]], _smallest_drive(stages) / height)
    sc = probe_scene(prep, packing, name, stages, pair_probe(chirp.sample_every, protocol), plain,
                     suffix=f"-{labels[0]}")
    steps_text = "; ".join(f"{s.label}: {s.start / 1e3:g} -> {s.target / 1e3:g} kPa in {s.duration * 1e3:.3g} ms, "
                           f"v_max {s.max_velocity:.3g} m/s" for s in steps)
    meta = sc.meta.model_dump(mode="json")
    meta["description"] = f"Paired stress path of one packing of {prep.meta.name}: {' -> '.join(labels)}"
    meta["assumptions"] = [*meta["assumptions"], f"ramped re-servo, rho c v_max <= {protocol.ramp_wave:g} of the "
                           f"target stress, gain v_max / sigma: {steps_text}"]
    if amps:
        meta["assumptions"].append("softening sweep at every stress up the path, after its own chirp: chirps at "
                                   f"{', '.join(f'{m:g}' for m in amps)} x its amplitude"
                                   + (f" x (sigma / sigma_0)^{sweep_exponent:.4g}" if sweep_exponent else "")
                                   + ", ascending, one packing")
    if condition is not None and hasattr(condition, "describe"):
        meta["assumptions"].append(f"probe: conditioned at every stress before its chirp ({condition.describe()})")
    return sc.with_changes(meta=meta)


__all__ = ["ProbeProtocol", "probe_scene", "sweep_scenes", "broadband_scene", "mode_scene",
           "paired_scene", "ramp_plan"]


# ============================================================================ the plan of a study
@dataclass(frozen=True)
class ResonancePlan:
    """What one variant of the study runs (see the module docstring; the suites at the end).

    ``tags``: stresses of the independent packings (way 1); the first is the paper's Fig. 2
    packing, which the stepped sine, the linearity and softening runs and the mode profile probe;
    ``restress``: the one-packing way (the first tag's packing re-servoed to every other tag).
    ``linearity``: velocity amplitudes of extra broadband runs at the first tag, as multiples of
    ``broadband.velocity_amplitude``. ``softening``: drive strains of stepped sines around the
    3 lambda/4 peak. ``stepped``: the stepped sine around each broadband peak (the window as a
    fraction of the peak frequency, the number of points), None for none.
    """

    size: str
    tags: tuple[str, ...]
    broadband: Broadband
    #: which packings' broadband runs get a dt/2 twin: "all", "first" (the first tag's) or "none"
    halve_dt: str = "all"
    restress: bool = True
    moduli: bool = True
    stepped: tuple[float, int] | None = (0.12, 9)
    #: which named modes get a stepped window (all of them by default)
    stepped_modes: tuple[str, ...] = ("lambda/4", "3 lambda/4", "5 lambda/4")
    stepped_periods: tuple[int, int] = (24, 12)
    #: (periods, discarded) of the stepped windows around the peaks, if not ``stepped_periods`` (which
    #: the softening runs and the mode profile keep): a linear peak of quality Q rings up in
    #: Q / (pi f), 1.6 ms for Q = 100 at 20 kHz, longer than 24 periods (1.2 ms)
    window_periods: tuple[int, int] | None = None
    #: the ring-up stepped sine around each of ``stepped_modes`` (issue 20 item 4), None for none
    ringup: RingUp | None = None
    #: how many of the study's engines run it, the first in the registry's preference order
    #: (:func:`demxval.adapters.by_preference`; None: every engine of the study)
    ringup_engines: int | None = None
    #: engines that also run the continuous sweep (by default the reference engine alone)
    continuous_on: tuple[str, ...] = (REFERENCE,)
    linearity: tuple[float, ...] = (0.1, 0.3, 3.0, 10.0)
    #: a second stepped window around 3 lambda/4 at this multiple of the chirp's amplitude, compared
    #: with the linearity run at the same multiple (both linear where the chirp itself is not); None: none
    linear_stepped: float | None = None
    softening: tuple[float, ...] = ()
    softening_points: int = 7
    mode_periods: int = 40
    protocol: ProbeProtocol = field(default_factory=ProbeProtocol)
    #: seeds of the independent packings at every tag (way 1 of the exponent); the first is the one every
    #: other role probes, the others get a broadband run each (role ``broadband:s<seed>``) and their moduli
    seeds: tuple[int, ...] = (1,)
    #: seeds of the paired stress paths (way 2): each seed's packing at ``path[0]`` taken through ``path`` in one
    #: probe scene (:func:`paired_scene`, role ``paired:s<seed>``); () for none
    paired: tuple[int, ...] = ()
    #: the paired path's stresses: up through every stress, then back to the first (the control)
    path: tuple[str, ...] = ("10kpa", "22kpa", "55kpa", "113kpa", "10kpa")
    #: the paired paths' softening sweep (the paper's Fig. 3 on one packing; :func:`paired_scene`'s ``amplitudes``):
    #: multiples of the chirp's amplitude chirped at every stress up the path after its own chirp; () for none
    paired_amplitudes: tuple[float, ...] = ()
    #: the sweep's multiples scaled by (sigma / sigma_0)^this at each stress (2/3: the same Hertz-rescaled strain)
    paired_sweep_exponent: float = 0.0
    #: the first tag's broadband and linearity runs again in other ways (:data:`VARIANTS`), each on the
    #: engines that can run it, beside the plan's own: "unconditioned" (the protocol without its
    #: conditioning: the before of the after), "rolling" (the paper's rolling resistance, ``rolling``)
    variants: tuple[str, ...] = ()
    #: the paper's rolling-resistance coefficient (constant directional torque, mu_r) of the "rolling" variant
    rolling: float = 0.01


# ============================================================================ running it
@dataclass(frozen=True)
class PackingView:
    """What the report's picture of a probed packing draws (the paper's Fig. 1, seen from the side): the
    beads as the probe scene loads them, the walls by role, the layers probes' edges along y [m]."""

    #: bead centres along x and along the column axis y, and radii [m]
    x: np.ndarray
    y: np.ndarray
    radius: np.ndarray
    #: the bead centres' depth (z) [m]: the picture draws the far beads first
    z: np.ndarray
    #: the cell along x [m]
    x_span: tuple[float, float]
    #: role ("driven wall", "servo wall") -> (wall name, its y at step 0 [m])
    walls: dict
    #: the shape layers' edges along y, ascending [m]
    shape_edges: tuple
    #: the paper's layer pair: ((lo, hi), (lo, hi)) along y [m]
    pair: tuple


def packing_view(sc: Scenario) -> PackingView:
    """The :class:`PackingView` of a probe scene (its first layers probe the pair, its second the shape layers)."""
    from ..scenarios.layers import layer_bounds

    pos, walls = sc.positions(), {w.name: w.offset for w in sc.walls}
    shape = layer_bounds(sc, sc.probes[1])
    return PackingView(pos[:, 0], pos[:, 1], sc.radii(), pos[:, 2], (float(sc.domain.lo[0]), float(sc.domain.hi[0])),
                       {"driven wall": (DRIVE_WALL, float(walls[DRIVE_WALL])),
                        "servo wall": (SERVO_WALL, float(walls[SERVO_WALL]))},
                       tuple(sorted({float(v) for v in shape.ravel()})),
                       tuple((float(a), float(b)) for a, b in layer_bounds(sc, sc.probes[0])))


@dataclass(frozen=True)
class Probed:
    """The study's result: its outcomes, each probe with its role, and what the report needs to read them
    (the plan, the packer, the stresses by tag, the preparation stage), so that the report only renders."""

    packings: tuple = ()
    moduli: tuple = ()
    #: (role, tag, outcome): role "broadband", "broadband-dt/2", "restress" (tag: the stress it was
    #: brought to), "linearity:<factor>", "stepped:<mode>", "continuous:<mode>",
    #: "softening:<drive strain>", "mode"; tag the stress tag
    probes: tuple = ()
    plan: ResonancePlan | None = None
    #: the engine whose packings every engine probes
    packer: str = ""
    #: stress tag -> stress [Pa]
    stresses: dict = field(default_factory=dict)
    #: the study's measurements (:func:`demxval.metrics.resonance.analyse`): every run's transfer function,
    #: peaks named by shape, stepped points, mode profile; the report renders them
    measured: dict = field(default_factory=dict)
    #: the preparation stage whose packing file the probes load
    prep_stage: str = ""
    #: stress tag -> the packing's computed normal modes (:func:`demxval.metrics.resonance.normal_mode_prediction`:
    #: servo free / fixed / slip bound, cost, predicted Q; or an error), no engine involved
    normal_modes: dict = field(default_factory=dict)
    #: stress tag -> the :class:`PackingView` of the packing every engine probed there (the report's Fig. 1)
    views: dict = field(default_factory=dict)

    @property
    def outcomes(self) -> list:
        """Every outcome, packings first."""
        return [*self.packings, *self.moduli, *(o for _, _, o in self.probes)]


def shared_packer(engines: list[str]) -> str:
    """The engine that makes the packings every engine probes: the first of
    :func:`~demxval.studies.packings.shared_packers` asked for."""
    packers = shared_packers()
    return next((e for e in packers if e in engines), packers[0])


def _name(plan: ResonancePlan, tag: str, what: str) -> str:
    return f"res-{plan.size}-{tag}-{what}"


def _broadband_for(plan: ResonancePlan, factor: float) -> Broadband:
    """The plan's chirp with its velocity (or displacement) amplitude scaled by ``factor``."""
    bb = plan.broadband
    if bb.velocity_amplitude is not None:
        return bb.model_copy(update={"velocity_amplitude": bb.velocity_amplitude * factor})
    key = "amplitude" if bb.amplitude is not None else "drive_strain"
    return bb.model_copy(update={key: getattr(bb, key) * factor})


#: variant -> what it changes (the roles of its runs are ``<variant>+<role>``)
VARIANTS = {"unconditioned": "the probe protocol without its conditioning stage",
            "rolling": "the paper's rolling resistance (constant directional torque) on the engines that have it",
            "fixed-servo": "the servo wall held where the settle left it during chirp and ring-down (a fixed-fixed "
                           "column: its Q without the servo's dashpot)"}


def variant_of(plan: ResonancePlan, variant: str, prep: Scenario, engines: list[str]):
    """(preparation scene, protocol, engines) of one variant of the plan's first-tag runs."""
    from dataclasses import replace

    from ..adapters import supporting

    if variant == "unconditioned":
        return prep, replace(plan.protocol, condition=None), list(engines)
    if variant == "rolling":
        contact = prep.contact.model_dump(mode="json", exclude_none=True)
        contact["rolling"] = {"model": "constant_directional_torque", "coefficient": plan.rolling}
        meta = prep.meta.model_dump(mode="json") | {"name": f"{prep.meta.name}-rolling"}
        return (prep.with_changes(contact=contact, meta=meta), plan.protocol,
                supporting("rolling.constant_directional_torque", engines, exact=True))
    if variant == "fixed-servo":
        return prep, replace(plan.protocol, hold_servo=True), list(engines)
    raise ValueError(f"variant = {variant!r}: allowed {sorted(VARIANTS)}")


def variant_cells(plan: ResonancePlan, engines: list[str], o, pk: Path) -> list[tuple[str, str, Cell]]:
    """The first tag's broadband and linearity runs in each of ``plan.variants``."""
    out, first = [], plan.tags[0]
    for variant in plan.variants:
        prep, protocol, on = variant_of(plan, variant, o.scenario, engines)
        for factor, role in ((1.0, "broadband"), *((f, f"linearity:{f:g}") for f in plan.linearity)):
            chirp = plan.broadband if factor == 1.0 else _broadband_for(plan, factor)
            what = "bb" if factor == 1.0 else f"x{factor:g}-bb"
            sc = broadband_scene(prep, pk, chirp, _name(plan, first, f"{variant}-{what}"), protocol)
            out += [(f"{variant}+{role}", first, Cell(sc, e, stage="probe", upstream=(o.key,))) for e in on]
    return out


def first_cells(plan: ResonancePlan, engines: list[str], shared: dict, store: Path) -> list[tuple[str, str, Cell]]:
    """Broadband runs (and their dt/2 twins) per stress, the one-packing re-servoed runs and the
    linearity runs: (role, tag, cell)."""
    out, first = [], plan.tags[0]
    for tag, o in shared.items():
        pk = packing_file(o, store)
        bb = broadband_scene(o.scenario, pk, plan.broadband, _name(plan, tag, "bb"), plan.protocol)
        out += [("broadband", tag, Cell(bb, e, stage="probe", upstream=(o.key,))) for e in engines]
        if plan.halve_dt == "all" or (plan.halve_dt == "first" and tag == first):
            half = at_timestep_fraction(bb, 0.5)
            out += [("broadband-dt/2", tag, Cell(half, e, stage="probe", upstream=(o.key,))) for e in engines]
    if first in shared:
        o = shared[first]
        pk = packing_file(o, store)
        if plan.restress:
            for tag in plan.tags[1:]:
                sc = broadband_scene(o.scenario, pk, plan.broadband, _name(plan, first, f"to-{tag}-bb"), plan.protocol,
                                     stress=STRESSES[tag])
                out += [("restress", tag, Cell(sc, e, stage="probe", upstream=(o.key,))) for e in engines]
        for factor in plan.linearity:
            sc = broadband_scene(o.scenario, pk, _broadband_for(plan, factor), _name(plan, first, f"x{factor:g}-bb"),
                                 plan.protocol)
            out += [(f"linearity:{factor:g}", first, Cell(sc, e, stage="probe", upstream=(o.key,))) for e in engines]
        out += variant_cells(plan, engines, o, pk)
    return out


def paired_cells(plan: ResonancePlan, engines: list[str], starts: dict, store: Path) -> list[tuple[str, str, Cell]]:
    """One paired-path scene per seed of ``plan.paired`` (``starts``: seed -> the packing run at ``plan.path[0]``)
    and engine: (``paired:s<seed>``, the path's first tag, cell)."""
    out, first = [], plan.path[0]
    for seed in plan.paired:
        o = starts.get(seed)
        if o is None:
            continue
        sc = paired_scene(o.scenario, packing_file(o, store), plan.broadband, plan.path,
                          _name(plan, first, f"s{seed}-paired" + ("-sweep" if plan.paired_amplitudes else "")),
                          plan.protocol, amplitudes=plan.paired_amplitudes,
                          sweep_exponent=plan.paired_sweep_exponent)
        out += [(f"paired:s{seed}", first, Cell(sc, e, stage="probe", upstream=(o.key,))) for e in engines]
    return out


def seed_cells(plan: ResonancePlan, engines: list[str], others: dict, store: Path) -> list[tuple[str, str, Cell]]:
    """Broadband runs of the independent packings of the seeds after the first (``others``: (tag, seed) ->
    packing run): (``broadband:s<seed>``, tag, cell)."""
    out = []
    for (tag, seed), o in others.items():
        bb = broadband_scene(o.scenario, packing_file(o, store), plan.broadband, _name(plan, tag, f"s{seed}-bb"),
                             plan.protocol)
        out += [(f"broadband:s{seed}", tag, Cell(bb, e, stage="probe", upstream=(o.key,))) for e in engines]
    return out


def window_sweep(plan: ResonancePlan, f0: float, amplitude: float, mode: str = "independent") -> Sweep:
    """A stepped sine of ``plan.stepped`` points over ``f0 (1 +- window)`` at ``amplitude`` [m]."""
    window, points = plan.stepped
    lo, hi = f0 * (1.0 - window), f0 * (1.0 + window)
    step = (hi - lo) / max(1, points - 1)
    periods, discard = plan.window_periods or plan.stepped_periods
    return Sweep(start=lo, stop=hi * (1 + 1e-9), step=step, periods=periods, discard=discard, amplitude=amplitude,
                 mode=mode)


def second_cells(plan: ResonancePlan, engines: list[str], shared: dict, store: Path,
                 peaks: dict[str, float], quality: dict[str, float] | None = None) -> list[tuple[str, str, Cell]]:
    """Around the packer's broadband peaks of the first stress (``peaks``: mode name -> Hz): the
    stepped sine (every engine, independent runs; the packer also continuous), the ring-up stepped
    sine (``quality``: mode name -> the Q its windows are scaled by, :func:`ringup_quality`), the
    softening runs and the mode profile at 3 lambda/4."""
    first = plan.tags[0]
    if first not in shared or not peaks:
        return []
    o = shared[first]
    pk, prep, out = packing_file(o, store), o.scenario, []
    height = sample_height(probe_scene(prep, pk, _name(plan, first, "height"), [], pair_probe(1), plan.protocol))
    amp = {name: _amplitude(plan, f, height) for name, f in peaks.items()}
    upstream = (o.key,)
    if plan.stepped is not None:
        for name, f in ((n, f) for n, f in peaks.items() if n in plan.stepped_modes):
            label = name.replace(" ", "").replace("/", "o")
            for sc in sweep_scenes(prep, pk, window_sweep(plan, f, amp[name]), _name(plan, first, f"st-{label}"),
                                   plan.protocol):
                out += [(f"stepped:{name}", first, Cell(sc, e, stage="probe", upstream=upstream)) for e in engines]
            for e in [x for x in plan.continuous_on if x in engines]:
                (sc,) = sweep_scenes(prep, pk, window_sweep(plan, f, amp[name], "continuous"),
                                     _name(plan, first, f"ct-{label}"), plan.protocol)
                out.append((f"continuous:{name}", first, Cell(sc, e, stage="probe", upstream=upstream)))
    if plan.ringup is not None:
        out += _ringup_cells(plan, engines, prep, pk, peaks, quality or {}, amp, upstream)
    f3 = peaks.get("3 lambda/4")
    if f3 is not None and plan.stepped is not None and plan.linear_stepped:
        k = plan.linear_stepped
        for sc in sweep_scenes(prep, pk, window_sweep(plan, f3, amp["3 lambda/4"] * k), _name(plan, first, f"stl{k:g}"),
                               plan.protocol):
            out += [(f"stepped-linear:{k:g}", first, Cell(sc, e, stage="probe", upstream=upstream)) for e in engines]
    if f3 is not None and plan.mode_periods > 0:
        sc = mode_scene(prep, pk, f3, amp["3 lambda/4"], plan.mode_periods, _name(plan, first, "mode"),
                        protocol=plan.protocol)
        out += [("mode", first, Cell(sc, e, stage="probe", upstream=upstream)) for e in engines]
    if f3 is not None:
        for strain in plan.softening:
            # peaks move down as the drive grows: the window reaches further below than above
            periods, discard = plan.stepped_periods
            sw = Sweep(start=f3 * 0.75, stop=f3 * 1.05, step=f3 * 0.3 / max(1, plan.softening_points - 1),
                       periods=periods, discard=discard, amplitude=strain * height)
            for sc in sweep_scenes(prep, pk, sw, _name(plan, first, f"soft{strain:g}"), plan.protocol):
                out += [(f"softening:{strain:g}", first, Cell(sc, e, stage="probe", upstream=upstream)) for e in engines]
    return out


def _ringup_cells(plan, engines, prep, pk, peaks, quality, amp, upstream) -> list[tuple[str, str, Cell]]:
    """The ring-up stepped sine around each of ``plan.stepped_modes`` that the packer's chirp named and
    whose Q is known: role ``ringup:<mode>``."""
    r, first, out = plan.ringup, plan.tags[0], []
    from ..adapters import by_preference

    engines = by_preference(engines)[:plan.ringup_engines]
    for name, f in ((n, f) for n, f in peaks.items() if n in plan.stepped_modes and quality.get(n)):
        label = name.replace(" ", "").replace("/", "o")
        for sc in ringup_scenes(prep, pk, f, quality[name], amp[name] * r.factor, _name(plan, first, f"ru-{label}"),
                                r, plan.protocol):
            out += [(f"ringup:{name}", first, Cell(sc, e, stage="probe", upstream=upstream)) for e in engines]
    return out


def ringup_quality(probes: list, packer: str, tag: str, normal_modes: dict) -> dict[str, tuple[float, str]]:
    """Mode name -> (the Q the ring-up windows are scaled by, where it came from): the larger of the packer's
    broadband fit of that peak and the normal-mode prediction's Q with the servo's dashpot (the pair's H1).

    Why the larger: the ring-up time grows with Q, and a too-short discard is the failure to avoid. The
    chirp's Q is measured on this packing but at the chirp's amplitude, where amplitude-dependent loss
    lowers it (ci 10 kPa: Q 19-22 at 1x, 114-117 at 0.1x, docs/findings/resonance.md), while the
    stepped sine drives below it; the prediction is the linear Q of the same packing (servo dashpot and
    contact damping, no slip), which the engines' small-amplitude Q matched at smoke size (54-59
    against 50-57). Either alone would undercount the ring-up in one of those cases."""
    from ..metrics.probe import broadband

    bb = {}
    for role, t, o in probes:
        if role == "broadband" and t == tag and o.engine == packer and o.ok:
            try:
                bb = {n: p.peak.quality.value for n, p in broadband(o.scenario, o.results).modes.items()}
            except ValueError:
                pass
    nm = (normal_modes.get(tag) or {}).get("q") or {}
    out = {}
    for mode in set(bb) | set(nm):
        cands = [(q, src) for q, src in ((bb.get(mode), "broadband fit"), ((nm.get(mode) or {}).get("dashpot"),
                                                                           "normal-mode prediction (dashpot)"))
                 if q is not None and math.isfinite(q) and q > 0]
        if cands:
            out[mode] = max(cands)
    return out


def _amplitude(plan: ResonancePlan, f: float, height: float) -> float:
    """The displacement amplitude the chirp has at ``f`` (the stepped sine drives as the chirp did there)."""
    bb = plan.broadband
    if bb.velocity_amplitude is not None:
        return bb.velocity_amplitude / (2.0 * math.pi * f)
    return bb.amplitude if bb.amplitude is not None else bb.drive_strain * height


def packer_peaks(probes: list, packer: str, tag: str) -> dict[str, float]:
    """Mode name -> frequency [Hz] of the peaks the packer's broadband run at ``tag`` names by their shape
    ({} if it named none)."""
    from ..metrics.probe import broadband

    for role, t, o in probes:
        if role == "broadband" and t == tag and o.engine == packer and o.ok:
            try:
                b = broadband(o.scenario, o.results)
            except ValueError:
                return {}
            return {name: n.peak.frequency.value for name, n in b.modes.items()}
    return {}


def run_resonance(engines: list[str], run_cells, store: Path, plan: ResonancePlan) -> Probed:
    """Packings by the shared packer, then moduli and broadband runs, then the runs around the peaks."""
    from .packings import shared_outcomes

    packer, store = shared_packer(engines), Path(store)
    # the first seed's packings first (as before the other seeds and the paired paths), each scene once
    cells = {}
    for c in (preparation_cells([packer], plan.size, plan.tags, plan.seeds[:1])
              + preparation_cells([packer], plan.size, plan.tags, plan.seeds[1:])
              + (preparation_cells([packer], plan.size, plan.path[:1], plan.paired) if plan.paired else [])):
        cells.setdefault(c.scenario.meta.name, c)
    preps = run_cells(list(cells.values()))
    shared = {tag: o for tag in plan.tags for o in shared_outcomes(preps, plan.seeds[0]).values()
              if o.scenario.meta.name.startswith(f"oedo-{plan.size}-{tag}-")}
    by_seed = {seed: shared_outcomes(preps, seed) for seed in {*plan.seeds, *plan.paired}}
    others = {(tag, seed): o for seed in plan.seeds[1:] for tag in plan.tags for o in by_seed[seed].values()
              if o.scenario.meta.name.startswith(f"oedo-{plan.size}-{tag}-")}
    starts = {seed: o for seed in plan.paired for o in by_seed[seed].values()
              if o.scenario.meta.name.startswith(f"oedo-{plan.size}-{plan.path[0]}-")}
    moduli = []
    if plan.moduli and shared:
        moduli = run_cells(moduli_cells(engines, shared_outcomes(preps, plan.seeds[0]), store)
                           + seed_moduli_cells(engines, others, store))
    probes = _run_roles(run_cells, first_cells(plan, engines, shared, store) + seed_cells(plan, engines, others, store)
                        + paired_cells(plan, engines, starts, store))
    peaks = packer_peaks(probes, packer, plan.tags[0])
    # the normal modes before the second runs: the ring-up windows are scaled by their Q (kept as a derived value)
    normal = normal_modes_of(shared, probes, store)
    quality = ({m: q for m, (q, _) in ringup_quality(probes, packer, plan.tags[0], normal).items()}
               if plan.ringup is not None else {})
    probes += _run_roles(run_cells, second_cells(plan, engines, shared, store, peaks, quality))
    from dataclasses import replace

    from ..metrics.resonance import analyse
    from .packings import PREP_STAGE

    result = Probed(tuple(preps), tuple(moduli), tuple(probes), plan, packer, dict(STRESSES), prep_stage=PREP_STAGE,
                    normal_modes=normal, views=views_of(probes))
    return replace(result, measured=analyse(result, packer))


def seed_moduli_cells(engines: list[str], others: dict, store: Path) -> list:
    """The moduli of every independent packing after the first seed's, named ``moduli-<size>-<tag>-s<seed>``
    (each peak is compared with its own packing's moduli prediction)."""
    from .packings import moduli_name, moduli_scene

    cells = []
    for (tag, seed), o in others.items():
        sc = moduli_scene(o.scenario, packing_file(o, store), name=f"{moduli_name(o.scenario)}-s{seed}")
        cells += [Cell(sc, e, stage="moduli", upstream=(o.key,)) for e in engines]
    return cells


def normal_modes_of(shared: dict, probes: list, store: Path) -> dict:
    """Stress tag -> the normal-mode prediction of the packing every engine probed there (its broadband scene:
    the servo's gain), kept as a derived value under the packing run's key and the scene's content (the
    eigen-solve runs once per packing and code version; a second report reads it back)."""
    from .. import derived
    from ..metrics.resonance import normal_mode_prediction

    out = {}
    for tag, o in shared.items():
        scene = next((p.scenario for role, t, p in probes if role == "broadband" and t == tag), None)
        if scene is None or not o.ok:
            continue
        pk = packing_file(o, store)
        out[tag] = derived.of_run(o, "normal-modes", lambda s=scene, p=pk, t=tag: _solving(t, s, p, normal_mode_prediction),
                                  scene.content_hash(), code=derived.REFERENCE_CODE)
    return out


def _solving(tag: str, scene, packing: Path, predict) -> dict:
    """``predict(scene, packing)`` with a line before and after it on stderr: the eigen-solve runs no engine and
    shows no run progress, and takes from seconds (smoke) to minutes (paper size, the reduced solve)."""
    import sys
    import time

    n = len(scene.particles)
    print(f"normal modes of the {tag} packing ({n} beads, {6 * n} dofs): solving its linearised contact network "
          "(no engine; ~20 s at 900 beads, ~6 min at 4100)", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    nm = predict(scene, packing)
    what = f"not computed ({nm['kind']})" if nm.get("error") else "reduced solve" if nm.get("reduced") else "done"
    print(f"normal modes of the {tag} packing: {what} in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return nm


def views_of(probes: list) -> dict:
    """Stress tag -> the :class:`PackingView` of its broadband scene (the packing every engine probed there)."""
    out = {}
    for role, tag, o in probes:
        if role == "broadband" and tag not in out:
            out[tag] = packing_view(o.scenario)
    return out


def _run_roles(run_cells, roles: list[tuple[str, str, Cell]]) -> list:
    if not roles:
        return []
    outcomes = run_cells([c for _, _, c in roles])
    return [(role, tag, o) for (role, tag, _), o in zip(roles, outcomes)]


# ============================================================================ the variants
#: the chirp of every variant: 3 -> 60 kHz in 3 ms (the three quarter-wave modes of a 12 mm column
#: from 10 to 113 kPa lie in 6-50 kHz), then 0.8 ms of ring-down, at 1e-4 m/s (ENGINE-NOTES: a
#: 900-bead column stayed linear up to ~1.5e-4 m/s), sampled every 20 steps (~25 samples per period
#: at 60 kHz). 47.7k probing steps at dt = T_R / 4: 405 x fewer than the paper's full stepped sweep.
CHIRP = Broadband(start=3e3, stop=60e3, duration=3e-3, ringdown=0.8e-3, velocity_amplitude=1e-4, sample_every=20)
#: the softening curve's drive strains: the chirp's own at 3 lambda/4 (~6e-8 for a 12 mm column at
#: ~20 kHz, linear), then the paper's range from 4.13e-6 to 4.95e-3
PAPER_STRAINS = (6e-8, 4.13e-6, 3e-5, 2e-4, 1e-3, 4.95e-3)

#: the stepped sine: the ring-up windows (RingUp: 5 ring-up times discarded, >= 100 periods analysed, points over
#: f0 (1 +- 2 / Q)) around every named peak at 0.3x the chirp (strain 2.1e-8 at 10 kPa, the lower end of the
#: measured threshold bracket 2.1e-8 .. 7.2e-8), compared with the chirp's 0.3x linearity run. They replace the
#: former fixed windows (+-12 % in 9 points, 24 periods, 12 analysed; stepped / linear_stepped / continuous_on),
#: whose peaks sat 1.3-2.9 % below broadband (docs/findings/resonance.md)
FULL = ResonancePlan("ci", tuple(STRESSES), CHIRP, softening=PAPER_STRAINS, stepped=None, continuous_on=(),
                     ringup=RingUp(factor=0.3, points=9))
#: the full study's broadband part alone (every packing, dt/2, re-servoed, linearity): Fig. 3 and the
#: peak tables on every engine without the stepped sines, softening and mode profile
BROADBAND = ResonancePlan("ci", tuple(STRESSES), CHIRP, stepped=None, continuous_on=(), mode_periods=0)
#: smoke size (200 beads, ~10 mm): 6 shape layers of ~1.7 mm keep >= 20 non-rattlers in each
SMOKE_PROTOCOL = ProbeProtocol(shape_layers=6)
QUICK = ResonancePlan("smoke", ("55kpa",), CHIRP, restress=False, stepped=None, continuous_on=(), linearity=(),
                      mode_periods=0, protocol=SMOKE_PROTOCOL)
#: the ring-up stepped sine around 3 lambda/4 of the 10 kPa packing on the two engines issue 20 measures it on
#: (LIGGGHTS, LAMMPS; YADE runs the broadband part), 5 points at 0.3x the chirp (FULL: 9; measured at smoke
#: size, 5 points give -0.13 / -0.10 % against broadband +- 0.14 %, 9 points -0.06 / -0.03 % +- 0.05 %)
CI = ResonancePlan("smoke", ("10kpa", "55kpa"), CHIRP, halve_dt="first", moduli=False, stepped=None, continuous_on=(),
                   stepped_modes=("3 lambda/4",), linearity=(), mode_periods=0, protocol=SMOKE_PROTOCOL,
                   ringup=RingUp(factor=0.3), ringup_engines=2)
#: the paired stress path (issue 20 item 3): three packings each taken 10 -> 22 -> 55 -> 113 -> 10 kPa in one
#: scene, beside four independent packings per stress with their own moduli (ci size, broadband only)
PAIRED = ResonancePlan("ci", tuple(STRESSES), CHIRP, halve_dt="none", restress=False, stepped=None, continuous_on=(),
                       linearity=(), mode_periods=0, seeds=(1, 2, 3, 4), paired=(1, 2, 3))
#: the paired paths alone at smoke size (three packings), and the first packing's own broadband at 10 kPa (the
#: path's first chirp runs the same stages: the two must give the same peaks)
PAIRED_SMOKE = ResonancePlan("smoke", ("10kpa",), CHIRP, halve_dt="none", restress=False, moduli=False, stepped=None,
                             continuous_on=(), linearity=(), mode_periods=0, protocol=SMOKE_PROTOCOL, paired=(1, 2, 3))
#: the paper's Fig. 3 on the paired paths (issue 20 item 5): the smoke paths with a softening sweep at every stress
#: up the path, 3, 10 and 30 x the chirp's amplitude at 10 kPa (drive strains ~2e-7 to 2e-6 at 3 lambda/4, across
#: the measured linearity threshold, 2e-7, and below the static strain the gap check allows), scaled by
#: (sigma / 10 kPa)^(2/3) at the other stresses: the same rescaled strains at every stress (with the same
#: multiples everywhere the 55 and 113 kPa sweeps ended below the strain where 10 and 22 kPa soften)
PAIRED_SWEEP_SMOKE = ResonancePlan("smoke", ("10kpa",), CHIRP, halve_dt="none", restress=False, moduli=False,
                                   stepped=None, continuous_on=(), linearity=(), mode_periods=0,
                                   protocol=SMOKE_PROTOCOL, paired=(1, 2, 3), paired_amplitudes=(3.0, 10.0, 30.0),
                                   paired_sweep_exponent=2.0 / 3.0)
#: the conditioning of the conditioned suites (issue 20 item 1; docs/findings/conditioning.md says how N, M and the
#: rest were chosen); it ends at 2e-9, below the smallest drive strain of any linearity run down to 0.1x the chirp
CONDITION = Conditioning(cycles=20, ramp_cycles=20, final_strain=2e-9, rest=1e-3)
#: the before and after of conditioning at ci size, 10 kPa: the broadband peak and the linearity threshold, with
#: the paper's rolling resistance (on the engines that have it) as a second variant
CONDITIONED = ResonancePlan("ci", ("10kpa",), CHIRP, halve_dt="none", restress=False, moduli=False, stepped=None,
                            continuous_on=(), linearity=(3.0, 10.0, 30.0), mode_periods=0,
                            protocol=ProbeProtocol(condition=CONDITION), variants=("unconditioned", "rolling"))
#: CI's reduced conditioned probe: the smoke packing at 10 kPa, 4 + 4 cycles and 0.2 ms of rest, before and after
CONDITIONED_SMOKE = ResonancePlan(
    "smoke", ("10kpa",), CHIRP, halve_dt="none", restress=False, moduli=False, stepped=None, continuous_on=(),
    linearity=(), mode_periods=0, variants=("unconditioned",),
    protocol=ProbeProtocol(shape_layers=6, condition=Conditioning(cycles=4, ramp_cycles=4, final_strain=2e-9,
                                                                  rest=2e-4)))
#: issue 19 item 3, Q material or boundary: the smoke packing at 10 kPa probed as usual and with the servo wall held
#: (the "fixed-servo" variant), the chirp followed by a 12 ms ring-down so the |H1| record (15 ms: 67 Hz bins) resolves
#: a Q up to f / (3 x 67 Hz) = 114 at 22.8 kHz (the smoke 3 lambda/4; the eigen-solve's material Q there is 114)
Q_CHIRP = CHIRP.model_copy(update={"ringdown": 12e-3})
Q_SMOKE = ResonancePlan("smoke", ("10kpa",), Q_CHIRP, halve_dt="none", restress=False, moduli=False, stepped=None,
                        continuous_on=(), linearity=(), mode_periods=0, protocol=SMOKE_PROTOCOL,
                        variants=("fixed-servo",))
#: paper size (4100 beads, ~12 mm): 12 layers of ~1 mm
PAPER = ResonancePlan("paper", ("10kpa",), CHIRP, halve_dt="none", restress=False, moduli=False, stepped=None,
                      continuous_on=(), linearity=(), mode_periods=0, protocol=ProbeProtocol(shape_layers=12))


def write(probed: Probed, engines: list[str], out: Path) -> Path:
    """The resonance report (:func:`demxval.reports.resonance.write_resonance_report`)."""
    from ..reports.resonance import write_resonance_report

    return write_resonance_report(probed, engines, out)


def _study(name: str, plan: ResonancePlan, what: str) -> Study:
    return Study(name, lambda engines, run_cells, store: run_resonance(engines, run_cells, store, plan), write, what)


RESONANCE = _study("resonance", FULL, "ci-size resonance spectroscopy: Fig. 2-4 of the paper on every engine")
RESONANCE_BROADBAND = _study("resonance-broadband", BROADBAND, "ci size, four stresses: the broadband part of resonance")
RESONANCE_QUICK = _study("resonance-quick", QUICK, "one smoke packing's broadband response on every engine (dt, dt/2)")
RESONANCE_CI = _study("resonance-ci", CI, "smoke size, two stresses, broadband and a few stepped frequencies")
RESONANCE_PAIRED = _study("resonance-paired", PAIRED, "ci size: three packings each through 10-22-55-113-10 kPa in one "
                          "scene, four independent packings per stress with their moduli")
RESONANCE_PAIRED_SMOKE = _study("resonance-paired-smoke", PAIRED_SMOKE, "smoke size: three packings each through "
                                "10-22-55-113-10 kPa in one scene")
RESONANCE_PAIRED_SWEEP_SMOKE = _study("resonance-paired-sweep-smoke", PAIRED_SWEEP_SMOKE,
                                     "smoke size: three paired paths with a softening sweep at every stress (Fig. 3)")
RESONANCE_CONDITION = _study("resonance-condition", CONDITIONED,
                             "ci size, 10 kPa: conditioned against as loaded, and with rolling resistance")
RESONANCE_CONDITION_SMOKE = _study("resonance-condition-smoke", CONDITIONED_SMOKE,
                                   "one smoke packing conditioned briefly, before and after (CI)")
RESONANCE_Q_SMOKE = _study("resonance-q-smoke", Q_SMOKE, "smoke size, 10 kPa: Q from |H1|, from the ring-down and "
                            "with the servo wall held, beside the eigen-solve's damped Q (issue 19 item 3)")
RESONANCE_PAPER = _study("resonance-paper", PAPER, "one paper-size packing (4100 beads, 10 kPa), one broadband run")
