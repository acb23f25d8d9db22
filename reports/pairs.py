"""The pair-impact verification report: engines against Hertz, against each other, against run time."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..metrics.base import relative_error
from .. import derived
from ..metrics.contact import compare, measure_contact, reference_for, reference_scene
from ..metrics.convergence import observed_order
from . import html, plots
from .provenance import machine_info
from .tolerances import ALL, CROSS_ENGINE, HERTZ_PEAKS, OBLIQUE_SLIDING, RESTITUTION, Tolerance

#: metrics judged against theory, and the tolerance each is judged by
JUDGED = {
    "contact_duration": HERTZ_PEAKS,
    "max_overlap": HERTZ_PEAKS,
    "max_normal_force": HERTZ_PEAKS,
    "normal_restitution": RESTITUTION,
    "tangential_restitution": OBLIQUE_SLIDING,
    "rebound_angular_velocity": OBLIQUE_SLIDING,
    "rebound_angular_velocity_1": OBLIQUE_SLIDING,
    "rebound_angle": None,  # shown, not judged: it follows from the two restitutions
}
OBLIQUE_METRICS = {k for k, v in JUDGED.items() if v is OBLIQUE_SLIDING or k == "rebound_angle"}
AGREEMENT_METRICS = ("contact_duration", "max_overlap", "max_normal_force", "normal_restitution")


def _steps_per_contact(o) -> float:
    return o.scenario.hertz_time() / o.scenario.dt


def _run_row(o) -> dict:
    rec = o.record
    return {
        "scenario": o.scenario.meta.name, "engine": o.engine, "variant": o.variant or "",
        "dt": o.scenario.dt, "steps_per_contact": _steps_per_contact(o), "steps": o.scenario.n_steps,
        "wall_time": rec.wall_time, "status": rec.status, "message": rec.message,
        "approximated": ", ".join(sorted(o.approximations)),  # reasons: the capability table
        "run": o.key, "workdir": rec.workdir, "reused": o.reused,
    }


def _verdict(tol: Tolerance | None, err: float, o) -> str:
    if tol is None:
        return "info"
    if tol.max_dt_fraction is not None and o.scenario.dt > tol.max_dt_fraction * o.scenario.hertz_time() * (1 + 1e-9):
        return "info"
    return "pass" if abs(err) <= tol.rel else "FAIL"


def _metric_rows(o, measured, reference) -> list[dict]:
    base = _run_row(o)
    rows = []
    requested = o.scenario.contact.damping.restitution if o.scenario.contact.damping else 1.0
    for c in compare(measured, reference):
        if c.name not in JUDGED:
            continue
        ref_value, ref_note = c.reference.value, c.reference.note
        if c.name == "normal_restitution":  # judged against what the user asked for
            ref_value, ref_note = requested, f"requested (the damped Hertz ODE gives {c.reference.value:.6f})"
        err = relative_error(c.measured.value, ref_value) if ref_value != 0.0 else math.nan
        tol = JUDGED[c.name]
        regime = getattr(getattr(reference, "oblique", None), "regime", None)
        if c.name in OBLIQUE_METRICS and regime != "sliding":
            tol = None  # the rolling limit ignores tangential elasticity: no reference to judge by
        rows.append({**base, "metric": c.name, "unit": c.unit, "value": c.measured.value,
                     "reference": ref_value, "reference_from": ref_note, "rel_error": err,
                     "tolerance": tol.rel if tol else math.nan, "tolerance_name": tol.name if tol else "",
                     "regime": regime or "", "verdict": _verdict(tol, err, o)})
    return rows


def reference(scenario):
    """The theory of a two-body scene (:func:`reference_for`), computed once per physical scene
    (not per timestep) and kept in the run store's derived values (:mod:`demxval.derived`)."""
    return derived.current().get("reference", reference_scene(scenario), lambda: reference_for(scenario),
                                 derived.REFERENCE_CODE)


def analyse(outcomes) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """Run table, metric table and the curves of each measured run (keyed by outcome index)."""
    runs, metrics, curves = [], [], {}
    refs: dict[str, object] = {}
    for i, o in enumerate(outcomes):
        row = _run_row(o)
        if o.ok:
            try:
                measured = derived.of_run(o, "contact", lambda o=o: measure_contact(o.scenario, o.results))
                key = o.scenario.content_hash()
                if key not in refs:
                    refs[key] = reference(o.scenario)
                metrics += _metric_rows(o, measured, refs[key])
                h = measured.histories
                curves[i] = {"t": h.time - measured.contact_start, "delta": h.overlap,
                             "force": h.force if h.force is not None else np.full_like(h.time, np.nan)}
            except (ValueError, KeyError) as exc:
                row["status"], row["message"] = "unmeasurable", str(exc)
        runs.append(row)
    return pd.DataFrame(runs), pd.DataFrame(metrics), {"curves": curves, "references": refs}


def agreement(outcomes, metrics: pd.DataFrame, curves: dict) -> pd.DataFrame:
    """Exact engines against each other: same scene, same dt, each metric and the force history."""
    rows = []
    if metrics.empty:
        return pd.DataFrame(rows)
    base = metrics[metrics["variant"] == ""]
    for (scene, dt), g in base.groupby(["scenario", "dt"]):
        engines = sorted(g["engine"].unique())
        if len(engines) < 2:
            continue
        ref_engine = "liggghts" if "liggghts" in engines else engines[0]
        by_metric = {m: dict(zip(sub["engine"], sub["value"])) for m, sub in g.groupby("metric")}
        for metric in AGREEMENT_METRICS:
            vals = by_metric.get(metric, {})
            for e in engines:
                if e == ref_engine or e not in vals:
                    continue
                diff = relative_error(vals[e], vals[ref_engine])
                rows.append(_agree_row(scene, dt, metric, e, ref_engine, diff))
        rows += _curve_agreement(outcomes, curves, scene, dt, engines, ref_engine)
    out = pd.DataFrame(rows)
    if not out.empty:
        flags = _scene_flags(base)
        out["approximated"] = [flags.get((r.scenario, r.engine), "") for r in out.itertuples()]
    return out


def _scene_flags(metrics: pd.DataFrame) -> dict[tuple[str, str], str]:
    """(scene, engine) -> the features its runs approximate (one pass: a filter per row took 1 s)."""
    return {key: ", ".join(sorted({f for a in sel if a for f in a.split(", ")}))
            for key, sel in metrics.groupby(["scenario", "engine"])["approximated"]}


def agreement_summary(agree: pd.DataFrame) -> pd.DataFrame:
    """Largest difference over the timesteps, per scene, quantity and engine."""
    if agree.empty:
        return agree
    agree = agree.assign(abs_difference=agree["rel_difference"].abs())
    idx = agree.groupby(["scenario", "quantity", "engine"])["abs_difference"].idxmax()
    out = agree.loc[idx, ["scenario", "quantity", "engine", "against", "dt", "rel_difference",
                          "tolerance", "verdict", "approximated"]]
    return out.rename(columns={"dt": "at dt", "rel_difference": "largest rel. difference"})


def _agree_row(scene, dt, metric, e, ref_engine, diff) -> dict:
    ok = abs(diff) <= CROSS_ENGINE.rel
    return {"scenario": scene, "dt": dt, "quantity": metric, "engine": e, "against": ref_engine,
            "rel_difference": diff, "tolerance": CROSS_ENGINE.rel, "verdict": "agree" if ok else "disagree"}


def _curve_agreement(outcomes, curves, scene, dt, engines, ref_engine) -> list[dict]:
    """max |F_e(step) - F_ref(step)| / max F_ref over the steps both recorded."""
    by_engine = {}
    for i, o in enumerate(outcomes):
        if i in curves and o.scenario.meta.name == scene and o.scenario.dt == dt and not o.variant:
            df = o.results.particles
            by_engine[o.engine] = (df[df["id"] == 0]["step"].to_numpy(), curves[i]["force"])
    rows = []
    if ref_engine not in by_engine:
        return rows
    s_ref, f_ref = by_engine[ref_engine]
    for e in engines:
        if e == ref_engine or e not in by_engine:
            continue
        s_e, f_e = by_engine[e]
        common, ia, ib = np.intersect1d(s_ref, s_e, return_indices=True)
        if len(common) == 0:
            continue
        diff = float(np.nanmax(np.abs(f_e[ib] - f_ref[ia])) / np.nanmax(np.abs(f_ref)))
        rows.append(_agree_row(scene, dt, "force history (max over steps)", e, ref_engine, diff))
    return rows


def convergence(metrics: pd.DataFrame) -> pd.DataFrame:
    """Observed order of each metric per scene and engine, from the dt series."""
    rows = []
    if metrics.empty:
        return pd.DataFrame(rows)
    base = metrics[(metrics["variant"] == "") & ~metrics["metric"].isin(OBLIQUE_METRICS)]
    for (scene, engine, metric), g in base.groupby(["scenario", "engine", "metric"]):
        if g["dt"].nunique() < 3:
            continue
        if metric == "normal_restitution" and (g["reference"] != 1.0).any():
            continue  # judged against the requested e, whose error does not vanish with dt
        order = observed_order(g["dt"].to_numpy(), g["rel_error"].to_numpy())
        finest = g.loc[g["dt"].idxmin()]
        rows.append({"scenario": scene, "engine": engine, "metric": metric, "observed_order": order,
                     "error_at_finest_dt": finest["rel_error"], "finest_steps_per_contact": finest["steps_per_contact"]})
    return pd.DataFrame(rows)


def native_table(metrics: pd.DataFrame) -> pd.DataFrame:
    """Restitution with the harness's mapping beside each engine's native restitution input."""
    if metrics.empty:
        return pd.DataFrame()
    r = metrics[(metrics["metric"] == "normal_restitution") & (metrics["scenario"] == "pair-damped")]
    rows = []
    for engine, g in r.groupby("engine"):
        dt_native = g[g["variant"] == "native_damping"]["dt"]
        at = g[g["dt"].isin(dt_native)] if len(dt_native) else g[g["steps_per_contact"].round() == 50]
        mapped = at[at["variant"] == ""]["value"]
        native = at[at["variant"] == "native_damping"]["value"]
        rows.append({"engine": engine, "requested": g["reference"].iloc[0],
                     "mapped": mapped.iloc[0] if len(mapped) else math.nan,
                     "native input": native.iloc[0] if len(native) else math.nan,
                     "mapped error": relative_error(mapped.iloc[0], g["reference"].iloc[0]) if len(mapped) else math.nan,
                     "native error": relative_error(native.iloc[0], g["reference"].iloc[0]) if len(native) else math.nan})
    return pd.DataFrame(rows)


def _force_plots(outcomes, runs, curves, refs) -> str:
    from ..studies.pairs import PAIR_SCENES

    out = []
    for scene in [s for s in dict.fromkeys(o.scenario.meta.name for o in outcomes) if s in PAIR_SCENES]:
        finest = {}
        for i, o in enumerate(outcomes):
            if i in curves and o.scenario.meta.name == scene and not o.variant:
                if o.engine not in finest or o.scenario.dt < outcomes[finest[o.engine]].scenario.dt:
                    finest[o.engine] = i
        if not finest:
            continue
        ref = refs[outcomes[next(iter(finest.values()))].scenario.content_hash()].history
        theory = {"t": ref.t, "delta": ref.delta, "force": ref.force}
        out.append(html.figure(plots.force_histories(scene, {e: curves[i] for e, i in finest.items()}, theory)))
    return "".join(out) or "<p>No engine produced a force history.</p>"


def write_pair_report(outcomes, engines: list[str], out: Path, engine_infos: dict | None = None) -> Path:
    """Analyse the outcomes of the pairs suite and write report.html, results.json, results.csv."""
    from ..capabilities import capability_rows  # declarations only: no engine is started

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs, metrics, extra = analyse(outcomes)
    agree = agreement(outcomes, metrics, extra["curves"])
    conv = convergence(metrics)
    native = native_table(metrics)
    machine = machine_info()
    engine_rows = _engine_rows(engines, engine_infos, runs)
    caps = pd.DataFrame([{"feature": f, **r} for f, r in capability_rows().items()])
    tols = pd.DataFrame([{"name": t.name, "relative": t.rel, "applies to": t.applies, "why": t.why} for t in ALL])
    sections = _sections(outcomes, runs, metrics, agree, conv, native, engine_rows, caps, tols, machine, extra)
    (out / "report.html").write_text(html.page("demxval: pair-impact verification", sections, _intro(metrics)))
    metrics.to_csv(out / "results.csv", index=False, float_format="%.17g")
    payload = {"machine": machine, "engines": engine_rows.to_dict("records"),
               "tolerances": tols.to_dict("records"), "runs": runs.to_dict("records"),
               "metrics": metrics.to_dict("records"), "agreement": agree.to_dict("records"),
               "convergence": conv.to_dict("records"), "native_restitution": native.to_dict("records"),
               "capabilities": caps.to_dict("records")}
    (out / "results.json").write_text(json.dumps(payload, indent=1, default=_json_default))
    return out / "report.html"


def _json_default(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return None if not np.isfinite(x) else float(x)
    return str(x)


def _engine_rows(engines, infos, runs: pd.DataFrame) -> pd.DataFrame:
    from ..runner import discover

    rows = []
    for e in engines:
        info = (infos or {}).get(e) or discover(e)
        n = int((runs["engine"] == e).sum()) if not runs.empty else 0
        ok = int(((runs["engine"] == e) & (runs["status"] == "ok")).sum()) if not runs.empty else 0
        rows.append({"engine": e, "version": info.version if info.available else "",
                     "status": "found" if info.available else info.missing, "runs": n, "ok": ok})
    return pd.DataFrame(rows)


def _variant_section(metrics: pd.DataFrame, native: pd.DataFrame) -> str:
    """Each engine's native inputs or default geometry beside the harness's mapping, same scene and dt."""
    parts = ["<p>Restitution of the damped pair with the harness's mapping and with each engine's own "
             "restitution input (same dt, T_c/50):</p>" + html.table(native, None)] if not native.empty else []
    var = metrics[metrics["variant"] != ""]
    for (scene, variant), g in var.groupby(["scenario", "variant"]):
        if variant == "native_damping":
            continue
        mapped = metrics[(metrics["scenario"] == scene) & (metrics["variant"] == "")
                         & metrics["engine"].isin(g["engine"]) & metrics["dt"].isin(g["dt"])]
        both = pd.concat([mapped, g])[["scenario", "engine", "variant", "metric", "value", "reference", "rel_error", "verdict"]]
        parts.append(f"<p>{html.esc(scene)}: the harness's mapping against the variant "
                     f"<code>{html.esc(variant)}</code>:</p>" + html.table(both.sort_values(["engine", "metric", "variant"])))
    return "".join(parts)


def _series(metrics: pd.DataFrame) -> pd.DataFrame:
    """Metric rows of the timestep series (the pair scenes, harness mapping)."""
    from ..studies.pairs import PAIR_SCENES

    return metrics[(metrics["variant"] == "") & metrics["scenario"].isin(PAIR_SCENES)
                   & metrics["metric"].isin(["contact_duration", "max_overlap", "max_normal_force"])]


def _intro(metrics: pd.DataFrame) -> str:
    if metrics.empty:
        return "<p>No engine produced results.</p>"
    counts = metrics["verdict"].value_counts().to_dict()
    parts = ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
    return (f"<p>Metric verdicts: {html.esc(parts)}. <i>info</i> rows are coarser than the timestep a "
            "tolerance applies at (convergence study); <i>approximated</i> rows come from an engine "
            "that approximates a feature the scene uses.</p>")


def _sections(outcomes, runs, metrics, agree, conv, native, engine_rows, caps, tols, machine, extra):
    S = html.Section
    failed = runs[runs["status"] != "ok"] if not runs.empty else runs
    sec = [S("Engines and machine", html.table(engine_rows, None)
             + html.table(pd.DataFrame([machine]), None))]
    if not metrics.empty:
        cols = ["scenario", "engine", "variant", "steps_per_contact", "metric", "value", "reference",
                "rel_error", "tolerance", "verdict", "wall_time", "approximated", "run"]
        judged = metrics[(metrics["verdict"] != "info") & ~metrics["metric"].isin(OBLIQUE_METRICS)
                         & (metrics["variant"] == "")]
        sec.append(S("Metrics against theory (judged rows)", html.table(judged[cols])))
        sec.append(S("Force histories against theory", _force_plots(outcomes, runs, extra["curves"], extra["references"])))
        obl = metrics[metrics["metric"].isin(OBLIQUE_METRICS)]
        if not obl.empty:
            sec.append(S("Oblique and spinning impacts against rigid-body theory",
                         html.figure(plots.oblique_sweep(obl)) + html.table(obl[cols + ["regime"]])))
        sec.append(S("Error against run time",
                     html.figure(plots.error_vs(_series(metrics), "wall_time", "wall time [s]"))
                     + html.figure(plots.error_vs(_series(metrics), "dt", "timestep [s]"))
                     + html.table(conv, None)))
    if not native.empty or (not metrics.empty and (metrics["variant"] != "").any()):
        sec.append(S("What the harness's mappings are worth", _variant_section(metrics, native)))
    if not agree.empty:
        sec.append(S("Agreement between engines (same scene, same dt; largest difference over the timesteps)",
                     html.table(agreement_summary(agree))))
    if not failed.empty:
        tails = "".join(f"<h3>{html.esc(o.engine)} {html.esc(o.scenario.meta.name)}: {html.esc(o.record.status)}</h3>"
                        f"<p>{html.esc(o.record.message)}</p><pre>{html.esc(o.record.log_tail)}</pre>"
                        for o in outcomes if o.record.status not in ("ok",) and o.record.log_tail)
        sec.append(S("Runs that did not complete", html.table(failed[["scenario", "engine", "variant", "dt", "status", "message"]], None) + tails))
    sec.append(S("Capabilities (engine x feature)", html.table(caps, None)))
    sec.append(S("Tolerances and why", html.table(tols, None)))
    if not metrics.empty:
        sec.append(S("All metric rows", html.table(metrics[["scenario", "engine", "variant", "steps_per_contact", "metric",
                                                            "value", "reference", "rel_error", "verdict", "wall_time", "run"]])))
    return sec
