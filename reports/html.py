"""Self-contained HTML pages: tables, embedded PNG plots, no external assets."""

from __future__ import annotations

import base64
import functools
import html
import io
from dataclasses import dataclass

import pandas as pd

from ..metrics.verdict import css_class

STYLE = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1200px;color:#222;line-height:1.4;padding:0 1em}
.tbl{max-width:100%;overflow-x:auto;margin:0.5em 0 1.5em}
table{border-collapse:collapse;font-size:0.85em}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right;white-space:nowrap}
td.l{white-space:normal;min-width:4em}
details{margin:0.3em 0}details>summary{cursor:pointer;font-weight:600}
th{background:#f0f0f0} td.l,th.l{text-align:left}
.pass{background:#e3f6e3}.fail{background:#fbe0e0}.info{background:#f6f6f6}.approx{background:#fff4d6}
.skip{background:#eeeeff} code,pre{background:#f6f6f6;padding:1px 3px} pre{padding:6px;overflow:auto}
img{max-width:100%} h2{border-bottom:1px solid #ddd;margin-top:2em}
details.sec>summary>h2{display:inline-block;font-size:1.2em;margin:0.2em 0;max-width:calc(100% - 1.5em);vertical-align:top} details.sec{margin-top:0.4em}
.first{border:1px solid #ccc;padding:0.3em 1em;background:#fcfcfc} ul.fails{font-size:0.9em;margin:0.3em 0}
ul.fails li{margin:0.1em 0} .pair{display:flex;flex-wrap:wrap;gap:0.5em}.pair img{max-width:49%}
"""



@dataclass
class Section:
    """One titled block of a report page."""

    title: str
    body: str
    #: shown folded (a ``<details>`` whose summary is the title): the details below the first screen
    folded: bool = False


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


def table(df: pd.DataFrame, verdict_col: str | None = "verdict", units: dict[str, str] | None = None) -> str:
    """A DataFrame as an HTML table, scrolling inside its box; rows are coloured by their verdict column.

    Each column named in ``units`` or in :data:`units.COLUMN_UNITS` is shown at its reading prefix
    with the unit in its header (:func:`units.with_units`)."""
    from .units import COLUMN_UNITS, with_units

    df = with_units(df, {**COLUMN_UNITS, **(units or {})})
    head = "".join(f"<th class='l'>{esc(c)}</th>" for c in df.columns)
    rows = []
    for _, row in df.iterrows():
        cls = css_class(row.get(verdict_col, "")) if verdict_col else ""
        cells = "".join(
            f"<td class='{'' if isinstance(v, (int, float)) else 'l'}'>{esc(fmt(v))}</td>" for v in row
        )
        rows.append(f"<tr class='{cls}'>{cells}</tr>")
    return f"<div class='tbl'><table><tr>{head}</tr>{''.join(rows)}</table></div>"


def details(summary: str, body: str, open_: bool = False) -> str:
    """A folded block: ``summary`` (HTML-escaped) shown, ``body`` (HTML) on a click."""
    return f"<details{' open' if open_ else ''}><summary>{esc(summary)}</summary>{body}</details>"


def grouped(df: pd.DataFrame, by: str, verdict_col: str | None = "verdict", **kw) -> str:
    """One folded table per value of ``by`` (a scene), its summary the value and its verdict counts."""
    if df.empty:
        return ""
    parts = []
    for key, g in df.groupby(by, sort=False):
        n = g[verdict_col].value_counts() if verdict_col and verdict_col in g else pd.Series(dtype=int)
        label = f"{key}: {len(g)} rows" + "".join(f", {c} {v}" for v, c in n.items())
        parts.append(details(label, table(g.drop(columns=by), verdict_col, **kw)))
    return "".join(parts)


@dataclass(frozen=True)
class Png:
    """A rendered figure: PNG bytes (what :func:`cached_figure` plot functions return)."""

    data: bytes


def pyplot():
    """matplotlib's pyplot on the Agg backend, imported when a figure is first drawn (0.8 s that
    a report whose figures are all kept does not spend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def png(fig) -> Png:
    """Render a matplotlib figure to PNG and close it."""
    plt = pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return Png(buf.getvalue())


def figure(fig) -> str:
    """A matplotlib figure (closed here) or a :class:`Png` as an inline PNG ``<img>``."""
    data = (fig if isinstance(fig, Png) else png(fig)).data
    return f"<img src='data:image/png;base64,{base64.b64encode(data).decode()}'/>"


def cached_figure(plot):
    """Decorate a plot function (arguments -> matplotlib figure, or None for no figure): it then
    returns the :class:`Png`, rendered only when its arguments' data or the plotting code changed.

    The PNG is kept in the run store's derived values (:mod:`demxval.derived`), keyed by the
    function's name and the hash of its arguments' data (:func:`demxval.derived.content_key`);
    the :data:`NOT_PLOTTED` columns are dropped from table arguments first (for the key and the plot).
    """
    from .. import derived

    @functools.wraps(plot)
    def wrapper(*args, **kwargs):
        args = tuple(_plotted(a) for a in args)
        kwargs = {k: _plotted(v) for k, v in kwargs.items()}

        def render():
            fig = plot(*args, **kwargs)
            return None if fig is None else png(fig)

        key = derived.content_key(f"{plot.__module__}.{plot.__qualname__}", args, kwargs)
        return derived.current().get("figure", key, render, derived.FIGURE_CODE)

    return wrapper


#: columns of a table that no figure draws (whether a run was reused from the store differs between
#: the report that ran it and the next one); dropped before a plot function sees its data
NOT_PLOTTED = ("reused",)


def _plotted(arg):
    if isinstance(arg, pd.DataFrame):
        return arg.drop(columns=[c for c in NOT_PLOTTED if c in arg.columns])
    return arg


def _section(i: int, s: Section) -> str:
    if s.folded:
        return f"<details class='sec' id='s{i}'><summary><h2>{esc(s.title)}</h2></summary>{s.body}</details>"
    return f"<h2 id='s{i}'>{esc(s.title)}</h2>{s.body}"


def page(title: str, sections: list[Section], intro: str = "") -> str:
    """The whole HTML document: the title, ``intro`` (the first screen: :func:`summary.first_screen`),
    the contents folded, then the sections (folded ones as ``<details>``)."""
    toc = "".join(f"<li><a href='#s{i}'>{esc(s.title)}</a></li>" for i, s in enumerate(sections))
    body = "".join(_section(i, s) for i, s in enumerate(sections))
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{esc(title)}</title>"
            f"<style>{STYLE}</style></head><body><h1>{esc(title)}</h1>{intro}"
            f"{details(f'Contents ({len(sections)} sections)', f'<ul>{toc}</ul>') if sections else ''}{body}"
            "</body></html>")

