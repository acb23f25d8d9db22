"""The resonance report: the seed paper's Fig. 2-4 per engine, peaks, convergence, agreement, scaling.

Every number comes from the runs of :mod:`demxval.studies.resonance` (their roles say what each
is); the analysis is :mod:`demxval.metrics.probe` and the functions it calls. Agreement between
engines on the same packing counts only where each engine's peak is converged in dt.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd

from ..metrics.convergence import check_verdict
from ..metrics.peaks import curve_shift, find_resonances
from ..metrics.probe import broadband, chirp_drive, mode_profile, sample_height, stage_steps, stepped_points
from ..metrics.resonance import FREQUENCY_EXPONENT, STRAIN_EXPONENT, linearity_threshold, scaling_exponent
from . import html, summary
from .provenance import machine_info
from .results_json import write_results
from .tolerances import BROADBAND_STEPPED, LINEARITY_FREQUENCY, MODE_FIT, RESONANCE, RESONANCE_ENGINES, TIMESTEP_PEAK

MODES = ("lambda/4", "3 lambda/4", "5 lambda/4")
#: the band around a peak [relative] in which two curves are compared (curve_shift)
SHIFT_BAND = 0.15
#: the paper's full stepped sweep: 1 to 103 kHz by 300 Hz, 100 periods each, at dt = 8e-8 s
PAPER_SWEEP = {"start": 1e3, "stop": 103e3, "step": 300.0, "periods": 100, "dt": 8e-8}


def paper_sweep_steps(dt: float = PAPER_SWEEP["dt"]) -> int:
    """Timesteps of the paper's full stepped sweep (341 frequencies x 100 periods) at ``dt``."""
    p = PAPER_SWEEP
    freqs = p["start"] + p["step"] * np.arange(int(round((p["stop"] - p["start"]) / p["step"])) + 1)
    return int(np.sum(np.ceil(p["periods"] / (freqs * dt))))


def _kind(role: str) -> tuple[str, str]:
    kind, _, param = role.partition(":")
    return kind, param


def _stress(tag: str) -> float:
    from ..studies.packings import STRESSES

    return STRESSES[tag]


# ============================================================================ analysis
def analyse(probed, packer: str) -> dict:
    """Everything the report shows, from the study's outcomes (see :class:`demxval.studies.resonance.Probed`);
    ``packer``: the engine whose runs name each packing's modes."""
    a = {"runs": _runs(probed), "broadband": {}, "errors": []}
    for role, tag, o in probed.probes:
        kind, _ = _kind(role)
        if o.ok and kind in ("broadband", "broadband-dt/2", "restress", "linearity"):
            try:
                a["broadband"][(role, tag, o.engine)] = (o, broadband(o.scenario, o.results))
            except ValueError as exc:
                a["errors"].append({"role": role, "tag": tag, "engine": o.engine, "problem": str(exc)})
    a["peaks"] = _peak_table(a["broadband"], packer)
    a["stepped"] = _stepped(probed, a["errors"])
    a["mode"] = _modes(probed, a["errors"])
    return a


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


#: a run's peak takes a mode's name when it lies within this (relative) of the reference's named peak
MATCH_WINDOW = 0.08


def _group(role: str) -> str:
    return "restress" if role == "restress" else "probe"


def reference_modes(bb: dict, packer: str) -> dict:
    """(group, tag) -> {mode: frequency}: the modes named on the packer's run of each packing (its
    broadband run, or for a re-servoed packing its own), by the 1:3:5 comb; every other run of that
    packing (other engines, dt/2, other amplitudes) is named by nearness to these, so one packing's
    modes carry one name on every engine."""
    refs = {}
    for prefer in (packer, None):
        for (role, tag, engine), (o, b) in bb.items():
            key = (_group(role), tag)
            if key in refs or role not in ("broadband", "restress") or b.modes is None:
                continue
            if prefer is None or engine == prefer:
                refs[key] = {n: p.frequency.value for n, p in zip(b.modes.names, b.modes.peaks)}
    return refs


def _match(peaks, named: dict) -> dict:
    out = {}
    for mode, f0 in named.items():
        near = [p for p in peaks if p.status == "ok" and abs(p.frequency.value / f0 - 1.0) < MATCH_WINDOW]
        if near:
            out[mode] = max(near, key=lambda p: p.height.value)
    return out


PEAK_COLUMNS = ["role", "tag", "engine", "mode", "frequency_Hz", "frequency_sd_Hz", "Q", "Q_sd", "height", "note"]


def _peak_table(bb: dict, packer: str) -> pd.DataFrame:
    rows, refs = [], reference_modes(bb, packer)
    for (role, tag, engine), (o, b) in bb.items():
        ref = refs.get((_group(role), tag), {})
        named = _match(b.peaks, ref)
        for mode in MODES:
            p = named.get(mode)
            note = "" if p else ("no mode named on this packing" if mode not in ref else
                                 f"no peak within {MATCH_WINDOW:.0%} of {ref[mode]:.0f} Hz (the packing's {mode})")
            rows.append({"role": role, "tag": tag, "engine": engine, "mode": mode,
                         "frequency_Hz": p.frequency.value if p else math.nan,
                         "frequency_sd_Hz": p.frequency.uncertainty if p else math.nan,
                         "Q": p.quality.value if p else math.nan, "Q_sd": p.quality.uncertainty if p else math.nan,
                         "height": p.height.value if p else math.nan, "note": note})
    return pd.DataFrame(rows, columns=PEAK_COLUMNS)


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


def _modes(probed, errors: list) -> dict:
    out = {}
    for role, tag, o in probed.probes:
        if role == "mode" and o.ok:
            try:
                prof = mode_profile(o.scenario, o.results, discard=probed.plan.stepped_periods[1] if probed.plan else 0)
                out[o.engine] = (prof, prof.identify())
            except ValueError as exc:
                errors.append({"role": role, "tag": tag, "engine": o.engine, "problem": str(exc)})
    return out


# ============================================================================ comparisons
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


def _verdict(d: float, u: float, tol: float, z: float = 1.96) -> str:
    """"agree" within ``tol``; "disagree" when even the 95 % interval's near end is outside; else "inconclusive"."""
    if abs(d) <= tol:
        return "agree"
    return "disagree" if abs(d) - z * u > tol else "inconclusive"


def scaling(a: dict, probed) -> pd.DataFrame:
    """Exponent of f(3 lambda/4) (and of the mode's local strain under the chirp) against sigma, both ways."""
    peaks, rows = a["peaks"], []
    first = probed.plan.tags[0]
    for engine in sorted(set(peaks.engine)):
        p3 = peaks[(peaks.engine == engine) & (peaks["mode"] == "3 lambda/4")]
        ways = {"independent packings": p3[p3.role == "broadband"],
                "one packing re-servoed": pd.concat([p3[(p3.role == "broadband") & (p3.tag == first)],
                                                     p3[p3.role == "restress"]])}
        for way, g in ways.items():
            g = g[np.isfinite(g.frequency_Hz)]
            if len(g) < 3:
                rows.append({"engine": engine, "way": way, "quantity": "f(3 lambda/4)", "points": len(g),
                             "verdict": "not measured", "note": "fewer than 3 stresses with a 3 lambda/4 peak"})
                continue
            sigma = [_stress(t) for t in g.tag]
            fit = scaling_exponent(sigma, g.frequency_Hz, FREQUENCY_EXPONENT)
            rows.append(_exponent_row(engine, way, "f(3 lambda/4)", len(g), fit))
            strain = [_local_strain(a, r, probed) for _, r in g.iterrows()]
            if all(math.isfinite(x) and x > 0 for x in strain):
                rows.append(_exponent_row(engine, way, "eps_local(3 lambda/4)", len(g),
                                          scaling_exponent(sigma, strain, STRAIN_EXPONENT)))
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
    c, height = chirp_drive(o.scenario, o.results)[0].chirp, sample_height(o.scenario)
    amplitude = c.velocity_amplitude / (2 * math.pi * row.frequency_Hz) if c.velocity_amplitude else c.amplitude
    return row.height * amplitude / height


def linearity(a: dict, probed) -> pd.DataFrame:
    """f(3 lambda/4) against the chirp's drive strain at the peak; the threshold per engine."""
    peaks, rows = a["peaks"], []
    first = probed.plan.tags[0]
    for engine in sorted(set(peaks.engine)):
        g = peaks[(peaks.engine == engine) & (peaks["mode"] == "3 lambda/4") & (peaks.tag == first)
                  & peaks.role.str.match(r"^(broadband|linearity)(:|$)") & np.isfinite(peaks.frequency_Hz)]
        if len(g) < 2:
            continue
        drive = [_local_strain(a, r, probed) / r.height for _, r in g.iterrows()]
        t = linearity_threshold(drive, g.frequency_Hz, g.frequency_sd_Hz, LINEARITY_FREQUENCY.rel)
        rows.append({"engine": engine, "drive_strains": ", ".join(f"{x:.3g}" for x in t.drive),
                     "departures": ", ".join(f"{x:+.2%}" for x in t.departures),
                     "threshold": t.threshold if t.threshold is not None else math.nan,
                     "bracket": f"{t.bracket[0]:.3g} .. {t.bracket[1]:.3g}", "criterion": t.criterion,
                     "paper_linear_at": 4.13e-6})
    return pd.DataFrame(rows)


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


def prediction(a: dict, probed) -> pd.DataFrame:
    """f(lambda/4) and f(3 lambda/4) / 3 against sqrt(M / rho_bulk) / (4 l_y) from the moduli runs."""
    from ..metrics.moduli import constrained_modulus
    from ..metrics.packing import packing_fraction
    from ..metrics.theory.column import quarter_wave_prediction
    from ..studies.packings import PREP_STAGE

    rows, peaks = [], a["peaks"]
    phi = {}
    for o in probed.packings:
        if o.ok and PREP_STAGE in o.results.packings:
            phi[o.scenario.meta.name] = packing_fraction(o.scenario, o.results.packings[PREP_STAGE]).value
    for o in probed.moduli:
        if not o.ok:
            continue
        tag = next((t for t in probed.plan.tags if f"-{t}" in o.scenario.meta.name), None)
        prep = next((p for p in probed.packings if p.ok and f"-{tag}-" in p.scenario.meta.name), None)
        bb = a["broadband"].get(("broadband", tag, o.engine))
        if tag is None or prep is None or bb is None:
            continue
        try:
            m = constrained_modulus(o.scenario, o.results)
        except ValueError:
            continue
        height = sample_height(bb[0].scenario)
        pred = quarter_wave_prediction(m.value, phi[prep.scenario.meta.name], prep.scenario.materials[0].density,
                                       height, m.uncertainty or 0.0)
        got = peaks[(peaks.role == "broadband") & (peaks.tag == tag) & (peaks.engine == o.engine)].set_index("mode")
        f1, f3 = got.frequency_Hz.get("lambda/4", math.nan), got.frequency_Hz.get("3 lambda/4", math.nan)
        rows.append({"tag": tag, "engine": o.engine, "M_MPa": m.value / 1e6, "phi": phi[prep.scenario.meta.name],
                     "height_mm": height * 1e3, "predicted_lambda4_Hz": pred.value, "predicted_sd_Hz": pred.uncertainty,
                     "measured_lambda4_Hz": f1, "measured_3lambda4_over_3_Hz": f3 / 3.0,
                     "ratio_3lambda4_over_3": f3 / 3.0 / pred.value})
    return pd.DataFrame(rows)


def mode_table(a: dict) -> pd.DataFrame:
    rows = []
    for engine, (prof, ident) in a["mode"].items():
        rows.append({"engine": engine, "frequency_Hz": prof.frequency, "pairs": len(prof.x_mid), "named": ident.mode,
                     "r2": ident.r2[ident.mode], "runner_up": ident.runner_up, "margin": ident.margin,
                     **{f"r2 {k}": v for k, v in ident.r2.items()},
                     "verdict": _mode_verdict(ident)})
    return pd.DataFrame(rows)


def _mode_verdict(ident) -> str:
    """The mode named by its profile, or only the best of three where the fit is weak (:data:`MODE_FIT`)."""
    r2 = ident.r2[ident.mode]
    if not r2 >= MODE_FIT.rel:
        return f"weak fit: {ident.mode} best (R2 {r2:.2f} < {MODE_FIT.rel:g})"
    return f"{ident.mode} named"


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
def write_resonance_report(probed, engines: list[str], out: Path) -> Path:
    """Analyse the study's outcomes and write report.html, results.json and results.csv into ``out``."""
    from ..studies.resonance import shared_packer
    from . import resonance_plots as plots

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    packer, first = shared_packer(engines), probed.plan.tags[0]
    a = analyse(probed, packer)
    conv = convergence(a)
    sp = stepped_peaks(a)
    tables = {"runs": a["runs"], "peaks": a["peaks"], "timestep_convergence": conv,
              "engine_agreement": engine_agreement(a, packer, conv), "stepped_peaks": sp,
              "broadband_vs_stepped": broadband_vs_stepped(a, sp, first), "scaling": scaling(a, probed),
              "linearity": linearity(a, probed), "softening": softening_table(sp), "prediction": prediction(a, probed),
              "mode": mode_table(a), "cost": cost_table(a, probed), "problems": pd.DataFrame(a["errors"]),
              "tolerances": pd.DataFrame([{"name": t.name, "bound": t.rel, "applies to": t.applies, "why": t.why}
                                          for t in RESONANCE])}
    ratio = broadband_ratio(probed)
    figs = plots.figures(a, probed, tables, first)
    sections = _sections(tables, figs, ratio, probed, packer)
    first_rows = first_screen_rows(tables)
    intro = summary.first_screen(first_rows, _intro(tables, ratio, probed))
    (out / "report.html").write_text(html.page("demxval: resonance spectroscopy", sections, intro))
    payload = {"machine": machine_info(), "broadband_ratio": ratio, summary.KEY: first_rows.to_dict("records"),
               **{k: v.drop(columns=[c for c in ("response",) if c in v]).to_dict("records") for k, v in tables.items()}}
    write_results(out / "results.json", payload)
    _long(tables).to_csv(out / "results.csv", index=False, float_format="%.17g")
    return out / "report.html"


#: the study's verdicts in the first screen's words (:data:`demxval.reports.summary.PASSING` / ``FAILING``)
FIRST_SCREEN_VERDICT = {"converged": "pass", "not converged": "FAIL", "contains Hertz": "pass", "misses Hertz": "FAIL"}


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
    verdict = lambda r: FIRST_SCREEN_VERDICT.get(str(r.get("verdict")), str(r.get("verdict")))  # noqa: E731
    tag = lambda r: f"{r.get('tag', '')} {r.get('mode', '')}".strip()  # noqa: E731
    parts = []
    if not t["timestep_convergence"].empty:
        parts.append(summary.from_table(t["timestep_convergence"], tag, "peak at dt vs dt/2", "dt_vs_dt2", "tolerance",
                                        verdict=verdict, reason=_reason))
    if not t["engine_agreement"].empty:
        parts.append(summary.from_table(t["engine_agreement"], tag, lambda r: f"peak vs {r['against']}",
                                        "relative_difference", "tolerance", verdict=verdict, reason=_reason))
    if not t["broadband_vs_stepped"].empty:
        parts.append(summary.from_table(t["broadband_vs_stepped"], lambda r: f"{r['mode']} ({r['stepped']})",
                                        "broadband vs stepped", "relative_difference", "tolerance",
                                        verdict=verdict, reason=_reason))
    if not t["scaling"].empty:
        parts.append(summary.from_table(t["scaling"], "way", lambda r: f"{r['quantity']} exponent",
                                        lambda r: r.get("exponent", math.nan) - r.get("hertz", math.nan),
                                        verdict=verdict, reason=_reason))
    parts.append(summary.from_runs(t["runs"]))
    return summary.rows_frame(parts)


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
            f"layer pair at 0.2 and 0.4 l_y (+-0.2 mm).{html.esc(r)} Agreement between engines counts only where both "
            "peaks are converged in dt.</p>")


def _sections(tables: dict, figs: dict, ratio: dict, probed, packer: str) -> list:
    t = html.table

    def S(title: str, body: str) -> html.Section:  # noqa: N802 - every section folded below the first screen
        return html.Section(title, body, folded=True)

    out = [S("Fig. 2: response against frequency", figs.get("fig2", "") + "<p>Broadband |H1| (lines) and stepped-sine "
             "points (markers, +-1 sigma) of the first stress's packing, per engine.</p>"),
           S("Peaks per engine (broadband)", t(tables["peaks"], None)),
           S("Timestep convergence (dt against dt/2)", t(tables["timestep_convergence"])),
           S(f"Engines on the same packing (against {packer})", t(tables["engine_agreement"])),
           S("Broadband against stepped sine", t(tables["broadband_vs_stepped"]) + t(tables["stepped_peaks"], None)),
           S("Fig. 3: sigma scaling and collapse", figs.get("fig3", "") + t(tables["scaling"])),
           S("f(lambda/4) predicted from the P-wave modulus", t(tables["prediction"], None)),
           S("Fig. 4: mode profile", figs.get("fig4", "") + t(tables["mode"])),
           S("Linearity and softening", figs.get("softening", "") + t(tables["linearity"], None)
             + t(tables["softening"], None)),
           S("Cost", t(tables["cost"], None) + t(pd.DataFrame([ratio]) if ratio else pd.DataFrame(), None)),
           S("Runs", t(tables["runs"], "status")),
           S("Problems", t(tables["problems"], None) if not tables["problems"].empty else "<p>none</p>"),
           S("Tolerances", t(tables["tolerances"], None))]
    return out
