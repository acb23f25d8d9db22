"""Self-contained HTML pages: tables, embedded PNG plots, no external assets."""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass

import numpy as np
import pandas as pd

STYLE = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1200px;color:#222;line-height:1.4}
table{border-collapse:collapse;font-size:0.85em;margin:0.5em 0 1.5em}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#f0f0f0} td.l,th.l{text-align:left}
.pass{background:#e3f6e3}.fail{background:#fbe0e0}.info{background:#f6f6f6}.approx{background:#fff4d6}
.skip{background:#eeeeff} code,pre{background:#f6f6f6;padding:1px 3px} pre{padding:6px;overflow:auto}
img{max-width:100%} h2{border-bottom:1px solid #ddd;margin-top:2em}
"""

VERDICT_CLASS = {"pass": "pass", "FAIL": "fail", "info": "info", "approximated": "approx",
                 "not run": "skip", "disagree": "fail", "agree": "pass"}


@dataclass
class Section:
    """One titled block of a report page."""

    title: str
    body: str


def esc(text: object) -> str:
    """HTML-escape any value."""
    return html.escape(str(text))


def fmt(value: object) -> str:
    """Numbers in a compact scientific form, the rest as text."""
    if isinstance(value, float):
        if value != value:
            return ""
        return f"{value:.6g}" if 1e-3 <= abs(value) < 1e5 or value == 0 else f"{value:.4e}"
    return "" if value is None else str(value)


def table(df: pd.DataFrame, verdict_col: str | None = "verdict") -> str:
    """A DataFrame as an HTML table; rows are coloured by their verdict column."""
    head = "".join(f"<th class='l'>{esc(c)}</th>" for c in df.columns)
    rows = []
    for _, row in df.iterrows():
        cls = VERDICT_CLASS.get(str(row.get(verdict_col, "")), "") if verdict_col else ""
        cells = "".join(
            f"<td class='{'' if isinstance(v, (int, float)) else 'l'}'>{esc(fmt(v))}</td>" for v in row
        )
        rows.append(f"<tr class='{cls}'>{cells}</tr>")
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>"


def figure(fig) -> str:
    """A matplotlib figure as an inline PNG ``<img>``; the figure is closed."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return f"<img src='data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}'/>"


def page(title: str, sections: list[Section], intro: str = "") -> str:
    """The whole HTML document."""
    toc = "".join(f"<li><a href='#s{i}'>{esc(s.title)}</a></li>" for i, s in enumerate(sections))
    body = "".join(f"<h2 id='s{i}'>{esc(s.title)}</h2>{s.body}" for i, s in enumerate(sections))
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{esc(title)}</title>"
            f"<style>{STYLE}</style></head><body><h1>{esc(title)}</h1>{intro}<ul>{toc}</ul>{body}</body></html>")


def json_default(x):
    """``json.dumps(default=...)`` for the values of report tables: numpy scalars as Python ones,
    non-finite floats as null, anything else as its text."""
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return str(x)
