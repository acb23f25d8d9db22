"""The pair-impact verification report: engines against Hertz, against each other, against run time."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import derived
from ..adapters import by_preference, supporting
from ..status import Status
from ..metrics.base import relative_error
from ..metrics.contact import reference_scene, timestep_series
from ..metrics.convergence import dt_convergence, observed_order
from . import html, plots, summary, units
from .provenance import machine_info
from .results_json import write_results
from .tolerances import (AGREEMENT, ALL, CONVERGED_IN_DT, HERTZ_PEAKS, OBLIQUE_SLIDING, RESTITUTION, TIMESTEP_EXPLAINS,
                         Tolerance)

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
#: every quantity a pair scene measures that two engines are compared on (each with its tolerance in
#: :data:`~.tolerances.AGREEMENT`); the histories are compared apart (:func:`_curve_agreement`)
AGREEMENT_METRICS = ("contact_duration", "max_overlap", "max_normal_force", "normal_restitution",
                     "tangential_restitution", "rebound_angle", "rebound_angular_velocity", "rebound_angular_velocity_1")
#: short names of the quantities on the first screen's "engines disagree" lines
SHORT = {"tangential_restitution": "e_t", "normal_restitution": "e_n", "rebound_angle": "theta'",
         "rebound_angular_velocity": "omega'", "rebound_angular_velocity_1": "omega'_1", "contact_duration": "t_c",
         "max_overlap": "delta_max", "max_normal_force": "F_max"}


def reference_engines(engines) -> list[str]:
    """The engines of ``engines`` others may be compared with, best first: those whose Hertz-Mindlin
    contact is exact, the study's own engine first (:data:`demxval.adapters.PREFERENCE`); an engine
    that approximates the contact law is never the yardstick if another ran."""
    return by_preference(supporting("hertz_mindlin", engines, exact=True))


def reference_order(engines) -> list[str]:
    """``engines`` with the :func:`reference_engines` first, best first, the others after in their order."""
    engines = list(engines)
    yardsticks = reference_engines(engines)
    return yardsticks + [e for e in engines if e not in yardsticks]


def _steps_per_contact(o) -> float:
    return o.scenario.hertz_time() / o.scenario.dt


def _swept(sc) -> tuple[str, float, str, str]:
    """(family, first swept value, its label with unit, the other swept values in words) ('' / nan if none)."""
    fam = sc.meta.family
    if fam is None:
        return "", math.nan, "", ""
    first = fam.swept[0]
    label = first.label + (f" [{first.unit}]" if first.unit else "")
    rest = ", ".join(f"{s.label} = {s.value:g}{' ' + s.unit if s.unit else ''}" for s in fam.swept[1:])
    return fam.name, first.value, label, rest


def _run_row(o) -> dict:
    rec = o.record
    family, value, label, rest = _swept(o.scenario)
    return {
        "scenario": o.scenario.meta.name, "engine": o.engine, "variant": o.variant or "",
        "dt": o.scenario.dt, "steps_per_contact": _steps_per_contact(o), "steps": o.scenario.n_steps,
        "wall_time": rec.wall_time, "loop_time": rec.loop_time,
        "startup_time": rec.wall_time - rec.loop_time if rec.wall_time and rec.loop_time is not None else math.nan,
        "status": rec.status, "message": rec.message,
        "approximated": ", ".join(sorted(o.approximations)),  # reasons: the capability table
        "run": o.key, "workdir": rec.workdir, "reused": o.reused,
        # what the report groups by, from the scene itself: the same scene, the same scene at other dt, a family
        "scene": o.scenario.content_hash(), "series": timestep_series(o.scenario),
        "family": family, "swept": value, "swept_label": label, "swept_other": rest,
    }


def _verdict(tol: Tolerance | None, comp, o, predicted: dict, ref) -> tuple[str, str]:
    """(verdict, what to change): pass / FAIL, or info, no reference, too coarse, each with why.

    "too coarse" only where the timestep explains the miss: an exact second-order engine is itself beyond
    the tolerance at this dt, and the miss is within :data:`~.tolerances.TIMESTEP_EXPLAINS` of its error;
    a miss beyond that is a FAIL at any dt (:func:`_explained_by_own_series` may still call a FAIL the
    engine's own timestep error, from its run at dt/2)."""
    if comp.outside:
        return "no reference", comp.outside
    if tol is None:
        return "info", ""
    base = comp.name.removesuffix("_sampled")
    err = predicted.get(base)
    miss = abs(comp.relative_error)
    if err is not None and abs(err) > tol.rel:
        if miss <= tol.rel + TIMESTEP_EXPLAINS.rel * abs(err):
            return "too coarse", _finer(o, ref, base, tol, err)
        return "FAIL", (f"off by {comp.relative_error:+.3g}: beyond any timestep error at dt = T_c/{_steps_per_contact(o):.0f} "
                        f"(an exact second-order engine is off by {err:+.3g}; explained up to {tol.rel:g} + "
                        f"{TIMESTEP_EXPLAINS.rel:g} x that)")
    return ("pass" if miss <= tol.rel else "FAIL"), ""


def _explained_by_own_series(metrics: pd.DataFrame) -> pd.DataFrame:
    """FAIL rows whose miss the engine's own timestep error explains, from its run at dt/2 of the same scene:
    "too coarse" where refining would close the miss, i.e. the engine's extrapolated limit
    ``m(dt/2) + (m(dt/2) - m(dt)) / (2^p - 1)`` is within the tolerance for an order p between 1 and 2
    (:data:`~.tolerances.TIMESTEP_EXPLAINS`). A miss that does not close (an engine converging to another
    number) stays a FAIL."""
    if metrics.empty:
        return metrics
    base = metrics[metrics["variant"] == ""]
    status = dt_status(base)
    value = {(r.series, r.engine, r.metric, float(r.dt)): r.value for r in base.itertuples()}
    verdicts, whys = list(metrics["verdict"]), list(metrics["why"])
    for i, r in enumerate(metrics.itertuples()):
        found = status.get((r.series, r.engine, r.metric, float(r.dt))) if r.variant == "" else None
        if r.verdict != "FAIL" or not found or not found["how"].startswith("dt/") or not np.isfinite(r.reference):
            continue
        fine = value[(r.series, r.engine, r.metric, found["against"][0])]
        limits = [fine + (fine - r.value) / (2.0**p - 1.0) for p in (1.0, 2.0)]
        lo, hi = (min(limits) - r.reference) / abs(r.reference), (max(limits) - r.reference) / abs(r.reference)
        if lo <= r.tolerance and hi >= -r.tolerance:  # the limits' interval meets the tolerance band
            verdicts[i] = "too coarse"
            whys[i] = (f"off by {r.rel_error:+.3g}; the engine's own run at dt/2 extrapolates to {lo:+.3g} .. {hi:+.3g} "
                       f"(orders 1 to 2), within the tolerance: refine dt ({found['how']})")
    return metrics.assign(verdict=verdicts, why=whys)


def _finer(o, ref, metric: str, tol: Tolerance, err: float) -> str:
    """Why a timestep is too coarse for a tolerance, and the one that is fine enough."""
    from ..metrics.discrete import steps_for_tolerance

    n = _steps_per_contact(o)
    need = steps_for_tolerance(ref, metric, tol.rel, 2 * n)
    fix = f"use dt <= T_c/{need:.0f} (timestep.fraction = {1 / need:.3g} of hertz)" if need else \
        "no dt down to T_c/64000 reaches it"
    return (f"at dt = T_c/{n:.0f} an exact second-order engine is off by {err:+.2e} in {metric} (the reference "
            f"stepped by velocity Verlet), beyond the tolerance {tol.rel:g}: {fix}")


def _metric_rows(o, ev, predicted: dict) -> list[dict]:
    base = _run_row(o)
    rows = []
    requested = o.scenario.contact.damping.restitution if o.scenario.contact.damping else 1.0
    regime = getattr(getattr(ev.reference, "oblique", None), "regime", None)
    for c in ev.comparisons:
        if c.name not in JUDGED:
            continue
        tol = JUDGED[c.name]
        verdict, why = _verdict(tol, c, o, predicted, ev.reference)
        ref_value = c.reference.value if not c.outside else math.nan
        rows.append({**base, "metric": c.name, "unit": c.unit, "value": c.measured.value,
                     "reference": ref_value, "reference_from": c.reference.note if not c.outside else "",
                     "requested": requested if c.name == "normal_restitution" else math.nan,
                     "rel_error": c.relative_error, "tolerance": tol.rel if tol else math.nan,
                     "tolerance_name": tol.name if tol else "", "regime": regime or "",
                     "predicted_error": predicted.get(c.name.removesuffix("_sampled"), math.nan),
                     "verdict": verdict, "why": why, **_stated(o.scenario, c)})
    return rows


def _stated(scenario, comp) -> dict:
    """The scene's own tolerance for a metric (``[[tolerances]]``), its miss and the verdict it gives, beside
    the harness's (empty where the scene states none)."""
    st = next((t for t in scenario.tolerances if t.metric == comp.name), None)
    if st is None:
        return {"stated_tolerance": math.nan, "stated_kind": "", "stated_miss": math.nan, "stated_verdict": "",
                "stated_source": ""}
    kind, limit = ("absolute", st.absolute) if st.absolute is not None else ("relative", st.relative)
    if comp.outside:
        miss, verdict = math.nan, "no reference"
    else:
        miss = comp.measured.value - comp.reference.value if kind == "absolute" else comp.relative_error
        verdict = "pass" if abs(miss) <= limit else "FAIL"
    return {"stated_tolerance": limit, "stated_kind": kind, "stated_miss": miss, "stated_verdict": verdict,
            "stated_source": st.source}


def reference(scenario):
    """The scene's reference and why there is none (one of them is None).

    The reference depends on the physical scene only, not on its timestep: it is computed once per
    physical scene and kept in the run store's derived values (:mod:`demxval.derived`)."""
    from ..metrics.evaluation import reference_or_reason

    return derived.current().get("reference", reference_scene(scenario), lambda: reference_or_reason(scenario),
                                 derived.REFERENCE_CODE)


def _theory(o, cache: dict):
    """The scene's reference (or why none) and the timestep errors an exact engine makes, once per scene."""
    from ..metrics.discrete import timestep_errors

    key = o.scenario.content_hash()
    if key not in cache:
        ref, why = reference(o.scenario)
        cache[key] = (ref, why, timestep_errors(ref, o.scenario.dt) if ref is not None else {})
    return cache[key]


def analyse(outcomes) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """Run table, metric table and the curves of each measured run (keyed by outcome index).

    Nothing here raises for a scene or a record: a scene that is not two bodies is "not measured",
    a record that ends in contact keeps its peaks and says how long to run, a metric whose reference
    does not hold is "no reference" with why, a timestep too coarse for a tolerance says which dt is not.
    """
    from ..metrics.evaluation import evaluate

    runs, metrics, curves, cache = [], [], {}, {}
    for i, o in enumerate(outcomes):
        row = _run_row(o)
        if o.ok:
            ref, why, predicted = _theory(o, cache)
            ev = derived.of_run(o, "evaluation", lambda o=o, ref=ref: evaluate(o.scenario, o.results, ref))
            if ev.problem and ev.measured is None:
                row["status"] = "not measured" if ev.problem.startswith("not measured") else "unmeasurable"
            row["message"] = "; ".join(filter(None, [ev.problem, why if ev.measured is not None else ""]))
            metrics += _metric_rows(o, ev, predicted)
            if ev.measured is not None:
                h = ev.measured.histories
                curves[i] = {"t": h.time - ev.measured.contact_start, "delta": h.overlap,
                             "force": h.force if h.force is not None else np.full_like(h.time, np.nan)}
        runs.append(row)
    refs = {k: v[0] for k, v in cache.items() if v[0] is not None}
    return pd.DataFrame(runs), _explained_by_own_series(pd.DataFrame(metrics)), {"curves": curves, "references": refs}


def agreement(outcomes, metrics: pd.DataFrame, curves: dict) -> pd.DataFrame:
    """Exact engines against each other: same scene (content hash), so same dt, each metric and the force history.

    An agreement counts only where both engines' metric is converged in dt (:func:`dt_status`): otherwise
    the verdict is "agree, not converged" (engines that integrate the same equation agree at any dt)."""
    rows = []
    if metrics.empty:
        return pd.DataFrame(rows)
    base = metrics[metrics["variant"] == ""]
    status = dt_status(base)
    for scene_hash, g in base.groupby("scene"):
        engines = sorted(g["engine"].unique())
        if len(engines) < 2:
            continue
        where = (g["scenario"].iloc[0], g["dt"].iloc[0], g["series"].iloc[0])
        ref_engine = next(iter(reference_engines(engines)), engines[0])
        by_metric = {m: dict(zip(sub["engine"], sub["value"])) for m, sub in g.groupby("metric")}
        for metric in AGREEMENT_METRICS:
            vals = by_metric.get(metric, {})
            for e in engines:
                if e == ref_engine or e not in vals or ref_engine not in vals:
                    continue
                rows.append(_agree_row(where, metric, e, ref_engine, vals[e], vals[ref_engine]))
        rows += _curve_agreement(outcomes, curves, scene_hash, where, engines, ref_engine)
    out = pd.DataFrame(rows)
    if not out.empty:
        flags = _scene_flags(base)
        out["approximated"] = [flags.get((r.series, r.engine), "") for r in out.itertuples()]
        out = _with_convergence(out, status)
    return out


def dt_status(metrics: pd.DataFrame) -> dict:
    """(series, engine, metric, dt) -> :func:`~demxval.metrics.convergence.dt_convergence`'s row for the
    harness-mapping runs of each timestep series, judged by :data:`~.tolerances.CONVERGED_IN_DT`.

    A series is every run of one physical scene (:func:`~demxval.metrics.contact.timestep_series`), however
    it came to be; each row's ``how`` names the runs its verdict rests on (the finer run, or the two coarser
    ones of a Richardson triple)."""
    out = {}
    for (series, engine, metric), g in metrics.groupby(["series", "engine", "metric"]):
        tol = CONVERGED_IN_DT.get(metric)
        g = g[np.isfinite(g["value"].astype(float))].drop_duplicates("dt")
        if tol is None or g.empty:
            continue
        names = dict(zip(g["dt"].astype(float), g["scenario"]))
        for r in dt_convergence(g["dt"].to_numpy(), g["value"].to_numpy(float), tol.rel):
            if r["against"]:
                runs = ", ".join(f"{names[d]} (dt = {d:.3g} s)" for d in r["against"])
                r = {**r, "how": f"{r['how']} against {runs}"}
            out[(series, engine, metric, r["dt"])] = r
    return out


def _converged(status: dict, r, engine: str) -> dict:
    metric = ("max_normal_force" if r.quantity.startswith("force history") else
              "max_overlap" if r.quantity.startswith("overlap history") else r.quantity)
    found = status.get((r.series, engine, metric, float(r.dt)), {"converged": None, "error_estimate": math.nan})
    if found["converged"] is None:  # one dt, or the finest of two: nothing to tell convergence by
        return {**found, "how": "unknown (no run at dt/2, nor two coarser ones)"}
    return found


def _with_convergence(agree: pd.DataFrame, status: dict) -> pd.DataFrame:
    """Each agreement row with whether both engines are converged in dt, how it was told, and the verdict
    "agree, not converged" where either is not (or it cannot be told)."""
    conv, est, how, verdicts = [], [], [], []
    for r in agree.itertuples():
        both = [_converged(status, r, e) for e in (r.engine, r.against)]
        ok = all(b["converged"] is True for b in both)
        conv.append(ok)
        est.append(max((b["error_estimate"] for b in both), key=lambda x: -1 if not math.isfinite(x) else x))
        how.append("; ".join(f"{e}: {b['how']}" + (f" {b['error_estimate']:.2g}" if math.isfinite(b["error_estimate"])
                                                    else "") for e, b in zip((r.engine, r.against), both)))
        verdicts.append("agree, not converged" if r.verdict == "agree" and not ok else r.verdict)
    tol = [CONVERGED_IN_DT[q].rel for q in agree["quantity"]]
    return agree.assign(verdict=verdicts, converged=conv, dt_error_estimate=est, dt_tolerance=tol, converged_how=how)


def _scene_flags(metrics: pd.DataFrame) -> dict:
    """(series, engine) -> the approximated features of its runs, joined."""
    return {key: ", ".join(sorted({f for a in g if a for f in a.split(", ")}))
            for key, g in metrics.groupby(["series", "engine"])["approximated"]}


def agreement_summary(agree: pd.DataFrame) -> pd.DataFrame:
    """Largest difference over the timesteps, per scene, quantity and engine."""
    if agree.empty:
        return agree
    agree = agree.assign(abs_difference=agree["rel_difference"].abs())
    idx = agree.groupby(["series", "quantity", "engine"])["abs_difference"].idxmax()
    out = agree.loc[idx, ["scenario", "quantity", "engine", "against", "dt", "rel_difference",
                          "tolerance", "verdict", "dt_error_estimate", "dt_tolerance", "converged_how", "approximated"]]
    return out.rename(columns={"dt": "at dt", "rel_difference": "largest rel. difference"})


def _agree_row(where, metric, e, ref_engine, a: float, b: float) -> dict:
    """Engine ``e``'s value ``a`` against the reference engine's ``b``, judged by the quantity's tolerance
    (:data:`~.tolerances.AGREEMENT`: relative, or absolute where it says so)."""
    scene, dt, series = where
    tol = AGREEMENT[metric]
    diff = a - b if tol.absolute else relative_error(a, b)
    return {"scenario": scene, "dt": dt, "series": series, "quantity": metric, "engine": e, "against": ref_engine,
            "value": a, "against_value": b, "rel_difference": diff, "tolerance": tol.rel,
            "tolerance_name": tol.name, "verdict": "agree" if tol.holds(diff) else "disagree"}


def _curve_agreement(outcomes, curves, scene_hash, where, engines, ref_engine) -> list[dict]:
    """max |X_e(step) - X_ref(step)| / max |X_ref| over the steps both recorded, for the force and the overlap."""
    by_engine = {}
    for i, o in enumerate(outcomes):
        if i in curves and not o.variant and o.scenario.content_hash() == scene_hash:
            df = o.results.particles
            by_engine[o.engine] = (df[df["id"] == 0]["step"].to_numpy(), curves[i])
    rows = []
    if ref_engine not in by_engine:
        return rows
    s_ref, c_ref = by_engine[ref_engine]
    for e in engines:
        if e == ref_engine or e not in by_engine:
            continue
        s_e, c_e = by_engine[e]
        common, ia, ib = np.intersect1d(s_ref, s_e, return_indices=True)
        for key, name in (("force", "force history (max over steps)"), ("delta", "overlap history (max over steps)")):
            x_ref, x_e = np.asarray(c_ref[key], float), np.asarray(c_e[key], float)
            if len(common) == 0 or not np.isfinite(x_ref).any() or not np.isfinite(x_e).any():
                continue
            diff = float(np.nanmax(np.abs(x_e[ib] - x_ref[ia])) / np.nanmax(np.abs(x_ref)))
            row = _agree_row(where, name, e, ref_engine, math.nan, math.nan)
            rows.append({**row, "rel_difference": diff, "verdict": "agree" if AGREEMENT[name].holds(diff) else "disagree"})
    return rows


def convergence(metrics: pd.DataFrame) -> pd.DataFrame:
    """Observed order of each metric per scene and engine, from its timestep series (>= 3 dt)."""
    rows = []
    if metrics.empty:
        return pd.DataFrame(rows)
    base = metrics[(metrics["variant"] == "") & ~metrics["metric"].isin(OBLIQUE_METRICS)
                   & np.isfinite(metrics["rel_error"].astype(float))]
    for (_, engine, metric), g in base.groupby(["series", "engine", "metric"]):
        if g["dt"].nunique() < 3:
            continue
        order = observed_order(g["dt"].to_numpy(), g["rel_error"].to_numpy())
        finest = g.loc[g["dt"].idxmin()]
        rows.append({"scenario": finest["scenario"], "engine": engine, "metric": metric, "observed_order": order,
                     "error_at_finest_dt": finest["rel_error"], "finest_steps_per_contact": finest["steps_per_contact"]})
    return pd.DataFrame(rows)


def native_table(metrics: pd.DataFrame) -> pd.DataFrame:
    """Restitution with the harness's mapping beside each engine's native restitution input, per scene
    run with the ``native_damping`` variant (same dt)."""
    if metrics.empty:
        return pd.DataFrame()
    r = metrics[metrics["metric"] == "normal_restitution"]
    rows = []
    for (series, engine), g in r.groupby(["series", "engine"]):
        native = g[g["variant"] == "native_damping"]
        if native.empty:
            continue
        mapped = g[(g["variant"] == "") & g["dt"].isin(native["dt"])]["value"]
        requested = native["requested"].iloc[0]
        rows.append({"scenario": native["scenario"].iloc[0], "engine": engine, "requested": requested,
                     "mapped": mapped.iloc[0] if len(mapped) else math.nan, "native input": native["value"].iloc[0],
                     "mapped error": relative_error(mapped.iloc[0], requested) if len(mapped) else math.nan,
                     "native error": relative_error(native["value"].iloc[0], requested)})
    return pd.DataFrame(rows)


def _force_plots(outcomes, runs, curves, refs) -> str:
    """F(t) and F(delta) of each scene (its finest dt per engine) against the reference; family members
    are drawn as their family's curves instead."""
    out = []
    series = dict.fromkeys(timestep_series(o.scenario) for o in outcomes if o.scenario.meta.family is None)
    for key in series:
        finest = {}
        for i, o in enumerate(outcomes):
            if i in curves and not o.variant and timestep_series(o.scenario) == key:
                if o.engine not in finest or o.scenario.dt < outcomes[finest[o.engine]].scenario.dt:
                    finest[o.engine] = i
        if not finest:
            continue
        first = outcomes[next(iter(finest.values()))].scenario
        ref = refs.get(first.content_hash())
        theory = ({"t": ref.history.t, "delta": ref.history.delta, "force": ref.history.force} if ref is not None
                  else {"t": np.array([0.0, 1e-30]), "delta": np.full(2, np.nan), "force": np.full(2, np.nan)})
        order = reference_order(finest)
        out.append(html.figure(plots.force_histories(first.meta.name, {e: curves[finest[e]] for e in order}, theory)))
    return "".join(out) or "<p>No engine produced a force history.</p>"


def _families(metrics: pd.DataFrame) -> str:
    """Each family as curves (the metric against the swept value, per engine, reference beside it) and a table."""
    if metrics.empty or not (metrics["family"] != "").any():
        return ""
    fam = metrics[(metrics["family"] != "") & (metrics["variant"] == "")]
    parts = []
    for name, g in fam.groupby("family", sort=False):
        label = g["swept_label"].iloc[0]
        parts.append(f"<h3>{html.esc(name)}: against {html.esc(label)}</h3>"
                     + html.figure(plots.family_curves(g, name, label))
                     + html.details(f"{name}: every member", html.table(_readable(g.sort_values(
                         ["metric", "engine", "swept"])[["scenario", "engine", "swept", "swept_other", "metric", "value",
                                                        "reference", "rel_error", "verdict", "why", "unit"]]).drop(
                         columns="unit").rename(columns={"swept": label}))))
    return "".join(parts)


def _reference_table(refs: dict, metrics: pd.DataFrame) -> pd.DataFrame:
    """Each reference the report uses, where it holds, and the scenes outside it."""
    holds = {v.reference: v.holds for ref in refs.values() for v in ref.validity.values()}
    outside = metrics[metrics["verdict"] == "no reference"] if not metrics.empty else metrics
    rows = []
    for name, text in holds.items():
        scenes = sorted({r.scenario for r in outside.itertuples() if str(r.why).startswith(name)})
        rows.append({"reference": name, "holds": text, "scenes outside": ", ".join(scenes)})
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class PairsResult:
    """What the pairs study and the user study (``demxval run``) hand the pair report.

    Everything is drawn from the outcomes themselves (any scene, library or not): the same scene at
    several dt is a timestep series, a family's members (``meta.family``) are one curve. What the
    engines are is given, never discovered by the report.

    Attributes
    ----------
    outcomes : tuple
        Every run of two-body scenes (``Outcome``), in the order run.
    engines : tuple of str
        The engines asked for (a row each in the engine table, even one that ran nothing).
    title : str
        The page's title.
    engine_infos : dict
        Engine -> ``EngineInfo`` (version, or why it is missing); an engine without one shows the
        version its runs recorded.
    capabilities : dict
        Feature -> engine -> support text, as the adapters declare them.
    limits : tuple of dict
        One dict per declared limit.
    """

    outcomes: tuple
    engines: tuple[str, ...]
    title: str
    engine_infos: dict = field(default_factory=dict)
    capabilities: dict = field(default_factory=dict)
    limits: tuple = ()


def write_pair_report(result: PairsResult, out: Path) -> Path:
    """Render a :class:`PairsResult`: analyse its outcomes and write report.html, results.json,
    results.csv into ``out``."""
    outcomes, engines = list(result.outcomes), list(result.engines)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs, metrics, extra = analyse(outcomes)
    agree = agreement(outcomes, metrics, extra["curves"])
    conv = convergence(metrics)
    native = native_table(metrics)
    machine = machine_info()
    engine_rows = _engine_rows(engines, result.engine_infos, outcomes)
    caps = pd.DataFrame([{"feature": f, **r} for f, r in result.capabilities.items()])
    limits = pd.DataFrame(list(result.limits))
    tols = pd.DataFrame([{"name": t.name, "relative": t.rel, "applies to": t.applies, "why": t.why} for t in ALL])
    refs = _reference_table(extra["references"], metrics)
    tables = {"runs": runs, "metrics": metrics, "agree": agree, "conv": conv, "native": native,
              "engines": engine_rows, "caps": caps, "limits": limits, "tols": tols, "refs": refs}
    sections = _sections(outcomes, tables, machine, extra)
    first = summary_rows(metrics, agree, runs)
    (out / "report.html").write_text(html.page(result.title, sections, summary.first_screen(first, _intro(metrics))))
    csv_rows(metrics, runs).to_csv(out / "results.csv", index=False, float_format="%.17g")
    payload = {"machine": machine, "engines": engine_rows.to_dict("records"),
               "tolerances": tols.to_dict("records"), "references": refs.to_dict("records"),
               "runs": runs.to_dict("records"), "metrics": metrics.to_dict("records"),
               "agreement": agree.to_dict("records"), "convergence": conv.to_dict("records"),
               "native_restitution": native.to_dict("records"), "capabilities": caps.to_dict("records"),
               "limits": limits.to_dict("records"), summary.KEY: first.to_dict("records")}
    write_results(out / "results.json", payload)
    return out / "report.html"


#: run statuses with nothing started (an engine not installed, a scene it does not support): not a run
NOT_RUN = ("unsupported", "not installed")


def csv_rows(metrics: pd.DataFrame, runs: pd.DataFrame) -> pd.DataFrame:
    """results.csv: every metric row, and a row for each run that gave none (it failed, blew up, timed out,
    could not be read or measured), with its status as the verdict and its message as why; a run that was
    never started (:data:`NOT_RUN`) has none."""
    if runs.empty:
        return metrics
    measured = set(zip(metrics["run"], metrics["variant"])) if not metrics.empty else set()
    unmeasured = np.array([(r, v) not in measured for r, v in zip(runs["run"], runs["variant"])], dtype=bool)
    bare = runs[~runs["status"].isin(NOT_RUN).to_numpy() & unmeasured]
    if bare.empty:
        return metrics
    extra = bare.assign(metric="", verdict=bare["status"], why=bare["message"])
    return pd.concat([metrics, extra[[c for c in extra.columns if metrics.empty or c in metrics.columns]]],
                     ignore_index=True)


def summary_rows(metrics: pd.DataFrame, agree: pd.DataFrame, runs: pd.DataFrame) -> pd.DataFrame:
    """The first screen's rows (:mod:`.summary`): each metric against theory, each agreement between engines,
    each run that did not end "ok"; grouped by family (its members are one curve) or scene."""
    theory = summary.from_table(metrics, lambda r: r["family"] or r["scenario"], "metric", "rel_error", "tolerance")
    engines = summary.from_table(
        agree, "scenario", summary.versus, "rel_difference", "tolerance",
        reason=lambda r: summary.reason_for(r["verdict"], r["approximated"], "",
                                            r["converged_how"] if "not converged" in r["verdict"] else ""))
    return summary.rows_frame([theory, stated_rows(metrics), engines, unreferenced_disagreements(metrics, agree),
                               summary.from_runs(runs)])


def stated_rows(metrics: pd.DataFrame) -> pd.DataFrame:
    """First-screen rows of the tolerances the scenes state (``[[tolerances]]``): the verdict each gives, with
    the harness's verdict on the same number in the reason."""
    if metrics.empty or "stated_verdict" not in metrics:
        return summary.rows_frame([])
    st = metrics[metrics["stated_verdict"] != ""]
    return summary.from_table(
        st, lambda r: r["family"] or r["scenario"], lambda r: f"{r['metric']} (stated tolerance)", "stated_miss",
        "stated_tolerance", verdict="stated_verdict",
        reason=lambda r: (f"{r['stated_kind']} {r['stated_tolerance']:g} stated by the scene ({r['stated_source']}); "
                          f"the harness's {r['tolerance_name']} ({r['tolerance']:g} relative) gives {r['verdict']}"))


def unreferenced_disagreements(metrics: pd.DataFrame, agree: pd.DataFrame) -> pd.DataFrame:
    """One failing first-screen row per scene and quantity that has no reference and on which engines disagree:
    there, the disagreement is the result ("engines disagree, no reference: e_t 0.950 .. 0.714").

    Counted for no engine in particular (engine ''): none is known to be right."""
    if agree.empty or metrics.empty:
        return summary.rows_frame([])
    base = metrics[metrics["variant"] == ""]
    unref = base.groupby(["scenario", "metric"])["verdict"].agg(lambda v: set(v) == {"no reference"})
    rows = []
    for (scene, quantity), g in agree[agree["verdict"] == "disagree"].groupby(["scenario", "quantity"], sort=False):
        if not unref.get((scene, quantity), False):
            continue
        vals = base[(base["scenario"] == scene) & (base["metric"] == quantity)]
        order = reference_order(vals["engine"])
        by = dict(zip(vals["engine"], vals["value"].astype(float)))
        ref = by[g["against"].iloc[0]]
        far = max(by.values(), key=lambda v: abs(v - ref))
        worst = g.loc[g["rel_difference"].abs().idxmax()]
        each = ", ".join(f"{e} {by[e]:.3g}" for e in order)
        rows.append({"engine": "", "group": vals["family"].iloc[0] or scene, "metric": quantity, "verdict": "disagree",
                     "miss": worst["rel_difference"], "tolerance": worst["tolerance"],
                     "reason": f"engines disagree, no reference: {SHORT.get(quantity, quantity)} {ref:.3g} .. {far:.3g} "
                               f"({each}; {scene})"})
    return summary.rows_frame(rows)


def _engine_rows(engines, infos, outcomes) -> pd.DataFrame:
    rows = []
    for e in engines:
        mine = [o for o in outcomes if o.engine == e]
        info = (infos or {}).get(e)
        if info is not None:
            version, found = (info.version, "found") if info.available else ("", info.missing)
        else:  # not given: what its runs recorded
            version = next((o.record.version for o in mine if o.record.version), "")
            found = "found" if version else ""
        rows.append({"engine": e, "version": version, "status": found, "runs": len(mine),
                     "ok": sum(o.record.status == Status.OK for o in mine)})
    return pd.DataFrame(rows)


def _variant_section(metrics: pd.DataFrame, native: pd.DataFrame) -> str:
    """Each engine's native inputs or default geometry beside the harness's mapping, same scene and dt."""
    parts = ["<p>Restitution with the harness's mapping and with each engine's own restitution input "
             "(same scene, same dt):</p>" + html.table(native, None)] if not native.empty else []
    var = metrics[metrics["variant"] != ""]
    for (scene, variant), g in var.groupby(["scene", "variant"]):
        if variant == "native_damping":
            continue
        mapped = metrics[(metrics["scene"] == scene) & (metrics["variant"] == "") & metrics["engine"].isin(g["engine"])]
        both = pd.concat([mapped, g])[["scenario", "engine", "variant", "metric", "value", "reference", "rel_error",
                                       "verdict", "unit"]].sort_values(["engine", "metric", "variant"])
        parts.append(f"<p>{html.esc(g['scenario'].iloc[0])}: the harness's mapping against the variant "
                     f"<code>{html.esc(variant)}</code>:</p>" + html.table(_readable(both).drop(columns="unit")))
    return "".join(parts)


def _series(metrics: pd.DataFrame) -> pd.DataFrame:
    """Metric rows of the timestep series: scenes run at more than one dt (harness mapping, peak metrics)."""
    if metrics.empty:
        return metrics
    base = metrics[(metrics["variant"] == "") & metrics["metric"].isin(["contact_duration", "max_overlap", "max_normal_force"])]
    several = base.groupby("series")["dt"].nunique()
    return base[base["series"].isin(several[several > 1].index)]


def _intro(metrics: pd.DataFrame) -> str:
    if metrics.empty:
        return "<p>No engine produced results.</p>"
    return ("<p><i>info</i> rows are not judged (no tolerance); <i>no reference</i> rows are outside the "
            "domain of every reference the harness has (the row says why, and no error is computed against a "
            "number that does not hold); <i>too coarse</i> rows are at a timestep where even an exact "
            "second-order engine misses the tolerance and the miss is within what that timestep explains (the row "
            "says which dt does not); a miss beyond any timestep error at that dt is a FAIL; <i>approximated</i> "
            "rows come from an engine that approximates a feature the scene uses; <i>agree, not converged</i>: "
            "engines agree at a timestep where their result still moves beyond the metric's tolerance from dt to "
            "dt/2 (or cannot be shown not to): not counted as agreement. Details below, folded.</p>")


def _problems(outcomes, runs: pd.DataFrame) -> str:
    """Runs that failed, could not be measured, or were measured in part: status, why, what to change, log tail."""
    bad = runs[(runs["status"] != "ok") | (runs["message"].astype(str) != "")] if not runs.empty else runs
    if bad.empty:
        return ""
    tails = "".join(f"<h3>{html.esc(o.engine)} {html.esc(o.scenario.meta.name)}: {html.esc(o.record.status)}</h3>"
                    f"<p>{html.esc(o.record.message)}</p><pre>{html.esc(o.record.log_tail)}</pre>"
                    for o in outcomes if o.record.status != "ok" and o.record.log_tail)
    return html.table(bad[["scenario", "engine", "variant", "dt", "status", "message"]], None) + tails


#: the columns of a metric table, in reading order (value and reference carry their unit in the cell)
METRIC_COLS = ["scenario", "engine", "variant", "steps_per_contact", "metric", "value", "reference", "rel_error",
               "tolerance", "verdict", "why", "loop_time", "approximated", "run"]
VALUE_HEAD = "{} [unit of the metric]"


def _readable(df: pd.DataFrame) -> pd.DataFrame:
    """Metric rows for reading: value and reference at their reading prefix with the metric's unit in the cell."""
    out = df.copy()
    for col in ("value", "reference"):
        if col in out:
            out[col] = [units.fmt_si(v, u) for v, u in zip(out[col], df["unit"])]
    return out.rename(columns={c: VALUE_HEAD.format(c) for c in ("value", "reference")})


def _by_scene(df: pd.DataFrame, cols: list[str], verdict_col: str | None = "verdict") -> str:
    """A metric table folded per scene (family members under their family)."""
    group = df["family"].where(df["family"] != "", df["scenario"]) if "family" in df else df["scenario"]
    shown = _readable(df[[c for c in cols if c in df] + ["unit"]]).drop(columns="unit").assign(scene=group.values)
    return html.grouped(shown, "scene", verdict_col)


def _timing(series: pd.DataFrame, runs: pd.DataFrame, conv: pd.DataFrame) -> str:
    """Error against the engine's own loop time (start-up apart; the stability report's work-precision
    plot, one per scene) and against dt, the start-up per engine and the observed orders."""
    from .stability_plots import work_precision

    figs = "".join(html.figure(work_precision(g.assign(error=g["rel_error"]), f"{name}: error against Hertz"))
                   for name, g in series.groupby("scenario", sort=False))
    ok = runs[runs["status"] == "ok"]
    startup = ok.groupby("engine")[["startup_time", "loop_time", "wall_time"]].median().reset_index()
    note = ("<p>Cost is the engine's own loop time (LIGGGHTS and LAMMPS print it; YADE and pybullet time their "
            "loop); start-up (process, imports, reading the deck) is apart, median per engine over its pair runs:</p>")
    return (figs + html.figure(plots.error_vs(series, "dt", "timestep [s]")) + note + html.table(startup, None)
            + html.table(conv, None))


def _theory_sections(outcomes, t: dict, extra) -> list:
    S = html.Section
    metrics = t["metrics"]
    plain = (metrics["variant"] == "") & ~metrics["metric"].isin(OBLIQUE_METRICS)
    judged = metrics[plain & metrics["verdict"].isin(["pass", "FAIL", "too coarse"])]
    sec = [S("Metrics against theory (judged rows, per scene)", _by_scene(judged, METRIC_COLS), True)]
    unref = metrics[metrics["verdict"] == "no reference"]
    if not unref.empty:
        sec.append(S("Metrics without a reference, and why",
                     _by_scene(unref, ["scenario", "engine", "metric", "value", "why"], None), True))
    stated = metrics[metrics["stated_verdict"] != ""] if "stated_verdict" in metrics else metrics.iloc[:0]
    if not stated.empty:
        sec.append(S("Tolerances the scenes state, beside the harness's (verdict by each)",
                     _by_scene(stated, ["scenario", "engine", "metric", "value", "reference", "rel_error", "tolerance",
                                        "verdict", "stated_miss", "stated_tolerance", "stated_kind", "stated_verdict",
                                        "stated_source"], "stated_verdict"), True))
    families = _families(metrics)
    if families:
        sec.append(S("Families (the metric against the varied quantity)", families, True))
    sec.append(S("Force histories against theory, and their residuals",
                 _force_plots(outcomes, t["runs"], extra["curves"], extra["references"]), True))
    obl = metrics[metrics["metric"].isin(OBLIQUE_METRICS)]
    if not obl.empty:
        sec.append(S("Oblique and spinning impacts against rigid-body theory", _by_scene(obl, METRIC_COLS + ["regime"]),
                     True))
    series = _series(metrics)
    if not series.empty:
        sec.append(S("Error against the engine's run time", _timing(series, t["runs"], t["conv"]), True))
    return sec


def _sections(outcomes, t: dict, machine, extra):
    S = html.Section
    metrics = t["metrics"]
    sec = [S("Engines and machine", html.table(t["engines"], None) + html.table(pd.DataFrame([machine]), None), True)]
    if not metrics.empty:
        sec += _theory_sections(outcomes, t, extra)
    if not t["native"].empty or (not metrics.empty and (metrics["variant"] != "").any()):
        sec.append(S("What the harness's mappings are worth", _variant_section(metrics, t["native"]), True))
    if not t["agree"].empty:
        sec.append(S("Agreement between engines",
                     "<p>Same scene, same dt; the largest difference over the timesteps; counted only where both "
                     "engines are converged in dt.</p>" + html.table(agreement_summary(t["agree"])), True))
    problems = _problems(outcomes, t["runs"])
    if problems:
        sec.append(S("Runs that did not complete, or could not be measured in full", problems, True))
    if not t["refs"].empty:
        sec.append(S("References and where they hold", html.table(t["refs"], None), True))
    sec.append(S("Capabilities (engine x feature)", html.table(t["caps"], None), True))
    sec.append(S("Engine limits", html.table(t["limits"], None), True))
    sec.append(S("Tolerances and why", html.table(t["tols"], None), True))
    if not metrics.empty:
        sec.append(S("All metric rows (per scene)", _by_scene(metrics, ["scenario", "engine", "variant",
                     "steps_per_contact", "metric", "value", "reference", "rel_error", "verdict", "loop_time", "run"]),
                     True))
    return sec
