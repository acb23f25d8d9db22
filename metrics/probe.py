"""Metrics of one resonance-probe run, from (scenario, results): the drive stages found in the scene
and the layer records, handed to the lock-in, transfer-function and mode-profile functions.

A probe run (``demxval.studies.resonance``) loads a packing, equilibrates it under the bottom
servo, then drives the top wall: one or more ``drive`` stages with a sine (a stepped sweep), or a
chirp stage and a ring-down. Stage boundaries come from ``results.meta["stages"]`` (the steps each
engine ran), drive parameters from the scene, the sample height ``l_y`` from the walls at step 0.
The first layers probe's layers 0 and 1 are the paper's pair (lower, upper); the second layers probe, when
there is one, holds the shape layers (equal layers wall to wall, rattlers left out), from which each peak's
operating shape is taken and named (:func:`name_peaks`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..scenarios.layers import sample_walls
from .lockin import SweepPoint, stepped_point
from .modes import (MAC_NAMED, LayerResponse, ShapeMatch, displacement_profile, fixed_name, harmonic_of,
                    layer_response, match_shape, modal_coordinate)
from .theory.column import mode_name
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


def stepped_points(scenario, results, discard: float, lower: int = 0, upper: int = 1,
                   analysed=None) -> list[SweepPoint]:
    """The paper's lock-in on every sine drive stage of the run, the first ``discard`` periods left out;
    or, with ``analysed`` (a number, or a function of the stage's periods), the last that many periods."""
    series, height = layer_series(results), sample_height(scenario)
    points = []
    for d in drive_stages(scenario, results):
        if d.frequency is None:
            continue
        periods = (d.stop - d.t0) * d.frequency - discard
        if analysed is not None:
            periods = analysed((d.stop - d.t0) * d.frequency) if callable(analysed) else analysed
        points.append(stepped_point(series, lower, upper, d.frequency, d.amplitude, height, periods, d.t0, d.stop))
    return points


@dataclass(frozen=True)
class NamedPeak:
    """One candidate peak of a chirp run and what it is.

    ``match``: its operating shape against the column's mode shapes (None without shape layers);
    ``harmonic``: ``(j, m)`` when it sits at ``m`` times the stronger peak ``j`` (indices into the
    run's peaks); ``comb``: the name the ``1 : 3 : 5`` comb gives it (the cross-check), or None.
    """

    peak: Peak
    match: ShapeMatch | None
    harmonic: tuple[int, int] | None
    comb: str | None
    #: for the peak that names a mode: the fit of the layers' response filtered onto that mode's shape
    #: (:func:`demxval.metrics.modes.modal_coordinate`) within +-FILTER_BAND of it, or None
    filtered: Peak | None = None

    @property
    def name(self) -> str | None:
        """The mode it is named by its shape (MAC >= threshold), else None."""
        return self.match.named if self.match is not None else None

    def label(self, peaks=()) -> str:
        """Its name; a harmonic's "harmonic m x of <f>"; else "unnamed: best X"."""
        if self.name:
            return self.name
        if self.harmonic is not None:
            j, m = self.harmonic
            base = f" ({peaks[j].frequency.value / 1e3:.3g} kHz)" if peaks else ""
            return f"harmonic {m}x{base}"
        return self.match.label() if self.match is not None else "unnamed: no shape layers"


@dataclass(frozen=True)
class Broadband:
    """A chirp run's transfer function, its candidate peaks, their operating shapes and names.

    ``peaks``: every peak of the pair's ``|H1|`` in the band (no coherence gate: a peak is a mode
    when its shape says so); ``named``: one :class:`NamedPeak` per peak; ``modes``: mode name -> the
    strongest ``ok`` peak named so by its shape; ``comb``: the ``1 : 3 : 5`` comb's naming (the
    cross-check, None when no comb has two teeth, ``note`` then says why); ``shapes``: the shape
    layers' transfer functions (None for a run without shape layers).
    """

    transfer: TransferFunction
    peaks: tuple[Peak, ...]
    named: tuple[NamedPeak, ...]
    modes: dict
    comb: ModeAssignment | None
    shapes: LayerResponse | None
    band: tuple[float, float]
    note: str = ""
    #: the servo wall was held during the chirp (the fixed-servo probe): the shapes are the fixed-fixed column's
    held: bool = False

    def disagreements(self) -> list[str]:
        """Where the shape and the comb name a peak differently, in words (one line each)."""
        out = []
        for n in self.named:
            if n.comb is not None and n.peak.ok and n.comb != n.name:
                got = n.name or n.label(self.peaks)
                out.append(f"{n.peak.frequency.value / 1e3:.3g} kHz: comb {n.comb}, shape {got}")
        return out


def chirp_drive(scenario, results, stage: str | None = None) -> tuple[DriveStage, np.ndarray, np.ndarray]:
    """The chirp stage, the record's times from the chirp's start on, and the drive displacement [m].

    ``stage``: the chirp stage's name, for a scene with several (a paired stress path: one chirp and
    ring-down per stress); its window then ends where the stage after the chirp (its ring-down: a stage
    that moves no wall) ends, so the next stress step is not in it. Default: the scene's one chirp stage,
    the window to the end of the record.
    """
    series = layer_series(results)
    chirps = [d for d in drive_stages(scenario, results) if d.chirp is not None]
    if stage is not None:
        named = [d for d in chirps if d.name == stage]
        if not named:
            raise ValueError(f"{scenario.meta.name!r} has no chirp stage {stage!r} (chirp stages: "
                             f"{[d.name for d in chirps]})")
        chirps = named
    if not chirps:
        raise ValueError(f"{scenario.meta.name!r} has no chirp stage")
    d = chirps[0]
    keep = series.time >= d.t0 - 1e-12 * max(1.0, d.t0)
    if stage is not None:
        keep &= series.time <= window_end(scenario, results, d) + 1e-12 * max(1.0, d.stop)
    t = series.time[keep] - d.t0
    c = d.chirp
    drive = chirp_displacement(t, c.start, c.stop, d.stop - d.t0, velocity=c.velocity_amplitude, amplitude=c.amplitude)
    return d, keep, drive


def window_end(scenario, results, d: DriveStage) -> float:
    """Where a chirp's analysis window ends [s]: the end of the stage right after it when that stage moves
    no wall (its ring-down), else the chirp's own end."""
    names = [st.name for st in scenario.stages]
    ran = {st["name"]: st for st in results.meta.get("stages", [])}
    i = names.index(d.name)
    if i + 1 < len(names) and names[i + 1] in ran:
        nxt = scenario.stages[i + 1]
        if all(ctl.motion is None or not ctl.motion.oscillates for ctl in nxt.walls.values()) and nxt.kind == "relax":
            return ran[nxt.name]["end_step"] * scenario.dt
    return d.stop


def servo_impedance(scenario, stage: str | None = None) -> float:
    """``Z = 1 / gain`` [Pa s/m] of the servo wall during ``stage`` (the last stage with a servo by default):
    for the dynamic part, ``v = gain (sigma - sigma_wall)`` is a dashpot (metrics/modes.py ``column_shape``)."""
    for st in reversed(scenario.stages):
        if stage is not None and st.name != stage:
            continue
        for ctl in st.walls.values():
            if ctl.servo is not None:
                return 1.0 / ctl.servo.k
    return 0.0


def bulk_density(scenario, axis: int = 1) -> float:
    """Bead mass over the volume between the walls (periodic cross-section times ``l_y``) [kg/m^3]."""
    lo, hi = np.asarray(scenario.domain.lo, float), np.asarray(scenario.domain.hi, float)
    area = float(np.prod(np.delete(hi - lo, axis)))
    mass = sum(scenario.particle_mass(i) for i in range(len(scenario.particles)))
    return mass / (area * sample_height(scenario, axis))


def _slice(series, keep):
    from dataclasses import replace

    return replace(series, step=series.step[keep], time=series.time[keep], position=series.position[keep])


def shape_response(scenario, results, keep, drive) -> LayerResponse | None:
    """The shape layers' (second layers probe's) displacement transfer functions over the chirp, or None."""
    if len(results.layers) < 2:
        return None
    bottom, top = sample_walls(scenario, results.layers[1].axis)
    return layer_response(_slice(results.layers[1], keep), drive, bottom.offset, top.offset)


def name_peaks(peaks, shapes: LayerResponse | None, impedance: float = 0.0, density: float | None = None,
               modes: int = 3, threshold: float = MAC_NAMED,
               held: bool = False) -> tuple[tuple[NamedPeak, ...], dict, ModeAssignment | None, str]:
    """Each peak named by its operating shape (:func:`demxval.metrics.modes.match_shape`), harmonics
    marked, the comb's names beside; returns (named peaks, mode -> strongest ok peak so named, comb, note).
    ``held``: the servo wall was held (fixed-fixed shapes; no comb: the 1 : 3 : 5 comb is the servo end's)."""
    try:
        if held:
            raise ValueError("servo wall held: the 1 : 3 : 5 comb is the servo-end column's (fixed-fixed: 1 : 2 : 3)")
        comb, note = name_by_ratio(peaks, modes), ""
    except ValueError as exc:
        comb, note = None, str(exc)
    by_comb = {id(p): n for n, p in zip(comb.names, comb.peaks)} if comb else {}
    freqs = [p.frequency.value for p in peaks]
    heights = [p.height.value if p.ok else 0.0 for p in peaks]
    named = []
    for i, p in enumerate(peaks):
        match = None
        if shapes is not None:
            f0 = p.frequency.value
            match = match_shape(shapes.shape_at(f0), shapes.x, shapes.height, tuple(range(1, modes + 1)),
                                impedance, density, f0, threshold, held)
        named.append(NamedPeak(p, match, harmonic_of(freqs, heights, i), by_comb.get(id(p))))
    best: dict = {}
    for n in named:
        if n.name and n.peak.ok and (n.name not in best or n.peak.height.value > best[n.name].peak.height.value):
            best[n.name] = n
    if shapes is not None:
        best = {name: replace(n, filtered=filtered_peak(shapes, name, n.peak.frequency.value, held))
                for name, n in best.items()}
        named = [next((b for b in best.values() if b.peak is n.peak), n) for n in named]
    return tuple(named), best, comb, note


#: the band (relative) around a named peak in which its modal coordinate is fitted
FILTER_BAND = 0.2


def filtered_peak(shapes: LayerResponse, name: str, frequency: float, held: bool = False) -> Peak | None:
    """The strongest ok peak of the modal coordinate of mode ``name`` within +-FILTER_BAND of ``frequency``
    (``held``: of the fixed-fixed column's mode)."""
    n = next(k for k in range(1, 10) if (fixed_name(k) if held else mode_name(k)) == name)
    q = modal_coordinate(shapes, n, held)
    try:
        found = [p for p in find_resonances(shapes.frequency, q, band=(frequency * (1 - FILTER_BAND),
                                                                       frequency * (1 + FILTER_BAND))) if p.ok]
    except ValueError:
        return None
    return max(found, key=lambda p: p.height.value, default=None)


def broadband(scenario, results, lower: int = 0, upper: int = 1, modes: int = 3,
              threshold: float = MAC_NAMED, stage: str | None = None) -> Broadband:
    """H1 from the drive strain to the pair's local strain over the chirp and its ring-down, its peaks in
    the chirp's band, each named by the operating shape of the shape layers at its frequency
    (:func:`name_peaks`), the 1 : 3 : 5 comb beside as a cross-check. ``stage``: which chirp stage
    (:func:`chirp_drive`; default the one chirp)."""
    series = layer_series(results)
    d, keep, drive = chirp_drive(scenario, results, stage)
    tf = layer_transfer_function(_slice(series, keep), lower, upper, drive, sample_height(scenario))
    band = (d.chirp.start, d.chirp.stop)
    peaks = tuple(find_resonances(tf.frequency, tf.h1, band=band))
    shapes = shape_response(scenario, results, keep, drive)
    held = servo_held(scenario, d.name)
    named, best, comb, note = name_peaks(peaks, shapes, servo_impedance(scenario, d.name), bulk_density(scenario),
                                         modes, threshold, held)
    return Broadband(tf, peaks, named, best, comb, shapes, band, note, held)


@dataclass(frozen=True)
class ModeShape:
    """The stepped-sine mode profile on the shape layers: heights [m], the lock-in per layer, the match."""

    x: np.ndarray
    height: float
    frequency: float
    lock: object
    match: ShapeMatch


def mode_shape(scenario, results, discard: float = 0.0, threshold: float = MAC_NAMED) -> ModeShape:
    """The complex displacement shape of a single-frequency run on its shape layers, named by MAC."""
    if len(results.layers) < 2:
        raise ValueError(f"{scenario.meta.name!r} recorded no shape layers")
    series = results.layers[1]
    d = next((s for s in drive_stages(scenario, results) if s.frequency is not None), None)
    if d is None:
        raise ValueError(f"{scenario.meta.name!r} has no sine drive stage")
    bottom, top = sample_walls(scenario, series.axis)
    periods = (d.stop - d.t0) * d.frequency - discard
    x, lock = displacement_profile(series, d.frequency, bottom.offset, top.offset, periods, d.t0, d.stop)
    height = top.offset - bottom.offset
    m = match_shape(lock.complex, x, height, impedance=servo_impedance(scenario, d.name),
                    density=bulk_density(scenario), frequency=d.frequency, threshold=threshold)
    return ModeShape(x, height, d.frequency, lock, m)


def stage_steps(results) -> int:
    """Steps the run took."""
    stages = results.meta.get("stages") or []
    return int(stages[-1]["end_step"]) if stages else int(results.meta.get("n_steps", 0))


# ============================================================================ the free decay after the chirp
#: most damped sinusoids a ring-down fit carries: the shape-named peaks first, then the strongest other ok peaks
#: of |H1| (a strong mode left out of the model would be fitted by its neighbours)
RINGDOWN_COMPONENTS = 6


def servo_held(scenario, stage: str) -> bool:
    """Is the servo wall held during ``stage`` (no wall of that stage under a servo, so every wall the stage
    does not move stays where the stage found it: the fixed-servo probe)?"""
    st = next((s for s in scenario.stages if s.name == stage), None)
    if st is None:
        raise ValueError(f"{scenario.meta.name!r} has no stage {stage!r}")
    return all(ctl.servo is None for ctl in st.walls.values())


#: each mode's fit window: this many of its decay times tau = Q / (pi f) (its amplitude is e^-5 = 0.7 % of the start
#: there), at least RINGDOWN_MIN_PERIODS of its periods, at most the ring-down: over a much longer window a strongly
#: damped mode is gone after the first few per cent of the samples, and its component fits a long-lived neighbour
RINGDOWN_TAUS = 5.0
RINGDOWN_MIN_PERIODS = 10


@dataclass(frozen=True)
class RingdownQ:
    """The ring-down fits of one chirp run (:func:`ringdown_q`): the ``|H1|`` peaks the components started at,
    their names ("" for an unnamed one), per peak its component from the fit over its own window (None where
    there is none), that fit's ``r2`` and window [s] from the ring-down's start; the ``|H1|`` record's bin width
    [Hz], the ring-down stage [s], whether the servo wall was held (then the names are the fixed-fixed column's,
    :data:`demxval.metrics.modes.FIXED_NAMES`), and a note (why there is no fit)."""

    peaks: tuple[Peak, ...]
    names: tuple[str, ...]
    components: tuple
    r2: tuple[float, ...]
    windows: tuple[float, ...]
    bin_width: float
    stage: tuple[float, float]
    held: bool
    note: str = ""
    #: per peak: the time [s] from the chirp passing its frequency to the ring-down's start (a mode of decay time
    #: tau has e^(-that / tau) of its amplitude left when the free decay starts)
    since_passed: tuple[float, ...] = ()


def ringdown_stage(scenario, results, d: DriveStage) -> tuple[float, float] | None:
    """(start, end) [s] of the stage right after chirp ``d`` when it moves no wall (its ring-down), else None."""
    end = window_end(scenario, results, d)
    return (d.stop, end) if end > d.stop else None


def ringdown_q(scenario, results, b: Broadband, stage: str | None = None, lower: int = 0, upper: int = 1,
               components: int = RINGDOWN_COMPONENTS) -> RingdownQ:
    """Fit the free decay after the chirp (:func:`demxval.metrics.ringdown.fit_ringdown`) to the pair's local
    strain: the components started at the shape-named peaks of ``b`` (their ``|H1|`` Q as the start Q), then at
    the strongest other ok peaks, ``components`` in all; each named peak (every peak of a held run) read from a
    fit over its own window, RINGDOWN_TAUS of its decay times (from the start Q, then once more from the fitted
    one). ``stage``: the chirp stage (a paired path's)."""
    from .lockin import layer_strain

    series = layer_series(results)
    d, _, _ = chirp_drive(scenario, results, stage)
    held = servo_held(scenario, d.name)
    binw = float(b.transfer.frequency[1] - b.transfer.frequency[0])
    win = ringdown_stage(scenario, results, d)
    chosen = [(n.peak, name) for name, n in b.modes.items()]
    for p in sorted((p for p in b.peaks if p.ok), key=lambda p: -p.height.value):
        if len(chosen) >= components:
            break
        if all(abs(p.frequency.value - q.frequency.value) > binw for q, _ in chosen):
            chosen.append((p, ""))
    chosen.sort(key=lambda x: x[0].frequency.value)
    peaks, names = tuple(p for p, _ in chosen), tuple(n for _, n in chosen)
    empty = dict(components=(None,) * len(peaks), r2=(math.nan,) * len(peaks), windows=(math.nan,) * len(peaks))
    if win is None:
        return RingdownQ(peaks, names, bin_width=binw, stage=(d.stop, d.stop), held=held,
                         note="no ring-down stage after the chirp", **empty)
    if not chosen:
        return RingdownQ(peaks, names, bin_width=binw, stage=win, held=held,
                         note="no ok |H1| peak to start a component at", **empty)
    keep = (series.time >= win[0] - 1e-12 * max(1.0, win[0])) & (series.time <= win[1] + 1e-12 * max(1.0, win[1]))
    t = series.time[keep]
    y = layer_strain(_slice(series, keep), lower, upper).strain
    out, notes = [], []
    for i, (p, name) in enumerate(chosen):
        if not (name or held):
            out.append((None, math.nan, math.nan))
            continue
        try:
            out.append(_own_window_fit(t, y, peaks, i))
        except ValueError as exc:
            out.append((None, math.nan, math.nan))
            notes.append(f"{p.frequency.value / 1e3:.4g} kHz: {exc}")
    comps, r2, windows = (tuple(x) for x in zip(*out))
    c = d.chirp  # f(t) = start + (stop - start) t / T over the chirp, T = its stage's duration
    passed = tuple((d.stop - d.t0) * (1.0 - (p.frequency.value - c.start) / (c.stop - c.start)) for p in peaks)
    return RingdownQ(peaks, names, comps, r2, windows, binw, win, held, "; ".join(notes), passed)


def _own_window_fit(t, y, peaks, i: int):
    """(component i, r2, window [s]) of the fit over peak i's own window (:func:`ringdown_q`)."""
    from .ringdown import fit_ringdown

    f, q = peaks[i].frequency.value, peaks[i].quality.value
    q = q if math.isfinite(q) and q > 0 else 20.0
    span = float(t[-1] - t[0])
    fit, w = None, span
    for _ in range(2):
        w = min(span, max(RINGDOWN_TAUS * q / (math.pi * f), RINGDOWN_MIN_PERIODS / f))
        sel = t <= t[0] + w * (1 + 1e-12)
        fit = fit_ringdown(t[sel], y[sel], [p.frequency.value for p in peaks], [p.quality.value for p in peaks])
        c = fit.components[i] if fit.ok else None
        if c is None or c.at_bound or not math.isfinite(c.quality.value):
            break
        q, f = c.quality.value, c.frequency.value
    if not fit.ok:
        raise ValueError(fit.note)
    return fit.components[i], fit.r2, w
