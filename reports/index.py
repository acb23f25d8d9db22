"""The index page of a suite made of parts (the default ``quick`` suite): per part, its verdict
counts and a link to its own report."""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

import pandas as pd

from . import html


def verdict_counts(results_json: Path) -> Counter:
    """Every verdict in a report's results.json: the values of its ``verdict`` / ``*_verdict`` columns."""
    data = json.loads(Path(results_json).read_text())
    counts: Counter = Counter()
    for rows in data.values():
        if isinstance(rows, list):
            for row in rows:
                if isinstance(row, dict):
                    counts.update(str(v) for k, v in row.items()
                                  if (k == "verdict" or k.endswith("_verdict")) and v is not None)
    return counts


def run_counts(results_json: Path) -> Counter:
    """Runs of a report by status."""
    data = json.loads(Path(results_json).read_text())
    return Counter(str(r.get("status")) for r in data.get("runs", []) if isinstance(r, dict))


def write_index(parts: list[tuple[str, Path]], out: Path) -> Path:
    """``out/report.html``: one row per part (runs by status, verdicts, link to its report)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, report in parts:
        results = Path(report).with_name("results.json")
        rel = os.path.relpath(report, out)
        rows.append({"part": name,
                     "runs": ", ".join(f"{n} {k}" for k, n in sorted(run_counts(results).items())),
                     "verdicts": ", ".join(f"{n} {k}" for k, n in sorted(verdict_counts(results).items())),
                     "report": rel})
    links = "".join(f"<li><a href='{html.esc(r['report'])}'>{html.esc(r['part'])}</a></li>" for r in rows)
    intro = ("<p>The default suite, a first look: each part below is a suite of its own with its report "
             "(tables, plots, tolerances and why). A disagreement between engines is a result, shown as such "
             f"in the part's report.</p><ul>{links}</ul>")
    page = html.page("demxval: verification report", [html.Section("Parts", html.table(pd.DataFrame(rows), None))],
                     intro)
    (out / "report.html").write_text(page)
    return out / "report.html"
