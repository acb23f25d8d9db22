"""The index page of a suite made of parts (the default ``quick`` suite): per part, its verdict
counts and a link to its own report."""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

import pandas as pd

from . import html, summary


def _rows(results_json: Path) -> list[dict]:
    """Every row of every table of a report's results.json."""
    data = json.loads(Path(results_json).read_text())
    return [row for rows in data.values() if isinstance(rows, list) for row in rows if isinstance(row, dict)]


def first_screen_rows(results_json: Path) -> pd.DataFrame:
    """A part's first-screen rows (:mod:`.summary`): those it wrote (``summary.KEY``), or for a report that
    wrote none, one per value of a ``verdict`` or ``*_verdict`` column of every table (engine, verdict)."""
    data = json.loads(Path(results_json).read_text())
    if summary.KEY in data:
        return summary.rows_frame(data[summary.KEY])
    rows = [{"engine": str(row.get("engine") or ""), "verdict": str(v), "metric": k}
            for row in _rows(results_json) for k, v in row.items()
            if (k == "verdict" or k.endswith("_verdict")) and v is not None]
    return summary.rows_frame(rows)


def verdict_counts(results_json: Path) -> dict[str, Counter]:
    """Per engine (a row's ``engine``, '' if it has none), its verdicts (:func:`first_screen_rows`)."""
    counts: dict[str, Counter] = {}
    for r in first_screen_rows(results_json).itertuples():
        counts.setdefault(r.engine, Counter()).update([r.verdict])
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


def write_index(parts: list[tuple[str, Path]], out: Path, left_out=()) -> Path:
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
        runs, verdicts = run_counts(results), summary.counts(first_screen_rows(results)).set_index("engine")
        for engine in sorted(set(runs) | {"" if e == "(all)" else e for e in verdicts.index}):
            v = verdicts.loc[engine or "(all)"] if (engine or "(all)") in verdicts.index else None
            rows.append({"part": name, "engine": engine or "(all)", "runs": _text(runs.get(engine, Counter())),
                         **{k: (v[k] if v is not None else "") for k in verdicts.columns}, "report": rel})
    intro = ("<p>The default suite, a first look: per part and engine its runs, its verdicts (pass, FAIL, the "
             "rest not judged) and where its FAILs come from: an engine that approximates a feature the scene "
             "uses, an adapter variant (an engine's native inputs or default geometry, run beside the harness's "
             "mapping to show what the mapping is worth), an engine disagreement (a result). Each part's own "
             "first screen names every failing group with its metric, miss and reason.</p>"
             + html.table(pd.DataFrame(rows), None) + _left_out(left_out)
             + f"<p>The parts:</p><ul>{''.join(links)}</ul>")
    page = html.page("demxval: verification report", [], intro)
    (out / "report.html").write_text(page)
    return out / "report.html"


def _left_out(left_out) -> str:
    """A paragraph per engine the first look left out of some parts: which, and why (its adapter's words)."""
    by = {}
    for part, engine, why in left_out:
        by.setdefault((engine, why), []).append(part)
    return "".join(f"<p><b>{html.esc(e)}</b> is left out of {html.esc(', '.join(p))}: {html.esc(why)}.</p>"
                   for (e, why), p in by.items())
