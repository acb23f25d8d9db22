"""The index page of a suite made of parts (the default ``quick`` suite): per part, its verdict
counts and a link to its own report."""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

import pandas as pd

from . import html


def _rows(results_json: Path) -> list[dict]:
    """Every row of every table of a report's results.json."""
    data = json.loads(Path(results_json).read_text())
    return [row for rows in data.values() if isinstance(rows, list) for row in rows if isinstance(row, dict)]


def verdict_counts(results_json: Path) -> dict[str, Counter]:
    """Per engine (a row's ``engine``, '' if it has none), its verdicts: the values of the ``verdict``
    and ``*_verdict`` columns of every table."""
    counts: dict[str, Counter] = {}
    for row in _rows(results_json):
        found = [str(v) for k, v in row.items() if (k == "verdict" or k.endswith("_verdict")) and v is not None]
        if found:
            counts.setdefault(str(row.get("engine") or ""), Counter()).update(found)
    return counts


def run_counts(results_json: Path) -> dict[str, Counter]:
    """Per engine, its runs by status."""
    data = json.loads(Path(results_json).read_text())
    counts: dict[str, Counter] = {}
    for r in data.get("runs", []):
        counts.setdefault(str(r.get("engine") or ""), Counter()).update([str(r.get("status"))])
    return counts


def _text(c: Counter) -> str:
    return ", ".join(f"{n} {k}" for k, n in sorted(c.items()))


def write_index(parts: list[tuple[str, Path]], out: Path) -> Path:
    """``out/report.html``: a row per part and engine (runs by status, verdicts), a link per part.

    A verdict row of a table comparing two engines counts for the engine it names (the one
    compared against the reference); rows with no engine (e.g. the paper's references) as "(all)".
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows, links = [], []
    for name, report in parts:
        results = Path(report).with_name("results.json")
        rel = os.path.relpath(report, out)
        links.append(f"<li><a href='{html.esc(rel)}'>{html.esc(name)}</a></li>")
        runs, verdicts = run_counts(results), verdict_counts(results)
        for engine in sorted(set(runs) | set(verdicts)):
            rows.append({"part": name, "engine": engine or "(all)", "runs": _text(runs.get(engine, Counter())),
                         "verdicts": _text(verdicts.get(engine, Counter())), "report": rel})
    links = "".join(links)
    intro = ("<p>The default suite, a first look: each part below is a suite of its own with its report "
             "(tables, plots, tolerances and why). Verdicts are counted per engine. <i>FAIL</i> and "
             "<i>disagree</i> rows come from an engine that approximates a feature the scene uses (flagged "
             "as such in the part's report) or from an adapter variant (an engine's native inputs or default "
             "geometry, run beside the harness's mapping to show what the mapping is worth): a "
             f"disagreement between engines is a result.</p><ul>{links}</ul>")
    page = html.page("demxval: verification report", [html.Section("Parts", html.table(pd.DataFrame(rows), None))],
                     intro)
    (out / "report.html").write_text(page)
    return out / "report.html"
