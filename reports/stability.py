"""The stability report: stability maps, double against extended precision, work precision and the
cost of accuracy per engine (``demxval report --suite stability``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..metrics.contact import compare, measure_contact, reference_for
from ..metrics.convergence import cost_to_reach, observed_order
from . import html, summary
from .provenance import machine_info
from .results_json import write_results
from .tolerances import HEALTH

#: error levels of the cost table (relative)
LEVELS = (1e-2, 1e-3)
#: a packing series cannot resolve an error level below this many standard errors of its seed means
NOISE_SE = 2.0
#: Hertz metrics of the pair work precision (restitution against 1: the pair is elastic)
PAIR_METRICS = ("contact_duration", "max_overlap", "max_normal_force", "normal_restitution")
PACKING_METRICS = ("packing_fraction", "coordination")
MODULI_METRICS = ("constrained_modulus", "shear_modulus")


# ============================================================================ stability maps
def map_table(searches) -> pd.DataFrame:
    """One row per search: the bracket of the critical dt in T_R and in T_c, and why it blew up."""
    return pd.DataFrame([s.row() for s in searches])


def map_points(searches) -> pd.DataFrame:
    """Every run of every search."""
    return pd.DataFrame([{"family": s.family, "value": s.value, "engine": s.engine + (f"[{s.variant}]" if s.variant
                                                                                      else ""), **p}
                         for s in searches for p in s.points])


# ============================================================================ precision
def precision_table(outcomes) -> pd.DataFrame:
    """YADE double against float128, same scene and dt: each contact metric and its relative difference."""
    by = {}
    for o in outcomes:
        if o.ok:
            by[(o.scenario.content_hash(), o.variant)] = o
    rows = []
    for (key, variant), o in sorted(by.items(), key=lambda kv: kv[1].scenario.dt):
        quad = by.get((key, "float128"))
        if variant is not None or quad is None:
            continue
        a, b = _contact(o), _contact(quad)
        for name in PAIR_METRICS:
            if name in a and name in b:
                diff = (a[name] - b[name]) / abs(b[name]) if b[name] else math.nan
                rows.append({"scenario": o.scenario.meta.name, "dt_rayleigh": o.scenario.dt / o.scenario.rayleigh_time(),
                             "metric": name, "double": a[name], "float128": b[name], "rel_difference": diff,
                             "loop_time_double": o.record.loop_time, "loop_time_float128": quad.record.loop_time})
    return pd.DataFrame(rows)


def _contact(o) -> dict:
    try:
        return {m.name: m.value for m in measure_contact(o.scenario, o.results).measurements}
    except (ValueError, KeyError):
        return {}


# ============================================================================ work precision
def pair_work(outcomes) -> pd.DataFrame:
    """Per engine and steps per contact: the errors against closed-form Hertz and the loop time
    (median over the repetitions; their spread and count beside it)."""
    rows, refs = [], {}
    for o in outcomes:
        if not o.ok:
            continue
        sc = o.scenario
        ref = refs.setdefault(sc.timestep.fraction, reference_for(sc))
        try:
            errs = {c.name: c.relative_error for c in compare(measure_contact(sc, o.results), ref)
                    if c.name in PAIR_METRICS}
        except (ValueError, KeyError):
            continue
        rows.append({"engine": o.engine, "steps_per_contact": round(sc.hertz_time() / sc.dt), "dt": sc.dt,
                     **{f"error_{k}": v for k, v in errs.items()},
                     "error": max(abs(v) for v in errs.values()), "loop_time": o.record.loop_time,
                     "startup_time": (o.record.wall_time or math.nan) - (o.record.loop_time or math.nan),
                     "run": o.key})
    if not rows:
        return pd.DataFrame()
    df = pd.DataFrame(rows)
    agg = df.groupby(["engine", "steps_per_contact"], as_index=False).agg(
        dt=("dt", "first"), error=("error", "first"), error_spread=("error", lambda x: float(np.ptp(x))),
        loop_time=("loop_time", "median"), loop_time_min=("loop_time", "min"), loop_time_max=("loop_time", "max"),
        startup_time=("startup_time", "median"), repetitions=("run", "count"),
        **{f"error_{k}": (f"error_{k}", "first") for k in PAIR_METRICS if f"error_{k}" in df})
    return agg.assign(kind="pair", metric="hertz (worst of t_c, delta_max, F_max, e)")


def staged_values(outcomes, kind: str) -> pd.DataFrame:
    """Per good run of a packing or moduli series: engine, dt [T_R], seed, loop time and the metrics."""
    from ..metrics.moduli import measure_moduli
    from ..metrics.packing import measure_packing

    rows = []
    for o in outcomes:
        if not o.ok:
            continue
        try:
            if kind == "moduli":
                vals = {m.name: m.value for m in measure_moduli(o.scenario, o.results)}
            else:
                vals = measure_packing(o.scenario, o.results).values()
        except (ValueError, KeyError):
            continue
        seed = o.scenario.sources[0].get("seed") if o.scenario.sources else None
        names = MODULI_METRICS if kind == "moduli" else PACKING_METRICS
        rows += [{"kind": kind, "engine": o.engine, "fraction": o.scenario.timestep.fraction, "seed": seed,
                  "metric": k, "value": vals[k], "loop_time": o.record.loop_time, "run": o.key}
                 for k in names if k in vals]
    return pd.DataFrame(rows)


def against_finest(values: pd.DataFrame) -> pd.DataFrame:
    """Per engine and metric, each dt's mean (over seeds) against the finest dt's: relative error,
    its standard error (seed spread), loop time, and the observed order of the error in dt."""
    if values.empty:
        return values
    rows = []
    for (kind, engine, metric), g in values.groupby(["kind", "engine", "metric"]):
        by = g.groupby("fraction").agg(mean=("value", "mean"), sd=("value", "std"), n=("value", "count"),
                                       loop_time=("loop_time", "median")).reset_index()
        if len(by) < 2:
            continue
        fine = by.loc[by["fraction"].idxmin()]
        err = (by["mean"] - fine["mean"]) / abs(fine["mean"])
        sem = np.sqrt((by["sd"].fillna(0) ** 2 / by["n"]) + (0.0 if np.isnan(fine["sd"]) else fine["sd"] ** 2 / fine["n"]))
        coarse = by["fraction"] > fine["fraction"]
        order = observed_order(by["fraction"][coarse].to_numpy(), err[coarse].to_numpy())
        for k, r in by.iterrows():
            rows.append({"kind": kind, "engine": engine, "metric": metric, "fraction": r["fraction"],
                         "seeds": int(r["n"]), "mean": r["mean"], "error": err[k],
                         "error_sem": sem[k] / abs(fine["mean"]), "loop_time": r["loop_time"],
                         "finest": r["fraction"] == fine["fraction"], "observed_order": order})
    return pd.DataFrame(rows)


def cost_table(pairs: pd.DataFrame, staged: pd.DataFrame) -> pd.DataFrame:
    """Loop time each engine needs to reach each error level, per kind and metric, and its rank there."""
    rows = []
    series = []
    if not pairs.empty:
        series += [("pair", e, g["metric"].iloc[0], g.sort_values("steps_per_contact"))
                   for e, g in pairs.groupby("engine")]
    if not staged.empty:
        coarse = staged[~staged["finest"]]
        series += [(k, e, m, g.sort_values("fraction", ascending=False))
                   for (k, e, m), g in coarse.groupby(["kind", "engine", "metric"])]
    for kind, engine, metric, g in series:
        noise = NOISE_SE * float(np.nanmedian(g["error_sem"])) if "error_sem" in g else 0.0
        for level in LEVELS:
            cost, how = cost_to_reach(g["loop_time"].to_numpy(float), g["error"].to_numpy(float), level)
            if level <= noise:
                cost, how = math.nan, f"below the seed noise ({NOISE_SE:g} standard errors = {noise:.1e})"
            rows.append({"kind": kind, "metric": metric, "level": level, "engine": engine, "loop_time": cost,
                         "how": how, "best_error": float(np.nanmin(np.abs(g["error"]))), "noise": noise})
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    df["rank"] = df.groupby(["kind", "metric", "level"])["loop_time"].rank(method="min")
    return df.sort_values(["kind", "metric", "level", "rank", "engine"]).reset_index(drop=True)


# ============================================================================ the report
@dataclass(frozen=True)
class StabilityResult:
    """What the stability study hands its report (``demxval.studies.stability``).

    Attributes
    ----------
    searches : tuple
        One bracket search per family member and engine (``Search``: family, value, engine, the probes'
        outcomes and the bracket found).
    maps, precision, pairs, packings, moduli : tuple
        The outcomes of each part: the maps' probes, double against extended precision, the pair and
        the staged work-precision series.
    repetitions : int
        Timing repetitions per pair timestep (the loop time shown is their median).
    search : dict
        How the maps searched: ``start`` [T_R], ``factor``, ``dt_range`` [T_R], ``refinements``.
    """

    searches: tuple
    maps: tuple
    precision: tuple
    pairs: tuple
    packings: tuple
    moduli: tuple
    repetitions: int
    search: dict


def analyse(result: StabilityResult) -> dict[str, pd.DataFrame]:
    """Every table of the report."""
    staged = pd.concat([staged_values(result.packings, "packing"), staged_values(result.moduli, "moduli")],
                       ignore_index=True)
    pairs = pair_work(result.pairs)
    finest = against_finest(staged)
    runs = run_table(result)
    return {"maps": map_table(result.searches), "points": map_points(result.searches),
            "precision": precision_table(result.precision), "pairs": pairs, "staged": finest,
            "cost": cost_table(pairs, finest), "runs": runs, "failed": _failed(runs)}


def run_table(result: StabilityResult) -> pd.DataFrame:
    """Every run of the study: part, scene, engine, variant, status, loop and wall time, run key."""
    rows = []
    for part in ("maps", "precision", "pairs", "packings", "moduli"):
        for o in getattr(result, part):
            rows.append({"part": part, "scenario": o.scenario.meta.name, "engine": o.engine, "variant": o.variant or "",
                         "dt": o.scenario.dt, "status": o.record.status, "message": o.record.message,
                         "flags": "; ".join(o.record.flags), "loop_time": o.record.loop_time,
                         "wall_time": o.record.wall_time, "run": o.key, "reused": o.reused})
    return pd.DataFrame(rows)


def _failed(runs: pd.DataFrame) -> pd.DataFrame:
    """The runs outside the stability searches that did not complete (a blow-up there is no result)."""
    if runs.empty:
        return runs
    return runs[(runs["part"] != "maps") & (runs["status"] != "ok")][["part", "scenario", "engine", "variant",
                                                                      "status", "message"]]


def write_stability_report(result: StabilityResult, engines: list[str], out: Path) -> Path:
    """report.html, results.json and results.csv (the stability maps) of a stability study."""
    from . import stability_plots as sp

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = analyse(result)
    machine = machine_info()
    reps = result.repetitions
    sections = _sections(t, result, machine, reps, sp)
    rows = summary_rows(t)
    (out / "report.html").write_text(html.page("demxval: stability and the cost of accuracy", sections,
                                               summary.first_screen(rows, _intro(t))))
    t["maps"].to_csv(out / "results.csv", index=False, float_format="%.17g")
    payload = {"machine": machine, "engines": engines, "repetitions": reps,
               "health_bounds": [{"name": b.name, "bound": b.rel, "applies": b.applies, "why": b.why} for b in HEALTH],
               **{k: _records(v) for k, v in t.items()}, summary.KEY: _records(rows)}
    write_results(out / "results.json", payload)
    return out / "report.html"


def summary_rows(t) -> pd.DataFrame:
    """The first screen's rows (:mod:`.summary`): each stability search (bracketed, or its bracket open, and
    why), and each run outside the searches that did not complete (a blow-up inside a search is its result)."""
    maps = summary.from_table(
        t["maps"], "family", lambda r: f"critical dt at {r['value']:g}",
        verdict=lambda r: "bracketed" if isinstance(r["critical"], float) and math.isfinite(r["critical"])
        else "open bracket", reason=lambda r: summary.text(r, "note"))
    return summary.rows_frame([maps, summary.from_runs(t["failed"])])


def _records(df: pd.DataFrame) -> list[dict]:
    """A table's rows with every missing or non-finite number as None (valid JSON: no NaN)."""
    return [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}
            for row in df.to_dict("records")]


def _intro(t) -> str:
    maps = t["maps"]
    if maps.empty:
        return "<p>No stability search ran.</p>"
    closed = maps["critical"].notna().sum()
    return (f"<p>{len(maps)} searches of the largest stable timestep ({closed} with a closed bracket); a run is "
            "stable when it passes every health check and unstable when it blew up. Costs are the engine's own "
            "loop time, start-up apart.</p>")


def _sections(t, result, machine, reps, sp) -> list:
    S = lambda title, text: html.Section(title, text, True)  # noqa: E731  (every section folded)
    search = result.search
    maps_cols = ["family", "value", "engine", "stable_max", "unstable_min", "stable_max_hertz", "unstable_min_hertz",
                 "t_hertz_over_t_rayleigh", "runs", "blew_up_by", "note"]
    sec = [S("Machine", html.table(pd.DataFrame([machine]), None) +
             f"<p>Timing repetitions per pair timestep: {reps} (median loop time).</p>")]
    if not t["maps"].empty:
        figs = "".join(html.figure(sp.stability_map(t["maps"], fam)) for fam in dict.fromkeys(t["maps"]["family"]))
        sec.append(S("Stability maps: largest stable dt",
                     f"<p>Bracket [stable_max, unstable_min] in Rayleigh times (and in elastic Hertz contact times "
                     f"at the member's impact speed); search from {search['start']:g} T_R up (or down) by a factor "
                     f"{search['factor']:g} within [{search['dt_range'][0]:g}, {search['dt_range'][1]:g}] T_R, then "
                     f"{search['refinements']} bisections in log(dt).</p>"
                     + html.table(t["maps"][maps_cols], None) + figs))
        sec.append(S("Every stability run", html.table(t["points"][["family", "value", "engine", "fraction", "verdict",
                                                                  "dt_hertz", "steps", "message", "run"]], None)))
    if not t["precision"].empty:
        sec.append(S("Double against extended precision (YADE float128)", html.table(t["precision"], None)))
    if not t["pairs"].empty or not t["staged"].empty:
        sec.append(S("Error against the engine's run time", sp.work_precision_figures(t["pairs"], t["staged"])
                     + html.table(t["pairs"], None) + html.table(t["staged"], None)))
    if not t["cost"].empty:
        sec.append(S("Cost to reach 1 % and 0.1 % error (engine loop time, ranked)", html.table(t["cost"], None)))
    sec.append(S("Health bounds and why", html.table(pd.DataFrame(
        [{"name": b.name, "bound": b.rel, "applies to": b.applies, "why": b.why} for b in HEALTH]), None)))
    if not t["failed"].empty:
        sec.append(S("Runs that did not complete", html.table(t["failed"], None)))
    return sec
