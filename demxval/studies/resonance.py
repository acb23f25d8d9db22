"""The resonance study: the seed paper's Fig. 2-4 on every engine, from shared packings.

What runs (``demxval report --suite resonance``; smaller variants below):

1. **Packings** at each stress, made once by the shared packer (LIGGGHTS if asked for, else the
   next of :data:`demxval.studies.packings.SHARED_PACKERS`), exactly the packings study's cells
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
   Layers are the paper's pair (0.2 l_y and 0.4 l_y +- 0.2 mm: the text's "+- 2e-2 m" is a typo,
   NOTES), sampled inside the engine (``kind = "layers"`` probe).
3. The **one-packing** way to the sigma exponent: the lowest stress's packing re-servoed to each
   other stress in its damped equilibration, so the contact law is separated from packing-to-
   packing scatter.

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

from ..matrix import Cell
from ..scenarios import Scenario, scenario_from_dict
from ..scenarios.probing import Broadband, Sweep, check_probe, sample_height
from ..scenarios.packing import read_packing
from . import Study
from .packings import SHARED_PACKERS, STRESSES, moduli_cells, packing_file, preparation_cells, servo_of

#: engines the study probes (pybullet has no periodic boundaries: its cells come back "unsupported")
RESONANCE_ENGINES = ("liggghts", "lammps", "yade", "pybullet")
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
    #: thickness [m] of the slabs of the mode profile (the paper's 2e-4 m layers)
    slab_width: float = 2e-4
    #: wall records per drive stage (the drive is known; the records check it)
    wall_records: int = 50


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
                protocol: ProbeProtocol = ProbeProtocol(), stress: float | None = None) -> Scenario:
    """A scene that loads ``packing`` (at rest), equilibrates it under the bottom servo, then ``drive``.

    ``drive``: the drive stages (dicts in the scenario format; each must keep the servo itself),
    ``probe``: the layers probe (dict), ``stress``: re-servo to this stress [Pa] (default: the
    preparation's), with the longer ``protocol.restress`` equilibration.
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
    data.update(packing={"file": Path(packing).name, "velocities": "zero"},
                stages=[_hold("equilibrate", hold, servo, protocol.equilibrate_drag),
                        _hold("settle", protocol.settle, servo), *drive],
                probes=[probe])
    return scenario_from_dict(data, f"probe scene {name} from {Path(packing).name}", Path(packing).parent)


def pair_probe(every: int, protocol: ProbeProtocol = ProbeProtocol()) -> dict:
    """The paper's two layers (0.2 and 0.4 l_y, +- 0.2 mm), sampled every ``every`` steps."""
    return {"kind": "layers", "axis": "y", "every": int(every),
            "layers": [{"center_fraction": c, "half_width": h} for c, h in protocol.pair]}


def slab_probe(every: int, protocol: ProbeProtocol = ProbeProtocol()) -> dict:
    """Slabs of ``protocol.slab_width`` over the whole height (the mode profile)."""
    return {"kind": "layers", "axis": "y", "every": int(every), "slabs": {"width": protocol.slab_width}}


def every_for(dt: float, frequency: float, samples_per_period: int) -> int:
    """Steps between samples so that a period of ``frequency`` holds at least ``samples_per_period``."""
    return max(1, int(math.floor(1.0 / (frequency * dt * samples_per_period))))


def _record_every(dt: float, duration: float, records: int) -> int:
    return max(1, int(duration / dt) // max(1, records))


def sine_stage(name: str, frequency: float, amplitude: float, periods: int, dt: float, servo: dict,
               records: int) -> dict:
    """A drive stage: the top wall at ``amplitude sin(2 pi f t)`` for ``periods`` periods, servo kept."""
    duration = periods / frequency
    return {"name": name, "kind": "drive", "duration": duration, "record_every": _record_every(dt, duration, records),
            "walls": {DRIVE_WALL: {"motion": {"amplitude": amplitude, "frequency": frequency}},
                      SERVO_WALL: {"servo": servo}}}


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


def broadband_scene(prep: Scenario, packing: Path, chirp: Broadband, name: str,
                    protocol: ProbeProtocol = ProbeProtocol(), stress: float | None = None) -> Scenario:
    """The fast path: a linear chirp of the top wall, then a ring-down with the wall held."""
    servo = _servo(prep, stress)
    base = probe_scene(prep, packing, f"{name}-check", [], pair_probe(1, protocol), protocol, stress)
    height, dt = sample_height(base), base.dt
    motion = {"start": chirp.start, "stop": chirp.stop}
    if chirp.velocity_amplitude is not None:
        motion["velocity_amplitude"] = chirp.velocity_amplitude
    else:
        motion["amplitude"] = chirp.amplitude if chirp.amplitude is not None else chirp.drive_strain * height
    check_probe(base, DRIVE_WALL, SERVO_WALL, chirp.stop, 4, chirp.largest_displacement(height))
    stages = [{"name": "chirp", "kind": "drive", "duration": chirp.duration,
               "record_every": chirp.sample_every,
               "walls": {DRIVE_WALL: {"motion": {"chirp": motion}}, SERVO_WALL: {"servo": servo}}}]
    if chirp.ringdown > 0.0:
        stages.append({**_hold("ringdown", chirp.ringdown, servo), "record_every": chirp.sample_every})
    return probe_scene(prep, packing, name, stages, pair_probe(chirp.sample_every, protocol), protocol, stress)


def mode_scene(prep: Scenario, packing: Path, frequency: float, amplitude: float, periods: int, name: str,
               samples_per_period: int = 50, protocol: ProbeProtocol = ProbeProtocol()) -> Scenario:
    """A long sine at one (A, f) recorded by thin slabs over the whole height (the mode profile)."""
    base = probe_scene(prep, packing, f"{name}-check", [], pair_probe(1, protocol), protocol)
    check_probe(base, DRIVE_WALL, SERVO_WALL, frequency, samples_per_period, amplitude)
    stage = sine_stage("drive", frequency, amplitude, periods, base.dt, _servo(prep), protocol.wall_records)
    return probe_scene(prep, packing, name, [stage], slab_probe(every_for(base.dt, frequency, samples_per_period),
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


__all__ = ["ProbeProtocol", "probe_scene", "sweep_scenes", "broadband_scene", "mode_scene", "RESONANCE_ENGINES"]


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
    halve_dt: bool = True
    restress: bool = True
    moduli: bool = True
    stepped: tuple[float, int] | None = (0.12, 13)
    stepped_periods: tuple[int, int] = (24, 12)
    continuous_on: tuple[str, ...] = ("liggghts",)
    linearity: tuple[float, ...] = (10.0, 100.0)
    softening: tuple[float, ...] = ()
    softening_points: int = 7
    mode_periods: int = 40
    protocol: ProbeProtocol = field(default_factory=ProbeProtocol)
