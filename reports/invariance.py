"""The invariance report: every metric of a scene against its translated, permuted, relabelled and turned twin."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..metrics.contact import measure_contact
from ..metrics.protocol import stress_of
from ..metrics.verdict import judge
from ..status import Status
from . import html
from . import summary as first
from .packings import _engine_versions, packing_row
from .provenance import machine_info
from .results_json import write_results
from .tolerances import INVARIANCE, WALL_STRESS, Tolerance
from .tolerances import INVARIANCE_BOX_FRACTION, INVARIANCE_COORDINATION
from .tolerances import INVARIANCE_FRACTION, REORDERED_CONTACT, TRANSLATED_CONTACT

#: single-contact metrics compared (the ``*_sampled`` raw maxima are left out: under round-off two
#: nearly equal samples may swap which is largest, a jump of the sampling, not of the physics)
CONTACT_METRICS = ("contact_duration", "max_overlap", "max_normal_force", "impact_speed", "normal_restitution",
                   "tangential_restitution", "incidence_angle", "rebound_angle", "rebound_angular_velocity",
                   "rebound_angular_velocity_1")
FORCE_HISTORY = "force history (max over steps)"
#: packing metrics shown beside the judged ones (noisy at these sizes: a few beads' worth of core)
PACKING_INFO = ("packing_fraction_core", "packing_fraction_core_box", "coordination_nonrattler", "wall_gap",
                "lateral_stress_ratio")
NOT_RUN = tuple(s for s in Status if not s.ran)


# ============================================================================ tolerances
def contact_tolerance(check: str) -> Tolerance:
    """Translation changes the round-off of every position; the other checks only reorder operations."""
    return TRANSLATED_CONTACT if check == "translation" else REORDERED_CONTACT


def packing_tolerance(metric: str, sc) -> Tolerance | None:
    """The ensemble bound of a packing metric (the periodic cell's, or the small walled box's; None:
    shown, not judged, as the box's coordination, whose spread is a third of its value)."""
    box = not any(sc.domain.periodic)
    return {"packing_fraction": INVARIANCE_BOX_FRACTION if box else INVARIANCE_FRACTION,
            "coordination": None if box else INVARIANCE_COORDINATION,
            "wall_stress": WALL_STRESS}.get(metric)


def _row(t, metric, unit, base, twin, diff, relative, tol: Tolerance | None) -> dict:
    verdict = judge(diff, tol).word
    return {"scenario": t.base.scenario.meta.name, "kind": t.kind, "engine": t.base.engine, "check": t.check.name,
            "metric": metric, "unit": unit, "base": base, "twin": twin, "difference": diff,
            "difference_is": "relative" if relative else "absolute", "tolerance": tol.rel if tol else math.nan,
            "tolerance_name": tol.name if tol else "", "verdict": verdict}


# ============================================================================ single contacts
def _contact(o) -> tuple[dict, pd.DataFrame]:
    """name -> (value, unit) of the compared metrics, and the normal force per step."""
    m = measure_contact(o.scenario, o.results)
    values = {x.name: (x.value, x.unit) for x in m.measurements if x.name in CONTACT_METRICS}
    steps = o.results.particle(0)["step"].to_numpy()
    force = m.histories.force if m.histories.force is not None else np.full(len(steps), np.nan)
    return values, pd.Series(force, index=steps)


def contact_rows(t) -> list[dict]:
    """Each metric of the base run against the twin's (per-particle names mapped back), and the force
    history. Relative differences; angles (rad) absolute, since a head-on angle is ~0."""
    (base, f_base), (twin, f_twin) = _contact(t.base), _contact(t.twin)
    names = t.check.renamed(t.base.scenario)
    twin = {names.get(k, k): v for k, v in twin.items()}
    tol, rows = contact_tolerance(t.check.name), []
    for name in CONTACT_METRICS:
        if name not in base:
            continue
        (b, unit), tv = base[name], twin.get(name, (math.nan, ""))[0]
        relative = unit != "rad" and b != 0.0
        diff = (tv - b) / abs(b) if relative else tv - b
        rows.append(_row(t, name, unit, b, tv, diff, relative, tol))
    common = f_base.index.intersection(f_twin.index)
    scale = float(np.nanmax(np.abs(f_base.to_numpy()))) if len(f_base) else math.nan
    diff = float(np.nanmax(np.abs(f_twin[common].to_numpy() - f_base[common].to_numpy()))) / scale \
        if len(common) and scale > 0 else math.nan
    rows.append(_row(t, FORCE_HISTORY, "N", scale, float(np.nanmax(np.abs(f_twin.to_numpy()))), diff, True, tol))
    return rows


# ============================================================================ packings
def packing_values(o) -> dict:
    """The packings report's metrics of a preparation run's final packing, and the steps it took."""
    row = packing_row(o)
    stages = o.results.meta.get("stages") or []
    row["steps"] = int(stages[-1]["end_step"]) if stages and stages[-1].get("end_step") is not None else math.nan
    return row


def packing_rows(t) -> list[dict]:
    """Ensemble metrics of the final packings (judged), and a few more (info)."""
    base, twin = packing_values(t.base), packing_values(t.twin)
    rows = []
    for name in ("packing_fraction", "coordination"):
        rows.append(_row(t, name, "1", base[name], twin[name], twin[name] - base[name], False,
                         packing_tolerance(name, t.base.scenario)))
    target = stress_of(t.base.scenario)
    rows.append(_row(t, "wall_stress", "Pa", base["wall_stress"], twin["wall_stress"],
                     (twin["wall_stress"] - base["wall_stress"]) / target, True, WALL_STRESS))
    for name in (*PACKING_INFO, "steps"):
        b, tv = base.get(name, math.nan), twin.get(name, math.nan)
        if isinstance(b, float) and math.isnan(b):
            continue
        rows.append(_row(t, name, "", b, tv, tv - b, False, None))
    return rows


def divergence_rows(t) -> list[dict]:
    """How far the twin's particles are from the base run's (mapped back), at the end of each stage:
    median and largest distance in mean diameters, minimum image on periodic axes."""
    sc, rows = t.base.scenario, []
    extent = np.array(sc.domain.hi) - np.array(sc.domain.lo)
    diameter = 2.0 * float(np.mean(sc.radii()))
    for stage, pk in t.base.results.packings.items():
        other = t.twin.results.packings.get(stage)
        if other is None:
            continue
        d = t.check.back(np.asarray(other.position, dtype=float), sc) - np.asarray(pk.position, dtype=float)
        for k in range(3):
            if sc.domain.periodic[k]:
                d[:, k] -= extent[k] * np.round(d[:, k] / extent[k])
        dist = np.linalg.norm(d, axis=1) / diameter
        rows.append({"scenario": sc.meta.name, "engine": t.base.engine, "check": t.check.name, "stage": stage,
                     "median_distance_diameters": float(np.median(dist)), "max_distance_diameters": float(dist.max()),
                     "identical": bool(dist.max() == 0.0)})
    return rows


# ============================================================================ analysis
def _status_row(t, o, role) -> dict:
    rec = o.record
    return {"scenario": o.scenario.meta.name, "engine": o.engine, "role": role, "check": t.check.name if role == "twin" else "",
            "status": rec.status, "message": rec.message, "wall_time": rec.wall_time,
            "approximated": ", ".join(sorted(o.approximations)), "run": o.key, "reused": o.reused}


def _unusable(t, rows: list, skipped: list) -> bool:
    """Record why a check cannot be judged (not applicable, not run here, a failed run); True if so."""
    base, twin = t.base, t.twin
    where = {"scenario": base.scenario.meta.name, "engine": base.engine, "check": t.check.name}
    if twin is None or base.record.status in NOT_RUN or twin.record.status in NOT_RUN:
        why = t.reason or (base.record.message if base.record.status in NOT_RUN else twin.record.message)
        skipped.append({**where, "kind": t.kind, "reason": why})
        return True
    if not base.ok:
        rows.append(_row(t, "run", "", base.record.status, twin.record.status, math.nan, False, None)
                    | {"verdict": "no result", "message": f"base run {base.record.status}: {base.record.message}"})
        return True
    if not twin.ok:
        rows.append(_row(t, "run", "", base.record.status, twin.record.status, math.nan, False, None)
                    | {"verdict": "FAIL", "message": f"the twin run {twin.record.status} where the base ran: "
                                                       f"{twin.record.message}"})
        return True
    return False


def analyse(twins) -> dict[str, pd.DataFrame]:
    """runs, checks (one row per metric), divergence (packings), not_applicable, summary."""
    runs, rows, skipped, div, seen = [], [], [], [], set()
    for t in twins:
        for o, role in ((t.base, "base"), (t.twin, "twin")):
            if o is not None and (o.key or id(o)) not in seen:
                seen.add(o.key or id(o))
                runs.append(_status_row(t, o, role))
        if _unusable(t, rows, skipped):
            continue
        try:
            rows += contact_rows(t) if t.kind == "contact" else packing_rows(t)
            div += divergence_rows(t) if t.kind == "packing" else []
        except (KeyError, ValueError) as exc:
            rows.append(_row(t, "measurement", "", math.nan, math.nan, math.nan, False, None)
                        | {"verdict": "FAIL", "message": f"{type(exc).__name__}: {exc}"})
    checks = pd.DataFrame(rows)
    return {"runs": pd.DataFrame(runs), "checks": checks, "divergence": pd.DataFrame(div),
            "not_applicable": pd.DataFrame(skipped), "summary": summary(checks)}


def summary(checks: pd.DataFrame) -> pd.DataFrame:
    """Per engine, kind and check: judged metrics, passes, failures, identical values, and the
    largest difference against its tolerance (which scene and metric)."""
    if checks.empty:
        return checks
    out = []
    judged = checks[checks["verdict"].isin(["pass", "FAIL", "no result"])]
    for (engine, kind, check), g in judged.groupby(["engine", "kind", "check"]):
        ratio = (g["difference"].abs() / g["tolerance"]).where(g["verdict"] != "no result")
        worst = g.loc[ratio.idxmax()] if ratio.notna().any() else None
        fails = g[g["verdict"] == "FAIL"]
        out.append({"engine": engine, "kind": kind, "check": check, "scenes": g["scenario"].nunique(),
                    "judged": len(g), "pass": int((g["verdict"] == "pass").sum()), "FAIL": len(fails),
                    "no result": int((g["verdict"] == "no result").sum()),
                    "identical": int((g["difference"] == 0.0).sum()),
                    "largest |difference| / tolerance": float(ratio.max()) if worst is not None else math.nan,
                    "largest at": _largest(worst, ratio.max()),
                    "failed": "; ".join(f"{r.scenario}: {r.metric}" for r in fails.itertuples()),
                    "result": "FAIL" if len(fails) else ("pass" if (g["verdict"] == "pass").any() else "no result")})
    return pd.DataFrame(out)


def _largest(worst, ratio: float) -> str:
    if worst is None:
        return ""
    if ratio == 0.0:
        return "every value identical"
    return f"{worst['scenario']}: {worst['metric']} ({worst['difference']:.3g}, tolerance {worst['tolerance']:g})"


# ============================================================================ writing
@dataclass(frozen=True)
class InvarianceResult:
    """What the invariance study hands its report (``demxval.studies.invariance``).

    Attributes
    ----------
    twins : tuple
        One ``Twin`` per check, scene and engine: ``check`` (with ``name``), ``kind`` ("contact" or
        "packing"), ``base`` and ``twin`` outcomes (twin None where the check does not apply), ``reason``.
    checks : tuple of (str, str)
        Every check the study defines: its name and what the twin changes.
    engines : tuple of str
        The engines asked for.
    """

    twins: tuple
    checks: tuple[tuple[str, str], ...]
    engines: tuple[str, ...]


def write_invariance_report(result: InvarianceResult, out: Path) -> Path:
    """Render the study's twins: write report.html, results.json, results.csv into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    twins, engines = list(result.twins), list(result.engines)
    t = analyse(twins)
    t["tolerances"] = pd.DataFrame([{"name": x.name, "bound": x.rel, "absolute": x.absolute, "applies to": x.applies,
                                     "why": x.why} for x in INVARIANCE])
    t["checks_defined"] = pd.DataFrame([{"check": name, "what": what} for name, what in result.checks])
    machine, versions = machine_info(), _engine_versions([o for x in twins for o in (x.base, x.twin) if o], engines)
    rows = summary_rows(t)
    (out / "report.html").write_text(html.page("demxval: invariance checks", _sections(t, versions, machine),
                                               first.first_screen(rows, _intro(t))))
    t["checks"].to_csv(out / "results.csv", index=False, float_format="%.17g")
    payload = {"machine": machine, "engines": versions, **{k: v.to_dict("records") for k, v in t.items()},
               first.KEY: rows.to_dict("records")}
    write_results(out / "results.json", payload)
    return out / "report.html"


def summary_rows(t) -> pd.DataFrame:
    """The first screen's rows (:mod:`.summary`): each metric of each check against its twin, per scene, and
    the runs that did not end "ok"."""
    checks = first.from_table(t["checks"], "scenario", lambda r: f"{r['check']}: {r['metric']}", "difference",
                              "tolerance", reason=lambda r: f"not invariant under {r['check']} (the twin differs in "
                              "nothing physical)" if r["verdict"] == "FAIL" else "")
    return first.rows_frame([checks, first.from_runs(t["runs"])])


def _intro(t) -> str:
    checks = t["checks"]
    if checks.empty:
        return "<p>No check could be judged.</p>"
    return ("<p>Every scene is run beside twins that differ in nothing physical: translated, its particles "
            "permuted, its materials relabelled, its axes turned. A failed check is an engine (or a mapping) that "
            "is not invariant: a finding, named above with its metric. Details below, folded.</p>")


def _sections(t, versions, machine):
    S = lambda title, text: html.Section(title, text, True)  # noqa: E731  (every section folded)
    checks = t["checks"]
    sec = [S("Summary per engine and check", html.table(t["summary"], "result") if not t["summary"].empty
             else "<p>Nothing judged.</p>"),
           S("The checks", html.table(t["checks_defined"], None))]
    if not checks.empty:
        fails = checks[checks["verdict"].isin(["FAIL", "no result"])]
        if not fails.empty:
            sec.append(S("Failed checks (the check and the metric)", html.table(fails)))
        for kind, title in (("contact", "Single contacts: every metric against its twin"),
                            ("packing", "Packings: ensemble metrics against the twin's")):
            part = checks[checks["kind"] == kind]
            if not part.empty:
                sec.append(S(title + " (per scene)", html.grouped(part.drop(columns=["kind"]), "scenario")))
    if not t["divergence"].empty:
        sec.append(S("Packings: where the twin's particles are (mapped back), per stage end",
                     "<p>Distance of each particle from its base-run counterpart, in mean diameters. Identical "
                     "means bit for bit the same positions; otherwise the trajectories parted (chaos amplifies the "
                     "smallest change), which is why packings are judged on ensemble metrics.</p>"
                     + html.table(t["divergence"], None)))
    if not t["not_applicable"].empty:
        sec.append(S("Checks not applicable or not run here", html.table(t["not_applicable"], None)))
    runs = t["runs"]
    if not runs.empty and (runs["status"] != "ok").any():
        sec.append(S("Runs without results", html.table(runs[runs["status"] != "ok"], None)))
    sec += [S("Tolerances and why", html.table(t["tolerances"], None)),
            S("Engines and machine", html.table(pd.DataFrame(versions), None) + html.table(pd.DataFrame([machine]), None)),
            S("All runs", html.table(runs, None))]
    return sec
