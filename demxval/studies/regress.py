"""``demxval regress``: run a small suite, compare every metric with a committed baseline, fail on regression.

The default suite, ``regress-smoke``: pair-elastic and pair-damped at T_c/50 on every installed
engine, and the smoke packing (oedo-smoke-55kpa, seed 1) on LIGGGHTS, LAMMPS and YADE (an engine
that does not support staged scenes is reported as such and skipped), each of its stages capped
at ``STAGE_CAP`` (2 ms, ~25k steps): a regression check needs a deterministic scene that exercises
the staged protocol (walls moving and servoed, stage ends, packings written and read), not a
converged packing, and the full protocol costs minutes per engine (``packings-smoke`` runs it).

Two tiers of tolerance (``reports/tolerances.py``), chosen per engine:

tight (the engine's version is the baseline's)
    a same-build regression check: single-contact metrics to ``REGRESS_DETERMINISTIC`` (1e-9),
    packing metrics to ``REGRESS_PACKING`` and ``REGRESS_COORDINATION`` (three standard deviations
    over seeds: another CPU makes another sample of the ensemble), wall stress to ``WALL_STRESS``;
loose (another engine version)
    what we would call agreement with theory or between engines: Hertz peaks to ``HERTZ_PEAKS``,
    restitution to ``RESTITUTION``, packing fractions to ``PACKING_FRACTION_ENGINES`` (absolute),
    the rest as in the tight tier.

Every metric of every run is compared before the verdict; a baseline metric that is missing now
(the run failed, or the engine lost a feature) is a failure, an engine not installed here is
skipped (under ``CI=true``: a failure, as in the tests), a metric new since the baseline is
listed as new. ``--update`` rewrites the baseline
(metric values, engine versions, machine) from a run with no failure.

By default every run is done afresh in a temporary store (an engine regression must not hide
behind a stored result); ``--store DIR`` reuses the complete runs of DIR. The environment
variable ``DEMXVAL_REGRESS_SCENARIOS`` names a folder whose ``<name>.toml`` files replace the
library's scenarios of the same name (a test hook: run the suite on a deliberately changed scene).
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

from ..reports.tolerances import (
    HERTZ_PEAKS, PACKING_FRACTION_ENGINES, REGRESS_COORDINATION, REGRESS_DETERMINISTIC, REGRESS_PACKING, RESTITUTION,
    WALL_STRESS, Tolerance,
)

FORMAT = "demxval-regress/1"
SCENARIO_DIR_ENV = "DEMXVAL_REGRESS_SCENARIOS"
DEFAULT_BASELINE = Path(__file__).resolve().parents[2] / "tests" / "baselines" / "regress-smoke.json"
PAIR_SCENES = ("pair-elastic", "pair-damped")
PAIR_FRACTION = 1 / 50
PACKING = ("smoke", "55kpa", 1)
PACKING_ENGINES = ("liggghts", "lammps", "yade")
PAIR_METRICS = ("contact_duration", "max_overlap", "max_normal_force", "normal_restitution")
PACKING_METRICS = ("packing_fraction", "packing_fraction_core", "coordination", "coordination_nonrattler",
                   "wall_gap")
#: longest a stage of the regression packing lasts [s]
STAGE_CAP = 2e-3
#: coordination differences are relative to d + 1 = 4 (the isostatic coordination of frictional
#: spheres), not to the value itself, which is ~0 in a loose packing; wall stress differences are
#: relative to the servo's target
COORDINATION_SCALE = 4.0

#: metric -> (tight, loose) tolerance
TIERS: dict[str, tuple[Tolerance, Tolerance]] = {
    **{m: (REGRESS_DETERMINISTIC, HERTZ_PEAKS) for m in PAIR_METRICS[:3]},
    "normal_restitution": (REGRESS_DETERMINISTIC, RESTITUTION),
    "packing_fraction": (REGRESS_PACKING, PACKING_FRACTION_ENGINES),
    "packing_fraction_core": (REGRESS_PACKING, PACKING_FRACTION_ENGINES),
    "coordination": (REGRESS_COORDINATION, REGRESS_COORDINATION),
    "coordination_nonrattler": (REGRESS_COORDINATION, REGRESS_COORDINATION),
    "wall_gap": (REGRESS_PACKING, REGRESS_PACKING),
    "wall_stress": (WALL_STRESS, WALL_STRESS),
}


# ============================================================================ the suite
def scenario_path(name: str) -> Path:
    """``$DEMXVAL_REGRESS_SCENARIOS/<name>.toml`` if it exists, else the library's file."""
    from ..scenarios import library_path

    override = os.environ.get(SCENARIO_DIR_ENV)
    if override and (Path(override) / f"{name}.toml").is_file():
        return Path(override) / f"{name}.toml"
    return library_path(name)


def smoke_cells(engines: list[str]) -> list:
    """The cells of ``regress-smoke``."""
    from ..matrix import Cell
    from ..scenarios import load_scenario
    from ..scenarios.transforms import at_fraction
    from .packings import packing_scene

    cells = [Cell(at_fraction(load_scenario(scenario_path(n)), PAIR_FRACTION), e) for n in PAIR_SCENES for e in engines]
    size, tag, seed = PACKING
    sc = capped(packing_scene(size, tag, seed, scenario_path(f"oedo-{size}-{tag}")), STAGE_CAP)
    return cells + [Cell(sc, e, stage="packing") for e in engines if e in PACKING_ENGINES]


def capped(sc, cap: float):
    """The scene with every stage lasting at most ``cap`` seconds, named ``<name>-cap<ms>ms``."""
    stages = [st.model_dump(mode="json") | {"duration": min(st.duration, cap)} for st in sc.stages]
    meta = sc.meta.model_dump(mode="json") | {"name": f"{sc.meta.name}-cap{cap * 1e3:g}ms"}
    return sc.with_changes(stages=stages, meta=meta)


def regress_smoke(engines, run, store) -> list:
    """Run the regress-smoke cells (``run`` as in a study's ``run_cells``)."""
    return run(smoke_cells(engines))


REGRESS_SUITES = {"regress-smoke": regress_smoke}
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
def compare(baseline: dict, rows: list[dict], status: dict, versions: dict) -> list[dict]:
    """One verdict row per metric of the baseline or of this run (see the module docstring)."""
    now = {(r["scenario"], r["engine"], r["metric"]): r for r in rows}
    then = {(r["scenario"], r["engine"], r["metric"]): r for r in baseline.get("metrics", [])}
    base_versions = baseline.get("engines", {})
    out = []
    for key in sorted(set(now) | set(then)):
        scene, engine, metric = key
        b, v = then.get(key), now.get(key)
        same = versions.get(engine) == base_versions.get(engine)
        tight, loose = TIERS.get(metric, (REGRESS_DETERMINISTIC, REGRESS_DETERMINISTIC))
        tol = tight if same else loose
        row = {"scenario": scene, "engine": engine, "metric": metric, "tier": "tight" if same else "loose",
               "baseline": b["value"] if b and b["value"] is not None else math.nan, "value": v["value"] if v else math.nan,
               "difference": math.nan, "tolerance": tol.rel, "tolerance_name": tol.name, "verdict": "", "note": ""}
        if b is None:
            row.update(verdict="new", note="not in the baseline")
        elif v is None:
            st = status.get((scene, engine), "not run")
            missing_ok = st == "not installed" and os.environ.get("CI", "").lower() != "true"
            row.update(verdict="skipped" if missing_ok else "FAIL", note=f"no value now: {st}")
        elif _undefined(b["value"]) or _undefined(v["value"]):
            both = _undefined(b["value"]) and _undefined(v["value"])
            row.update(verdict="pass" if both else "FAIL", note="undefined in both" if both else "undefined in one")
        else:
            row["difference"] = _difference(v["value"], b["value"], tol, b.get("scale"))
            row["verdict"] = "pass" if tol.holds(row["difference"]) else "FAIL"
        if not same and b is not None:
            row["note"] = (row["note"] + "; " if row["note"] else "") + \
                f"{engine} {versions.get(engine, '?')} vs baseline {base_versions.get(engine, '?')}"
        out.append(row)
    return out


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
    from ..reports.provenance import machine_info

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
def run_regress(suite: str, engines, store: Path, timeout: float, **options) -> tuple[list[dict], dict, dict]:
    """Run a regress suite; returns its metric rows, run statuses and engine versions."""
    from ..adapters import ENGINES
    from ..matrix import run_matrix

    engines = list(engines or ENGINES)
    outcomes = REGRESS_SUITES[suite](engines, lambda cells: run_matrix(cells, store, timeout, **options), store)
    return collect(outcomes)


def regress_main(args) -> int:
    """``demxval regress``: 0 if every metric holds, 1 on a regression, 2 on a usage problem."""
    from ..runs_cli import SETUP_ERRORS, execution_options

    suite = ALIASES.get(args.suite, args.suite)
    if suite not in REGRESS_SUITES:
        print(f"unknown regress suite {args.suite!r}; known: {', '.join([*REGRESS_SUITES, *ALIASES])}", file=sys.stderr)
        return 2
    baseline_path = Path(args.baseline)
    if not args.update:
        try:
            baseline = read_baseline(baseline_path)
        except ValueError as err:
            print(f"demxval regress: {err}", file=sys.stderr)
            return 2
    engines = args.engines.split(",") if args.engines else None
    with tempfile.TemporaryDirectory(prefix="demxval-regress-") as tmp:
        try:
            rows, status, versions = run_regress(suite, engines, Path(args.store or tmp), args.timeout,
                                                 **execution_options(args))
        except SETUP_ERRORS as err:
            print(f"demxval regress: {err}", file=sys.stderr)
            return 2
    bad = {k: s for k, s in status.items() if s not in ("ok", "not installed", "unsupported")}
    if args.update:
        return _update(baseline_path, suite, rows, versions, bad)
    table = compare(baseline, rows, status, versions)
    print(format_table(table))
    failed = sum(r["verdict"] == "FAIL" for r in table)
    print(f"regression check against {baseline_path}: {'FAILED' if failed else 'passed'}"
          f"{f' ({failed} metric(s))' if failed else ''}")
    return 1 if failed else 0


def _update(path: Path, suite: str, rows, versions, bad) -> int:
    if bad:
        print("not updating the baseline: runs did not succeed: " + ", ".join(f"{e} {s}: {st}" for (s, e), st in bad.items()),
              file=sys.stderr)
        return 1
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(make_baseline(suite, rows, versions), indent=1, sort_keys=True) + "\n")
    print(f"baseline written: {path} ({len(rows)} metrics; engines: "
          f"{', '.join(f'{e} {v}' for e, v in sorted(versions.items()))})")
    return 0


def add_regress_parser(sub) -> None:
    """The ``regress`` verb."""
    from ..runs_cli import add_execution_options

    r = sub.add_parser("regress", help="run a small suite and compare every metric with a committed baseline")
    r.add_argument("--suite", default="regress-smoke", help="regress suite (default regress-smoke, alias smoke)")
    r.add_argument("--baseline", default=str(DEFAULT_BASELINE), help=f"baseline file (default {DEFAULT_BASELINE})")
    r.add_argument("--update", action="store_true", help="rewrite the baseline from this run (engine versions, machine)")
    r.add_argument("--store", default=None, help="reuse the complete runs of this run store (default: run afresh)")
    r.add_argument("--engines", default=None, help="comma-separated subset of engines")
    r.add_argument("--timeout", type=float, default=600.0, help="per-run timeout in seconds")
    add_execution_options(r)
    r.set_defaults(func=regress_main)
