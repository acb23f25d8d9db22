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
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.8), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        sub = metric_rows[(metric_rows["metric"] == metric) & (metric_rows["rel_error"].abs() > 0)]
        for (engine, scene), g in sub.groupby(["engine", "scenario"]):
            g = g.sort_values(x)
            st = style(engine)
            ls = {"pair-elastic": "-", "plane-elastic": "--", "pair-bidisperse": ":", "pair-damped": "-."}.get(scene, "-")
            ax.loglog(g[x], g["rel_error"].abs(), ls, color=st["color"], marker=st["marker"], ms=4,
                      label=f"{engine} {scene}")
        ax.set(xlabel=xlabel, ylabel="|relative error|", title=metric)
        ax.grid(alpha=0.3, which="both")
    axes[0][-1].legend(fontsize=6, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    return fig


@cached_figure
def oblique_sweep(rows: pd.DataFrame) -> Figure:
    """Tangential restitution and rebound spin against incidence angle, per engine, with theory."""
    plt = pyplot()
    from ..metrics.theory.oblique import sphere_plane_oblique
    from ..scenarios import load_scenario

    sweep = rows[rows["scenario"].str.startswith("plane-oblique")]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.8))
    base = load_scenario("plane-oblique")
    p = base.particles[0]
    mu, e = base.contact.friction, base.contact.damping.restitution
    speed = float(np.linalg.norm(p.velocity))
    th = np.radians(np.linspace(1, 85, 200))
    theory = [sphere_plane_oblique(t, mu, e, p.radius, speed) for t in th]
    ax1.plot(np.degrees(th), [r.tangential_restitution for r in theory], "k-", lw=3, alpha=0.35, label="rigid-body theory")
    ax2.plot(np.degrees(th), [r.angular_velocity * p.radius / speed for r in theory], "k-", lw=3, alpha=0.35,
             label="rigid-body theory")
    for engine, g in sweep.groupby("engine"):
        st = style(engine)
        angle = g["scenario"].str.extract(r"-([0-9.]+)deg$")[0].astype(float)
        et = g["metric"] == "tangential_restitution"
        w = g["metric"] == "rebound_angular_velocity"
        ax1.plot(angle[et], g["value"][et], st["marker"], color=st["color"], label=engine, mfc="none")
        ax2.plot(angle[w], g["value"][w] * p.radius / speed, st["marker"], color=st["color"], label=engine, mfc="none")
    ax1.set(xlabel="incidence angle [deg]", ylabel="tangential restitution v_t'/v_t", title="plane-oblique sweep")
    ax2.set(xlabel="incidence angle [deg]", ylabel="rebound spin w' R / v", title="plane-oblique sweep")
    for ax in (ax1, ax2):
        ax.axvline(np.degrees(np.arctan(3.5 * mu * (1 + e))), color="grey", ls=":", lw=1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
