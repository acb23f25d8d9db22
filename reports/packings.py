"""The packings report: packing fraction, coordination, wall stress and equilibrium per engine and
stress; moduli of the shared packings against the paper and effective medium theory; run cost."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..adapters import REFERENCE
from ..metrics.moduli import EMT_EXPONENT, measure_moduli, paper_reference, power_law, shear_record, strain_record
from ..metrics.packing import measure_packing
from ..metrics.protocol import is_moduli, steps_run, stress_of
from ..metrics.theory.emt import walton
from ..metrics.verdict import judge
from .. import derived
from . import html, summary
from .units import fmt_si
from .provenance import machine_info
from .results_json import write_results
from .tolerances import MODULI_ENGINES, PACKING_FRACTION_ENGINES, PACKINGS, WALL_STRESS

PACKING_METRICS = ("packing_fraction", "packing_fraction_core", "packing_fraction_core_box", "coordination",
                   "coordination_nonrattler",
                   "rattler_fraction", "load_bearing_contacts_per_particle", "wall_gap", "axial_stress_contacts",
                   "mean_stress_contacts", "lateral_stress_ratio", "kinetic_elastic_ratio", "unbalanced_force_ratio")
SUMMARY_METRICS = ("packing_fraction", "packing_fraction_core", "packing_fraction_core_box", "coordination",
                   "coordination_nonrattler", "rattler_fraction")
#: core margin of a walled box, in large diameters: the smoke box is 3.1 large diameters wide, so the
#: default two (metrics.packing.core_margin) would leave no core; every box is measured with one
BOX_CORE_DIAMETERS = 1.0
MODULI = ("constrained_modulus", "shear_modulus", "youngs_modulus", "poisson_ratio")


# ============================================================================ per run
def _scene_info(sc) -> dict:
    m = re.search(r"-s(\d+)$", sc.meta.name)
    size = re.sub(r"^(oedo|moduli)-((?:box-)?[a-z]+)-.*$", r"\2", sc.meta.name)  # "ci", "box-ci", ...
    return {"scenario": sc.meta.name, "kind": "moduli" if is_moduli(sc) else "preparation", "size": size,
            "stress": stress_of(sc), "seed": int(m.group(1)) if m else None}


def _steps_run(o) -> int:
    return steps_run(o.scenario, o.results) if o.results is not None else int(o.record.steps or 0)


def run_row(o) -> dict:
    """Status and cost of one run."""
    rec, steps, n = o.record, _steps_run(o), len(o.scenario.particles)
    wall = rec.wall_time or math.nan
    timings = (o.provenance or {}).get("timings", {})
    harness = sum(timings.get(k, 0.0) for k in ("translate", "read"))
    return {**_scene_info(o.scenario), "engine": o.engine, "status": rec.status, "message": rec.message,
            "particles": n, "steps": steps, "wall_time": wall,
            "particle_steps_per_s": n * steps / wall if wall and wall > 0 else math.nan,
            "harness_overhead": harness / timings["engine"] if timings.get("engine") else math.nan,
            "ended_by": ",".join(str(s.get("ended_by", "")) for s in (o.results.meta.get("stages") or [])) if o.ok else "",
            "approximated": ", ".join(sorted(o.approximations)), "run": o.key, "reused": o.reused}


def packing_row(o) -> dict:
    """Packing metrics of a preparation run's final packing."""
    options = {} if any(o.scenario.domain.periodic) else {"margin": BOX_CORE_DIAMETERS * 2 * max(o.scenario.radii())}
    m = derived.of_run(o, "packing", lambda: measure_packing(o.scenario, o.results, **options).values(), options)
    row = {**_scene_info(o.scenario), "engine": o.engine, "run": o.key}
    row.update({k: m.get(k, math.nan) for k in PACKING_METRICS})
    wall = next((k for k in m if k.startswith("wall_stress_error_")), None)
    row["servo_wall"] = wall.removeprefix("wall_stress_error_") if wall else ""
    row["wall_stress"] = m.get(f"wall_stress_{row['servo_wall']}", math.nan)
    row["wall_stress_error"] = m.get(wall, math.nan) if wall else math.nan
    row["wall_stress_verdict"] = judge(row["wall_stress_error"], WALL_STRESS if wall else None, missing="FAIL").word
    return row


def moduli_row(o) -> tuple[dict, dict]:
    """Moduli of a moduli run (with uncertainties), and its stress-strain records for the plots
    (computed once per run: :mod:`demxval.derived`)."""
    return derived.of_run(o, "moduli", lambda: _moduli_row(o))


def _moduli_row(o) -> tuple[dict, dict]:
    row = {**_scene_info(o.scenario), "engine": o.engine, "run": o.key}
    for m in measure_moduli(o.scenario, o.results):
        row[m.name], row[f"{m.name}_uncertainty"] = m.value, m.uncertainty
    if "hold" in o.results.packings:  # the state the moduli were measured from, for the EMT reference
        held = measure_packing(o.scenario, o.results, "hold").values()
        row.update(phi=held["packing_fraction"], z_load=held["load_bearing_contacts_per_particle"],
                   z_nonrattler=held["coordination_nonrattler"], mean_stress=held["mean_stress_contacts"])
    return row, {"strain": strain_record(o.scenario, o.results), "shear": shear_record(o.scenario, o.results)}


def analyse(outcomes) -> dict:
    """runs, packings, moduli tables and the stress-strain records (keyed by (engine, stress))."""
    runs, packs, mods, curves = [], [], [], {}
    for o in outcomes:
        row = run_row(o)
        if o.ok:
            try:
                if row["kind"] == "preparation":
                    packs.append(packing_row(o))
                else:
                    mrow, rec = moduli_row(o)
                    mods.append(mrow)
                    curves[(o.engine, row["stress"])] = rec
            except (KeyError, ValueError) as exc:
                row["status"], row["message"] = "unmeasurable", f"{type(exc).__name__}: {exc}"
        runs.append(row)
    return {"runs": pd.DataFrame(runs), "packings": pd.DataFrame(packs), "moduli": pd.DataFrame(mods),
            "curves": curves}


# ============================================================================ across runs
def packing_summary(packs: pd.DataFrame) -> pd.DataFrame:
    """Mean and spread (sample standard deviation) over seeds, per size, stress and engine."""
    if packs.empty:
        return packs
    rows = []
    for (size, stress, engine), g in packs.groupby(["size", "stress", "engine"]):
        row = {"size": size, "stress": stress, "engine": engine, "seeds": len(g)}
        for k in SUMMARY_METRICS:
            row[f"{k}_mean"] = g[k].mean()
            row[f"{k}_std"] = g[k].std(ddof=1) if len(g) > 1 else math.nan
        row["worst_wall_stress_error"] = g["wall_stress_error"].abs().max()
        row["wall_stress_verdict"] = "pass" if (g["wall_stress_verdict"] == "pass").all() else "FAIL"
        row["max_kinetic_elastic_ratio"] = g["kinetic_elastic_ratio"].max()
        rows.append(row)
    return pd.DataFrame(rows)


def _against_reference(table: pd.DataFrame, reference: str, quantities: tuple[str, ...]):
    """Each engine but the reference, per (size, stress) group and quantity: (the row's identifying
    columns, the group indexed by engine, engine, reference engine, quantity). The reference is
    ``reference`` where it ran, else the group's first engine."""
    if table.empty:
        return
    for (size, stress), g in table.groupby(["size", "stress"]):
        g = g.set_index("engine")
        ref = reference if reference in g.index else g.index[0]
        for e in g.index.drop(ref):
            for k in quantities:
                yield {"size": size, "stress": stress, "quantity": k, "engine": e, "against": ref}, g, e, ref, k


def engine_differences(summary: pd.DataFrame, reference: str = REFERENCE) -> pd.DataFrame:
    """Each engine's mean packing fractions minus the reference engine's, judged against 0.01."""
    rows = []
    quantities = ("packing_fraction", "packing_fraction_core", "packing_fraction_core_box")
    for row, g, e, ref, k in _against_reference(summary, reference, quantities):
        diff = g.at[e, f"{k}_mean"] - g.at[ref, f"{k}_mean"]
        if not np.isfinite(diff):
            continue  # a quantity the cell does not have (the core box of a periodic cell)
        se = math.sqrt(np.nansum([g.at[e, f"{k}_std"] ** 2 / g.at[e, "seeds"],
                                  g.at[ref, f"{k}_std"] ** 2 / g.at[ref, "seeds"]]))
        rows.append({**row, "difference": diff, "standard_error": se if se > 0 else math.nan,
                     "tolerance": PACKING_FRACTION_ENGINES.rel,
                     "verdict": "agree" if PACKING_FRACTION_ENGINES.holds(diff) else "disagree"})
    return pd.DataFrame(rows)


def moduli_agreement(mods: pd.DataFrame, reference: str = REFERENCE) -> pd.DataFrame:
    """M and G of each engine against the reference engine's on the same shared packing."""
    rows = []
    for row, g, e, ref, k in _against_reference(mods, reference, ("constrained_modulus", "shear_modulus")):
        rel = (g.at[e, k] - g.at[ref, k]) / abs(g.at[ref, k])
        rows.append({**row, "rel_difference": rel, "tolerance": MODULI_ENGINES.rel,
                     "verdict": "agree" if MODULI_ENGINES.holds(rel) else "disagree"})
    return pd.DataFrame(rows)


def references(mods: pd.DataFrame, outcomes) -> pd.DataFrame:
    """The paper's moduli and Walton's (rough, smooth) at each engine's held state."""
    rows = []
    mats = {o.scenario.meta.name: o.scenario.materials[0] for o in outcomes}
    for r in mods.itertuples():
        mat = mats[r.scenario]
        for contact in ("rough", "smooth"):
            if not all(np.isfinite([getattr(r, "phi", np.nan), getattr(r, "z_load", np.nan)])) or not r.z_load > 0:
                continue  # no held state, or one without load-bearing contacts
            p = r.mean_stress if np.isfinite(getattr(r, "mean_stress", np.nan)) and r.mean_stress > 0 else r.stress
            w = walton(r.phi, r.z_load, p, mat.youngs_modulus, mat.poisson_ratio, contact)
            rows.append({"stress": r.stress, "engine": r.engine, "reference": f"Walton {contact} (Z={r.z_load:.2f}, "
                         f"phi={r.phi:.3f}, p={p:.4g} Pa)", "constrained_modulus": w.constrained,
                         "shear_modulus": w.shear, "youngs_modulus": w.youngs, "poisson_ratio": w.poisson})
    for stress in sorted(set(mods["stress"])) if not mods.empty else []:
        ref = paper_reference(stress)
        if ref:
            rows.append({"stress": stress, "engine": "", "reference": "paper (kPa read as Pa: assumed)", **ref})
    return pd.DataFrame(rows)


def power_laws(mods: pd.DataFrame) -> pd.DataFrame:
    """modulus ~ sigma^n per engine and modulus, with the 95 % interval of n (>= 3 stresses)."""
    rows = []
    if mods.empty:
        return pd.DataFrame(rows)
    for (engine, size), g in mods.groupby(["engine", "size"]):
        if g["stress"].nunique() < 3:
            continue
        for k in MODULI[:3]:
            try:
                fit = power_law(g["stress"], g[k])
            except ValueError as exc:  # a non-positive modulus: shown in the moduli table, not fitted
                rows.append({"engine": engine, "size": size, "modulus": k, "verdict": "info", "note": str(exc)})
                continue
            lo, hi = fit.interval
            rows.append({"engine": engine, "size": size, "modulus": k, "stresses": fit.n, "exponent": fit.exponent,
                         "ci_low": lo, "ci_high": hi, "emt_exponent": EMT_EXPONENT,
                         "verdict": "pass" if fit.contains(EMT_EXPONENT) else "info"})
    return pd.DataFrame(rows)


def cost_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per engine and run kind: runs, steps, particle-steps per second, wall time."""
    ok = runs[runs["status"] == "ok"] if not runs.empty else runs
    if ok.empty:
        return pd.DataFrame()
    return ok.groupby(["engine", "kind", "size"]).agg(
        runs=("run", "count"), steps_total=("steps", "sum"), wall_time_total=("wall_time", "sum"),
        particle_steps_per_s_median=("particle_steps_per_s", "median"),
        harness_overhead_median=("harness_overhead", "median")).reset_index()


# ============================================================================ writing
@dataclass(frozen=True)
class PackingsResult:
    """What the packings study hands its report (``demxval.studies.packings``).

    Attributes
    ----------
    outcomes : tuple
        Every run: the preparations (periodic cells and walled boxes), then the moduli runs on the
        shared packings. Each scene carries what the report groups by (its servo's stress, its stages:
        :mod:`demxval.metrics.protocol`).
    engines : tuple of str
        The engines asked for.
    """

    outcomes: tuple
    engines: tuple[str, ...]


def write_packing_report(result: PackingsResult, out: Path) -> Path:
    """Render the packings study's runs: write report.html, results.json, results.csv into ``out``."""
    from .packing_plots import box_fractions, moduli_vs_stress, packing_fractions, stress_strain

    outcomes, engines = list(result.outcomes), list(result.engines)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    a = analyse(outcomes)
    per_stress = packing_summary(a["packings"])
    tables = {"runs": a["runs"], "packings": a["packings"], "packing_summary": per_stress,
              "engine_differences": engine_differences(per_stress), "moduli": a["moduli"],
              "moduli_agreement": moduli_agreement(a["moduli"]), "references": references(a["moduli"], outcomes),
              "power_laws": power_laws(a["moduli"]), "cost": cost_table(a["runs"]),
              "tolerances": pd.DataFrame([{"name": t.name, "bound": t.rel, "absolute": t.absolute,
                                           "applies to": t.applies, "why": t.why} for t in PACKINGS])}
    machine = machine_info()
    versions = _engine_versions(outcomes, engines)
    figs = {"phi": packing_fractions(per_stress) if not per_stress.empty else None,
            "box": box_fractions(per_stress) if not per_stress.empty else None,
            "curves": stress_strain(a["curves"]) if a["curves"] else None,
            "moduli": moduli_vs_stress(a["moduli"], tables["references"]) if not a["moduli"].empty else None}
    first = summary_rows(tables)
    (out / "report.html").write_text(html.page("demxval: oedometric packings and moduli",
                                               _sections(tables, figs, versions, machine),
                                               summary.first_screen(first, _intro(tables))))
    _long(tables).to_csv(out / "results.csv", index=False, float_format="%.17g")
    payload = {"machine": machine, "engines": versions,
               **{k: v.to_dict("records") for k, v in tables.items()}, summary.KEY: first.to_dict("records")}
    write_results(out / "results.json", payload)
    return out / "report.html"


def summary_rows(t) -> pd.DataFrame:
    """The first screen's rows (:mod:`.summary`): each packing's wall stress against its target, the engines'
    packing fractions and moduli against each other, the power laws, the runs that did not end "ok"."""
    packs, runs = t["packings"], t["runs"]
    if not packs.empty:  # a packing's approximated features are its run's
        packs = packs.assign(approximated=packs["run"].map(dict(zip(runs["run"], runs["approximated"]))).fillna(""))
    where = lambda r: f"{r['size']} at {fmt_si(r['stress'], 'Pa')}"  # noqa: E731
    return summary.rows_frame([
        summary.from_table(packs, "scenario", "wall_stress", "wall_stress_error", WALL_STRESS.rel,
                           verdict="wall_stress_verdict"),
        summary.from_table(t["engine_differences"], where, summary.versus, "difference", "tolerance"),
        summary.from_table(t["moduli_agreement"], where, summary.versus, "rel_difference", "tolerance"),
        summary.from_table(t["power_laws"], lambda r: f"{r['size']} power law", "modulus",
                           reason=lambda r: summary.text(r, "note")),
        summary.from_runs(runs)])


def _long(tables) -> pd.DataFrame:
    """One row per (run, metric): the packing and moduli tables in long form."""
    parts = []
    for name, cols in (("packings", PACKING_METRICS + ("wall_stress", "wall_stress_error")), ("moduli", MODULI)):
        df = tables[name]
        if df.empty:
            continue
        ids = [c for c in ("scenario", "kind", "size", "stress", "seed", "engine", "run") if c in df]
        parts.append(df.melt(id_vars=ids, value_vars=[c for c in cols if c in df], var_name="metric"))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=["metric", "value"])


def _engine_versions(outcomes, engines) -> list[dict]:
    seen = {o.engine: o.record.version for o in outcomes if o.record.version}
    return [{"engine": e, "version": seen.get(e, "")} for e in engines]


def _intro(tables) -> str:
    runs = tables["runs"]
    if runs.empty:
        return "<p>No runs.</p>"
    counts = runs["status"].value_counts().to_dict()
    parts = ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
    return (f"<p>Runs: {html.esc(parts)}. Details below, folded. Packing fractions are judged between engines (means over seeds, "
            f"bound {PACKING_FRACTION_ENGINES.rel:g}); the wall stress against its target ({WALL_STRESS.rel:.0%}); "
            "moduli of one shared packing per stress, engine against engine, are shown beside the paper's and "
            "effective medium theory's (references, not tolerances).</p>")


def _sections(t, figs, versions, machine):
    S = lambda title, text: html.Section(title, text, True)  # noqa: E731  (every section folded)
    cols = lambda df, c: df[[x for x in c if x in df]]  # noqa: E731
    sec = [S("Engines and machine", html.table(pd.DataFrame(versions), None)
             + html.table(pd.DataFrame([machine]), None))]
    if not t["packing_summary"].empty:
        sec.append(S("Packing fraction and coordination per engine and stress (mean and spread over seeds)",
                     (html.figure(figs["phi"]) if figs["phi"] is not None else "")
                     + html.table(t["packing_summary"], "wall_stress_verdict")))
    if figs["box"] is not None:
        sec.append(S("Walled boxes (oedo-box-*: rigid side walls; every engine, pybullet included)",
                     html.figure(figs["box"]) + f"<p>Core margins: one large diameter at every wall of a box "
                     f"({BOX_CORE_DIAMETERS:g}), two in the periodic cell's slab. Boxes compare with boxes: "
                     "their side walls layer the beads and carry part of the load.</p>"))
    if not t["engine_differences"].empty:
        sec.append(S("Engine mean differences (packing fraction)", html.table(t["engine_differences"])))
    if not t["packings"].empty:
        sec.append(S("Every packing: wall stress, coordination, equilibrium",
                     html.table(cols(t["packings"], ["scenario", "engine", "packing_fraction", "packing_fraction_core",
                                                     "packing_fraction_core_box", "coordination", "coordination_nonrattler", "rattler_fraction",
                                                     "wall_stress", "wall_stress_error", "wall_stress_verdict",
                                                     "lateral_stress_ratio", "kinetic_elastic_ratio",
                                                     "unbalanced_force_ratio", "run"]), "wall_stress_verdict")))
    if not t["moduli"].empty:
        mcols = ["stress", "engine"] + [c for m in MODULI for c in (m, f"{m}_uncertainty")] + ["run"]
        body = (html.figure(figs["moduli"]) if figs["moduli"] is not None else "") + html.table(cols(t["moduli"], mcols), None)
        body += "<p>References (paper; Walton's effective medium theory at each engine's held state):</p>"
        body += html.table(t["references"], None)
        if not t["moduli_agreement"].empty:
            body += html.table(t["moduli_agreement"])
        if not t["power_laws"].empty:
            body += ("<p>Power law modulus ~ sigma^n (95 % interval, t-distribution), EMT n = 1/3:</p>"
                     + html.table(t["power_laws"]))
        sec.append(S("Moduli of the shared packings", body))
    if figs["curves"] is not None:
        sec.append(S("Stress-strain records per engine", html.figure(figs["curves"])))
    if not t["cost"].empty:
        sec.append(S("Run cost", html.table(t["cost"], None)))
    bad = t["runs"][t["runs"]["status"] != "ok"] if not t["runs"].empty else t["runs"]
    if not bad.empty:
        sec.append(S("Runs without results", html.table(bad[["scenario", "engine", "status", "message"]], None)))
    sec.append(S("All runs", html.table(t["runs"], None)))
    sec.append(S("Tolerances and why", html.table(t["tolerances"], None)))
    return sec
