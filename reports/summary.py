"""The first screen of every report: per engine its pass / FAIL counts, and one line per failing group
naming the metric, the size of the miss and the reason.

A report (or a new one) calls :func:`first_screen` with one row per judged result::

    rows = pd.DataFrame([{"engine": "yade", "group": "pair-elastic", "metric": "max_overlap",
                          "verdict": "FAIL", "miss": 3e-3, "tolerance": 1e-3,
                          "reason": reason_for("FAIL", approximated="", variant="")}, ...])
    intro = summary.first_screen(rows, note="<p>what the verdicts mean</p>")

Columns (:data:`COLUMNS`): ``engine`` (who the verdict counts for; '' for none), ``group`` (the scene or
family a reader thinks in), ``metric``, ``verdict`` (a verdict word, counted by its kind,
:func:`demxval.metrics.verdict.kind_of`: pass, FAIL, or "not judged" with its word), ``miss`` (the number
judged against the tolerance: a relative error or difference, or an absolute one where the tolerance is absolute; nan if
none), ``tolerance`` (nan if none) and ``reason`` (why a row is not a plain pass: :func:`reason_for`).
The same rows are written to results.json under :data:`KEY`; the index reads them from there.
"""

from __future__ import annotations

import math

import pandas as pd

from ..metrics.verdict import kind_of
from . import html

COLUMNS = ("engine", "group", "metric", "verdict", "miss", "tolerance", "reason")
#: the key of results.json that holds the rows (the index counts from it, and only from it where present)
KEY = "first_screen"
#: failing-group lines shown per engine on the first screen (misses against theory first); the rest folded
SHOWN_PER_ENGINE = 3


def reason_for(verdict: str, approximated: str = "", variant: str = "", why: str = "") -> str:
    """Why a row is not a plain pass, in the words of the first screen (most specific first).

    An adapter variant (an engine's native inputs, run beside the harness's mapping) and an approximated
    feature explain a miss before anything else; then a reference outside its domain, a timestep too
    coarse for the tolerance, a result not converged in dt, an engine disagreement; else ``why``.
    """
    if variant:
        return f"adapter variant {variant} (the engine's own inputs, beside the harness's mapping)"
    if approximated:
        return f"approximated feature: {approximated}"
    if verdict == "no reference":
        return "reference outside its domain" + (f": {why}" if why else "")
    if verdict == "too coarse":
        return "timestep too coarse for the tolerance"
    if "not converged" in verdict:
        return "not converged in dt" + (f": {why}" if why else "")
    if verdict == "disagree":
        return "engine disagreement" + (f": {why}" if why else "")
    return why


def rows_frame(rows) -> pd.DataFrame:
    """Rows (a DataFrame, a list of dicts or a list of DataFrames: concatenated) with every column of :data:`COLUMNS` (missing ones empty / nan)."""
    df = pd.concat(rows, ignore_index=True) if isinstance(rows, (list, tuple)) and rows and all(
        isinstance(r, pd.DataFrame) for r in rows) else pd.DataFrame(rows).copy()
    for c in COLUMNS:
        if c not in df:
            df[c] = math.nan if c in ("miss", "tolerance") else ""
    df[["miss", "tolerance"]] = df[["miss", "tolerance"]].apply(pd.to_numeric, errors="coerce")
    df[["engine", "group", "metric", "verdict", "reason"]] = (
        df[["engine", "group", "metric", "verdict", "reason"]].fillna("").astype(str))
    return df[list(COLUMNS)]


def text(row: dict, key: str) -> str:
    """A row's text field, '' where it is missing or not text (a NaN of a table that lacks it)."""
    v = row.get(key)
    return v if isinstance(v, str) else ""


def from_table(df: pd.DataFrame, group, metric, miss=None, tolerance=None, verdict="verdict", reason=None,
                engine="engine") -> pd.DataFrame:
    """First-screen rows from a report table, one per row of ``df``.

    Each argument is a column of ``df`` (a string that names one), a function of the row (a dict) or a
    constant (any other value); ``None`` leaves the column empty. ``reason`` defaults to
    :func:`reason_for` of the row's verdict, ``approximated``, ``variant`` and ``why`` columns.
    """
    def value(spec, row):
        if callable(spec):
            return spec(row)
        return row[spec] if isinstance(spec, str) and spec in row else spec

    rows = []
    for row in df.to_dict("records") if not df.empty else []:
        v = str(value(verdict, row))
        why = value(reason, row) if reason is not None else reason_for(
            v, text(row, "approximated"), text(row, "variant"), text(row, "why"))
        rows.append({"engine": value(engine, row), "group": value(group, row), "metric": value(metric, row),
                     "verdict": v, "miss": value(miss, row), "tolerance": value(tolerance, row), "reason": why})
    return rows_frame(rows)


#: what joins a quantity and the engine it is compared with in the metric of an engine-against-engine row
VERSUS = " vs "


def versus(row: dict) -> str:
    """The metric of an engine-against-engine row: ``<quantity> vs <against>``."""
    return f"{row['quantity']}{VERSUS}{row['against']}"


def between_engines(metric: str) -> bool:
    """Is a first-screen row's metric an engine against another (:func:`versus`), not against theory?"""
    return VERSUS in str(metric)


def from_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """First-screen rows of the runs that did not end "ok": the run's status as its verdict, its message
    as the reason (a blow-up or failure counts as FAIL, an unsupported scene as not judged)."""
    bad = runs[runs["status"] != "ok"] if not runs.empty and "status" in runs else pd.DataFrame()
    return from_table(bad, "scenario", "run", verdict="status", reason=lambda r: text(r, "message"))


def _kind(verdict: str) -> str:
    return kind_of(verdict).value


def counts(rows) -> pd.DataFrame:
    """Per engine: pass, FAIL, the rest by verdict, and where its FAILs come from (reasons counted)."""
    df = rows_frame(rows)
    out = []
    for engine, g in df.groupby("engine", sort=True):
        kinds = g["verdict"].map(_kind)
        other = g.loc[kinds == "not judged", "verdict"].value_counts()
        fails = g[kinds == "FAIL"]
        sources = fails["reason"].map(lambda r: r.split(":")[0].split(" (")[0] or "unexplained").value_counts()
        out.append({"engine": engine or "(all)", "pass": int((kinds == "pass").sum()),
                    "FAIL": int((kinds == "FAIL").sum()),
                    "not judged": ", ".join(f"{n} {v}" for v, n in other.items()),
                    "FAILs come from": ", ".join(f"{n} {s}" for s, n in sources.items())})
    return pd.DataFrame(out, columns=["engine", "pass", "FAIL", "not judged", "FAILs come from"])


def failing_lines(rows) -> pd.DataFrame:
    """One row per (engine, group) with a FAIL: its worst miss (metric, miss, tolerance), how many rows fail
    there, and the reason of that miss.

    A miss against theory (or a stated tolerance, or a run that failed) ranks before a difference between
    engines (:func:`between_engines`), within a group and among an engine's lines: a force history that
    differs by 1.6 against a tolerance of 1e-6 is a million tolerances off, yet the reader's first question is
    whether the engine meets the physics; among misses of one rank, the largest in tolerances comes first."""
    df = rows_frame(rows)
    fails = df[df["verdict"].map(_kind) == "FAIL"].copy()
    if fails.empty:
        return pd.DataFrame(columns=["engine", "group", "metric", "miss", "tolerance", "failing", "reason"])
    # the size of a miss in tolerances (the miss itself where there is no tolerance)
    fails["size"] = (fails["miss"].abs() / fails["tolerance"].where(fails["tolerance"] > 0, 1.0)).fillna(-1.0)
    fails["between"] = fails["metric"].map(between_engines)
    out = []
    for (engine, group), g in fails.groupby(["engine", "group"], sort=True):
        worst = g.sort_values(["between", "size"], ascending=[True, False], kind="stable").iloc[0]
        out.append({"engine": engine, "group": group, "metric": worst["metric"], "miss": worst["miss"],
                    "tolerance": worst["tolerance"], "failing": len(g), "reason": worst["reason"],
                    "between": worst["between"], "size": worst["size"]})
    out = pd.DataFrame(out).sort_values(["engine", "between", "size"], ascending=[True, True, False], kind="stable")
    return out.drop(columns=["between", "size"]).reset_index(drop=True)


def _num(x) -> str:
    return "" if not isinstance(x, (int, float)) or not math.isfinite(x) else f"{x:.2g}"


def _line(r) -> str:
    miss = f" off by {_num(r.miss)}" if _num(r.miss) else ""
    tol = f" (tolerance {_num(r.tolerance)})" if _num(r.tolerance) else ""
    more = f", {r.failing} failing rows" if r.failing > 1 else ""
    why = f" &mdash; {html.esc(r.reason)}" if r.reason else " &mdash; unexplained"
    return (f"<li><b>{html.esc(r.engine or '(all)')}</b> &middot; {html.esc(r.group)}: "
            f"<code>{html.esc(r.metric)}</code>{miss}{tol}{more}{why}</li>")


def _lines(lines: pd.DataFrame) -> str:
    """Per engine its first :data:`SHOWN_PER_ENGINE` lines (misses against theory first, then the largest),
    the others folded below them."""
    out = []
    for engine, g in lines.groupby("engine", sort=True):
        items = [_line(r) for r in g.itertuples()]
        out.append("<ul class='fails'>" + "".join(items[:SHOWN_PER_ENGINE]) + "</ul>")
        if len(items) > SHOWN_PER_ENGINE:
            out.append(html.details(f"{len(items) - SHOWN_PER_ENGINE} more failing groups of {engine or '(all)'}",
                                    "<ul class='fails'>" + "".join(items[SHOWN_PER_ENGINE:]) + "</ul>"))
    return "".join(out)


def first_screen(rows, note: str = "") -> str:
    """The HTML of the first screen: the per-engine counts, one line per failing group, then ``note``
    (HTML: what the verdicts mean). Empty rows give a line saying nothing was judged."""
    df = rows_frame(rows) if len(rows) else rows_frame([])
    if df.empty:
        return "<div class='first'><p>Nothing was judged: no engine produced results.</p>" + note + "</div>"
    lines = failing_lines(df)
    body = html.table(counts(df), None)
    if lines.empty:
        body += "<p>No failing group.</p>"
    else:
        body += "<p>Failing groups (one line each: the largest miss, the tolerance, why):</p>" + _lines(lines)
    return f"<div class='first'>{body}{note}</div>"
