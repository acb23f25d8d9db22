"""The regress report: every metric of the regression suite against the committed baseline, per engine
in the tier its reproducibility allows (``demxval.studies.regress``: the study compares; this renders)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from . import html, summary
from .provenance import machine_info
from .results_json import write_results

COLUMNS = ["verdict", "tier", "scenario", "engine", "metric", "baseline", "value", "difference", "tolerance",
           "tolerance_name", "note"]


@dataclass(frozen=True)
class RegressResult:
    """What the regress study hands its report.

    Attributes
    ----------
    rows : tuple of dict
        One comparison per metric (the columns of :data:`COLUMNS`): verdict "pass", "FAIL", "new" (not
        in the baseline) or "skipped" (an engine not asked for, or not installed outside CI).
    tiers : tuple of dict
        Per engine: the tier its packing is compared in, the seeds, and the measured basis.
    baseline : str
        The baseline file compared against.
    engines : tuple of str
        The engines asked for.
    """

    rows: tuple
    tiers: tuple
    baseline: str
    engines: tuple[str, ...]


def first_rows(table: pd.DataFrame) -> pd.DataFrame:
    """The first screen's rows: each metric against its baseline value, grouped by scene."""
    return summary.from_table(table, "scenario", "metric", "difference", "tolerance",
                              reason=lambda r: r["note"] if r["verdict"] != "pass" else "")


def write_regress_report(result: RegressResult, out: Path) -> Path:
    """Render the comparison: write report.html and results.json into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = pd.DataFrame(list(result.rows), columns=COLUMNS)
    tiers = pd.DataFrame(list(result.tiers), columns=["engine", "tier", "packing seeds", "basis"])
    first = first_rows(table)
    intro = (f"<p>Every metric of the regression suite against the committed baseline <code>"
             f"{html.esc(result.baseline)}</code>, each engine in the tier the pair runs (which go first) allow.</p>")
    sections = [html.Section("Tiers", html.table(tiers, None)),
                html.Section("Every metric", html.table(table), folded=True)]
    (out / "report.html").write_text(html.page("demxval: regression check", sections,
                                               summary.first_screen(first, intro)))
    write_results(out / "results.json", {"machine": machine_info(), "baseline": result.baseline,
                                         "engines": list(result.engines), "tiers": tiers.to_dict("records"),
                                         "metrics": table.to_dict("records"), summary.KEY: first.to_dict("records")})
    return out / "report.html"
