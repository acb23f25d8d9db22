"""The resonance report: the seed paper's Fig. 2-4 per engine, peaks, convergence, agreement, scaling.

Every number comes from the runs of the study's result (``demxval.studies.resonance.Probed``: their roles
say what each is; the report imports nothing from the study). The measurements are
:mod:`demxval.metrics.resonance` (tables) and :mod:`demxval.metrics.probe` (one run); here the verdicts
against the tolerances, the first screen, the tables as read and the page. Agreement between engines
on the same packing counts only where each engine's peak is converged in dt.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from ..metrics.convergence import check_verdict
from ..metrics.modes import MAC_NAMED
from ..metrics.peaks import curve_shift
from ..metrics.resonance import (MODES, NORMAL_MODE_TARGET, PREDICTION_WINDOW, SLIP_FACTOR,  # noqa: F401
                                 _exponent_row, _local_strain, _stress, analyse,
                                 broadband_ratio, cost_table, harmonics, linearity_threshold, mode_table,
                                 moduli_exponent, paired_control, paired_collapse, paired_peaks, paired_ramps, paired_scaling,
                                 paired_softening,
                                 paper_sweep_steps, prediction, ringup_peaks, scaling, shape_vs_comb, stepped_peaks)
from ..metrics.verdict import Verdict, verdict
from . import html, summary
from .provenance import machine_info
from .results_json import write_results
from .tolerances import (BROADBAND_STEPPED, LINEARITY_FREQUENCY, MODE_FIT, RESONANCE, RESONANCE_ENGINES,
                         STEPPED_WINDOW, TIMESTEP_PEAK)

#: the band around a peak [relative] in which two curves are compared (curve_shift)
SHIFT_BAND = 0.15


def _band(f0: float) -> tuple[float, float]:
    return f0 * (1.0 - SHIFT_BAND), f0 * (1.0 + SHIFT_BAND)


def _shift(a, b, f0: float):
    """Relative shift of broadband ``b`` against ``a`` around ``f0``: (d, u)."""
    ta, tb = a.transfer, b.transfer
    s = curve_shift(ta.frequency, ta.h1, tb.h1, _band(f0), tb.frequency)
    return s.shift, s.uncertainty


def convergence(a: dict) -> pd.DataFrame:
    """Each named peak at dt against the same scene at dt/2 (differential shift of the curves)."""
    rows = []
    bb, peaks = a["broadband"], a["peaks"]
    for (role, tag, engine), (o, b) in bb.items():
        if role != "broadband" or ("broadband-dt/2", tag, engine) not in bb:
            continue
        _, half = bb[("broadband-dt/2", tag, engine)]
        for _, r in peaks[(peaks.role == role) & (peaks.tag == tag) & (peaks.engine == engine)].iterrows():
            if not math.isfinite(r.frequency_Hz):
                continue
            try:
                d, u = _shift(half, b, r.frequency_Hz)  # how far the dt curve sits from the dt/2 curve
            except ValueError as exc:
                rows.append({"tag": tag, "engine": engine, "mode": r["mode"], "verdict": "not measured",
                             "note": str(exc)})
                continue
            rows.append({"tag": tag, "engine": engine, "mode": r["mode"], "frequency_Hz": r.frequency_Hz,
                         "dt_vs_dt2": d, "sd": u, "tolerance": TIMESTEP_PEAK.rel,
                         "verdict": check_verdict(d, u, TIMESTEP_PEAK.rel)})
    return pd.DataFrame(rows)


def engine_agreement(a: dict, packer: str, conv: pd.DataFrame) -> pd.DataFrame:
    """Each engine's named peaks against the packer's, same packing (differential shift); agreement
    counts only where both are converged."""
    rows = []
    bb, peaks = a["broadband"], a["peaks"]
    done = {(r.tag, r.engine, r["mode"]): r.verdict for _, r in conv.iterrows()} if not conv.empty else {}
    for (role, tag, engine), (o, b) in bb.items():
        if role != "broadband" or engine == packer or ("broadband", tag, packer) not in bb:
            continue
        _, ref = bb[("broadband", tag, packer)]
        sel = peaks[(peaks.role == role) & (peaks.tag == tag) & (peaks.engine == packer)]
        for _, r in sel.iterrows():
            if not math.isfinite(r.frequency_Hz):
                continue
            d, u = _shift(ref, b, r.frequency_Hz)
            close = "agree" if abs(d) <= RESONANCE_ENGINES.rel else "disagree"
            checks = {done.get((tag, e, r["mode"])) for e in (engine, packer)}
            verdict = (close if checks == {"converged"} else f"{close}, convergence not checked (no dt/2 run)"
                       if None in checks else f"{close}, not converged")
            rows.append({"tag": tag, "engine": engine, "against": packer, "mode": r["mode"],
                         f"{packer}_Hz": r.frequency_Hz, "relative_difference": d, "sd": u,
                         "tolerance": RESONANCE_ENGINES.rel, "verdict": verdict})
    return pd.DataFrame(rows)


def broadband_vs_stepped(a: dict, sp: pd.DataFrame, first: str) -> pd.DataFrame:
    """The broadband peak against the stepped sine's around it, per engine and mode."""
    rows, peaks = [], a["peaks"]
    if sp.empty:
        return pd.DataFrame()
    for _, s in sp[sp.kind.isin(["stepped", "continuous", "stepped-linear"])].iterrows():
        # a linear window (stepped-linear:k) against the broadband run at the same multiple k of the chirp
        mode, role = ("3 lambda/4", f"linearity:{s.param}") if s.kind == "stepped-linear" else (s.param, "broadband")
        label = f"stepped x{s.param}" if s.kind == "stepped-linear" else s.kind
        if s.get("status") != "ok":
            rows.append({"engine": s.engine, "mode": mode, "stepped": label, "verdict": "not measured",
                         "note": f"stepped-sine peak fit: {s.get('status')} {s.get('note', '')}".strip()})
            continue
        b = peaks[(peaks.role == role) & (peaks.tag == first) & (peaks.engine == s.engine) & (peaks["mode"] == mode)]
        if b.empty or not math.isfinite(b.frequency_Hz.iloc[0]) or not math.isfinite(s.frequency_Hz):
            continue
        fb, ub = b.frequency_Hz.iloc[0], b.frequency_sd_Hz.iloc[0]
        d = (fb - s.frequency_Hz) / s.frequency_Hz
        u = math.hypot(ub, s.frequency_sd_Hz) / s.frequency_Hz
        rows.append({"engine": s.engine, "mode": mode, "stepped": label, "stepped_Hz": s.frequency_Hz,
                     "stepped_sd_Hz": s.frequency_sd_Hz, "broadband_Hz": fb, "broadband_sd_Hz": ub,
                     "relative_difference": d, "sd": u, "tolerance": BROADBAND_STEPPED.rel,
                     "verdict": _verdict(d, u, BROADBAND_STEPPED.rel)})
    return pd.DataFrame(rows)


def broadband_vs_ringup(a: dict, ru: pd.DataFrame, first: str, factor: float | None) -> pd.DataFrame:
    """The broadband peak against the ring-up stepped sine's complex single-mode fit, per engine and mode, with
    the target (BROADBAND_STEPPED) and the stepped f0's change between the last ``check_periods`` and the full
    analysed window (target STEPPED_WINDOW). A stepped drive at ``factor`` x the chirp is compared with the
    linearity run at that multiple where the study ran one (same drive), else with the chirp's own run."""
    rows, peaks = [], a["peaks"]
    if ru.empty:
        return pd.DataFrame()
    for _, s in ru.iterrows():
        role = f"linearity:{factor:g}" if factor is not None and factor != 1.0 else "broadband"
        if not (peaks.role == role).any():
            role = "broadband"
        label = f"ring-up x{factor:g} ({s.get('periods', math.nan):.0f} periods) vs {role}"
        base = {"engine": s.engine, "mode": s["mode"], "stepped": label, "tolerance": BROADBAND_STEPPED.rel,
                "window_change": s.get("window_change", math.nan), "window_tolerance": STEPPED_WINDOW.rel}
        if s.get("status") != "ok":
            rows.append({**base, "verdict": "not measured",
                         "note": f"ring-up fit: {s.get('status')} {s.get('note', '')}".strip()})
            continue
        b = peaks[(peaks.role == role) & (peaks.tag == first) & (peaks.engine == s.engine) & (peaks["mode"] == s["mode"])]
        if b.empty or not math.isfinite(b.frequency_Hz.iloc[0]):
            rows.append({**base, "verdict": "not measured", "note": f"no {s['mode']} peak in the {role} run"})
            continue
        fb, ub = b.frequency_Hz.iloc[0], b.frequency_sd_Hz.iloc[0]
        d = (fb - s.frequency_Hz) / s.frequency_Hz
        u = math.hypot(ub, s.frequency_sd_Hz) / s.frequency_Hz
        wc = s.get("window_change", math.nan)
        v = _verdict(d, u, BROADBAND_STEPPED.rel)
        note = ""
        if not (math.isfinite(wc) and abs(wc) <= STEPPED_WINDOW.rel):
            note = (f"the stepped f0 moves {wc:+.2%} between {s.get('check_periods', math.nan):.0f} and "
                    f"{s.get('periods', math.nan):.0f} analysed periods (target {STEPPED_WINDOW.rel:.1%})")
        rows.append({**base, "stepped_Hz": s.frequency_Hz, "stepped_sd_Hz": s.frequency_sd_Hz, "broadband_Hz": fb,
                     "broadband_sd_Hz": ub, "relative_difference": d, "sd": u, "verdict": v, "note": note})
    return pd.DataFrame(rows)


def _ringup_note(r) -> str:
    """How the ring-up stepped sine was run, in words (the report's note under its table)."""
    if r is None:
        return ""
    return (f"<p>Ring-up stepped sine (issue 20 item 4): {r.points} points over f0 (1 +- {r.band:g} / Q), each its own "
            f"run from the relaxed packing at {r.factor:g} x the chirp's displacement amplitude there; {r.rise} periods "
            f"of linearly ramped onset (Motion.envelope), then {r.discard:g} ring-up times Q / (pi f) "
            f"discarded and max({r.min_analysed}, {r.analysed:g} Q / pi) periods analysed (Q: the larger of the packer's "
            f"broadband fit and the normal-mode prediction); f0 from the complex single-mode fit through the points "
            f"(A / (f0^2 - f^2 + i f f0 / Q) + a {r.background} background). Targets: {BROADBAND_STEPPED.rel:.1%} against broadband, "
            f"{STEPPED_WINDOW.rel:.1%} between the last {r.check_periods} and all analysed periods.</p>")


def _verdict(d: float, u: float, tol: float, z: float = 1.96) -> str:
    """"agree" within ``tol``; "disagree" when even the 95 % interval's near end is outside; else "inconclusive"."""
    if abs(d) <= tol:
        return "agree"
    return "disagree" if abs(d) - z * u > tol else "inconclusive"


def linearity(a: dict, probed) -> pd.DataFrame:
    """f(3 lambda/4) against the chirp's drive strain at the peak; the threshold per engine and variant of the
    protocol (the plan's own, ``""``, and each of ``plan.variants``), with the chirp's own peak and Q."""
    peaks, rows = a["peaks"], []
    first = probed.plan.tags[0]
    for engine, var in [(e, v) for e in sorted(set(peaks.engine)) for v in ("", *probed.plan.variants)]:
        prefix = re.escape(f"{var}+") if var else ""
        g = peaks[(peaks.engine == engine) & (peaks["mode"] == "3 lambda/4") & (peaks.tag == first)
                  & peaks.role.str.match(rf"^{prefix}(broadband|linearity)(:|$)") & np.isfinite(peaks.frequency_Hz)]
        if len(g) < 2:
            continue
        own = g[g.role == f"{var}+broadband".lstrip("+")]
        drive = [_local_strain(a, r, probed) / r.height for _, r in g.iterrows()]
        t = linearity_threshold(drive, g.frequency_Hz, g.frequency_sd_Hz, LINEARITY_FREQUENCY.rel)
        rows.append({"engine": engine, "variant": var or _own_variant(probed),
                     "f_3l4_Hz": float(own.frequency_Hz.iloc[0]) if len(own) else math.nan,
                     "Q_3l4": float(own.Q.iloc[0]) if len(own) else math.nan,
                     "drive_strains": ", ".join(f"{x:.3g}" for x in t.drive),
                     "departures": ", ".join(f"{x:+.2%}" for x in t.departures),
                     "threshold": t.threshold if t.threshold is not None else math.nan,
                     "bracket": f"{t.bracket[0]:.3g} .. {t.bracket[1]:.3g}", "criterion": t.criterion,
                     "paper_linear_at": 4.13e-6})
    return pd.DataFrame(rows)


def _own_variant(probed) -> str:
    """How the plan's own runs were probed, in a word or two (the linearity table's variant column)."""
    return "conditioned" if probed.plan.protocol.condition is not None else "as loaded"


def softening_table(sp: pd.DataFrame) -> pd.DataFrame:
    """Peak frequency of the stepped sines around 3 lambda/4 per drive strain, and the threshold."""
    from ..metrics.resonance import softening

    rows = []
    if sp.empty:
        return pd.DataFrame()
    soft = sp[(sp.kind == "softening") & np.isfinite(sp.frequency_Hz)]
    for engine, g in soft.groupby("engine"):
        g = g.sort_values("drive_strain")
        row = {"engine": engine, "drive_strains": ", ".join(f"{x:.3g}" for x in g.drive_strain),
               "frequencies_Hz": ", ".join(f"{x:.0f}" for x in g.frequency_Hz)}
        if len(g) >= 2:
            s = softening(g.drive_strain, g.frequency_Hz)
            t = linearity_threshold(g.drive_strain, g.frequency_Hz, g.frequency_sd_Hz.fillna(0.0),
                                    LINEARITY_FREQUENCY.rel)
            row.update(shift=s.shift, slope_per_decade=s.slope,
                       threshold=t.threshold if t.threshold is not None else math.nan,
                       bracket=f"{t.bracket[0]:.3g} .. {t.bracket[1]:.3g}", paper_linear_at=4.13e-6)
        rows.append(row)
    return pd.DataFrame(rows)


# ============================================================================ against the normal modes
def _predictions(probed) -> dict:
    return getattr(probed, "normal_modes", None) or {}


def _peak_note(peaks: pd.DataFrame, tag: str, engine: str, mode: str) -> str:
    r = peaks[(peaks.role == "broadband") & (peaks.tag == tag) & (peaks.engine == engine) & (peaks["mode"] == mode)]
    return str(r.note.iloc[0]) if not r.empty else ""


def _why_off(f: float, nm: dict, mode: str, conv: str, note: str) -> str:
    """Why an engine's peak is more than the target off the computed modes, if the numbers give a reason ('' if none)."""
    free, slip, m = nm["free"][mode], nm["slip"].get(mode, math.nan), nm["mac"].get(mode, math.nan)
    reasons = []
    if conv == "not converged":
        reasons.append("the engine's peak is not converged in dt")
    if "harmonic" in note:
        reasons.append("the engine's peak sits at a multiple of a stronger one (a harmonic?)")
    if math.isfinite(slip) and min(slip, free) * (1 - NORMAL_MODE_TARGET) <= f <= max(slip, free):
        reasons.append(f"between the slip bound (every k_t x {SLIP_FACTOR:g}: {slip / 1e3:.4g} kHz) and the sticking "
                       "network: contacts at the Coulomb limit")
    if m < MAC_NAMED:
        reasons.append(f"the computed mode matches the column's shape only weakly (MAC {m:.2f}): a scattered family")
    return "; ".join(reasons)


def normal_mode_table(a: dict, probed, conv: pd.DataFrame) -> pd.DataFrame:
    """Per stress, mode and engine: the computed mode (servo free and fixed, the slip bound, and the peak of the
    damped prediction with the servo's dashpot, ``predicted_h1``) against the engine's shape-named broadband peak
    at dt, the difference against :data:`NORMAL_MODE_TARGET` and the verdict: "agree" within it of the free mode
    or of the damped prediction (the probe's own boundary; the note says which), "inconclusive" with the reason
    the numbers give, "disagree" with none, "not measured" where the engine named no peak or the eigen-solve
    refused the packing (its error as the note)."""
    peaks, rows = a["peaks"], []
    done = {(r.tag, r.engine, r["mode"]): r.verdict for _, r in conv.iterrows()} if not conv.empty else {}
    engines = sorted(set(peaks.engine)) if not peaks.empty else []
    for tag, nm in sorted(_predictions(probed).items(), key=lambda x: _stress(probed, x[0])):
        if nm.get("error"):
            rows.append({"tag": tag, "mode": "", "engine": "", "verdict": "not measured",
                         "note": f"normal modes not computed ({nm['kind']}): {nm['error']}"})
            continue
        for mode in MODES:
            free, fixed, slip = (nm[k].get(mode, math.nan) for k in ("free", "fixed", "slip"))
            damped = nm["q"].get(mode, {}).get("dashpot_peak_Hz", math.nan)
            base = {"tag": tag, "mode": mode, "computed_free_Hz": free, "computed_fixed_Hz": fixed,
                    "slip_bound_Hz": slip, "predicted_peak_Hz": damped, "MAC_computed": nm["mac"].get(mode, math.nan)}
            if not math.isfinite(free):
                rows.append({**base, "verdict": "not measured",
                             "note": nm.get("reduced") or "no computed mode's shape matches it (MAC >= 0.5)"})
                continue
            for e in engines:
                r = peaks[(peaks.role == "broadband") & (peaks.tag == tag) & (peaks.engine == e)
                          & (peaks["mode"] == mode)]
                f = float(r.frequency_Hz.iloc[0]) if not r.empty else math.nan
                sd = float(r.frequency_sd_Hz.iloc[0]) if not r.empty else math.nan
                row = {**base, "engine": e, "measured_Hz": f, "measured_sd_Hz": sd, "tolerance": NORMAL_MODE_TARGET}
                if not math.isfinite(f):
                    rows.append({**row, "verdict": "not measured", "note": "the engine named no peak so by its shape"})
                    continue
                d, dd = f / free - 1.0, f / damped - 1.0
                if abs(d) <= NORMAL_MODE_TARGET:
                    v, note = "agree", ""
                elif abs(dd) <= NORMAL_MODE_TARGET:
                    undamped = nm["q"][mode]["contact_peak_Hz"]
                    why = ("the strongest member of the split family in the probe's response, there without the "
                           "dashpot too" if abs(undamped / damped - 1) <= NORMAL_MODE_TARGET else
                           "the servo's dashpot moves the response there")
                    v, note = "agree", (f"against the damped prediction (modal superposition, servo dashpot), peaking "
                                        f"at {damped / 1e3:.4g} kHz ({dd:+.1%}): {why}; the free mode of largest "
                                        f"effective mass is {d:+.1%} off")
                else:
                    note = _why_off(f, nm, mode, done.get((tag, e, mode), ""), _peak_note(peaks, tag, e, mode))
                    v = "inconclusive" if note else "disagree"
                    note = note or (f"no reason in the numbers (damped prediction {damped / 1e3:.4g} kHz, {dd:+.1%}; "
                                    "not within the slip bound)")
                rows.append({**row, "relative_difference": d, "sd": sd / free, "vs_damped": dd, "verdict": v,
                             "note": note})
    return pd.DataFrame(rows)


def normal_mode_cost(a: dict, probed) -> pd.DataFrame:
    """Per stress: the eigen-solve's seconds (servo free with assembly, fixed, slip bound, predicted H1) beside
    one broadband run's wall time per engine (the issue: the solve must cost less than one broadband run)."""
    runs, rows = a["runs"], []
    for tag, nm in sorted(_predictions(probed).items(), key=lambda x: _stress(probed, x[0])):
        if nm.get("error"):
            continue
        s = nm["seconds"]
        row = {"tag": tag, "dof": nm["dof"], "bearing": nm["bearing"], "rattlers": nm["rattlers"],
               "f_max_Hz": nm.get("f_max", math.nan), "reduced": "yes" if nm.get("reduced") else "no",
               "free_s": s["free"], "fixed_s": s["fixed"], "slip_s": s["slip"], "h1_s": s["h1"],
               "h1_held_s": s.get("h1_held", math.nan),
               "eigen_total_s": sum(s.values())}
        bb = runs[(runs.role == "broadband") & (runs.tag == tag) & (runs.status == "ok")] if not runs.empty else runs
        for _, r in bb.iterrows():
            row[f"broadband_{r.engine}_s"] = r.wall_time_s
        rows.append(row)
    return pd.DataFrame(rows)


def q_table(a: dict, probed) -> pd.DataFrame:
    """Per stress and mode: the Q the damped network predicts (servo dashpot and contact damping: what the probe
    sees; contact damping alone: the material's) beside each engine's broadband fit's Q."""
    peaks, rows = a["peaks"], []
    for tag, nm in sorted(_predictions(probed).items(), key=lambda x: _stress(probed, x[0])):
        if nm.get("error"):
            continue
        for mode, q in nm["q"].items():
            row = {"tag": tag, "mode": mode, "predicted_peak_Hz": q["dashpot_peak_Hz"],
                   "Q_dashpot_and_contact": q["dashpot"],
                   "Q_contact_only": q["contact"], "Q_wall_dashpot_and_contact": q.get("dashpot_wall", math.nan),
                   "Q_wall_contact_only": q.get("contact_wall", math.nan)}
            for _, r in peaks[(peaks.role == "broadband") & (peaks.tag == tag) & (peaks["mode"] == mode)].iterrows():
                row[f"Q_{r.engine}"] = r.Q
            rows.append(row)
    return pd.DataFrame(rows)


def write_resonance_report(probed, engines: list[str], out: Path) -> Path:
    """Analyse the study's outcomes and write report.html, results.json and results.csv into ``out``."""
    from . import resonance_plots as plots

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    packer, first = probed.packer, probed.plan.tags[0]
    a = probed.measured or analyse(probed, packer)
    conv = convergence(a)
    sp = stepped_peaks(a)
    ringup = probed.plan.ringup
    ru = ringup_peaks(a, ringup.background) if ringup is not None else pd.DataFrame()
    bvs = broadband_vs_stepped(a, sp, first)
    bvr = broadband_vs_ringup(a, ru, first, ringup.factor if ringup is not None else None)
    tables = {"ringup_peaks": ru, "runs": a["runs"], "peaks": a["peaks"], "timestep_convergence": conv,
              "engine_agreement": engine_agreement(a, packer, conv), "stepped_peaks": sp,
              "broadband_vs_stepped": pd.concat([x for x in (bvs, bvr) if not x.empty], ignore_index=True)
              if not (bvs.empty and bvr.empty) else pd.DataFrame(), "scaling": scaling(a, probed),
              "linearity": linearity(a, probed), "cone": a.get("cone", pd.DataFrame()), "softening": softening_table(sp),
              "prediction": prediction(a, probed),
              "paired_peaks": paired_peaks(a, probed.stresses), "paired_control": paired_control(a, probed.stresses),
              "paired_scaling": paired_scaling(a, probed.stresses), "paired_ramps": paired_ramps(probed),
              "paired_softening": paired_softening(a, probed),
              "mode": mode_table(a), "cost": cost_table(a, probed), "problems": pd.DataFrame(a["errors"]),
              "candidates": a["candidates"], "shape_vs_comb": shape_vs_comb(a["broadband"]),
              "harmonics": harmonics(a["broadband"]), "normal_modes": normal_mode_table(a, probed, conv),
              "normal_mode_cost": normal_mode_cost(a, probed), "q": q_table(a, probed),
              "ringdown": a.get("ringdown", pd.DataFrame()),
              "tolerances": pd.DataFrame([{"name": t.name, "bound": t.rel, "applies to": t.applies, "why": t.why}
                                          for t in RESONANCE if t is not MODE_FIT] + _own_bounds())}
    tables["moduli_exponent"] = moduli_exponent(tables["prediction"])
    tables["paired_collapse"] = paired_collapse(tables["paired_softening"])
    ratio = broadband_ratio(probed)
    figs = plots.figures(a, probed, tables, first)
    sections = [s for s in (packing_section(probed, out),) if s] + _sections(tables, figs, ratio, probed, packer)
    first_rows = first_screen_rows(tables)
    intro = summary.first_screen(first_rows, headline(tables, probed) + _intro(tables, ratio, probed))
    (out / "report.html").write_text(html.page("demxval: resonance spectroscopy", sections, intro))
    payload = {"machine": machine_info(), "broadband_ratio": ratio, summary.KEY: first_rows.to_dict("records"),
               **{k: v.drop(columns=[c for c in ("response",) if c in v]).to_dict("records") for k, v in tables.items()}}
    write_results(out / "results.json", payload)
    _long(tables).to_csv(out / "results.csv", index=False, float_format="%.17g")
    return out / "report.html"


#: the file the picture of the probed packings is also written to (beside report.html, which inlines it)
PACKING_PNG = "fig1-packing.png"


def packing_section(probed, out: Path) -> html.Section | None:
    """The paper's Fig. 1 for the probed packings (:func:`resonance_plots.packing_picture`), folded, its PNG
    written to ``out`` / :data:`PACKING_PNG`; None if the study kept no view of its packings."""
    from . import resonance_plots as plots

    views = getattr(probed, "views", None) or {}
    if not views:
        return None
    fig = plots.packing_picture(views, dict(probed.stresses))
    (Path(out) / PACKING_PNG).write_bytes(fig.data)
    v = views[min(views, key=lambda t: probed.stresses.get(t, 0.0))]
    (lo1, hi1), (lo2, hi2) = v.pair
    note = (f"<p>Side view (x across, y the column axis) of the packing every engine probed at each stress: each bead "
            f"a circle of its radius, the far ones drawn first, coloured by radius; the walls in blue, by role; the "
            f"{len(v.shape_edges) - 1} shape layers' edges dashed; the paper's layer pair shaded (here "
            f"{lo1 * 1e3:.2f}-{hi1 * 1e3:.2f} mm and {lo2 * 1e3:.2f}-{hi2 * 1e3:.2f} mm at the lowest stress). "
            f"Also written to {html.esc(PACKING_PNG)}.</p>")
    return html.Section("Fig. 1: the probed packing", html.figure(fig) + note, folded=True)


def judged(r: dict) -> Verdict:
    """A table row's verdict word as the shared :class:`~demxval.metrics.verdict.Verdict` (its kind from the
    one vocabulary, :data:`demxval.metrics.verdict.WORDS`: "converged", "contains Hertz" pass, "not
    converged", "misses Hertz", "disagree" fail, the rest not judged), with the reason in words."""
    return verdict(str(r.get("verdict", "")), _reason(r))


def _reason(r: dict) -> str:
    v = str(r.get("verdict", ""))
    if v == "not converged":
        return "not converged in dt: the peak moves from dt to dt/2 by more than the tolerance"
    if v == "misses Hertz":
        return (f"the exponent's 95 % interval [{r.get('ci_low', math.nan):.3f}, {r.get('ci_high', math.nan):.3f}] "
                f"does not hold {r.get('hertz', math.nan):.4g} ({r.get('way', '')})")
    if v.startswith("disagree"):
        return "engine disagreement on the same packing" if "against" in r else "broadband and stepped sine disagree"
    return summary.reason_for(v, why=summary.text(r, "note"))


def first_screen_rows(t: dict) -> pd.DataFrame:
    """The first screen's rows (:mod:`demxval.reports.summary`): peaks at dt against dt/2, engines on the
    same packing, broadband against stepped sine, the sigma exponents, and the runs that did not end ok."""
    word = lambda r: judged(r).word  # noqa: E731
    why = lambda r: judged(r).reason  # noqa: E731
    tag = lambda r: f"{r.get('tag', '')} {r.get('mode', '')}".strip()  # noqa: E731
    parts = []
    if not t["timestep_convergence"].empty:
        parts.append(summary.from_table(t["timestep_convergence"], tag, "peak at dt vs dt/2", "dt_vs_dt2", "tolerance",
                                        verdict=word, reason=why))
    if not t["engine_agreement"].empty:
        parts.append(summary.from_table(t["engine_agreement"], tag, lambda r: f"peak vs {r['against']}",
                                        "relative_difference", "tolerance", verdict=word, reason=why))
    if not t["broadband_vs_stepped"].empty:
        parts.append(summary.from_table(t["broadband_vs_stepped"], lambda r: f"{r['mode']} ({r['stepped']})",
                                        "broadband vs stepped", "relative_difference", "tolerance",
                                        verdict=word, reason=why))
    nm = t.get("normal_modes", pd.DataFrame())
    if not nm.empty:
        parts.append(summary.from_table(nm, tag, "peak vs normal mode", "relative_difference", "tolerance",
                                        verdict="verdict",
                                        reason=lambda r: summary.text(r, "note") or judged(r).reason))
    if not t["scaling"].empty:
        parts.append(summary.from_table(t["scaling"], "way", lambda r: f"{r['quantity']} exponent",
                                        lambda r: r.get("exponent", math.nan) - r.get("hertz", math.nan),
                                        verdict=word, reason=why))
    ps = t.get("paired_scaling", pd.DataFrame())
    if not ps.empty:
        parts.append(summary.from_table(ps, lambda r: f"{r['engine']} {r['way']}", lambda r: f"{r['quantity']} exponent",
                                        lambda r: r.get("exponent", math.nan) - r.get("hertz", math.nan),
                                        verdict=word, reason=why))
    if not t["shape_vs_comb"].empty:
        parts.append(summary.from_table(t["shape_vs_comb"], lambda r: f"{r['tag']} {r['frequency_Hz'] / 1e3:.3g} kHz",
                                        "shape vs comb", verdict="verdict",
                                        reason=lambda r: f"shape vs comb: the 1 : 3 : 5 comb names it {r['comb']}, "
                                                         f"its shape says {r['shape']}"))
    parts.append(summary.from_runs(t["runs"]))
    return summary.rows_frame(parts)


# ============================================================================ numbers as read
def with_uncertainty(value: float, sd: float, factor: float = 1.0) -> str:
    """``value +- sd`` (both divided by ``factor``) to the digits the uncertainty allows: the uncertainty to
    two significant figures when it starts with 1 or 2, else one, the value to the same decimal place
    (``19539.2, 80.4`` -> ``19540 +- 80``; no uncertainty: 4 significant figures)."""
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        return ""
    v = value / factor
    if not isinstance(sd, (int, float)) or not math.isfinite(sd) or sd <= 0:
        return f"{v:.4g}"
    u = sd / factor
    exp = math.floor(math.log10(u))
    digits = 2 if f"{u:.1e}"[0] in "12" else 1
    place = exp - digits + 1  # the decimal place of the last shown digit
    big = math.floor(math.log10(max(abs(v), u)))
    if big < -3:  # a small relative number: one common power of ten, (-0.9 +- 0.9)e-5
        m = big + 1
        d = max(0, m - place)
        return f"({round(v / 10 ** m, d):.{d}f} +- {round(u / 10 ** m, d):.{d}f})e{m:d}"
    decimals = max(0, -place)
    return f"{round(v, -place):.{decimals}f} +- {round(u, -place):.{decimals}f}"


#: value column -> its 1 sigma column, shown as one "value +- sd" column
PAIRS = {"frequency_Hz": "frequency_sd_Hz", "filtered_Hz": "filtered_sd_Hz", "Q": "Q_sd", "measured_Hz": "measured_sd_Hz", "predicted_Hz": "predicted_sd_Hz",
         "stepped_Hz": "stepped_sd_Hz", "broadband_Hz": "broadband_sd_Hz", "relative_difference": "sd",
         "dt_vs_dt2": "sd", "predicted_lambda4_Hz": "predicted_sd_Hz", "back_Hz": "back_sd_Hz",
         "vs_first": "vs_first_sd", "returned": "returned_sd", "ringdown_Hz": "ringdown_sd_Hz",
         "Q_ringdown": "Q_ringdown_sd"}
#: shown to two decimals (criteria in [0, 1])
FIXED = ("MAC", "margin", "phi")
#: computed (no uncertainty of their own, judged at 2 %): four significant figures
FOUR = ("computed_free_Hz", "computed_fixed_Hz", "slip_bound_Hz", "predicted_peak_Hz", "computed_Hz", "r2")


def shown(df: pd.DataFrame) -> pd.DataFrame:
    """A table as read: frequencies in kHz, each value with its uncertainty to the digits it allows
    (:func:`with_uncertainty`), criteria to two decimals, other numbers to 3 significant figures."""
    if df.empty:
        return df
    out, drop = pd.DataFrame(index=df.index), set()
    for col in df.columns:
        if col in drop:
            continue
        sd = PAIRS.get(col)
        hz = col.endswith("_Hz")
        name = col[:-3] + " [kHz]" if hz else col
        factor = 1e3 if hz else 1.0
        if sd in df.columns:
            out[name] = [with_uncertainty(v, u, factor) for v, u in zip(df[col], df[sd])]
            drop.add(sd)
            out.pop(sd) if sd in out else None
        elif pd.api.types.is_float_dtype(df[col]):
            fixed = col in FIXED or col.startswith("MAC")
            fmt = ".2f" if fixed else ".4g" if col in FOUR else ".3g"
            out[name] = ["" if not math.isfinite(v) else f"{v / factor:{fmt}}" for v in df[col]]
        else:
            out[name] = df[col]
    return out


def _khz(v: float) -> str:
    """``v`` [Hz] in kHz to 4 digits, "-" where it is not a number (a mode above a reduced solve's f_max)."""
    return f"{v / 1e3:.4g}" if math.isfinite(v) else "-"


def headline(t: dict, probed) -> str:
    """The first screen's numbers: per stress and mode, each engine's shape-named peak (kHz, +- 1 sigma) and
    its MAC, from the broadband runs at dt; modes no engine named at a stress are left out."""
    p = t["peaks"]
    p = p[(p.role == "broadband") & np.isfinite(p.frequency_Hz)] if not p.empty else p
    nm = _predictions(probed)
    errors = "".join(f"<p><b>Normal modes of the {html.esc(tag)} packing not computed</b> ({html.esc(x['kind'])}): "
                     f"{html.esc(x['error'])}</p>" for tag, x in nm.items() if x.get("error"))
    errors += "".join(f"<p><b>Normal modes of the {html.esc(tag)} packing</b>: {html.esc(x['reduced'])}</p>"
                      for tag, x in nm.items() if x.get("reduced"))
    if p.empty:
        return "<p>No peak named by its shape (MAC >= {:g}) on any engine.</p>".format(MAC_NAMED) + errors
    engines = sorted(set(p.engine))
    rows = []
    for (tag, mode), g in sorted(p.groupby(["tag", "mode"]), key=lambda x: (_stress(probed, x[0][0]), MODES.index(x[0][1]))):
        row = {"packing": tag, "mode": mode}
        x = nm.get(tag, {})
        if nm:
            free, fixed = (x.get(k, {}).get(mode, math.nan) for k in ("free", "fixed"))
            damped = x.get("q", {}).get(mode, {}).get("dashpot_peak_Hz", math.nan)
            row["normal mode: servo free / fixed; damped H1 peak"] = (
                f"{_khz(free)} / {_khz(fixed)}; {_khz(damped)} kHz" if math.isfinite(free) else "")
        for e in engines:
            r = g[g.engine == e]
            d = r.frequency_Hz.iloc[0] / free - 1.0 if nm and not r.empty and math.isfinite(free) else math.nan
            row[e] = "" if r.empty else (f"{with_uncertainty(r.frequency_Hz.iloc[0], r.frequency_sd_Hz.iloc[0], 1e3)} kHz"
                                         f" (MAC {r.MAC.iloc[0]:.2f}" + (f", {d:+.1%}" if math.isfinite(d) else "") + ")")
        rows.append(row)
    note = (f"<p>Peaks named by their operating shape on the {probed.plan.protocol.shape_layers} shape layers "
            f"(MAC with the column's mode shape >= {MAC_NAMED:g}; rattlers left out), broadband at dt, +- 1 sigma of "
            "the fit." + (" Beside them the packing's normal modes computed from its linearised contact network "
                          "(no engine; metrics/network.py), the servo wall free and held (the bracket), the peak of "
                          "its predicted pair-strain H1 with the servo's dashpot and the contact damping, and each "
                          f"peak's difference from the free one (target {NORMAL_MODE_TARGET:.0%}; the verdicts, "
                          "against the free mode or the damped peak, are on the first screen's list)." if nm else "") + "</p>")
    return "<h3>Named peaks</h3>" + html.table(pd.DataFrame(rows), None) + note + errors


def _own_bounds() -> list[dict]:
    from ..metrics.modes import HARMONIC_WINDOW

    return [{"name": "MAC_NAMED", "bound": MAC_NAMED, "applies to": "naming a peak by its operating shape",
             "why": "the usual threshold of modal testing for one mode; the ideal shapes on equal layers are "
                    "orthogonal, so a shape at 0.9 with one leaves at most 0.1 to all the others"},
            {"name": "PREDICTION_WINDOW", "bound": PREDICTION_WINDOW, "applies to": "a named peak against its "
             "packing's moduli, (2n - 1) sqrt(M / rho) / (4 l_y)", "why": "M is a quasi-static modulus; the servo end "
             "and dispersion move peaks by a few per cent: a cross-check"},
            {"name": "NORMAL_MODE_TARGET", "bound": NORMAL_MODE_TARGET, "applies to": "an engine's shape-named "
             "peak against the packing's computed normal mode (servo free)", "why": "issue 19: the network is the "
             "tangent of the engines' own contact law on the same packing; what it leaves out (geometric term, the "
             "dashpot's shift) is under 1 %"},
            {"name": "HARMONIC_WINDOW", "bound": HARMONIC_WINDOW, "applies to": "a peak at m x a stronger one",
             "why": "bins are ~1 % of the peaks at ci size; fits scatter by ~0.5 %"}]


def _long(tables: dict) -> pd.DataFrame:
    p = tables["peaks"]
    if p.empty:
        return pd.DataFrame(columns=["role", "tag", "engine", "mode", "metric", "value"])
    return p.melt(id_vars=["role", "tag", "engine", "mode"], value_vars=["frequency_Hz", "frequency_sd_Hz", "Q"],
                  var_name="metric")


def _intro(tables: dict, ratio: dict, probed) -> str:
    plan = probed.plan
    bb = plan.broadband
    drive = (f"{bb.velocity_amplitude:g} m/s wall-velocity amplitude" if bb.velocity_amplitude else
             f"{bb.amplitude or bb.drive_strain:g} {'m' if bb.amplitude else '(drive strain)'}")
    r = (f" One broadband probe takes {ratio['probe_steps']} steps (chirp and ring-down; {ratio['run_steps']} with "
         f"its equilibration): {ratio['ratio_probe']:.0f}x ({ratio['ratio_run']:.0f}x) fewer than the paper's full "
         f"stepped sweep ({ratio['paper_sweep_steps']:.3g} steps: 341 frequencies x 100 periods at dt = 8e-8 s)."
         if ratio else "")
    return (f"<p>Size <b>{html.esc(plan.size)}</b>, stresses {html.esc(', '.join(plan.tags))}: each packing made once by "
            f"the shared packer and loaded by every engine; the top wall driven by a linear chirp "
            f"{bb.start / 1e3:g} to {bb.stop / 1e3:g} kHz in {bb.duration * 1e3:g} ms at {html.esc(drive)}, then "
            f"{bb.ringdown * 1e3:g} ms of ring-down, the bottom wall under the servo at the packing's stress; the paper's "
            f"layer pair at 0.2 and 0.4 l_y (+-0.2 mm) gives H1 and its peaks, {plan.protocol.shape_layers} equal layers "
            f"wall to wall (rattlers left out) give each peak's operating shape and its name.{html.esc(r)} Agreement between engines counts only where both "
            "peaks are converged in dt.</p>")


#: what each exponent is tested against, and why (issue 20 item 3)
PAIRED_NOTE = ("<p>Each paired path is one probe scene: the packing made at the first stress is loaded once and "
               "taken through every stress by a ramped re-servo (the servo's speed limit keeps the stress wave it can "
               "launch, rho c v_max, to a few per cent of the target; the gain v_max / sigma), the same equilibration "
               "at every stress, then the study's chirp and ring-down; each stress's peaks come from its own window "
               "of the one record. Exponents of f(3 lambda/4) against sigma: per packing over its stresses up the path "
               "(the return left out), and pooled over packings with one prefactor per packing (the slope is not "
               "moved by packing-to-packing scatter). The paired exponent is tested against Hertz at fixed fabric, "
               "1/6: the packing keeps its contacts, so a larger exponent measures contacts recruited (or "
               "tangential stiffness built) on loading. The independent packings' exponent (Fig. 3's table) mixes "
               "that with packing-to-packing scatter; the moduli exponent (M against sigma over the independent "
               "packings) is tested against 1/3, and departs from it with contact recruitment (Makse et al. 2004, "
               "Agnolin and Roux 2007: DEM moduli rise faster than sigma^(1/3) at low stress), so neither way is "
               "forced to Hertz: the table says what each way measured. The return: the peak at the first stress "
               "again, after the path, against the peak there at the start.</p>")


#: how the ring-down table is read (issue 19 item 3)
RINGDOWN_NOTE = ("<p>Q: the |H1| peak's fit (its half-power width on the record's DFT grid); Q_ringdown: a least-"
                 "squares fit of damped sinusoids to the pair's local strain over the ring-down (the drive wall held "
                 "after the chirp; components started at the shape-named peaks and the strongest other |H1| peaks; "
                 "Q = pi f tau; metrics/ringdown.py): no window or bin width enters it. bin: the |H1| record's "
                 "frequency step, 1 / (chirp + ring-down); f_over_3Q: f / (3 Q_ringdown), issue 19's widest bin for "
                 "an |H1| Q to be resolved (bins_resolve). Q_predicted_*: the eigen-solve's damped prediction for that "
                 "packing (with the servo's dashpot and the contact damping; the contact damping alone), on the runs "
                 "that load the packing it was computed for. servo 'held': the fixed-servo probe (the servo wall "
                 "held where the equilibration left it during chirp and ring-down: a fixed-fixed column, named by its "
                 "shapes sin(n pi x / L), beside the computed mode and the damped Q with both walls held). The "
                 "ring-down's errors assume white residuals and are a lower bound.</p>")


PAIRED_SOFTENING_NOTE = (
    "<p>The paper's Fig. 3 on one packing per path: at each stress up the path, after its own chirp, chirps at "
    "growing multiples of its amplitude (the sweep follows the smaller ones, and the next stress follows the largest: "
    "the paper swept every amplitude from the same packing). Each point is the shape-named 3 lambda/4 peak against "
    "its local strain (|H1| at the peak times the drive strain); the rescaled axes are Hertz's, f / (sigma/Y)^(1/6) "
    "and eps_local / (sigma/Y)^(2/3) with Y the particles' Young's modulus. spread_raw / spread_scaled: the rms "
    "relative frequency residual about one straight line in log strain through every stress's points, before and "
    "after rescaling (the curves collapse where spread_scaled falls to the fits' own scatter).</p>")


def _sections(tables: dict, figs: dict, ratio: dict, probed, packer: str) -> list:
    """The folded sections below the first screen; a section with nothing in it is left out."""
    def t(df, verdict="verdict"):
        return html.table(shown(df), verdict if verdict in df else None) if not df.empty else ""

    parts = [("Fig. 2: response against frequency", figs.get("fig2", ""), "<p>Broadband |H1| (lines) and stepped-sine "
              "points (markers, +-1 sigma) of the first stress's packing, per engine.</p>"),
             ("Mode shapes (operating shapes at the named peaks)", figs.get("shapes", ""),
              "<p>Each engine's operating shape (the shape layers' displacement against the drive at the peak, "
              "turned by the complex factor that fits it best) over the ideal column (driven wall: node; servo "
              "wall: free).</p>"),
             ("Peaks named by their shape (broadband)", t(tables["peaks"], None), ""),
             ("Every peak: its shape's MAC with each mode, and the comb's name", t(tables["candidates"], None), ""),
             ("Shape against comb", t(tables["shape_vs_comb"]), ""),
             ("Harmonics (a peak at m x a stronger one)", t(tables["harmonics"], None),
              "<p>drive_exponent: log(h'/h) / log(k) of the peak's |H1| height at k x the chirp's amplitude: ~0 for "
              "a linear mode, ~1 for a harmonic.</p>"),
             ("Timestep convergence (dt against dt/2)", t(tables["timestep_convergence"]), ""),
             (f"Engines on the same packing (against {packer})", t(tables["engine_agreement"]), ""),
             ("Broadband against stepped sine", t(tables["broadband_vs_stepped"]) + t(tables["stepped_peaks"], None)
              + t(tables["ringup_peaks"], None), _ringup_note(probed.plan.ringup)),
             ("Fig. 3: sigma scaling and collapse", figs.get("fig3", "") + t(tables["scaling"]), ""),
             ("The paired stress path (one packing through every stress, and back)",
              t(tables["paired_scaling"]) + t(tables["paired_control"], None) + t(tables["paired_peaks"], None)
              + t(tables["paired_ramps"], None) + t(tables["moduli_exponent"]), PAIRED_NOTE),
             ("Fig. 3 on one packing: softening along the paired path", figs.get("paired_softening", "")
              + t(tables["paired_collapse"], None) + t(tables["paired_softening"], None), PAIRED_SOFTENING_NOTE),
             ("Named peaks against the packing's normal modes (computed, no engine)",
              t(tables["normal_modes"]) + t(tables["normal_mode_cost"], None),
              f"<p>computed: the linearised Hertz-Mindlin network of the packing file (sticking contacts; rattlers out), "
              f"servo wall free and held; slip bound: every k_t x {SLIP_FACTOR:g}. Target {NORMAL_MODE_TARGET:.0%} "
              "where the engine's peak is linear; outside it the verdict is 'inconclusive' with the reason the numbers "
              "give, 'disagree' where they give none. Cost: the eigen-solve's seconds (when first computed; kept as a "
              "derived value after) beside one broadband run's wall time.</p>"),
             ("Q: the damped network's prediction against the broadband fits", t(tables["q"], None),
              "<p>Q_dashpot_and_contact: the half-power width of the predicted pair-strain H1 (modal superposition "
              "with the contact damping and the servo's dashpot c_w = A / g) near each computed mode; Q_contact_only: "
              "the same without the dashpot (the material's loss alone); Q_wall_*: the same read from the servo wall's "
              "displacement (a global field: every quarter-wave mode has an antinode there); Q_engine: each engine's broadband fit. "
              "NaN: the half-power level is not crossed on both sides within +-20 % (an overlapping neighbour).</p>"),
             ("Q from the free decay against Q from |H1|", t(tables["ringdown"], None), RINGDOWN_NOTE),
             ("Named peaks against the packing's P-wave modulus", t(tables["prediction"]), ""),
             ("Fig. 4: mode profile (stepped sine, shape layers)", figs.get("fig4", "") + t(tables["mode"], None), ""),
             ("Linearity and softening", figs.get("softening", "") + t(tables["linearity"], None)
              + t(tables["softening"], None), ""),
             ("Contacts near the Coulomb cone", t(tables["cone"], None) if not tables["cone"].empty else
              "<p>No probe wrote its contact table (only conditioned probes do: before and after).</p>", ""),
             ("Cost", t(tables["cost"], None) + (t(pd.DataFrame([ratio]), None) if ratio else ""), ""),
             ("Runs", t(tables["runs"], "status"), ""),
             ("Problems", t(tables["problems"], None), ""),
             ("Tolerances", t(tables["tolerances"], None), "")]
    return [html.Section(title, body + note, folded=True) for title, body, note in parts if body]
