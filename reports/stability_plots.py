"""Plots of the stability report: the critical timestep over a family's parameter, and work precision."""

from __future__ import annotations

import numpy as np
import pandas as pd

from . import html
from .html import cached_figure, pyplot
from .plots import legend, line_styles, style


@cached_figure
def stability_map(maps: pd.DataFrame, family: str):
    """Critical dt / T_R (geometric middle of the bracket, the bracket as error bar) over the family's
    parameter, one line per engine; open brackets drawn as arrows from their closed end."""
    from ..scenarios.extremes import get_family

    fam = get_family(family)
    rows = maps[maps["family"] == family]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for k, (engine, g) in enumerate(rows.groupby("engine")):
        st = style(engine.split("[")[0])
        g = g.sort_values("value")
        lo = g["stable_max"].astype(float).to_numpy()
        hi = g["unstable_min"].astype(float).to_numpy()
        mid = np.where(np.isfinite(lo) & np.isfinite(hi), np.sqrt(lo * hi), np.nan)
        mfc = "none" if "[" in engine else st["color"]
        # engines that agree would hide each other: each is drawn a little to the side
        x = g["value"].to_numpy(float) * 1.04**k if fam.log_axis else g["value"].to_numpy(float) + 0.01 * k
        ax.errorbar(x, mid, yerr=[mid - lo, hi - mid], fmt="-", color=st["color"], marker=st["marker"],
                    mfc=mfc, capsize=3, label=engine)  # an engine[variant] is its own entry (open markers)
        above = ~np.isfinite(hi) & np.isfinite(lo)
        ax.plot(x[above], lo[above], "^", color=st["color"], mfc="none", ms=9)
    ax.set(xlabel=f"{fam.parameter} [{fam.unit}]", ylabel="critical dt / T_Rayleigh", title=f"family {family}",
           yscale="log")
    if fam.log_axis:
        ax.set_xscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


@cached_figure
def work_precision(rows: pd.DataFrame, title: str):
    """|error| against the engine's loop time, log-log, one line per engine (and metric) through the
    timesteps in order (so that timing noise shows as a step back in time, not as a reordered curve)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    order = "steps_per_contact" if "steps_per_contact" in rows else "fraction"
    ascending = order == "steps_per_contact"
    styles = line_styles(rows["metric"])
    for (engine, metric), g in rows.groupby(["engine", "metric"]):
        g = g[np.abs(g["error"]) > 0].sort_values(order, ascending=ascending)
        st = style(engine)
        ax.loglog(g["loop_time"], np.abs(g["error"]), ls=styles[metric], color=st["color"], marker=st["marker"], ms=4)
    for level in (1e-2, 1e-3):
        ax.axhline(level, color="grey", lw=0.8, ls=":")
    ax.set(xlabel="engine loop time [s] (start-up apart)", ylabel="|relative error|", title=title)
    ax.grid(alpha=0.3, which="both")
    legend(ax, sorted(rows["engine"].unique()), styles, "colour: engine, line: metric",
           loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    return fig


def work_precision_figures(pairs: pd.DataFrame, staged: pd.DataFrame) -> str:
    """One work-precision figure per kind (pairs against Hertz; packings and moduli against their finest dt)."""
    parts = []
    if not pairs.empty:
        parts.append(html.figure(work_precision(pairs, "pairs: error against closed-form Hertz")))
    if not staged.empty:
        coarse = staged[~staged["finest"]]
        for kind, g in coarse.groupby("kind"):
            parts.append(html.figure(work_precision(g, f"{kind}: error against its own finest dt")))
    return "".join(parts)
