"""Plots of the packings report: packing fraction against stress, stress-strain records, moduli against stress."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from .html import cached_figure, pyplot

if TYPE_CHECKING:
    from matplotlib.figure import Figure
from .plots import legend, line_styles, style


@cached_figure
def packing_fractions(summary: pd.DataFrame) -> Figure:
    """Whole-cell and core packing fraction (mean, +- spread over seeds) and coordination against stress,
    periodic cells only (the walled boxes: :func:`box_fractions`)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    panels = (("packing_fraction", "packing fraction (whole cell)"), ("packing_fraction_core", "packing fraction (core)"),
              ("coordination_nonrattler", "Z without rattlers"))
    periodic = summary[~summary["size"].str.startswith("box-")]
    sizes = line_styles(periodic["size"])
    for ax, (k, label) in zip(axes, panels):
        for (engine, size), g in periodic.groupby(["engine", "size"]):
            g = g.sort_values("stress")
            st = style(engine)
            ax.errorbar(g["stress"] / 1e3, g[f"{k}_mean"], yerr=g[f"{k}_std"].fillna(0.0), color=st["color"],
                        marker=st["marker"], capsize=3, ls=sizes[size])
        ax.set(xscale="log", xlabel="stress [kPa]", ylabel=label)
        ax.grid(alpha=0.3, which="both")
    legend(axes[0], sorted(periodic["engine"].unique()), sizes, "colour: engine, line: size")
    fig.tight_layout()
    return fig


@cached_figure
def box_fractions(summary: pd.DataFrame) -> Figure | None:
    """The walled boxes: whole-cell, slab-core and box-core packing fraction per engine (bars, +-
    spread over seeds where there are several); None if the suite made no box."""
    plt = pyplot()
    boxes = summary[summary["size"].str.startswith("box-")]
    if boxes.empty:
        return None
    kinds = (("packing_fraction", "whole cell"), ("packing_fraction_core", "core slab"),
             ("packing_fraction_core_box", "core box"))
    fig, ax = plt.subplots(figsize=(7, 3.6))
    rows = list(boxes.sort_values(["size", "stress", "engine"]).itertuples())
    width = 0.8 / len(rows)
    for i, r in enumerate(rows):
        st = style(r.engine)
        means = [getattr(r, f"{k}_mean") for k, _ in kinds]
        errs = [getattr(r, f"{k}_std") for k, _ in kinds]
        ax.bar([j + (i - (len(rows) - 1) / 2) * width for j in range(len(kinds))], means, width,
               yerr=[0.0 if e != e else e for e in errs], color=st["color"], capsize=2,
               label=f"{r.engine} ({r.size}, {r.stress / 1e3:g} kPa, {r.seeds} seed{'s' if r.seeds > 1 else ''})")
    ax.set_xticks(range(len(kinds)), [label for _, label in kinds])
    finite = [v for r in rows for v in (getattr(r, f"{k}_mean") for k, _ in kinds) if v == v]
    ax.set(ylabel="packing fraction", ylim=(min(finite) - 0.02, max(finite) + 0.02))
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


@cached_figure
def stress_strain(curves: dict) -> Figure:
    """Mean wall stress vs axial strain and shear stress vs shear strain, per stress and engine, with fits."""
    plt = pyplot()
    stresses = sorted({s for _, s in curves})
    fig, axes = plt.subplots(len(stresses), 2, figsize=(11, 3.2 * len(stresses)), squeeze=False)
    for row, stress in zip(axes, stresses):
        for ax, kind, xlabel, ylabel in ((row[0], "strain", "axial strain", "mean wall stress - start [Pa]"),
                                         (row[1], "shear", "shear strain", "wall shear stress [Pa]")):
            for (engine, s), rec in curves.items():
                if s != stress:
                    continue
                r = rec[kind]
                st = style(engine)
                y0 = r.stress[0] if kind == "strain" else 0.0
                ax.plot(r.strain, r.stress - y0, "-", color=st["color"], lw=1, label=f"{engine}: {r.modulus / 1e6:.4g} MPa")
                x = np.array([r.strain[int(r.skip * len(r.strain))], r.strain[-1]])
                ax.plot(x, r.fit.slope * x + r.fit.intercept - y0, "--", color=st["color"], lw=0.8)
            ax.set(xlabel=xlabel, ylabel=ylabel, title=f"{stress / 1e3:g} kPa: {kind}")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


@cached_figure
def moduli_vs_stress(mods: pd.DataFrame, refs: pd.DataFrame) -> Figure:
    """M, G and E against stress (log-log), per engine with uncertainties, beside the paper and Walton."""
    plt = pyplot()
    keys = (("constrained_modulus", "M"), ("shear_modulus", "G"), ("youngs_modulus", "E"))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, (k, label) in zip(axes, keys):
        for engine, g in mods.groupby("engine"):
            g = g.sort_values("stress")
            st = style(engine)
            ax.errorbar(g["stress"] / 1e3, g[k] / 1e6, yerr=g[f"{k}_uncertainty"].fillna(0.0) / 1e6, color=st["color"],
                        marker=st["marker"], capsize=3, label=engine)
        if not refs.empty:
            paper = refs[refs["engine"] == ""]
            ax.plot(paper["stress"] / 1e3, paper[k] / 1e6, "k*", ms=10, label="paper")
            for contact, ls, mk in (("rough", ":", "v"), ("smooth", "--", "^")):
                w = refs[refs["reference"].str.startswith(f"Walton {contact}")].groupby("stress")[k].mean()
                if len(w):
                    ax.plot(w.index / 1e3, w.to_numpy() / 1e6, ls, marker=mk, mfc="none", color="grey",
                            label=f"Walton {contact} (engines' mean)")
        ax.set(xscale="log", yscale="log", xlabel="stress [kPa]", ylabel=f"{label} [MPa]")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig
