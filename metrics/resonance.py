"""Resonance study summaries: Hertzian scaling with stress, the paper's collapse, softening and linearity.

Hertzian scaling (the paper's eqs. 9-11). A Hertz contact ``F ~ Y R*^(1/2) delta^(3/2)`` under a
confining stress ``sigma ~ F / R*^2`` has ``delta / R* = (sigma / Y)^(2/3)`` (eq. 10): the static
strain ``eps_0`` and, at fixed drive, the local strain of a mode scale as ``sigma^(2/3)``. Its
stiffness ``K_c = d sigma / d eps_0 = Y (sigma / Y)^(1/3)``, so a mode frequency
``f ~ (1 / l_y) sqrt(K_c / rho) ~ (sigma / Y)^(1/6)`` (eq. 11). Fig. 3 (bottom) collapses all
stresses by plotting ``f / (sigma / Y)^(1/6)`` against ``eps_local / (sigma / Y)^(2/3)``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from .moduli import CONFIDENCE, LinearFit, PowerLaw, linear_fit, power_law

#: Hertz: f ~ sigma^(1/6), local strain ~ sigma^(2/3) (module docstring)
FREQUENCY_EXPONENT = 1.0 / 6.0
STRAIN_EXPONENT = 2.0 / 3.0


@dataclass(frozen=True)
class ScalingExponent:
    """A log-log power law ``value ~ sigma^n``, with its interval set against the expected ``n``.

    Attributes
    ----------
    law : PowerLaw
        The fit (``law.exponent``, ``law.interval``: t-distribution, ``n - 2`` degrees of freedom).
    expected : float
        The theory's exponent (1/6 or 2/3).
    contains_expected : bool
        Is ``expected`` inside the interval?
    deviation : float
        ``exponent - expected``.
    """

    law: PowerLaw
    expected: float
    contains_expected: bool
    deviation: float


def scaling_exponent(stress, values, expected: float, confidence: float = CONFIDENCE) -> ScalingExponent:
    """Fit ``log value = n log sigma + c`` (:func:`demxval.metrics.moduli.power_law`) and compare ``n``.

    Use ``expected = FREQUENCY_EXPONENT`` for ``f(3 lambda/4)`` against ``sigma`` and
    ``STRAIN_EXPONENT`` for the local strain of the mode. The fit is ordinary least squares on
    the logs (the values' own uncertainties are not used: the scatter between packings, which
    the residuals measure, dominates them).

    Raises
    ------
    ValueError
        Fewer than 3 points, a non-positive value (from ``power_law``).
    """
    law = power_law(stress, values, confidence)
    return ScalingExponent(law, float(expected), law.contains(expected), law.exponent - expected)


@dataclass(frozen=True)
class Collapse:
    """The paper's Fig. 3 (bottom): frequencies and local strains rescaled by Hertzian theory.

    ``frequency = f / (sigma / Y)^(1/6)`` [Hz], ``strain = eps_local / (sigma / Y)^(2/3)`` [1];
    ``dimensionless = f l_y sqrt(rho / Y) / (sigma / Y)^(1/6)`` when ``height`` and ``density``
    were given (eq. 11 with its constant left free), else ``None``.
    """

    frequency: np.ndarray
    strain: np.ndarray
    dimensionless: np.ndarray | None
    modulus: float


def hertz_collapse(frequency, local_strain, stress, modulus: float, height: float | None = None,
                   density: float | None = None) -> Collapse:
    """Rescale ``(f, eps_local)`` measured at ``sigma`` so that Hertzian packings collapse.

    Parameters
    ----------
    frequency, local_strain, stress : array_like
        Peak frequency [Hz], local strain amplitude at the peak [1], confining stress [Pa], one
        entry per (packing, drive amplitude).
    modulus : float
        The material modulus ``Y`` of ``sigma / Y`` [Pa]. Any fixed modulus collapses the data;
        the paper writes ``F = Y sqrt(R*) delta^(3/2)``, which makes it (4/3 of) the contact's
        ``Y* = Y / (2 (1 - nu^2))``; pass what the report states.
    height, density : float, optional
        ``l_y`` [m] and the bulk density ``rho`` [kg/m^3] for the dimensionless frequency.

    Raises
    ------
    ValueError
        Mismatched lengths, a non-positive stress or modulus.
    """
    f, e, s = (np.asarray(a, float) for a in (frequency, local_strain, stress))
    if not f.shape == e.shape == s.shape:
        raise ValueError(f"frequency, local_strain and stress must have one shape: {f.shape}, {e.shape}, {s.shape}")
    if np.any(~(s > 0)) or not modulus > 0:
        raise ValueError("stress and modulus must be > 0 Pa")
    r = s / modulus
    fs = f / r ** FREQUENCY_EXPONENT
    dimless = None
    if height is not None and density is not None:
        dimless = fs * height * math.sqrt(density / modulus)
    return Collapse(fs, e / r ** STRAIN_EXPONENT, dimless, float(modulus))


# ============================================================================ softening
@dataclass(frozen=True)
class LinearityThreshold:
    """The smallest drive strain at which a quantity leaves its small-amplitude value.

    Attributes
    ----------
    threshold : float or None
        That drive strain, or ``None`` if every amplitude measured stayed linear.
    bracket : tuple of float
        ``(largest linear drive below it, threshold)``: the response became nonlinear somewhere
        between; ``(largest measured, inf)`` when none departed.
    reference : float
        The small-amplitude value (at the smallest drive).
    departures : numpy.ndarray
        ``(value - reference) / |reference|`` per drive, sorted by drive.
    drive : numpy.ndarray
        The drive strains, sorted.
    criterion : str
        The rule applied, in words.
    """

    threshold: float | None
    bracket: tuple[float, float]
    reference: float
    departures: np.ndarray
    drive: np.ndarray
    criterion: str


def linearity_threshold(drive, values, uncertainties, rel_bound: float, z: float = 1.96) -> LinearityThreshold:
    """Where a peak frequency (or normalised response) stops being independent of the drive.

    The smallest drive strain is the reference. A larger drive ``i`` departs when both

        |v_i - v_0| > z sqrt(u_i^2 + u_0^2)     (significant: outside the combined uncertainty)
        |v_i - v_0| > rel_bound |v_0|           (material: larger than the stated bound)

    hold. Both are needed: significance alone would call a precise measurement's 0.01 % shift
    nonlinear, and a bound alone would call noise a softening. ``rel_bound`` is a tolerance
    (``reports/tolerances.py``: ``LINEARITY_FREQUENCY`` for peak frequencies, whose reason it
    states); ``z = 1.96`` is a two-sided 95 % test per amplitude. The threshold is the first
    departing drive; the bracket is that and the largest non-departing drive below it.

    Parameters
    ----------
    drive : array_like
        Drive strains ``A / l_y`` (any order, at least 2, distinct).
    values, uncertainties : array_like
        Measured quantity per drive and its 1 sigma.
    rel_bound : float
        Relative departure that counts as nonlinear (>= 0).
    z : float
        Coverage factor of the combined uncertainty.

    Raises
    ------
    ValueError
        Fewer than 2 drives, repeated drives, mismatched lengths, a negative bound.
    """
    d, v, u = (np.asarray(a, float) for a in (drive, values, uncertainties))
    if not d.shape == v.shape == u.shape or d.ndim != 1:
        raise ValueError(f"drive, values and uncertainties must be 1-D of one length: {d.shape}, {v.shape}, {u.shape}")
    if len(d) < 2 or len(np.unique(d)) != len(d):
        raise ValueError(f"a linearity threshold needs >= 2 distinct drive strains, got {d.tolist()}")
    if rel_bound < 0 or z < 0:
        raise ValueError(f"rel_bound and z must be >= 0, got {rel_bound}, {z}")
    order = np.argsort(d)
    d, v, u = d[order], v[order], u[order]
    delta = v - v[0]
    out = (np.abs(delta) > z * np.hypot(u, u[0])) & (np.abs(delta) > rel_bound * abs(v[0]))
    out[0] = False
    crit = f"|v - v0| > {z:g} x combined 1 sigma and > {rel_bound:.3g} |v0|, v0 at drive {d[0]:.4g}"
    dep = delta / abs(v[0])
    if not out.any():
        return LinearityThreshold(None, (float(d[-1]), math.inf), float(v[0]), dep, d, crit)
    i = int(np.argmax(out))
    return LinearityThreshold(float(d[i]), (float(d[i - 1]), float(d[i])), float(v[0]), dep, d, crit)


@dataclass(frozen=True)
class Softening:
    """Peak frequency against drive strain: the slope of ``f`` in ``log eps_drive`` and the total shift.

    ``shift`` is ``(f(largest drive) - f(smallest)) / f(smallest)``; ``slope`` the least-squares
    ``d (f / f_0) / d log10(eps_drive)`` (negative when the packing softens), with its 95 %
    half-width (t-distribution; ``nan`` with fewer than 3 drives).
    """

    drive: np.ndarray
    frequency: np.ndarray
    shift: float
    slope: float
    half_width: float


def softening(drive, frequency) -> Softening:
    """Summarise a softening curve (see :class:`Softening`); sorted by drive."""
    d, f = np.asarray(drive, float), np.asarray(frequency, float)
    if d.shape != f.shape or len(d) < 2:
        raise ValueError(f"drive and frequency must have one length >= 2, got {d.shape}, {f.shape}")
    if np.any(~(d > 0)) or np.any(~(f > 0)):
        raise ValueError("drive strains and frequencies must be > 0")
    o = np.argsort(d)
    d, f = d[o], f[o]
    slope, hw = math.nan, math.nan
    if len(d) >= 3 and np.ptp(d) > 0:
        fit = linear_fit(np.log10(d), f / f[0])
        slope, hw = fit.slope, fit.half_width
    return Softening(d, f, float(f[-1] / f[0] - 1.0), slope, hw)


# ============================================================================ the study's measurements
# Tables of the resonance study (pandas), from its result (``demxval.studies.resonance.Probed``): every
# run's peaks named by shape, the candidates and their MACs, harmonics, shape against comb, stepped-sine
# points and their peaks, the exponents, the moduli cross-check, the mode profile, cost. The verdicts
# against tolerances (dt convergence, engines, broadband against stepped, linearity) are the report's.
import pandas as pd  # noqa: E402

from .modes import MAC_NAMED  # noqa: E402
from .peaks import find_resonances  # noqa: E402
from .probe import broadband, chirp_drive, mode_shape, sample_height, stage_steps, stepped_points  # noqa: E402

#: a shape-named peak is consistent with its packing's moduli when within this of (2n - 1) sqrt(M / rho) / (4 l_y):
#: the moduli stage's M is a quasi-static secant modulus, and the column's servo end and dispersion move
#: the peaks by a few per cent (docs/findings/resonance.md), so a mode named by its shape stays a cross-check, not a test
PREDICTION_WINDOW = 0.10

MODES = ("lambda/4", "3 lambda/4", "5 lambda/4")
#: the paper's full stepped sweep: 1 to 103 kHz by 300 Hz, 100 periods each, at dt = 8e-8 s
PAPER_SWEEP = {"start": 1e3, "stop": 103e3, "step": 300.0, "periods": 100, "dt": 8e-8}


def paper_sweep_steps(dt: float = PAPER_SWEEP["dt"]) -> int:
    """Timesteps of the paper's full stepped sweep (341 frequencies x 100 periods) at ``dt``."""
    p = PAPER_SWEEP
    freqs = p["start"] + p["step"] * np.arange(int(round((p["stop"] - p["start"]) / p["step"])) + 1)
    return int(np.sum(np.ceil(p["periods"] / (freqs * dt))))


def _kind(role: str) -> tuple[str, str]:
    """(kind, parameter) of a run's role: ``linearity:0.3`` -> ("linearity", "0.3"); a variant's
    ``rolling+linearity:0.3`` the same (:func:`variant`)."""
    kind, _, param = role.rpartition("+")[2].partition(":")
    return kind, param


def variant(role: str) -> str:
    """The variant of a run's role (``rolling+broadband`` -> "rolling"), "" for the plan's own runs."""
    return role.rpartition("+")[0]


def _stress(probed, tag: str) -> float:
    return probed.stresses[tag]


# ============================================================================ analysis
def analyse(probed, packer: str) -> dict:
    """The study's measurements from its outcomes (:class:`demxval.studies.resonance.Probed`): per broadband
    run its transfer function and peaks named by shape (each run names its own), the peak and candidate
    tables, the stepped-sine points, the mode profile, the problems met. ``packer``: the engine whose
    packings every engine probes (the comparisons are against its runs)."""
    a = {"runs": _runs(probed), "broadband": {}, "errors": []}
    for role, tag, o in probed.probes:
        kind, _ = _kind(role)
        if o.ok and kind in ("broadband", "broadband-dt/2", "restress", "linearity"):
            try:
                a["broadband"][(role, tag, o.engine)] = (o, broadband(o.scenario, o.results))
            except ValueError as exc:
                a["errors"].append({"role": role, "tag": tag, "engine": o.engine, "problem": str(exc)})
        elif o.ok and kind == "paired":
            for label in paired_labels(o.scenario):  # one record, each stress's chirp and ring-down window of it
                try:
                    a["broadband"][(role, label, o.engine)] = (o, broadband(o.scenario, o.results,
                                                                            stage=f"{PAIRED_CHIRP}{label}"))
                except ValueError as exc:
                    a["errors"].append({"role": role, "tag": label, "engine": o.engine, "problem": str(exc)})
    a["peaks"] = _peak_table(a["broadband"])
    a["candidates"] = _candidates(a["broadband"])
    a["stepped"] = _stepped(probed, a["errors"])
    a["ringup"] = _ringup(probed, a["errors"])
    a["mode"] = _modes(probed, a["errors"])
    a["cone"] = cone_table(probed)
    a["ringdown"] = ringdown_table(a["broadband"], getattr(probed, "normal_modes", None) or {})
    return a


def cone_table(probed) -> pd.DataFrame:
    """Per probe run and stage whose end wrote the engine's contact table (a conditioned probe: the settle's end,
    before the conditioning, and the rest's end, after it): the fraction of contacts with |Ft| > 0.98 mu |Fn|
    (:func:`demxval.metrics.cone.near_cone_fraction`) and how many of how many."""
    from .cone import near_cone_fraction

    rows = []
    for role, tag, o in probed.probes:
        if not o.ok:
            continue
        for stage, pk in o.results.packings.items():
            if getattr(pk, "contacts", None) is None:
                continue
            frac, count = near_cone_fraction(pk.contacts, o.scenario.contact.friction)
            rows.append({"role": role, "tag": tag, "engine": o.engine, "stage": stage,
                         "near_cone_fraction": frac.value, "near_cone_contacts": count.value,
                         "contacts": int(np.count_nonzero(pk.contacts.fn > 0))})
    return pd.DataFrame(rows)


def _runs(probed) -> pd.DataFrame:
    rows = []
    roles = {id(o): (role, tag) for role, tag, o in probed.probes}
    for o in probed.outcomes:
        role, tag = roles.get(id(o), ("packing" if o in probed.packings else "moduli", ""))
        steps = stage_steps(o.results) if o.ok else 0
        wall = o.record.wall_time or math.nan
        rows.append({"role": role, "tag": tag, "scenario": o.scenario.meta.name, "engine": o.engine,
                     "status": o.record.status, "message": o.record.message, "particles": len(o.scenario.particles),
                     "steps": steps, "wall_time_s": wall, "reused": o.reused, "run": o.key})
    return pd.DataFrame(rows)


RINGDOWN_COLUMNS = ["role", "tag", "engine", "mode", "servo", "frequency_Hz", "frequency_sd_Hz", "Q", "Q_sd",
                    "ringdown_Hz", "ringdown_sd_Hz", "Q_ringdown", "Q_ringdown_sd", "bin_Hz", "f_over_3Q_Hz",
                    "bins_resolve", "Q_predicted_dashpot", "Q_predicted_contact", "computed_Hz", "window_s", "r2",
                    "note"]


def ringdown_table(bb: dict, normal_modes: dict) -> pd.DataFrame:
    """Per chirp run (at dt, every variant and paired stress) and mode: Q from the |H1| fit beside Q from the free
    decay after the chirp (:func:`demxval.metrics.probe.ringdown_q`), the record's bin width against f / (3 Q)
    with the ring-down's Q (issue 19: bins at most that wide, or the |H1| width is the grid's), and the
    eigen-solve's damped Q of that packing's mode where it exists (``normal_modes``: stress tag -> the
    prediction; servo dashpot and contact damping, and contact damping alone; for a held run, both walls held
    and the contact damping alone). Rows: the shape-named modes of
    a run with the servo; every fitted component of a run with the servo wall held (its column is fixed-fixed,
    named by the fixed-fixed shapes where they match, beside the computed mode with the servo held)."""
    from . import network as nw
    from .probe import ringdown_q
    from .ringdown import resolved

    rows = []
    for (role, tag, engine), (o, b) in bb.items():
        kind, param = _kind(role)
        if kind == "broadband-dt/2":
            continue
        try:
            rq = ringdown_q(o.scenario, o.results, b, stage=f"{PAIRED_CHIRP}{tag}" if kind == "paired" else None)
        except ValueError as exc:
            rows.append({"role": role, "tag": tag, "engine": engine, "note": f"no ring-down fit: {exc}"})
            continue
        # the prediction is of the first seed's packing at each stress (normal_modes_of): only the runs that load it
        nm = (normal_modes.get(tag) or {}) if kind == "linearity" or (kind == "broadband" and not param) else {}
        fixed = ({name: nm.get("fixed", {}).get(free) for free, name in zip(MODES, nw.mode_names("fixed"))}
                 if not nm.get("error") else {})
        if not rq.peaks:
            rows.append({"role": role, "tag": tag, "engine": engine, "servo": "held" if rq.held else "servo",
                         "bin_Hz": rq.bin_width, "note": rq.note})
        for p, name, c, r2, w, dt in zip(rq.peaks, rq.names, rq.components, rq.r2, rq.windows, rq.since_passed):
            if not rq.held and not name:
                continue
            bound = c is not None and c.at_bound
            if bound:  # the component fitted something else than the peak it started at
                c = None
            q_rd = c.quality.value if c is not None else math.nan
            f_rd = c.frequency.value if c is not None else p.frequency.value
            row = {"role": role, "tag": tag, "engine": engine, "mode": name, "servo": "held" if rq.held else "servo",
                   "frequency_Hz": p.frequency.value, "frequency_sd_Hz": p.frequency.uncertainty,
                   "Q": p.quality.value, "Q_sd": p.quality.uncertainty,
                   "ringdown_Hz": f_rd if c is not None else math.nan,
                   "ringdown_sd_Hz": _unc(c.frequency) if c is not None else math.nan, "Q_ringdown": q_rd,
                   "Q_ringdown_sd": _unc(c.quality) if c is not None else math.nan, "bin_Hz": rq.bin_width,
                   "f_over_3Q_Hz": f_rd / (3 * q_rd) if q_rd > 0 else math.nan,
                   "bins_resolve": ("yes" if resolved(rq.bin_width, f_rd, q_rd) else "no") if c is not None else "",
                   "window_s": w, "r2": r2,
                   "note": "; ".join(filter(None, [rq.note, _bound_note(p, dt) if bound else ""]))}
            q = (nm.get("q") or {}).get(name) or {}
            if name and not rq.held:
                row.update(Q_predicted_dashpot=q.get("dashpot", math.nan),
                           Q_predicted_contact=q.get("contact", math.nan),
                           computed_Hz=(nm.get("free") or {}).get(name, math.nan))
            elif rq.held:
                # the eigen-solve with the servo held: its frequency, and its damped Q (contact damping alone)
                f_c = fixed.get(name) if name else None
                row["Q_predicted_contact"] = ((nm.get("q_held") or {}).get(name) or {}).get("held", math.nan)
                near = min(((k, v) for k, v in fixed.items() if v), key=lambda kv: abs(kv[1] / f_rd - 1), default=None)
                near_q = ((nm.get("q_held") or {}).get(near[0]) or {}).get("held", math.nan) if near else math.nan
                what = (f"computed fixed-fixed {name}: {f_c / 1e3:.4g} kHz ({f_rd / f_c - 1:+.1%})" if f_c else
                        f"unnamed; nearest computed fixed-fixed mode {near[0]} ({near[1] / 1e3:.4g} kHz, "
                        f"{f_rd / near[1] - 1:+.1%}; its predicted Q {near_q:.3g})" if near else
                        "unnamed (no computed fixed-fixed mode)")
                row.update(computed_Hz=f_c or math.nan, note="; ".join(filter(None, [row["note"], what])))
            rows.append(row)
    return pd.DataFrame(rows, columns=RINGDOWN_COLUMNS)


def _bound_note(p, since: float) -> str:
    """Why a ring-down component that ended on its bound has no Q: what the |H1| Q leaves of the mode by then."""
    q, f = p.quality.value, p.frequency.value
    left = math.exp(-since * math.pi * f / q) if q > 0 else math.nan
    return (f"the fit's frequency or Q ended on its bound: not this peak's decay (the chirp passed it "
            f"{since * 1e3:.3g} ms before the ring-down; at the |H1| Q, e^(-t / tau) = {left:.1g} of it was left)")


def _unc(m) -> float:
    return m.uncertainty if m.uncertainty is not None else math.nan


PEAK_COLUMNS = ["role", "tag", "engine", "mode", "frequency_Hz", "frequency_sd_Hz", "Q", "Q_sd", "height", "MAC",
                "runner_up", "MAC_runner_up", "margin", "filtered_Hz", "filtered_sd_Hz", "comb", "note"]


def _peak_table(bb: dict) -> pd.DataFrame:
    """Per run and mode, the strongest peak that run names so by its operating shape (MAC >= MAC_NAMED)."""
    rows = []
    from .modes import FIXED_NAMES

    for (role, tag, engine), (o, b) in bb.items():
        for mode in (FIXED_NAMES if b.held else MODES):  # a fixed-servo probe's column is fixed-fixed
            n = b.modes.get(mode)
            p = n.peak if n else None
            m = n.match if n else None
            if n is None:
                best = [x for x in b.named if x.match is not None and x.match.best == mode and x.peak.ok]
                top = max(best, key=lambda x: x.match.best_mac, default=None)
                note = ("no shape layers in this run" if b.shapes is None else
                        f"no peak's shape reaches MAC {MAC_NAMED:g}" + (
                            f" (best {top.match.best_mac:.2f} at {top.peak.frequency.value / 1e3:.3g} kHz)" if top else ""))
            else:
                h = n.harmonic
                note = (f"also {h[1]}x the stronger {b.peaks[h[0]].frequency.value / 1e3:.3g} kHz peak: a harmonic?"
                        if h else "")
                twins = [x for x in b.named if x is not n and x.name == mode and x.peak.ok]
                if twins:  # one mode's broad response with more than one local maximum, or a split mode
                    note = "; ".join(filter(None, [note, "the shape also names " + ", ".join(
                        f"{x.peak.frequency.value / 1e3:.4g} kHz (MAC {x.match.best_mac:.2f})" for x in twins)]))
            rows.append({"role": role, "tag": tag, "engine": engine, "mode": mode,
                         "frequency_Hz": p.frequency.value if p else math.nan,
                         "frequency_sd_Hz": p.frequency.uncertainty if p else math.nan,
                         "Q": p.quality.value if p else math.nan, "Q_sd": p.quality.uncertainty if p else math.nan,
                         "height": p.height.value if p else math.nan, "MAC": m.best_mac if m else math.nan,
                         "runner_up": m.runner_up if m else "", "MAC_runner_up": m.mac[m.runner_up] if m else math.nan,
                         "margin": m.margin if m else math.nan,
                         "filtered_Hz": n.filtered.frequency.value if n and n.filtered else math.nan,
                         "filtered_sd_Hz": n.filtered.frequency.uncertainty if n and n.filtered else math.nan,
                         "comb": (n.comb or "") if n else "", "note": note})
    return pd.DataFrame(rows, columns=PEAK_COLUMNS)


def _candidates(bb: dict) -> pd.DataFrame:
    """Every peak of every broadband run: its fit, its shape's MAC with each mode, its name, the comb's."""
    rows = []
    for (role, tag, engine), (o, b) in bb.items():
        for n in b.named:
            p, m = n.peak, n.match
            rows.append({"role": role, "tag": tag, "engine": engine, "frequency_Hz": p.frequency.value,
                         "frequency_sd_Hz": p.frequency.uncertainty, "Q": p.quality.value,
                         "Q_sd": p.quality.uncertainty, "height": p.height.value, "status": p.status,
                         "shape": n.label(b.peaks), **({f"MAC {k}": v for k, v in m.mac.items()} if m else {}),
                         "margin": m.margin if m else math.nan, "comb": n.comb or ""})
    return pd.DataFrame(rows)


def harmonics(bb: dict) -> pd.DataFrame:
    """Every peak at an integer multiple of a stronger one (broadband at dt and re-servoed runs), and where
    the same packing ran at other drive amplitudes (linearity runs), how its |H1| height grows with the
    drive: exponent ~0 for a linear mode, ~1 for a harmonic (its output ~ drive^2)."""
    from .modes import HARMONIC_WINDOW, drive_exponent

    rows = []
    for (role, tag, engine), (o, b) in bb.items():
        if role not in ("broadband", "restress"):
            continue
        for n in b.named:
            if n.harmonic is None or not n.peak.ok:
                continue
            j, m = n.harmonic
            f = n.peak.frequency.value
            row = {"role": role, "tag": tag, "engine": engine, "frequency_Hz": f,
                   "frequency_sd_Hz": n.peak.frequency.uncertainty, "order": m,
                   "of_Hz": b.peaks[j].frequency.value, "shape": n.label(b.peaks)}
            exps = []
            for (r2, t2, e2), (o2, b2) in bb.items():
                factor = float(r2.partition(":")[2] or "nan") if r2.startswith("linearity:") else math.nan
                if role != "broadband" or t2 != tag or e2 != engine or not math.isfinite(factor):
                    continue
                near = [p for p in b2.peaks if p.ok and abs(p.frequency.value / f - 1) <= HARMONIC_WINDOW]
                if near:
                    p2 = max(near, key=lambda p: p.height.value)
                    exps.append(f"x{factor:g}: {drive_exponent(n.peak.height.value, p2.height.value, factor):.2f}")
            row["drive_exponent"] = ", ".join(exps) or "no other amplitude run"
            rows.append(row)
    return pd.DataFrame(rows)


def shape_vs_comb(bb: dict) -> pd.DataFrame:
    """One row per peak the comb names otherwise than its shape (broadband runs at dt)."""
    rows = []
    for (role, tag, engine), (o, b) in bb.items():
        if role not in ("broadband", "restress"):
            continue
        for n in b.named:
            if n.comb and n.peak.ok and n.comb != n.name:
                rows.append({"role": role, "tag": tag, "engine": engine, "frequency_Hz": n.peak.frequency.value,
                             "frequency_sd_Hz": n.peak.frequency.uncertainty, "comb": n.comb,
                             "shape": n.label(b.peaks), "MAC": n.match.mac.get(n.comb, math.nan) if n.match else math.nan,
                             "verdict": "disagree"})
    return pd.DataFrame(rows)


def _stepped(probed, errors: list) -> pd.DataFrame:
    """One row per stepped, continuous or softening point."""
    rows = []
    for role, tag, o in probed.probes:
        kind, param = _kind(role)
        if kind not in ("stepped", "continuous", "softening", "stepped-linear") or not o.ok:
            continue
        plan = probed.plan
        own = kind != "softening" and plan is not None and plan.window_periods is not None
        periods = (plan.window_periods[1] if own else plan.stepped_periods[1]) if plan else 0
        try:
            points = stepped_points(o.scenario, o.results, periods)
        except ValueError as exc:
            errors.append({"role": role, "tag": tag, "engine": o.engine, "problem": str(exc)})
            continue
        height = sample_height(o.scenario)
        for p in points:
            rows.append({"kind": kind, "param": param, "tag": tag, "engine": o.engine, "frequency_Hz": p.frequency,
                         "response": p.response, "magnitude": abs(p.response), "sd": p.d_response,
                         "drive_strain": p.lock.amplitude / abs(p.response) if abs(p.response) > 0 else math.nan,
                         "height_m": height, "steps": stage_steps(o.results), "wall_time_s": o.record.wall_time})
    return pd.DataFrame(rows)


def _ringup(probed, errors: list) -> pd.DataFrame:
    """One row per ring-up stepped point and window: the plan's analysed periods (``window`` "full") and the
    last ``check_periods`` of the same stage (``window`` "check")."""
    rows, r = [], probed.plan.ringup if probed.plan is not None else None
    for role, tag, o in probed.probes:
        kind, param = _kind(role)
        if kind != "ringup" or not o.ok or r is None:
            continue
        try:
            full = stepped_points(o.scenario, o.results, 0.0, analysed=r.analysed_of)
            check = stepped_points(o.scenario, o.results, 0.0, analysed=r.check_periods)
        except ValueError as exc:
            errors.append({"role": role, "tag": tag, "engine": o.engine, "problem": str(exc)})
            continue
        for window, points in (("full", full), ("check", check)):
            for p in points:
                rows.append({"param": param, "tag": tag, "engine": o.engine, "window": window,
                             "periods": p.lock.periods, "frequency_Hz": p.frequency, "response": p.response,
                             "magnitude": abs(p.response), "sd": p.d_response,
                             "drive_strain": p.lock.amplitude / abs(p.response) if abs(p.response) > 0 else math.nan,
                             "steps": stage_steps(o.results), "wall_time_s": o.record.wall_time})
    return pd.DataFrame(rows)


def ringup_peaks(a: dict, background: str = "constant") -> pd.DataFrame:
    """Per mode, stress and engine: the complex single-mode fit (:func:`demxval.metrics.peaks.fit_single_mode`)
    through the ring-up points over the full analysed window, and over the last ``check_periods``, and the
    relative change of ``f0`` between them; ``background``: the fit's (the plan's ``RingUp.background``)."""
    from .peaks import fit_single_mode

    st, rows = a.get("ringup", pd.DataFrame()), []
    if st.empty:
        return pd.DataFrame()
    for (param, tag, engine), g in st.groupby(["param", "tag", "engine"]):
        row = {"mode": param, "tag": tag, "engine": engine}
        for window, w in g.groupby("window"):
            w = w.sort_values("frequency_Hz")
            key = "" if window == "full" else "check_"
            row[f"{key}periods"] = float(w.periods.median())
            try:
                p = fit_single_mode(w.frequency_Hz.to_numpy(), w.response.to_numpy(), w.sd.to_numpy(), background)
                row.update({f"{key}frequency_Hz": p.frequency.value, f"{key}frequency_sd_Hz": p.frequency.uncertainty,
                            f"{key}Q": p.quality.value, f"{key}Q_sd": p.quality.uncertainty, f"{key}status": p.status,
                            f"{key}note": p.note})
            except ValueError as exc:
                row.update({f"{key}frequency_Hz": math.nan, f"{key}status": "no fit", f"{key}note": str(exc)})
            if window == "full":
                row.update(points=len(w), drive_strain=float(np.nanmedian(w.drive_strain)),
                           steps=int(w.steps.sum()), wall_time_s=float(w.wall_time_s.sum()))
        f, c = row.get("frequency_Hz", math.nan), row.get("check_frequency_Hz", math.nan)
        row["window_change"] = c / f - 1.0 if math.isfinite(f) and math.isfinite(c) else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def _modes(probed, errors: list) -> dict:
    out = {}
    for role, tag, o in probed.probes:
        if role == "mode" and o.ok:
            try:
                out[o.engine] = mode_shape(o.scenario, o.results, discard=probed.plan.stepped_periods[1] if probed.plan else 0)
            except ValueError as exc:
                errors.append({"role": role, "tag": tag, "engine": o.engine, "problem": str(exc)})
    return out


# ============================================================================ comparisons
def stepped_peaks(a: dict) -> pd.DataFrame:
    """A peak fitted to each stepped window (independent and continuous) and softening strain."""
    st, rows = a["stepped"], []
    if st.empty:
        return pd.DataFrame()
    for (kind, param, tag, engine), g in st.groupby(["kind", "param", "tag", "engine"]):
        g = g.sort_values("frequency_Hz")
        f, z, s = g.frequency_Hz.to_numpy(), g.response.to_numpy(), g.sd.to_numpy()
        row = {"kind": kind, "param": param, "tag": tag, "engine": engine, "points": len(g),
               "steps": int(g.steps.sum()) if kind != "continuous" else int(g.steps.iloc[0]),
               "wall_time_s": float(g.wall_time_s.sum()) if kind != "continuous" else float(g.wall_time_s.iloc[0]),
               "drive_strain": float(np.nanmedian(g.drive_strain))}
        try:
            p = max(find_resonances(f, z, s, background="linear"), key=lambda q: q.height.value)
            row.update(frequency_Hz=p.frequency.value, frequency_sd_Hz=p.frequency.uncertainty, Q=p.quality.value,
                       height=p.height.value, status=p.status, note=p.note)
        except ValueError as exc:
            row.update(frequency_Hz=math.nan, status="no peak", note=str(exc))
        rows.append(row)
    return pd.DataFrame(rows)


def scaling(a: dict, probed) -> pd.DataFrame:
    """Exponent of f(3 lambda/4) (and of the mode's local strain under the chirp) against sigma, both ways."""
    peaks, rows = a["peaks"], []
    first = probed.plan.tags[0]
    for engine in sorted(set(peaks.engine)):
        p3 = peaks[(peaks.engine == engine) & (peaks["mode"] == "3 lambda/4")]
        ways = {"independent packings": p3[p3.role.str.match(r"^broadband(:s\d+)?$")],
                "one packing re-servoed": pd.concat([p3[(p3.role == "broadband") & (p3.tag == first)],
                                                     p3[p3.role == "restress"]])}
        for way, g in ways.items():
            g = g[np.isfinite(g.frequency_Hz)]
            if len(g) < 3:
                rows.append({"engine": engine, "way": way, "quantity": "f(3 lambda/4)", "points": len(g),
                             "verdict": "not measured", "note": "fewer than 3 stresses with a 3 lambda/4 peak"})
                continue
            sigma = [_stress(probed, t) for t in g.tag]
            fit = scaling_exponent(sigma, g.frequency_Hz, FREQUENCY_EXPONENT)
            rows.append(_exponent_row(engine, way, "f(3 lambda/4)", len(g), fit))
            strain = [_local_strain(a, r, probed) for _, r in g.iterrows()]
            if all(math.isfinite(x) and x > 0 for x in strain):
                rows.append(_exponent_row(engine, way, "eps_local(3 lambda/4)", len(g),
                                          scaling_exponent(sigma, strain, STRAIN_EXPONENT)))
    return pd.DataFrame(rows)


#: the chirp stages of a paired path are named ``chirp-<label>`` (demxval.studies.resonance.paired_scene)
PAIRED_CHIRP = "chirp-"


def paired_labels(scenario) -> list[str]:
    """The stress labels of a paired path's chirp stages, in order (``22kpa``, ``10kpa-back``...)."""
    return [st.name[len(PAIRED_CHIRP):] for st in scenario.stages
            if st.kind == "drive" and st.name.startswith(PAIRED_CHIRP)]


#: a paired path's softening chirps are labelled ``<stress label><SWEEP_MARK><multiple>`` (``22kpa-x10``)
SWEEP_MARK = "-x"


def label_tag(label: str) -> str:
    """``10kpa-back`` -> ``10kpa``: the stress tag of a paired path's stage label."""
    return label.split("-")[0]


def label_amplitude(label: str) -> float:
    """``22kpa-x10`` -> 10.0: the multiple of the chirp's amplitude of a paired path's stage label (1 for the
    path's own chirp at that stress)."""
    head, mark, tail = label.rpartition(SWEEP_MARK)
    return float(tail) if mark and head else 1.0


def pooled_exponent(groups, expected: float, confidence: float = CONFIDENCE) -> ScalingExponent:
    """One exponent ``n`` of ``value ~ sigma^n`` over several packings, each with its own prefactor.

    ``groups``: per packing ``(stress, values)``. The fit is least squares on the logs with one intercept per
    packing (the paired path's point: packing-to-packing scatter in the prefactor does not enter the slope):
    ``log v`` and ``log sigma`` centred within each packing, the slope through the origin, its t-interval with
    ``N - G - 1`` degrees of freedom (N points, G packings). ``ValueError`` with fewer than 1 degree of freedom.
    """
    from scipy import stats

    xs, ys = [], []
    for sigma, values in groups:
        x, y = np.log(np.asarray(sigma, float)), np.log(np.asarray(values, float))
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() >= 2:
            xs.append(x[ok] - x[ok].mean())
            ys.append(y[ok] - y[ok].mean())
    n = sum(len(x) for x in xs)
    dof = n - len(xs) - 1
    if dof < 1:
        raise ValueError(f"a pooled exponent needs more points than packings + 1: {n} points in {len(xs)} packings")
    x, y = np.concatenate(xs), np.concatenate(ys)
    sxx = float(x @ x)
    slope = float(x @ y) / sxx
    resid = y - slope * x
    stderr = math.sqrt(float(resid @ resid) / dof / sxx)
    half = float(stats.t.ppf(0.5 + confidence / 2.0, dof)) * stderr
    r2 = 1.0 - float(resid @ resid) / float(y @ y) if float(y @ y) > 0 else math.nan
    law = PowerLaw(LinearFit(slope, math.nan, stderr, half, n, r2, confidence))
    return ScalingExponent(law, float(expected), law.contains(expected), slope - expected)


def paired_peaks(a: dict, stresses: dict) -> pd.DataFrame:
    """The paired paths' named peaks: per engine, packing (seed), stress step and mode, its frequency, Q, MAC,
    and its shift against the path's first stress of that packing (the control: does the peak return?).
    ``stresses``: stress tag -> Pa (the study's ``Probed.stresses``)."""
    p = a["peaks"]
    if p.empty:
        return pd.DataFrame()
    p = p[p.role.str.startswith("paired:")]
    rows = []
    for (role, engine, mode), g in p.groupby(["role", "engine", "mode"], sort=False):
        first = g.iloc[0]
        for _, r in g.iterrows():
            d = r.frequency_Hz / first.frequency_Hz - 1.0
            u = math.hypot(r.frequency_sd_Hz, first.frequency_sd_Hz) / first.frequency_Hz
            rows.append({"engine": engine, "seed": role.partition(":")[2], "step": r.tag,
                         "stress_Pa": stresses.get(label_tag(r.tag), math.nan), "amplitude": label_amplitude(r.tag),
                         "mode": mode, "frequency_Hz": r.frequency_Hz, "frequency_sd_Hz": r.frequency_sd_Hz, "Q": r.Q,
                         "MAC": r.MAC, "vs_first": d if r.tag != first.tag else math.nan,
                         "vs_first_sd": u if r.tag != first.tag else math.nan, "note": r.note})
    return pd.DataFrame(rows)


def paired_control(a: dict, stresses: dict) -> pd.DataFrame:
    """Per engine, packing and mode, the path's return to a stress it started at (``<tag>-back``): the peak then
    against the peak at the start, ``returned = f_back / f_first - 1`` with its 1 sigma."""
    pp = paired_peaks(a, stresses)
    if pp.empty:
        return pd.DataFrame()
    back = pp[pp.step.str.contains("-back") & (pp.amplitude == 1.0)]
    return back[["engine", "seed", "step", "mode", "frequency_Hz", "frequency_sd_Hz", "vs_first", "vs_first_sd"]].rename(
        columns={"frequency_Hz": "back_Hz", "frequency_sd_Hz": "back_sd_Hz", "vs_first": "returned",
                 "vs_first_sd": "returned_sd"}).reset_index(drop=True)


def paired_scaling(a: dict, stresses: dict, mode: str = "3 lambda/4") -> pd.DataFrame:
    """The exponent of the shape-named ``mode`` peak against sigma on the paired paths: per packing (its
    stresses up the path, the control left out) and pooled over packings (:func:`pooled_exponent`), per engine.
    Tested against Hertz at fixed fabric, 1/6: one packing keeps its contacts through the path, so a fabric
    that does not change gives exactly that, and a larger exponent measures contacts recruited on loading."""
    pp = paired_peaks(a, stresses)
    rows = []
    if pp.empty:
        return pd.DataFrame()
    up = pp[(pp["mode"] == mode) & ~pp.step.str.contains("-back") & (pp.amplitude == 1.0) & np.isfinite(pp.frequency_Hz)]
    for engine, g in up.groupby("engine"):
        groups = []
        for seed, gs in g.groupby("seed"):
            way = f"paired path {seed}"
            if len(gs) < 3:
                rows.append({"engine": engine, "way": way, "quantity": f"f({mode})", "points": len(gs),
                             "verdict": "not measured", "note": f"fewer than 3 stresses with a {mode} peak"})
                continue
            groups.append((gs.stress_Pa.to_numpy(), gs.frequency_Hz.to_numpy()))
            rows.append(_exponent_row(engine, way, f"f({mode})", len(gs),
                                      scaling_exponent(gs.stress_Pa, gs.frequency_Hz, FREQUENCY_EXPONENT)))
        try:
            fit = pooled_exponent(groups, FREQUENCY_EXPONENT)
            rows.append({**_exponent_row(engine, "paired paths pooled", f"f({mode})", fit.law.n, fit),
                         "packings": len(groups)})
        except ValueError as exc:
            rows.append({"engine": engine, "way": "paired paths pooled", "quantity": f"f({mode})",
                         "verdict": "not measured", "note": str(exc)})
    return pd.DataFrame(rows)


def paired_ramps(probed) -> pd.DataFrame:
    """What each ramped re-servo of a paired path reached: the servo wall's stress over the last tenth of the ramp
    and over the chirp that follows, against the target, with the ramp's duration and speed limit."""
    from .moduli import _normal_stress, _stage_rows

    rows = []
    for role, _, o in probed.probes:
        if not role.startswith("paired:") or not o.ok:
            continue
        wall = next(o.scenario.wall(n) for n, c in o.scenario.stages[0].walls.items() if c.servo is not None)
        for st in o.scenario.stages:
            if not st.name.startswith("ramp-"):
                continue
            label, sv = st.name[len("ramp-"):], st.walls[wall.name].servo
            row = {"engine": o.engine, "seed": role.partition(":")[2], "step": label, "target_Pa": sv.stress,
                   "ramp_ms": st.duration * 1e3, "v_max_m_s": sv.max_velocity}
            for key, stage, tail in (("ramp_end", st.name, 0.1), ("chirp", f"{PAIRED_CHIRP}{label}", 1.0)):
                try:
                    r = _stage_rows(o.scenario, o.results, stage)
                    steps = np.unique(r.step.to_numpy())
                    steps = steps[steps >= steps[0] + (1.0 - tail) * (steps[-1] - steps[0])]
                    sigma = float(np.mean(_normal_stress(o.scenario, r, wall, steps)))
                except (ValueError, KeyError):
                    sigma = math.nan
                row[f"{key}_Pa"], row[f"{key}_error"] = sigma, sigma / sv.stress - 1.0
            rows.append(row)
    return pd.DataFrame(rows)


def paired_softening(a: dict, probed, mode: str = "3 lambda/4") -> pd.DataFrame:
    """The paper's Fig. 3 on the paired paths: per engine, packing, stress up the path and chirp amplitude (the
    path's own chirp and its softening sweep), the shape-named ``mode`` peak against the local strain, and both
    rescaled as Hertz predicts (:func:`hertz_collapse`: ``f / (sigma / Y)^(1/6)``, ``eps / (sigma / Y)^(2/3)``,
    ``Y`` the particles' Young's modulus). Empty without a sweep."""
    pp = paired_peaks(a, probed.stresses)
    if pp.empty or not (pp.amplitude > 1.0).any():
        return pd.DataFrame()
    p = a["peaks"]
    pp = pp[(pp["mode"] == mode) & ~pp.step.str.contains("-back") & np.isfinite(pp.frequency_Hz)]
    y = probed.packings[0].scenario.materials[0].youngs_modulus
    rows = []
    for _, r in pp.iterrows():
        peak = p[(p.role == f"paired:{r.seed}") & (p.tag == r.step) & (p.engine == r.engine) & (p["mode"] == mode)]
        local = _local_strain(a, peak.iloc[0], probed) if len(peak) else math.nan
        o, _ = a["broadband"][(f"paired:{r.seed}", r.step, r.engine)]
        c = chirp_drive(o.scenario, o.results, f"{PAIRED_CHIRP}{r.step}")[0].chirp
        drive = (c.velocity_amplitude / (2 * math.pi * r.frequency_Hz) if c.velocity_amplitude else c.amplitude) \
            / sample_height(o.scenario)
        col = hertz_collapse([r.frequency_Hz], [local], [r.stress_Pa], y)
        rows.append({"engine": r.engine, "seed": r.seed, "stress_Pa": r.stress_Pa, "amplitude": r.amplitude,
                     "frequency_Hz": r.frequency_Hz, "frequency_sd_Hz": r.frequency_sd_Hz, "Q": r.Q, "MAC": r.MAC,
                     "drive_strain": drive, "local_strain": local, "f_scaled_Hz": float(col.frequency[0]),
                     "strain_scaled": float(col.strain[0]), "vs_own_chirp": math.nan})
    out = pd.DataFrame(rows)
    for _, g in out.groupby(["engine", "seed", "stress_Pa"]):
        own = g[g.amplitude == 1.0]
        if len(own):
            out.loc[g.index, "vs_own_chirp"] = g.frequency_Hz / own.frequency_Hz.iloc[0] - 1.0
    return out


def _line_spread(x, y) -> float:
    """The rms residual of ``y`` about one straight line in ``x`` (least squares), NaN with < 3 points."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return math.nan
    coef = np.polyfit(x[ok], y[ok], 1)
    return float(np.sqrt(np.mean((y[ok] - np.polyval(coef, x[ok])) ** 2)))


def paired_collapse(soft: pd.DataFrame) -> pd.DataFrame:
    """How well the paired paths' softening curves collapse (the paper's Fig. 3, bottom), per engine and packing.

    ``spread_raw``: the rms of ``log f`` about one straight line in ``log eps_local`` through every stress's
    points (one curve for all stresses, unscaled); ``spread_scaled``: the same on the Hertz-rescaled points. Both
    are relative frequency spreads (natural logs); the curves collapse as the paper says where ``spread_scaled``
    falls to the points' own scatter, far below ``spread_raw``. ``linear_spread_scaled``: the rescaled frequency's
    relative standard deviation over the stresses at the path's own chirp (the linear end: 0 for f ~ sigma^(1/6)).
    ``softening``: the peak's shift at the largest amplitude against the path's own chirp, per stress.
    """
    rows = []
    if soft.empty:
        return pd.DataFrame()
    for (engine, seed), g in soft.groupby(["engine", "seed"]):
        lin = g[g.amplitude == 1.0]
        top = g[g.amplitude == g.amplitude.max()]
        rows.append({"engine": engine, "seed": seed, "stresses": g.stress_Pa.nunique(), "points": len(g),
                     "spread_raw": _line_spread(np.log(g.local_strain), np.log(g.frequency_Hz)),
                     "spread_scaled": _line_spread(np.log(g.strain_scaled), np.log(g.f_scaled_Hz)),
                     "linear_spread_scaled": float(np.std(lin.f_scaled_Hz, ddof=1) / np.mean(lin.f_scaled_Hz))
                     if len(lin) > 1 else math.nan,
                     "softening": ", ".join(f"{s / 1e3:g} kPa {v:+.1%}" for s, v in zip(top.stress_Pa, top.vs_own_chirp)),
                     "largest_amplitude": float(g.amplitude.max())})
    return pd.DataFrame(rows)


def _exponent_row(engine, way, quantity, n, fit) -> dict:
    law = fit.law
    return {"engine": engine, "way": way, "quantity": quantity, "points": n, "exponent": law.exponent,
            "ci_low": law.interval[0], "ci_high": law.interval[1], "hertz": fit.expected,
            "verdict": "contains Hertz" if fit.contains_expected else "misses Hertz"}


def _local_strain(a: dict, row, probed) -> float:
    """The chirp's local strain at the peak: |H| there times the drive strain the run's own chirp had
    there (a linearity run drives at a multiple of the plan's amplitude)."""
    o, _ = a["broadband"].get((row.role, row.tag, row.engine), (None, None))
    if o is None:
        return math.nan
    stage = f"{PAIRED_CHIRP}{row.tag}" if str(row.role).startswith("paired:") else None  # that stress's own chirp
    c, height = chirp_drive(o.scenario, o.results, stage)[0].chirp, sample_height(o.scenario)
    amplitude = c.velocity_amplitude / (2 * math.pi * row.frequency_Hz) if c.velocity_amplitude else c.amplitude
    return row.height * amplitude / height


def prediction(a: dict, probed) -> pd.DataFrame:
    """f(lambda/4) and f(3 lambda/4) / 3 against sqrt(M / rho_bulk) / (4 l_y) from the moduli runs."""
    from .moduli import constrained_modulus
    from .packing import packing_fraction
    from .theory.column import quarter_wave_prediction
    PREP_STAGE = probed.prep_stage  # noqa: N806

    rows, peaks = [], a["peaks"]
    phi = {}
    for o in probed.packings:
        if o.ok and PREP_STAGE in o.results.packings:
            phi[o.scenario.meta.name] = packing_fraction(o.scenario, o.results.packings[PREP_STAGE]).value
    for o in probed.moduli:
        if not o.ok:
            continue
        tag = next((t for t in probed.plan.tags if f"-{t}" in o.scenario.meta.name), None)
        seed = re.search(r"-s(\d+)$", o.scenario.meta.name)  # the first seed's moduli scene has no seed in its name
        role, s = (f"broadband:s{seed.group(1)}", seed.group(1)) if seed else ("broadband", "")
        prep = next((p for p in probed.packings if p.ok and f"-{tag}-" in p.scenario.meta.name
                     and (not s or p.scenario.meta.name.endswith(f"-s{s}"))), None)
        bb = a["broadband"].get((role, tag, o.engine))
        if tag is None or prep is None or bb is None:
            continue
        try:
            m = constrained_modulus(o.scenario, o.results)
        except ValueError:
            continue
        height = sample_height(bb[0].scenario)
        pred = quarter_wave_prediction(m.value, phi[prep.scenario.meta.name], prep.scenario.materials[0].density,
                                       height, m.uncertainty or 0.0)
        got = peaks[(peaks.role == role) & (peaks.tag == tag) & (peaks.engine == o.engine)].set_index("mode")
        for k, mode in enumerate(MODES):
            f = got.frequency_Hz.get(mode, math.nan)
            fp, up = (2 * k + 1) * pred.value, (2 * k + 1) * pred.uncertainty
            d = f / fp - 1.0 if math.isfinite(f) else math.nan
            rows.append({"tag": tag, "seed": s or str(probed.plan.seeds[0]), "engine": o.engine, "mode": mode,
                         "stress_Pa": _stress(probed, tag), "M_MPa": m.value / 1e6,
                         "phi": phi[prep.scenario.meta.name], "height_mm": height * 1e3, "predicted_Hz": fp,
                         "predicted_sd_Hz": up, "measured_Hz": f, "measured_sd_Hz": got.frequency_sd_Hz.get(mode, math.nan),
                         "relative_difference": d, "tolerance": PREDICTION_WINDOW,
                         "verdict": ("not named" if not math.isfinite(d) else "consistent" if abs(d) <= PREDICTION_WINDOW
                                     else "off the moduli")})
    return pd.DataFrame(rows)


def moduli_exponent(pred: pd.DataFrame) -> pd.DataFrame:
    """The exponent of the packings' P-wave modulus M against sigma over every independent packing (seeds
    pooled, one point per packing), per engine, beside the peaks' (:func:`prediction`'s table). Tested against
    Hertz at fixed fabric, 1/3; with contacts recruited on loading it is larger (Makse et al. 2004, Agnolin and
    Roux 2007), and a peak ~ sqrt(M) then rises faster than sigma^(1/6)."""
    from .moduli import power_law  # noqa: F811

    rows = []
    if pred.empty:
        return pd.DataFrame()
    one = pred[pred["mode"] == MODES[0]]
    for engine, g in one.groupby("engine"):
        g = g[np.isfinite(g.M_MPa)]
        if len(g) < 3 or g.stress_Pa.nunique() < 2:
            rows.append({"engine": engine, "way": "moduli of the independent packings", "quantity": "M",
                         "points": len(g), "verdict": "not measured", "note": "fewer than 3 packings at 2 stresses"})
            continue
        fit = scaling_exponent(g.stress_Pa, g.M_MPa, 2 * FREQUENCY_EXPONENT)
        rows.append(_exponent_row(engine, "moduli of the independent packings", "M", len(g), fit))
    return pd.DataFrame(rows)


def mode_table(a: dict) -> pd.DataFrame:
    """The stepped-sine mode profile on the shape layers, named by MAC as the broadband peaks are."""
    rows = []
    for engine, ms in a["mode"].items():
        m = ms.match
        rows.append({"engine": engine, "frequency_Hz": ms.frequency, "layers": len(ms.x), "named": m.label(),
                     "MAC": m.best_mac, "runner_up": m.runner_up, "margin": m.margin,
                     **{f"MAC {k}": v for k, v in m.mac.items()}})
    return pd.DataFrame(rows)


def cost_table(a: dict, probed) -> pd.DataFrame:
    """Per engine and role: runs, steps, wall time; the broadband's steps against the paper's sweep."""
    runs = a["runs"]
    if runs.empty:
        return pd.DataFrame()
    runs = runs.assign(kind=runs.role.str.split(":").str[0])
    out = runs.groupby(["engine", "kind"], as_index=False).agg(runs=("run", "count"), steps=("steps", "sum"),
                                                                wall_time_s=("wall_time_s", "sum"))
    return out


def broadband_ratio(probed) -> dict:
    """Timesteps of one broadband probe (chirp and ring-down, and with its equilibration) against the paper's sweep."""
    for role, _, o in probed.probes:
        if role == "broadband" and o.ok:
            stages = {s["name"]: s for s in o.results.meta.get("stages", [])}
            probe = sum(s["end_step"] - s["start_step"] for n, s in stages.items() if n in ("chirp", "ringdown"))
            total = stage_steps(o.results)
            paper = paper_sweep_steps()
            return {"paper_sweep_steps": paper, "probe_steps": probe, "run_steps": total,
                    "ratio_probe": paper / probe if probe else math.nan, "ratio_run": paper / total if total else math.nan,
                    "dt": o.scenario.dt}
    return {}


# ============================================================================ the page


# ============================================================================ the normal-mode reference
#: issue 19's target for an engine's small-amplitude peak against the packing's computed normal mode: the
#: linearised network is the tangent stiffness of the same contact law (Hertz-Mindlin, sticking) the engines
#: integrate, on the same packing; what it leaves out (geometric term < 6e-4, the dashpot's shift < 1 %,
#: docs/findings/resonance-network.md) is under 2 %, so a larger gap is a peak that is not the linear mode (or a
#: packing that slid between the file and the drive), and the report says which
NORMAL_MODE_TARGET = 0.02
#: k_t factor of the slip bound: every contact's tangential spring halved (contacts near the Coulomb limit)
SLIP_FACTOR = 0.5
#: the largest packing the study's eigen-solve takes on in full [degrees of freedom, 6 per bead]: a ci packing
#: (900 beads, ~4600 dofs after the rattlers) takes 21-24 s for its four solves up to 1.3 x f(5 lambda/4); the
#: paper-size one (4100 beads, 24.6k dofs) was still solving after 40 min (the modes below f_max grow as
#: N f_max^3, and so do the shift-invert windows), so a larger packing gets the reduced solve
NORMAL_MODE_MAX_DOF = 12000
#: the reduced solve's f_max, in units of the static column estimate of f(lambda/4) (network.column_estimate):
#: 3 lambda/4 and 30 % of room (network.AUTO_FMAX x 3), the mode the exponent is fitted to; 5 lambda/4 is left
#: out. At paper size (20.9k dofs after the rattlers) the free solve finds 224 modes up to 24 kHz in 92 s, where
#: 1.3 x 5 is ~5x the modes (docs/findings/resonance.md, "The paired path at paper size")
REDUCED_FMAX = 3.9
#: above this [dofs] even the reduced solve is refused (a report says so instead of hanging): twice the largest
#: packing measured with it (paper size)
NORMAL_MODE_REDUCED_MAX_DOF = 50000
#: the band [relative] around a computed mode in which the predicted H1's peak and half-power width are read
Q_BAND = 0.2
#: points of the predicted H1 over that band (a Q of 100 at 20 kHz is 200 Hz wide: 8 kHz / 800 = 10 Hz bins)
Q_POINTS = 801


def normal_mode_prediction(scenario, packing_path) -> dict:
    """The packing's first three axial modes (servo free and fixed, and with every k_t halved), the cost,
    and the Q the damped network predicts at each free mode (servo dashpot and contact damping, and the
    contact damping alone), from :mod:`demxval.metrics.network`; no engine runs.

    ``scenario``: the probe scene (its servo's gain gives the dashpot), ``packing_path``: the packing
    file it loads. Returns plain data (kept as a derived value): ``free`` / ``fixed`` / ``slip``
    {mode: Hz}, ``mac`` / ``effective_mass`` {mode: ...} (free), ``seconds`` {"free", "fixed", "slip",
    "h1"}, ``q`` {mode: {"dashpot": Q, "contact": Q, "peak_Hz": f}}, ``q_held`` {fixed-fixed mode: {"held": Q,
    "held_peak_Hz": f}} (servo wall held, contact damping alone: the fixed-servo probe's), ``bearing``, ``rattlers``, ``dof``;
    or ``{"error": message, "kind": error class}`` for a packing the solver refuses
    (:class:`~demxval.metrics.network.NetworkError`: not at rest, disconnected, layers).
    """
    from threadpoolctl import threadpool_limits

    # one BLAS thread: the matrices are ~1e3 dofs (one thread is within 10 % of two on a quiet machine) and the
    # harness computes this while engines hold the cores; OpenBLAS's spinning threads then cost 2-50x
    # (bench/bench_network.py --loaded measures it side by side)
    with threadpool_limits(limits=1, user_api="blas"):
        return _normal_mode_prediction(scenario, packing_path)


def _normal_mode_prediction(scenario, packing_path) -> dict:
    import time

    from ..scenarios.layers import layer_bounds
    from ..scenarios.packing import read_packing
    from . import network as nw

    try:
        pk, model = read_packing(packing_path), nw.contact_model(scenario)
        dof = 6 * len(pk.radius)
        if dof > NORMAL_MODE_REDUCED_MAX_DOF:
            return {"error": f"not computed: {len(pk.radius)} beads ({dof} dofs) is more than the eigen-solve takes on "
                             f"in a report ({NORMAL_MODE_REDUCED_MAX_DOF} dofs; its cost grows faster than the size)",
                    "kind": "TooLarge"}
        out = {"error": None, "kind": "", "seconds": {}, "reduced": ""}
        net = nw.network(pk, model)
        f_max = None
        if dof > NORMAL_MODE_MAX_DOF:
            f_max = REDUCED_FMAX * nw.column_estimate(net)
            out["reduced"] = (f"reduced solve: {len(pk.radius)} beads ({dof} dofs) is more than the full solve takes on "
                              f"({NORMAL_MODE_MAX_DOF} dofs), so the modes are solved up to {f_max / 1e3:.3g} kHz "
                              f"({REDUCED_FMAX:g} x the static column estimate of f(lambda/4)): lambda/4 and 3 lambda/4, "
                              "not 5 lambda/4, and a fixed-servo bracket of lambda/4 only")
        free = nw.normal_modes(pk, model, servo="free", f_max=f_max, net=net)
        out["seconds"]["free"] = free.assembly_seconds + free.solve_seconds
        fixed = nw.normal_modes(pk, model, servo="fixed", f_max=free.f_max, net=free.network)
        out["seconds"]["fixed"] = fixed.solve_seconds
        slip_net = nw.network(pk, model, tangential=SLIP_FACTOR)
        slip = nw.normal_modes(pk, model, servo="free", f_max=free.f_max, net=slip_net)
        out["seconds"]["slip"] = slip.assembly_seconds + slip.solve_seconds
        out.update(free=free.axial_frequencies(), fixed=_by_order(fixed, nw.mode_names("fixed")),
                   slip=slip.axial_frequencies(),
                   mac={k: float(free.mac[i, nw.mode_names("free").index(k)]) for k, i in free.axial.items()},
                   effective_mass={k: float(free.effective_mass[i]) for k, i in free.axial.items()},
                   bearing=free.bearing, rattlers=free.rattlers, dof=free.n_dof, f_max=free.f_max,
                   dashpot=model.servo_dashpot)
        if f_max is not None:
            # below a reduced f_max a mode named 5 lambda/4 (ideal 5 x the estimate) or a fixed-servo lambda (4 x) is
            # the best MAC of what was solved, not that mode: only the modes the f_max reaches are kept
            for key, keep in (("free", 2), ("slip", 2), ("mac", 2), ("effective_mass", 2), ("fixed", 1)):
                out[key] = {k: v for k, v in out[key].items() if k in MODES[:keep]}
        (a0, a1), (b0, b1) = layer_bounds(scenario, scenario.probes[0])[:2]
        out["q"], out["seconds"]["h1"] = _predicted_q(pk, model, fixed, out["free"], [a0, a1, b0, b1],
                                                      0.5 * (b0 + b1) - 0.5 * (a0 + a1), sample_height(scenario))
        t_held = time.perf_counter()
        out["q_held"] = _held_q(pk, model, fixed, [a0, a1, b0, b1], 0.5 * (b0 + b1) - 0.5 * (a0 + a1),
                                sample_height(scenario), only=nw.mode_names("fixed")[:1] if f_max is not None else None)
        out["seconds"]["h1_held"] = time.perf_counter() - t_held
    except nw.NetworkError as exc:
        return {"error": str(exc), "kind": type(exc).__name__}
    return out


def _by_order(modes, names) -> dict:
    """The fixed-servo family's named modes in the order of the free family (the n-th free mode's bracket)."""
    f = modes.axial_frequencies()
    return {free: f[name] for free, name in zip(MODES, names) if name in f}


def _predicted_q(pk, model, held, free: dict, edges: list, gap: float, height: float) -> tuple[dict, float]:
    """Per free mode, with the servo dashpot (what the probe sees) and without (the contact damping alone): the
    largest maximum within :data:`Q_BAND` of it and the Q of its half-power width, of the predicted pair-strain
    H1 (``<label>``, ``<label>_peak_Hz``: what the engines' peaks are fitted to, a local field that each member
    of a split mode family marks) and of the servo wall's displacement (``<label>_wall``,
    ``<label>_wall_peak_Hz``: a global field, an antinode of every quarter-wave mode)."""
    import time

    from . import network as nw

    t0, out = time.perf_counter(), {}
    for mode, f0 in free.items():
        f = np.linspace(f0 * (1 - Q_BAND), f0 * (1 + Q_BAND), Q_POINTS)
        row = {}
        for servo, label in (("dashpot", "dashpot"), ("free", "contact")):
            h = nw.predicted_h1(pk, model, f, servo=servo, edges=edges, min_beads=1, modes=held)
            peak, q = half_power_q(f, np.abs(h.pair_strain(0, 2, height, gap)))
            row[label], row[f"{label}_peak_Hz"] = q, peak
            peak, q = half_power_q(f, np.abs(h.servo))
            row[f"{label}_wall"], row[f"{label}_wall_peak_Hz"] = q, peak
        out[mode] = row
    return out, time.perf_counter() - t0


def _held_q(pk, model, held, edges: list, gap: float, height: float, only=None) -> dict:
    """Per mode of the column with the servo wall held (the fixed-servo probe; ``lambda/2``, ``lambda``, ...; those
    of ``only`` if given): the largest maximum within :data:`Q_BAND` of it and its half-power Q, of the predicted
    pair-strain H1 with both walls held and the contact damping alone (no dashpot: what the fixed-servo probe's Q
    is predicted to be)."""
    from . import network as nw

    out = {}
    for name, f0 in held.axial_frequencies().items():
        if only is not None and name not in only:
            continue
        f = np.linspace(f0 * (1 - Q_BAND), f0 * (1 + Q_BAND), Q_POINTS)
        h = nw.predicted_h1(pk, model, f, servo="fixed", edges=edges, min_beads=1, modes=held)
        peak, q = half_power_q(f, np.abs(h.pair_strain(0, 2, height, gap)))
        out[name] = {"held": q, "held_peak_Hz": peak}
    return out


def half_power_q(f: np.ndarray, mag: np.ndarray) -> tuple[float, float]:
    """(peak frequency, Q = f_peak / half-power width) of the largest maximum of ``mag`` over ``f``; Q is NaN
    where the half-power level is not crossed on both sides inside the band (an overlapping neighbour)."""
    k = int(np.argmax(mag))
    level = mag[k] / math.sqrt(2.0)
    lo = np.nonzero(mag[:k] < level)[0]
    hi = np.nonzero(mag[k:] < level)[0]
    if k in (0, len(f) - 1) or not len(lo) or not len(hi):
        return float(f[k]), math.nan
    i, j = lo[-1], k + hi[0]
    f1 = np.interp(level, [mag[i], mag[i + 1]], [f[i], f[i + 1]])
    f2 = np.interp(level, [mag[j], mag[j - 1]], [f[j], f[j - 1]])
    return float(f[k]), float(f[k] / (f2 - f1))
