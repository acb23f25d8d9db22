"""Metrics of one resonance-probe run, from (scenario, results): the drive stages found in the scene
and the layer records, handed to the lock-in, transfer-function and mode-profile functions.

A probe run (``demxval.studies.resonance``) loads a packing, equilibrates it under the bottom
servo, then drives the top wall: one or more ``drive`` stages with a sine (a stepped sweep), or a
chirp stage and a ring-down. Stage boundaries come from ``results.meta["stages"]`` (the steps each
engine ran), drive parameters from the scene, the sample height ``l_y`` from the walls at step 0.
The first layers probe's layers 0 and 1 are the paper's pair (lower, upper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scenarios.layers import sample_walls
from .lockin import SweepPoint, stepped_point
from .modes import StrainProfile, strain_profile
from .peaks import ModeAssignment, Peak, find_resonances, name_by_ratio
from .spectra import TransferFunction, chirp_displacement, layer_transfer_function


@dataclass(frozen=True)
class DriveStage:
    """A stage that drives a wall, as it ran: where it starts and ends [s], and what it drives."""

    name: str
    t0: float
    stop: float
    wall: str
    frequency: float | None = None
    amplitude: float | None = None
    chirp: object | None = None


def layer_series(results, k: int = 0):
    """The ``k``-th layers record of a run (``ValueError`` if the run has none)."""
    if len(results.layers) <= k:
        raise ValueError(f"the run has {len(results.layers)} layers records, not a {k + 1}th")
    return results.layers[k]


def sample_height(scenario, axis: int = 1) -> float:
    """``l_y``: bottom wall to top wall along ``axis`` at step 0 [m]."""
    bottom, top = sample_walls(scenario, axis)
    return top.offset - bottom.offset


def drive_stages(scenario, results) -> list[DriveStage]:
    """Every stage that moves a wall with a sine or a chirp, with its start and end time."""
    ran = {st["name"]: st for st in results.meta.get("stages", [])}
    out = []
    for st in scenario.stages:
        for name, ctl in st.walls.items():
            m = ctl.motion
            if m is None or not m.oscillates or st.name not in ran:
                continue
            t0, stop = ran[st.name]["start_step"] * scenario.dt, ran[st.name]["end_step"] * scenario.dt
            out.append(DriveStage(st.name, t0, stop, name, m.frequency, m.amplitude or None, m.chirp))
    return out


def stepped_points(scenario, results, discard: float, lower: int = 0, upper: int = 1) -> list[SweepPoint]:
    """The paper's lock-in on every sine drive stage of the run, the first ``discard`` periods left out."""
    series, height = layer_series(results), sample_height(scenario)
    points = []
    for d in drive_stages(scenario, results):
        if d.frequency is None:
            continue
        periods = (d.stop - d.t0) * d.frequency - discard
        points.append(stepped_point(series, lower, upper, d.frequency, d.amplitude, height, periods, d.t0, d.stop))
    return points


@dataclass(frozen=True)
class Broadband:
    """A chirp run's transfer function, its peaks and their names."""

    transfer: TransferFunction
    peaks: tuple[Peak, ...]
    modes: ModeAssignment | None
    band: tuple[float, float]
    note: str = ""


def chirp_drive(scenario, results) -> tuple[DriveStage, np.ndarray, np.ndarray]:
    """The chirp stage, the record's times from the chirp's start on, and the drive displacement [m]."""
    series = layer_series(results)
    chirps = [d for d in drive_stages(scenario, results) if d.chirp is not None]
    if not chirps:
        raise ValueError(f"{scenario.meta.name!r} has no chirp stage")
    d = chirps[0]
    keep = series.time >= d.t0 - 1e-12 * max(1.0, d.t0)
    t = series.time[keep] - d.t0
    c = d.chirp
    drive = chirp_displacement(t, c.start, c.stop, d.stop - d.t0, velocity=c.velocity_amplitude, amplitude=c.amplitude)
    return d, keep, drive


#: a peak of |H1| counts only where the coherence there is at least this: below, the output at that
#: frequency is not mostly the linear response to the drive (drift, rattlers, noise), and a fit to
#: it finds structure in noise (measured: spurious low-frequency "peaks" of Q ~ 1e11 where the
#: coherence of a ci run was 0.1-0.4)
MIN_COHERENCE = 0.8


def broadband(scenario, results, lower: int = 0, upper: int = 1, modes: int = 3) -> Broadband:
    """H1 from the drive strain to the pair's local strain over the chirp and its ring-down; its peaks
    in the chirp's band where the coherence is at least :data:`MIN_COHERENCE`, named lambda/4,
    3 lambda/4, 5 lambda/4 by the best 1 : 3 : 5 comb (:func:`demxval.metrics.peaks.name_by_ratio`)."""
    from dataclasses import replace

    series = layer_series(results)
    d, keep, drive = chirp_drive(scenario, results)
    part = replace(series, step=series.step[keep], time=series.time[keep], position=series.position[keep])
    tf = layer_transfer_function(part, lower, upper, drive, sample_height(scenario))
    band = (d.chirp.start, d.chirp.stop)
    found = find_resonances(tf.frequency, tf.h1, band=band)
    peaks = tuple(p for p in found if tf.coherence[p.index] >= MIN_COHERENCE)
    try:
        named = name_by_ratio(peaks, modes)
        note = ""
    except ValueError as exc:
        named, note = None, str(exc)
    return Broadband(tf, peaks, named, band, note)


def mode_profile(scenario, results, separation: float | None = None, discard: float = 0.0) -> StrainProfile:
    """The strain amplitude and phase profile of a single-frequency run with many slabs."""
    series = layer_series(results)
    (d,) = [s for s in drive_stages(scenario, results) if s.frequency is not None][:1] or [None]
    if d is None:
        raise ValueError(f"{scenario.meta.name!r} has no sine drive stage")
    bottom, top = sample_walls(scenario, series.axis)
    periods = (d.stop - d.t0) * d.frequency - discard
    return strain_profile(series, d.frequency, bottom.offset, top.offset, periods, d.t0, d.stop, separation)


def stage_steps(results) -> int:
    """Steps the run took."""
    stages = results.meta.get("stages") or []
    return int(stages[-1]["end_step"]) if stages else int(results.meta.get("n_steps", 0))
