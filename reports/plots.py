"""Plots of the pair report: force histories against theory, error against run time and dt."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..adapters import get_adapter
from ..adapters.base import DEFAULT_PLOT_STYLE
from .html import cached_figure, pyplot

if TYPE_CHECKING:
    from matplotlib.figure import Figure

def style(engine: str) -> dict:
    """Colour and marker of an engine (the same in every plot of every report): its adapter's
    :attr:`~demxval.adapters.base.Adapter.plot_style` (black crosses for an engine without one)."""
    try:
        return dict(get_adapter(engine).plot_style)
    except (ValueError, ImportError):  # not registered, or its adapter cannot be imported here
        return dict(DEFAULT_PLOT_STYLE)


#: line styles for a second grouping (scene, metric, swept value) once the colour names the engine
LINE_STYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1)), (0, (1, 3)))


def line_styles(keys) -> dict:
    """A line style per distinct key, in order of first appearance (cycling past six)."""
    return {k: LINE_STYLES[i % len(LINE_STYLES)] for i, k in enumerate(dict.fromkeys(keys))}


def legend(ax, engines, styles: dict | None = None, title: str = "", extra: list | None = None, **kw) -> None:
    """One legend that names each engine once (its colour and marker) and each line style once
    (``styles``: label -> style, in black), ``extra`` handles (a reference curve) first."""
    from matplotlib.lines import Line2D

    handles = list(extra or [])
    handles += [Line2D([], [], color=style(e)["color"], marker=style(e)["marker"], ms=4, label=e)
                for e in dict.fromkeys(engines)]
    if styles and len(styles) > 1:
        handles += [Line2D([], [], color="k", ls=ls, label=str(k) or "-") for k, ls in styles.items()]
    ax.legend(handles=handles, fontsize=7, title=title or None, title_fontsize=7, **kw)


#: relative residuals below this are drawn at it (round-off: exact engines often give the same bits)
RESIDUAL_FLOOR = 1e-17


@cached_figure
def force_histories(scene: str, curves: dict[str, dict], theory: dict) -> Figure:
    """F(t) and F(delta) of each engine beside the theory curve for one scene, and beside them the
    residuals the overlays hide: |engine - Hertz| and |engine - first engine| over time, relative to
    the peak force, on a log scale (floored at :data:`RESIDUAL_FLOOR`)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.6))
    ax1, ax2, ax3, ax4 = axes
    ax1.plot(theory["t"] * 1e6, theory["force"], "k-", lw=3, alpha=0.35)
    ax2.plot(theory["delta"] * 1e9, theory["force"], "k-", lw=3, alpha=0.35)
    t_c = float(theory["t"][-1])
    for engine, c in curves.items():
        st = style(engine)
        window = (c["t"] >= -0.1 * t_c) & (c["t"] <= 1.1 * t_c)
        ax1.plot(c["t"][window] * 1e6, c["force"][window], "-", color=st["color"], lw=1)
        touching = c["delta"] >= 0
        ax2.plot(c["delta"][touching] * 1e9, c["force"][touching], "-", color=st["color"], lw=1)
    _residuals(ax3, ax4, curves, theory, t_c)
    ax1.set(xlabel="time since contact [us]", ylabel="normal force [N]", title=f"{scene}: F(t)")
    ax2.set(xlabel="overlap [nm]", ylabel="normal force [N]", title="F(overlap)")
    ax3.set(xlabel="time since contact [us]", ylabel="|F - F_Hertz| / max F_Hertz", title="engine - Hertz",
            yscale="log")
    first = next(iter(curves), "")
    ax4.set(xlabel="time since contact [us]", ylabel=f"|F - F_{first}| / max F", title=f"engine - {first}",
            yscale="log")
    for ax in axes:
        ax.grid(alpha=0.3)
    from matplotlib.lines import Line2D

    legend(ax1, curves, extra=[Line2D([], [], color="k", lw=3, alpha=0.35, label="Hertz (scipy ODE)")])
    fig.tight_layout()
    return fig


def _residuals(ax_ref, ax_eng, curves: dict, theory: dict, t_c: float) -> None:
    """Engine minus the Hertz curve (interpolated at the engine's times) and engine minus the first
    engine (its curve interpolated at the other's times), inside the contact."""
    peak = np.nanmax(np.abs(theory["force"])) if np.isfinite(theory["force"]).any() else np.nan
    first = next(iter(curves), None)
    for engine, c in curves.items():
        st = style(engine)
        inside = (c["t"] >= 0) & (c["t"] <= t_c) & np.isfinite(c["force"])
        t, f = c["t"][inside], c["force"][inside]
        if np.isfinite(peak):
            ref = np.interp(t, theory["t"], theory["force"])
            ax_ref.plot(t * 1e6, np.maximum(np.abs(f - ref) / peak, RESIDUAL_FLOOR), "-", color=st["color"], lw=1)
        if engine != first:
            base = curves[first]
            scale = np.nanmax(np.abs(base["force"])) or 1.0
            other = np.interp(t, base["t"], base["force"])
            ax_eng.plot(t * 1e6, np.maximum(np.abs(f - other) / scale, RESIDUAL_FLOOR), "-", color=st["color"], lw=1)


@cached_figure
def error_vs(metric_rows: pd.DataFrame, x: str, xlabel: str) -> Figure:
    """Relative error of each metric against ``x`` (the timestep), log-log: colour = engine, line = scene."""
    plt = pyplot()
    metrics = sorted(metric_rows["metric"].unique())
    lines = line_styles(metric_rows["scenario"])
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.8), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        sub = metric_rows[(metric_rows["metric"] == metric) & (metric_rows["rel_error"].abs() > 0)]
        for (engine, scene), g in sub.groupby(["engine", "scenario"]):
            g = g.sort_values(x)
            st = style(engine)
            ls = lines.get(scene, "-")
            ax.loglog(g[x], g["rel_error"].abs(), ls=ls, color=st["color"], marker=st["marker"], ms=4)
        ax.set(xlabel=xlabel, ylabel="|relative error|", title=metric)
        ax.grid(alpha=0.3, which="both")
    legend(axes[0][-1], sorted(metric_rows["engine"].unique()), lines, "colour: engine, line: scene",
           loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    return fig


#: the metrics a family's curves show, in order: the rebound of oblique families first
FAMILY_PANELS = ("tangential_restitution", "rebound_angular_velocity", "normal_restitution", "contact_duration",
                 "max_normal_force", "max_overlap")


@cached_figure
def family_curves(rows: pd.DataFrame, family: str, xlabel: str) -> Figure:
    """Each metric of a family against its swept value: per engine, with the reference beside it.

    The reference is drawn where it holds (rows whose reference is finite); one line style per value
    of the family's other swept quantities (a grid). At most four panels (:data:`FAMILY_PANELS`).
    """
    plt = pyplot()
    present = [m for m in FAMILY_PANELS if m in set(rows["metric"])][:4]
    fig, axes = plt.subplots(1, max(len(present), 1), figsize=(4.2 * max(len(present), 1), 3.6), squeeze=False)
    styles = line_styles(rows["swept_other"])
    for ax, metric in zip(axes[0], present):
        sub = rows[rows["metric"] == metric]
        for other, g in sub.groupby("swept_other", sort=False):
            ref = g[np.isfinite(g["reference"].astype(float))].drop_duplicates("swept").sort_values("swept")
            if not ref.empty:
                ax.plot(ref["swept"], ref["reference"], color="k", ls=styles.get(other, "-"), lw=3, alpha=0.35)
            for engine, ge in g.groupby("engine"):
                ge = ge.sort_values("swept")
                st = style(engine)
                ax.plot(ge["swept"], ge["value"], ls=styles.get(other, "-"), color=st["color"], marker=st["marker"],
                        ms=4, lw=1, mfc="none")
        unit = sub["unit"].iloc[0] if len(sub) else ""
        ax.set(xlabel=xlabel, ylabel=f"{metric} [{unit}]", title=f"{family}: {metric}")
        ax.grid(alpha=0.3)
    from matplotlib.lines import Line2D

    refline = Line2D([], [], color="k", lw=3, alpha=0.35, label="reference")
    legend(axes[0][-1], sorted(rows["engine"].unique()), styles, "colour: engine, line: other swept values",
           extra=[refline], loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    return fig
