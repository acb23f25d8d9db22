"""``demxval regress``: run a small suite, compare every metric with a committed baseline, fail on regression.

The default suite, ``regress-smoke``: pair-elastic and pair-damped at T_c/50 on every installed
engine, and the smoke packing (oedo-smoke-55kpa, seed 1) on LIGGGHTS, LAMMPS and YADE (an engine
that does not support staged scenes is reported as such and skipped), each of its stages capped
at ``STAGE_CAP`` (2 ms, ~25k steps): a regression check needs a deterministic scene that exercises
the staged protocol (walls moving and servoed, stage ends, packings written and read), not a
converged packing, and the full protocol costs minutes per engine (``packings-smoke`` runs it).

The pair runs go first and decide, per engine, how its packing can be compared (tiers and
tolerances in ``reports/tolerances.py``; the table says which tier each row used, and the header
why):

bit (the engine's pair metrics equal the baseline's bit for bit: the baseline's machine, or one
with the same floating point)
    the run reproduces: every metric, pairs and the seed-1 packing, to ``REGRESS_BIT`` (1e-12).
    Any change of a packing parameter shows (friction 0.22 -> 0.30 moves phi by 0.005);
deterministic (same engine version, pair metrics not identical: another machine's round-off)
    single-contact metrics to ``REGRESS_DETERMINISTIC`` (1e-9: a contact is not chaotic);
ensemble (same engine version, not bit-reproducible)
    the packing is another sample of the ensemble: it runs over ``ENSEMBLE_SEEDS`` (1-4) and the
    mean of each metric over the seeds is compared with the baseline's mean, to three standard
    errors of a difference of means (``REGRESS_ENSEMBLE``, from the measured seed spread);
loose (another engine version)
    what we would call agreement with theory or between engines: Hertz peaks to ``HERTZ_PEAKS``,
    restitution to ``RESTITUTION``, mean packing fractions to ``PACKING_FRACTION_ENGINES``.

Every metric of every run is compared before the verdict; a baseline metric that is missing now
(the run failed, or the engine lost a feature) is a failure, an engine not installed here is
skipped (under ``CI=true``: a failure, as in the tests), a metric new since the baseline is
listed as new, an engine left out with ``--engines`` is skipped. ``--update`` rewrites the baseline
(metric values of every seed, engine versions, machine) from a run with no failure.

By default every run is done afresh in a temporary store (an engine regression must not hide
behind a stored result); ``--store DIR`` reuses the complete runs of DIR. The environment
variable ``DEMXVAL_REGRESS_SCENARIOS`` names a folder whose ``<name>.toml`` files replace the
library's scenarios of the same name (a test hook: run the suite on a deliberately changed scene).
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

from ..metrics.verdict import judge
from ..reports.tolerances import (
    ENSEMBLE_SEEDS, HERTZ_PEAKS, PACKING_FRACTION_ENGINES, REGRESS_BIT, REGRESS_COORDINATION, REGRESS_DETERMINISTIC,
    REGRESS_ENSEMBLE, RESTITUTION, Tolerance,
)
from ..status import Status
from . import Study

FORMAT = "demxval-regress/1"
SCENARIO_DIR_ENV = "DEMXVAL_REGRESS_SCENARIOS"
#: the committed baseline, shipped with the package (package data of demxval.studies)
DEFAULT_BASELINE = Path(__file__).resolve().parent / "baselines" / "regress-smoke.json"
PAIR_SCENES = ("pair-elastic", "pair-damped")
PAIR_FRACTION = 1 / 50
PACKING = ("smoke", "55kpa", 1)
PAIR_METRICS = ("contact_duration", "max_overlap", "max_normal_force", "normal_restitution")
PACKING_METRICS = ("packing_fraction", "packing_fraction_core", "coordination", "coordination_nonrattler",
                   "wall_gap")
#: longest a stage of the regression packing lasts [s]
STAGE_CAP = 2e-3
#: coordination differences are relative to d + 1 = 4 (the isostatic coordination of frictional
#: spheres), not to the value itself, which is ~0 in a loose packing; wall stress differences are
#: relative to the servo's target
COORDINATION_SCALE = 4.0

#: tier -> metric -> tolerance (module docstring)
TIERS: dict[str, dict[str, Tolerance]] = {
    "bit": {},  # every metric: REGRESS_BIT
    "deterministic": {m: REGRESS_DETERMINISTIC for m in PAIR_METRICS},
    "ensemble": dict(REGRESS_ENSEMBLE),
    "loose": {**{m: HERTZ_PEAKS for m in PAIR_METRICS[:3]}, "normal_restitution": RESTITUTION,
              "packing_fraction": PACKING_FRACTION_ENGINES, "packing_fraction_core": PACKING_FRACTION_ENGINES,
              "coordination": REGRESS_COORDINATION, "coordination_nonrattler": REGRESS_COORDINATION,
              "wall_gap": REGRESS_ENSEMBLE["wall_gap"], "wall_stress": REGRESS_ENSEMBLE["wall_stress"]},
}
_SEED = re.compile(r"-s(\d+)(-cap[0-9.]+ms)$")


def tolerance(tier: str, metric: str) -> Tolerance:
    """The tolerance a metric is judged by in a tier."""
    return REGRESS_BIT if tier == "bit" else TIERS[tier].get(metric, REGRESS_DETERMINISTIC)


# ============================================================================ the suite
def scenario_path(name: str) -> Path:
    """``$DEMXVAL_REGRESS_SCENARIOS/<name>.toml`` if it exists, else the library's file."""
    from ..scenarios import library_path

    override = os.environ.get(SCENARIO_DIR_ENV)
    if override and (Path(override) / f"{name}.toml").is_file():
        return Path(override) / f"{name}.toml"
    return library_path(name)


def pair_cells(engines: list[str]) -> list:
    """The pair cells of ``regress-smoke`` (run first: they decide the tiers)."""
    from ..matrix import Cell
    from ..scenarios import load_scenario
    from ..scenarios.transforms import at_fraction

    return [Cell(at_fraction(load_scenario(scenario_path(n)), PAIR_FRACTION), e) for n in PAIR_SCENES for e in engines]


def packing_cells(engines: list[str], seeds: dict[str, tuple[int, ...]]) -> list:
    """The capped smoke packing of ``regress-smoke`` on each packing engine (:func:`.packings.packing_engines`:
    the periodic ones), over its ``seeds[engine]``."""
    from ..matrix import Cell
    from .packings import packing_engines, packing_scene

    size, tag, _ = PACKING
    path = scenario_path(f"oedo-{size}-{tag}")
    scenes = {k: capped(packing_scene(size, tag, k, path), STAGE_CAP) for k in sorted({k for v in seeds.values() for k in v})}
    return [Cell(scenes[k], e, stage="packing") for e in packing_engines(engines) for k in seeds.get(e, ())]


def capped(sc, cap: float):
    """The scene with every stage lasting at most ``cap`` seconds, named ``<name>-cap<ms>ms``."""
    stages = [st.model_dump(mode="json") | {"duration": min(st.duration, cap)} for st in sc.stages]
    meta = sc.meta.model_dump(mode="json") | {"name": f"{sc.meta.name}-cap{cap * 1e3:g}ms"}
    return sc.with_changes(stages=stages, meta=meta)


#: suite -> (pair cells of engines, packing cells of engines and their seeds)
REGRESS_SUITES = {"regress-smoke": (pair_cells, packing_cells)}
ALIASES = {"smoke": "regress-smoke"}


# ============================================================================ metrics
def metric_rows(outcome) -> list[dict]:
    """The regression metrics of one good outcome: scenario, engine, metric, value, unit."""
    base = {"scenario": outcome.scenario.meta.name, "engine": outcome.engine}
    if outcome.scenario.stages:
        from ..metrics.packing import measure_packing

        from ..metrics.packing import servo_target

        pm = measure_packing(outcome.scenario, outcome.results)
        vals = pm.values()
        rows = [{**base, "metric": k, "value": vals[k], "unit": "m" if k == "wall_gap" else "1",
                 **({"scale": COORDINATION_SCALE} if k.startswith("coordination") else {})} for k in PACKING_METRICS]
        for w in outcome.scenario.walls:
            target = servo_target(outcome.scenario, w.name, None)
            if target is not None and f"wall_stress_{w.name}" in vals:
                rows.append({**base, "metric": "wall_stress", "value": vals[f"wall_stress_{w.name}"], "unit": "Pa",
                             "scale": target})
        return rows
    from ..metrics.contact import measure_contact

    m = measure_contact(outcome.scenario, outcome.results)
    names = {x.name: x for x in m.measurements}
    return [{**base, "metric": k, "value": names[k].value, "unit": names[k].unit} for k in PAIR_METRICS if k in names]


def collect(outcomes) -> tuple[list[dict], dict[tuple[str, str], str], dict[str, str]]:
    """Metric rows of the good runs, the status of every (scenario, engine), the engine versions."""
    rows, status, versions = [], {}, {}
    for o in outcomes:
        key = (o.scenario.meta.name, o.engine)
        status[key] = o.record.status
        if o.record.version:
            versions[o.engine] = o.record.version
        if o.ok:
            try:
                rows += metric_rows(o)
            except (KeyError, ValueError) as exc:
                status[key] = f"unmeasurable ({type(exc).__name__}: {exc})"
    return rows, status, versions


# ============================================================================ comparison
@dataclass(frozen=True)
class Reproducibility:
    """Whether an engine's runs here reproduce the baseline's bit for bit, and the measured basis."""

    engine: str
    bit: bool
    same_version: bool
    basis: str

    def tier(self, packing: bool) -> str:
        if self.bit:
            return "bit"
        if not self.same_version:
            return "loose"
        return "ensemble" if packing else "deterministic"


def reproducibility(baseline: dict, rows: list[dict], versions: dict, engines=None) -> dict[str, Reproducibility]:
    """Per engine: do its pair metrics (run first) equal the baseline's bit for bit?"""
    base_versions = baseline.get("engines", {})
    then = {_key(r): r["value"] for r in baseline.get("metrics", []) if r["scenario"] in PAIR_SCENES}
    now = {_key(r): r["value"] for r in rows if r["scenario"] in PAIR_SCENES}
    out = {}
    for e in sorted(set(engines or ()) | {k[1] for k in then} | {k[1] for k in now}):
        same = versions.get(e) == base_versions.get(e)
        keys = [k for k in then if k[1] == e]
        if not same:
            basis = f"{e} {versions.get(e, '?')}, baseline {base_versions.get(e, '?')}"
        elif not keys or any(k not in now for k in keys):
            basis = "no pair runs to compare with the baseline's"
        else:
            worst = max(_rel(now[k], then[k]) for k in keys)
            bit = all(now[k] == then[k] or (_undefined(now[k]) and _undefined(then[k])) for k in keys)
            basis = (f"its {len(keys)} pair metrics equal the baseline's bit for bit" if bit else
                     f"its pair metrics differ from the baseline's by up to {worst:.1e} (relative): another "
                     "machine's round-off, so a packing is another sample")
            out[e] = Reproducibility(e, bit, True, basis)
            continue
        out[e] = Reproducibility(e, False, same, basis)
    return out


def _key(r: dict) -> tuple[str, str, str]:
    return r["scenario"], r["engine"], r["metric"]


def _rel(a, b) -> float:
    if _undefined(a) or _undefined(b):
        return 0.0 if _undefined(a) and _undefined(b) else math.inf
    return abs(a - b) / abs(b) if b else abs(a)


def seed_means(rows: list[dict], engines: set[str], seeds=ENSEMBLE_SEEDS) -> list[dict]:
    """Rows of ``engines``' packings over ``seeds`` replaced by one row per metric: the mean over the seeds
    (``seeds`` lists those present); every other row kept."""
    keep, groups = [], {}
    for r in rows:
        m = _SEED.search(r["scenario"])
        if r["engine"] not in engines or m is None:
            keep.append(r)
        elif int(m.group(1)) in seeds:
            base = _SEED.sub(r"\2", r["scenario"]) + f" (mean of seeds {seeds[0]}-{seeds[-1]})"
            groups.setdefault((base, r["engine"], r["metric"]), []).append((int(m.group(1)), r))
    for (base, engine, metric), items in groups.items():
        vals = [r["value"] for _, r in items]
        mean = math.nan if any(_undefined(v) for v in vals) else sum(vals) / len(vals)
        keep.append({**items[0][1], "scenario": base, "value": mean, "seeds": sorted(k for k, _ in items)})
    return keep


def _bit_rows(rows: list[dict], engines: set[str]) -> list[dict]:
    """Only the seed-1 packing of ``engines`` (a bit-reproducible engine runs no other seed)."""
    return [r for r in rows if r["engine"] not in engines or not (m := _SEED.search(r["scenario"])) or m.group(1) == "1"]


def compare(baseline: dict, rows: list[dict], status: dict, versions: dict,
            repro: dict[str, Reproducibility] | None = None, engines=None) -> list[dict]:
    """One verdict row per metric of the baseline or of this run (see the module docstring).

    ``repro`` (default: from the pair rows) gives each engine's tier; ``engines``, if given, are
    the engines asked for (the baseline's other engines are skipped).
    """
    repro = repro if repro is not None else reproducibility(baseline, rows, versions)
    bit = {e for e, r in repro.items() if r.bit}
    pooled = {e for e, r in repro.items() if not r.bit}
    now = {_key(r): r for r in seed_means(_bit_rows(rows, bit), pooled)}
    then = {_key(r): r for r in seed_means(_bit_rows(baseline.get("metrics", []), bit), pooled)}
    out = []
    for key in sorted(set(now) | set(then)):
        scene, engine, metric = key
        rp = repro.get(engine) or Reproducibility(engine, False, versions.get(engine) ==
                                                  baseline.get("engines", {}).get(engine), "not compared")
        row = _verdict(then.get(key), now.get(key), rp, scene, metric, status, engines)
        out.append({"scenario": scene, "engine": engine, "metric": metric, **row})
    return out


def _verdict(b, v, rp: Reproducibility, scene: str, metric: str, status: dict, engines) -> dict:
    """The comparison of one metric: tier, values, difference, tolerance, verdict, note."""
    tier = rp.tier(packing=_SEED.search(scene) is not None or "(mean of seeds" in scene)
    tol = tolerance(tier, metric)
    row = {"tier": tier, "baseline": b["value"] if b and b["value"] is not None else math.nan,
           "value": v["value"] if v else math.nan, "difference": math.nan, "tolerance": tol.rel,
           "tolerance_name": tol.name, "verdict": "", "note": ""}
    if engines is not None and rp.engine not in engines:
        return row | {"verdict": "skipped", "note": "engine not asked for"}
    if b is None:
        return row | {"verdict": "new", "note": "not in the baseline"}
    if v is None:
        base = _SEED.sub(r"\2", scene.split(" (mean")[0])
        st = status.get((scene, rp.engine)) or next((x for (s_, e), x in status.items()
                                                     if e == rp.engine and _SEED.sub(r"\2", s_) == base), "not run")
        missing_ok = st == Status.NOT_INSTALLED and os.environ.get("CI", "").lower() != "true"
        return row | {"verdict": "skipped" if missing_ok else "FAIL", "note": f"no value now: {st}"}
    if b.get("seeds") is not None and b.get("seeds") != v.get("seeds"):
        return row | {"verdict": "FAIL", "note": f"seeds {v.get('seeds')} now, {b.get('seeds')} in the baseline"}
    if _undefined(b["value"]) or _undefined(v["value"]):
        both = _undefined(b["value"]) and _undefined(v["value"])
        return row | {"verdict": "pass" if both else "FAIL", "note": "undefined in both" if both else "undefined in one"}
    row["difference"] = _difference(v["value"], b["value"], tol, b.get("scale"))
    row["verdict"] = judge(row["difference"], tol, missing="FAIL").word
    if tier == "loose":
        row["note"] = rp.basis
    return row


def _undefined(x) -> bool:
    return x is None or (isinstance(x, float) and math.isnan(x))


def _difference(value: float, reference: float, tol: Tolerance, scale: float | None = None) -> float:
    """Absolute (``tol.absolute``), relative to ``scale`` if given, else relative to the reference."""
    if tol.absolute:
        return value - reference
    if scale:
        return (value - reference) / abs(scale)
    if reference == 0.0:
        return 0.0 if value == 0.0 else math.inf
    return (value - reference) / abs(reference)


def format_table(rows: list[dict]) -> str:
    """A fixed-width table, failures first, then a one-line summary."""
    order = {"FAIL": 0, "new": 1, "skipped": 2, "pass": 3}
    rows = sorted(rows, key=lambda r: (order.get(r["verdict"], 9), r["scenario"], r["engine"], r["metric"]))
    head = ("verdict", "tier", "scenario", "engine", "metric", "baseline", "now", "difference", "tolerance", "note")
    body = [(r["verdict"], r["tier"], r["scenario"], r["engine"], r["metric"], _num(r["baseline"]), _num(r["value"]),
             _num(r["difference"]), _num(r["tolerance"]), r["note"]) for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *body)]
    lines = ["  ".join(str(x).ljust(w) for x, w in zip(line, widths)).rstrip() for line in (head, *body)]
    lines.insert(1, "  ".join("-" * w for w in widths))
    counts = {k: sum(r["verdict"] == k for r in rows) for k in ("pass", "FAIL", "new", "skipped")}
    lines.append(", ".join(f"{v} {k}" for k, v in counts.items() if v) or "no metrics")
    return "\n".join(lines)


def _num(x) -> str:
    if isinstance(x, float):
        return "" if math.isnan(x) else f"{x + 0.0:.10g}"  # no "-0"
    return "" if x is None else str(x)


# ============================================================================ baseline
def make_baseline(suite: str, rows: list[dict], versions: dict) -> dict:
    """The baseline document: metric values, engine versions, machine."""
    from ..machine import machine_info

    return {"format": FORMAT, "suite": suite, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "machine": machine_info(), "engines": dict(sorted(versions.items())),
            "metrics": [{**r, "value": None if _undefined(r["value"]) else float(r["value"])}
                        for r in sorted(rows, key=lambda r: (r["scenario"], r["engine"], r["metric"]))]}


def read_baseline(path: Path) -> dict:
    """A baseline file; ``ValueError`` naming the file if it is missing or not one."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"no baseline {path}: {exc.strerror}; create it with `demxval regress --update`") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"baseline {path} is not JSON: {exc}") from None
    if data.get("format") != FORMAT:
        raise ValueError(f"baseline {path}: format {data.get('format')!r} is not {FORMAT!r}")
    return data


# ============================================================================ the verb
def measure(engines: list[str], run_cells, baseline: dict | None = None, suite: str = "regress-smoke"):
    """Run a regress suite through ``run_cells`` (a matrix runner): the pairs, then each engine's packing
    over the seeds its tier needs (seed 1 where the pairs reproduce ``baseline`` bit for bit,
    ``ENSEMBLE_SEEDS`` elsewhere and without a baseline); returns its metric rows, run statuses, engine
    versions and reproducibility."""
    pairs, packings = REGRESS_SUITES[suite]
    rows, status, versions = collect(run_cells(pairs(engines)))
    repro = reproducibility(baseline, rows, versions, engines) if baseline is not None else {}
    seeds = {e: (1,) if e in repro and repro[e].bit else ENSEMBLE_SEEDS for e in engines}
    more = collect(run_cells(packings(engines, seeds)))
    return rows + more[0], {**status, **more[1]}, {**versions, **more[2]}, repro


def run_regress(suite: str, engines, store: Path, timeout: float, baseline: dict | None = None,
                **options) -> tuple[list[dict], dict, dict, dict]:
    """:func:`measure` with :func:`demxval.matrix.run_matrix` on ``store`` (``demxval regress``)."""
    from ..adapters import ENGINES
    from ..matrix import run_matrix

    engines = list(engines or ENGINES)
    return measure(engines, lambda cells: run_matrix(cells, store, timeout, **options), baseline, suite)


def tier_rows(repro: dict[str, Reproducibility]) -> list[dict]:
    """Per engine: the tier its packing is compared in, the seeds, and the measured basis."""
    return [{"engine": e, "tier": r.tier(packing=True),
             "packing seeds": "seed 1" if r.bit else f"mean of seeds {ENSEMBLE_SEEDS[0]}-{ENSEMBLE_SEEDS[-1]}",
             "basis": r.basis} for e, r in sorted(repro.items())]


def format_tiers(repro: dict[str, Reproducibility]) -> str:
    """One line per engine: the tier its packing is compared in, and the measured basis."""
    lines = ["tiers (from the pair runs, which go first):"]
    lines += [f"  {r['engine']:9s} {r['tier']:8s} packing: {r['packing seeds']}; {r['basis']}" for r in tier_rows(repro)]
    return "\n".join(lines)


# ============================================================================ the registered study
def run_study(engines: list[str], run_cells, store: Path):
    """The suite against the committed baseline (``demxval report --suite regress``), as the report's
    one typed result (:class:`demxval.reports.regress.RegressResult`)."""
    from ..reports.regress import RegressResult

    baseline = read_baseline(DEFAULT_BASELINE)
    rows, status, versions, repro = measure(list(engines), run_cells, baseline)
    table = compare(baseline, rows, status, versions, repro, engines)
    return RegressResult(tuple(table), tuple(tier_rows(repro)), str(DEFAULT_BASELINE), tuple(engines))


def write(result, engines: list[str], out: Path) -> Path:
    """The regress report (:func:`demxval.reports.regress.write_regress_report`)."""
    from ..reports.regress import write_regress_report

    return write_regress_report(result, out)


STUDY = Study("regress", run_study, write, "the regression suite against the committed baseline (demxval regress "
              "prints it and exits 1 on a regression)")
