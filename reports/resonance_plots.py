"""Figures of the resonance report: the paper's Fig. 1 (packing), 2 (response), 3 (scaling, collapse), 4 (mode)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..metrics.resonance import FREQUENCY_EXPONENT, MODES
from ..metrics.modes import column_shape
from . import html
from .html import cached_figure, pyplot
from .plots import style

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def figures(a: dict, probed, tables: dict, first: str) -> dict:
    """Every figure the report has data for, as HTML ``<img>`` strings."""
    out = {}
    engines = sorted({e for (_, _, e) in a["broadband"]} | set(a["stepped"].engine if not a["stepped"].empty else []))
    if engines:
        out["fig2"] = html.figure(response(a, engines, first))
    if not tables["scaling"].empty and "exponent" in tables["scaling"]:
        out["fig3"] = html.figure(scaling(a, probed))
    if a["mode"]:
        out["fig4"] = html.figure(mode_profiles(a))
    if any(b.shapes is not None and b.modes for (role, _, _), (_, b) in a["broadband"].items() if role == "broadband"):
        out["shapes"] = html.figure(operating_shapes(a))
    if not tables["softening"].empty:
        out["softening"] = html.figure(softening(a))
    ps = tables.get("paired_softening")
    if ps is not None and not ps.empty:
        out["paired_softening"] = html.figure(paired_softening(ps))
    return out


def paired_softening(soft) -> Figure:
    """The paper's Fig. 3 on the paired paths: f(3 lambda/4) against the local strain per stress (top), and both
    rescaled by Hertz (bottom); colour: stress, marker: engine, one line per packing and stress."""
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    stresses = sorted(soft.stress_Pa.unique())
    cmap = plt.get_cmap("viridis")
    for (engine, seed, sigma), g in soft.groupby(["engine", "seed", "stress_Pa"]):
        g = g.sort_values("amplitude")
        color = cmap(stresses.index(sigma) / max(1, len(stresses) - 1))
        label = f"{sigma / 1e3:g} kPa, {engine} {seed}"
        ax1.errorbar(g.local_strain, g.frequency_Hz / 1e3, yerr=g.frequency_sd_Hz / 1e3, fmt=style(engine)["marker"] + "-",
                     color=color, ms=4, lw=0.8, label=label)
        ax2.plot(g.strain_scaled, g.f_scaled_Hz / 1e6, style(engine)["marker"] + "-", color=color, ms=4, lw=0.8,
                 label=label)
    ax1.set(xscale="log", xlabel="local strain eps_local", ylabel="f(3 lambda/4) [kHz]", title="Fig. 3 (top), paired path")
    ax2.set(xscale="log", xlabel="eps_local / (sigma/Y)^(2/3)", ylabel="f / (sigma/Y)^(1/6) [MHz]",
            title="Fig. 3 (bottom): Hertzian rescaling")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=5, ncol=2)
    fig.tight_layout()
    return fig


def response(a: dict, engines: list[str], first: str) -> Figure:
    """Fig. 2: |eps_local / eps_drive| against f per engine (broadband line, stepped markers)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(engines), figsize=(5.2 * len(engines), 3.8), squeeze=False, sharey=True)
    st = a["stepped"]
    for ax, engine in zip(axes[0], engines):
        c = style(engine)["color"]
        item = a["broadband"].get(("broadband", first, engine))
        if item is not None:
            _, b = item
            f, h = b.transfer.frequency, np.abs(b.transfer.h1)
            m = (f >= b.band[0]) & (f <= b.band[1])
            ax.semilogy(f[m] / 1e3, h[m], "-", color=c, lw=1, label="broadband (dt)")
            half = a["broadband"].get(("broadband-dt/2", first, engine))
            if half is not None:
                fh, hh = half[1].transfer.frequency, np.abs(half[1].transfer.h1)
                mh = (fh >= b.band[0]) & (fh <= b.band[1])
                ax.semilogy(fh[mh] / 1e3, hh[mh], ":", color="k", lw=0.8, label="broadband (dt/2)")
            named = a["peaks"][(a["peaks"].role == "broadband") & (a["peaks"].tag == first) & (a["peaks"].engine == engine)]
            for _, p in named[np.isfinite(named.frequency_Hz)].iterrows():  # one packing, one name per mode
                ax.axvline(p.frequency_Hz / 1e3, color=c, alpha=0.3, lw=3)
                ax.text(p.frequency_Hz / 1e3, ax.get_ylim()[1] * 0.5, p["mode"], rotation=90, fontsize=7, va="top")
        if not st.empty:
            for kind, mk in (("stepped", "o"), ("continuous", "s")):
                g = st[(st.engine == engine) & (st.kind == kind) & (st.tag == first)]
                if len(g):
                    ax.errorbar(g.frequency_Hz / 1e3, g.magnitude, yerr=g.sd, fmt=mk, ms=3, color="k" if kind == "stepped"
                                else "tab:gray", label=f"stepped sine ({'independent' if kind == 'stepped' else 'continuous'})")
        ax.set(title=engine, xlabel="f [kHz]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("eps_local / eps_drive")
    fig.tight_layout()
    return fig


def scaling(a: dict, probed) -> Figure:
    """Fig. 3: f(3 lambda/4) against sigma, both ways, per engine; and the Hertzian collapse."""
    plt = pyplot()
    STRESSES = probed.stresses  # noqa: N806

    peaks = a["peaks"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    first = probed.plan.tags[0]
    for engine in sorted(set(peaks.engine)):
        c = style(engine)
        p3 = peaks[(peaks.engine == engine) & (peaks["mode"] == "3 lambda/4") & np.isfinite(peaks.frequency_Hz)]
        ind = p3[p3.role == "broadband"]
        one = p3[(p3.role == "restress") | ((p3.role == "broadband") & (p3.tag == first))]
        for g, ls, label in ((ind, "-", "independent packings"), (one, "--", "one packing re-servoed")):
            if len(g) == 0:
                continue
            s = np.array([STRESSES[t] for t in g.tag])
            o = np.argsort(s)
            ax1.errorbar(s[o] / 1e3, g.frequency_Hz.to_numpy()[o] / 1e3, yerr=g.frequency_sd_Hz.to_numpy()[o] / 1e3,
                         fmt=c["marker"] + ls, color=c["color"], ms=4, label=f"{engine}, {label}")
            y = probed.packings[0].scenario.materials[0].youngs_modulus if probed.packings else 65e9
            ax2.plot(s[o] / 1e3, g.frequency_Hz.to_numpy()[o] / (s[o] / y) ** FREQUENCY_EXPONENT / 1e6,
                     c["marker"] + ls, color=c["color"], ms=4, label=f"{engine}, {label}")
    if len(peaks):
        s = np.array(sorted(STRESSES.values()))
        ref = peaks[(peaks["mode"] == "3 lambda/4") & (peaks.role == "broadband")].frequency_Hz.median()
        if math.isfinite(ref):
            mid = math.sqrt(s[0] * s[-1])  # through the median peak at the middle stress, in kHz as the data
            ax1.plot(s / 1e3, ref / 1e3 * (s / mid) ** FREQUENCY_EXPONENT, "k:", label="sigma^(1/6)")
    ax1.set(xscale="log", yscale="log", xlabel="sigma [kPa]", ylabel="f(3 lambda/4) [kHz]", title="Fig. 3 (top)")
    ax2.set(xscale="log", xlabel="sigma [kPa]", ylabel="f / (sigma/Y)^(1/6) [MHz]",
            title="Hertzian collapse: flat if f ~ sigma^(1/6)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    fig.tight_layout()
    return fig


def aligned(shape, ideal) -> np.ndarray:
    """``shape`` turned by the complex factor that best fits it to ``ideal`` (least squares), its real part:
    what a reader compares with the ideal column's (real) shape; 1 where the ideal's largest value is."""
    z, s = np.asarray(shape), np.asarray(ideal)
    c = np.vdot(s, z) / np.vdot(s, s)
    return np.real(z / c) if abs(c) > 0 else np.zeros(len(z))


def _ideal(ax, n: int, ls: str = "-") -> None:
    x = np.linspace(0, 1, 200)
    ax.plot(np.real(column_shape(n, x, 1.0)), x, "k" + ls, lw=1, alpha=0.5, label="ideal column")


def operating_shapes(a: dict) -> Figure:
    """Per stress (rows) and mode (columns): each engine's operating shape at its shape-named peak (the
    broadband run at dt), turned onto the ideal column's displacement shape, over the ideal."""
    plt = pyplot()
    runs = {(tag, e): b for (role, tag, e), (_, b) in a["broadband"].items() if role == "broadband" and b.shapes is not None}
    tags = sorted({t for t, _ in runs}, key=lambda t: float(t.rstrip("kpa") or 0))
    modes = [m for m in MODES if any(m in b.modes for b in runs.values())]
    fig, axes = plt.subplots(len(tags), len(modes), figsize=(3.4 * len(modes), 3.2 * len(tags)), squeeze=False,
                             sharey=True)
    for i, tag in enumerate(tags):
        for j, mode in enumerate(modes):
            ax, n = axes[i][j], list(MODES).index(mode) + 1
            _ideal(ax, n)
            for (t, engine), b in sorted(runs.items()):
                named = b.modes.get(mode)
                if t != tag or named is None:
                    continue
                sh = b.shapes
                z = sh.shape_at(named.peak.frequency.value)
                c = style(engine)
                ax.plot(aligned(z, column_shape(n, sh.x, sh.height)), sh.x / sh.height, c["marker"] + "-",
                        color=c["color"], ms=4, lw=0.8,
                        label=f"{engine} {named.peak.frequency.value / 1e3:.3g} kHz, MAC {named.match.best_mac:.2f}")
            ax.set(title=f"{tag}: {mode}", xlabel="u / u_max (turned onto the ideal)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6)
        axes[i][0].set_ylabel("height from the servo wall / l_y")
    fig.tight_layout()
    return fig


def mode_profiles(a: dict) -> Figure:
    """Fig. 4: the stepped-sine mode profile on the shape layers per engine, over the ideal modes."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 5))
    for n, ls in ((1, ":"), (2, "-"), (3, "--")):
        x = np.linspace(0, 1, 200)
        ax.plot(np.real(column_shape(n, x, 1.0)), x, "k" + ls, lw=1, alpha=0.5, label=f"ideal {(2 * n - 1)} lambda/4")
    for engine, ms in a["mode"].items():
        n = list(MODES).index(ms.match.best) + 1
        z = aligned(ms.lock.complex, column_shape(n, ms.x, ms.height))
        ax.plot(z, ms.x / ms.height, style(engine)["marker"], color=style(engine)["color"],
                ms=4, label=f"{engine}: {ms.match.label()} (MAC {ms.match.best_mac:.2f})")
    ax.set(xlabel="u (turned onto the best ideal shape)", ylabel="height from the servo wall / l_y",
           title="Fig. 4: mode profile")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def softening(a: dict) -> Figure:
    """Peak frequency of 3 lambda/4 against drive strain per engine (stepped sines)."""
    plt = pyplot()
    from ..metrics.resonance import stepped_peaks

    sp = stepped_peaks(a)
    fig, ax = plt.subplots(figsize=(6, 4))
    soft = sp[(sp.kind == "softening") & np.isfinite(sp.frequency_Hz)]
    for engine, g in soft.groupby("engine"):
        g = g.sort_values("drive_strain")
        c = style(engine)
        ax.errorbar(g.drive_strain, g.frequency_Hz / 1e3, yerr=g.frequency_sd_Hz / 1e3, fmt=c["marker"] + "-",
                    color=c["color"], label=engine)
    ax.axvline(4.13e-6, color="k", ls=":", label="paper: linear at 4.13e-6")
    ax.set(xscale="log", xlabel="drive strain A / l_y", ylabel="f(3 lambda/4) [kHz]", title="Softening")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return fig


@cached_figure
def packing_picture(views: dict, stresses: dict) -> Figure:
    """The paper's Fig. 1 (left), seen from the side: per stress, the probed packing's beads (circles of their
    radius, far ones first, coloured by radius), the walls by role, the shape layers' edges (thin dashed) and
    the paper's layer pair (shaded). ``views``: tag -> the study's ``PackingView``; ``stresses``: tag -> Pa."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from matplotlib.patheffects import withStroke

    plt = pyplot()
    tags = sorted(views, key=lambda t: stresses.get(t, 0.0))
    aspect = max((v.x_span[1] - v.x_span[0]) / (v.walls["driven wall"][1] - v.walls["servo wall"][1])
                 for v in views.values())
    panel_w = max(2.0, 5.0 * aspect)  # the column keeps its aspect (5 in tall); a narrow one still gets 2 in
    fig, axes = plt.subplots(1, len(tags), figsize=(panel_w * len(tags) + 1.2, 6.2), squeeze=False)
    edge = [withStroke(linewidth=2.2, foreground="w")]  # dashed black on white: seen on dark and light beads
    r_all = np.concatenate([views[t].radius for t in tags]) * 1e3
    norm = plt.Normalize(r_all.min(), r_all.max() if r_all.max() > r_all.min() else r_all.min() * 1.01)
    for ax, tag in zip(axes[0], tags):
        beads = _packing_panel(ax, views[tag], norm, edge)
        ax.set_title(f"{stresses.get(tag, float('nan')) / 1e3:g} kPa: {len(views[tag].x)} beads")
    axes[0][0].set_ylabel("y, the column axis [mm]")
    fig.colorbar(beads, ax=axes[0].tolist(), label="bead radius [mm]", shrink=0.7)
    fig.legend([Line2D([], [], color="tab:blue", lw=4), Patch(color="tab:red", alpha=0.45),
                Line2D([], [], color="k", ls="--", lw=0.8, path_effects=edge)],
               ["walls", "the paper's probe layers", "shape layers' edges"], loc="lower center", ncol=3, fontsize=8,
               frameon=False)
    return fig


def wrapped_beads(v) -> tuple[np.ndarray, ...]:
    """(x, y, z, radius) of the beads with their periodic images across the x edges of ``v.x_span``: a bead
    the box's edge cuts is drawn whole on both sides, as the periodic packing holds it."""
    x0, x1 = v.x_span
    x = x0 + np.mod(v.x - x0, x1 - x0)  # a packing file may hold centres outside the periodic box
    shift = np.where(x - v.radius < x0, x1 - x0, np.where(x + v.radius > x1, x0 - x1, 0.0))
    cut = shift != 0.0
    return (np.concatenate([x, x[cut] + shift[cut]]), *(np.concatenate([a, a[cut]]) for a in (v.y, v.z, v.radius)))


def _packing_panel(ax, v, norm, edge):
    """One packing's side view on ``ax`` in mm (beads, pair, shape edges, walls); the beads' collection."""
    from matplotlib.collections import EllipseCollection

    mm = 1e3
    x, y, z, r = wrapped_beads(v)
    o = np.argsort(z)  # the far beads first, the near ones drawn over them
    beads = EllipseCollection(2 * r[o] * mm, 2 * r[o] * mm, np.zeros(len(o)), units="xy",
                              offsets=np.column_stack([x[o], y[o]]) * mm, offset_transform=ax.transData,
                              cmap="viridis", norm=norm, edgecolors="k", linewidths=0.2)
    beads.set_array(r[o] * mm)
    ax.add_collection(beads)
    for lo, hi in v.pair:  # over the beads, else the near beads hide it
        ax.axhspan(lo * mm, hi * mm, color="tab:red", alpha=0.45, lw=0, zorder=3)
    for e in v.shape_edges:
        ax.axhline(e * mm, color="k", ls="--", lw=0.8, zorder=3, path_effects=edge)
    x0, x1 = v.x_span[0] * mm, v.x_span[1] * mm
    for role, (name, y) in v.walls.items():
        ax.axhline(y * mm, color="tab:blue", lw=4, zorder=4)
        top = role == "driven wall"
        ax.text((x0 + x1) / 2, y * mm + (0.2 if top else -0.2), f"{role} ({name})", ha="center",
                va="bottom" if top else "top", fontsize=7, color="tab:blue")
    ys = [y * mm for _, y in v.walls.values()]
    ax.set(xlim=(x0, x1), ylim=(min(ys) - 0.9, max(ys) + 0.9), aspect="equal", xlabel="x [mm]")
    return beads
