"""Plots of the pair report: force histories against theory, error against run time and dt."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from .html import cached_figure, pyplot

if TYPE_CHECKING:
    from matplotlib.figure import Figure

ENGINE_STYLE = {
    "liggghts": dict(color="tab:blue", marker="o"),
    "yade": dict(color="tab:orange", marker="s"),
    "lammps": dict(color="tab:green", marker="^"),
    "pybullet": dict(color="tab:red", marker="D"),
}


def style(engine: str) -> dict:
    return ENGINE_STYLE.get(engine, dict(color="k", marker="x"))


@cached_figure
def force_histories(scene: str, curves: dict[str, dict], theory: dict) -> Figure:
    """F(t) and F(delta) of each engine beside the theory curve for one scene."""
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.8))
    ax1.plot(theory["t"] * 1e6, theory["force"], "k-", lw=3, alpha=0.35, label="Hertz (scipy ODE)")
    ax2.plot(theory["delta"] * 1e9, theory["force"], "k-", lw=3, alpha=0.35, label="Hertz (scipy ODE)")
    t_c = float(theory["t"][-1])
    for engine, c in curves.items():
        st = style(engine)
        window = (c["t"] >= -0.1 * t_c) & (c["t"] <= 1.1 * t_c)
        ax1.plot(c["t"][window] * 1e6, c["force"][window], "-", color=st["color"], lw=1, label=engine)
        touching = c["delta"] >= 0
        ax2.plot(c["delta"][touching] * 1e9, c["force"][touching], "-", color=st["color"], lw=1, label=engine)
    ax1.set(xlabel="time since contact [us]", ylabel="normal force [N]", title=f"{scene}: F(t)")
    ax2.set(xlabel="overlap [nm]", ylabel="normal force [N]", title=f"{scene}: F(overlap)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


@cached_figure
def error_vs(metric_rows: pd.DataFrame, x: str, xlabel: str) -> Figure:
    """Relative error of each metric against ``x`` (wall time or dt), log-log, per engine."""
    plt = pyplot()
    metrics = sorted(metric_rows["metric"].unique())
    lines = dict(zip(dict.fromkeys(metric_rows["scenario"]), ["-", "--", ":", "-."] * len(metric_rows)))
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.8), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        sub = metric_rows[(metric_rows["metric"] == metric) & (metric_rows["rel_error"].abs() > 0)]
        for (engine, scene), g in sub.groupby(["engine", "scenario"]):
            g = g.sort_values(x)
            st = style(engine)
            ls = lines.get(scene, "-")
            ax.loglog(g[x], g["rel_error"].abs(), ls, color=st["color"], marker=st["marker"], ms=4,
                      label=f"{engine} {scene}")
        ax.set(xlabel=xlabel, ylabel="|relative error|", title=metric)
        ax.grid(alpha=0.3, which="both")
    axes[0][-1].legend(fontsize=6, loc="center left", bbox_to_anchor=(1.0, 0.5))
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
    styles = {other: ls for other, ls in zip(dict.fromkeys(rows["swept_other"]), ("-", "--", ":", "-."))}
    for ax, metric in zip(axes[0], present):
        sub = rows[rows["metric"] == metric]
        for other, g in sub.groupby("swept_other", sort=False):
            ref = g[np.isfinite(g["reference"].astype(float))].drop_duplicates("swept").sort_values("swept")
            if not ref.empty:
                ax.plot(ref["swept"], ref["reference"], "k" + styles.get(other, "-"), lw=3, alpha=0.35,
                        label="reference" + (f" ({other})" if other else ""))
            for engine, ge in g.groupby("engine"):
                ge = ge.sort_values("swept")
                st = style(engine)
                ax.plot(ge["swept"], ge["value"], styles.get(other, "-"), color=st["color"], marker=st["marker"],
                        ms=4, lw=1, mfc="none", label=engine + (f" ({other})" if other else ""))
        unit = sub["unit"].iloc[0] if len(sub) else ""
        ax.set(xlabel=xlabel, ylabel=f"{metric} [{unit}]", title=f"{family}: {metric}")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    return fig
