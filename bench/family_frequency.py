"""Benchmark (not a test): one frequency for a split mode family, against the strongest member the study names.

A 900-bead column's 3 lambda/4 is often a family of several peaks of the same shape (MAC >= 0.8 with the ideal
3 lambda/4, each a local maximum of the pair's |H1|), and which member is the tallest can differ between
engines whose trajectories have parted (docs/findings/resonance.md, the paired path at ci size). The study names
the strongest member with MAC >= 0.9. This script computes, from a resonance study's ``results.json`` (its
``candidates`` table: every peak of every broadband record, with its MAC against each mode), the family's
height-weighted centroid

    f_family = sum_i h_i f_i / sum_i h_i  over the peaks i whose shape is best 3 lambda/4 with MAC >= FAMILY_MAC,
    within FAMILY_BAND of the named peak (h_i: the fitted |H1| height),

per engine, paired path and stress, and the pooled exponent of both (``metrics.resonance.pooled_exponent``, one
prefactor per packing) side by side. ``--packings`` adds, for the paths' 10 kPa packing files, the same centroid
of the packing's computed normal modes (``metrics.network``, no engine; effective-mass weighted), the reference
the engines' first stress is checked against.

    python3 bench/family_frequency.py OUT/results.json [--packings STORE]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from demxval.metrics.resonance import FREQUENCY_EXPONENT, pooled_exponent

MODE = "3 lambda/4"
#: a family member's shape: best 3 lambda/4, at least this MAC (looser than the naming threshold, 0.9: a split
#: family's members share the shape imperfectly)
FAMILY_MAC = 0.8
#: how far from the named peak a member may lie [relative]: the members seen at ci size span -25 % .. +15 %
FAMILY_BAND = (0.7, 1.35)
STRESS = {"10kpa": 10e3, "22kpa": 22e3, "55kpa": 55e3, "113kpa": 113e3}


def family(cands: pd.DataFrame, named: float) -> tuple[float, int, float, float]:
    """(centroid, members, lowest, highest) of the family around the named peak ``named`` [Hz]."""
    macs = cands[[c for c in cands.columns if c.startswith("MAC ") and c != "MAC_runner_up"]]
    best = macs.idxmax(axis=1)
    f = cands.frequency_Hz
    m = ((best == f"MAC {MODE}") & (cands[f"MAC {MODE}"] >= FAMILY_MAC) & (f >= FAMILY_BAND[0] * named)
         & (f <= FAMILY_BAND[1] * named) & np.isfinite(cands.height) & (cands.height > 0))
    g = cands[m]
    if g.empty:
        return math.nan, 0, math.nan, math.nan
    return float((g.height * g.frequency_Hz).sum() / g.height.sum()), len(g), float(g.frequency_Hz.min()), \
        float(g.frequency_Hz.max())


def rows_of(results: dict) -> pd.DataFrame:
    cands = pd.DataFrame(results["candidates"])
    peaks = pd.DataFrame(results["peaks"])
    peaks = peaks[peaks.role.str.startswith("paired:") & (peaks["mode"] == MODE)]
    rows = []
    for _, p in peaks.iterrows():
        if p.tag not in STRESS or not math.isfinite(p.frequency_Hz or math.nan):
            continue  # the return to 10 kPa and the sweep's chirps are left out, as in paired_scaling
        c = cands[(cands.role == p.role) & (cands.tag == p.tag) & (cands.engine == p.engine)]
        fam, n, lo, hi = family(c, p.frequency_Hz)
        rows.append({"engine": p.engine, "seed": p.role.partition(":")[2], "step": p.tag, "stress_Pa": STRESS[p.tag],
                     "named_Hz": p.frequency_Hz, "MAC": p.MAC, "family_Hz": fam, "members": n, "lowest_Hz": lo,
                     "highest_Hz": hi})
    return pd.DataFrame(rows)


def exponents(rows: pd.DataFrame) -> pd.DataFrame:
    out = []
    for engine, g in rows.groupby("engine"):
        for col in ("named_Hz", "family_Hz"):
            groups = [(gs.stress_Pa.to_numpy(), gs[col].to_numpy()) for _, gs in g.groupby("seed")]
            fit = pooled_exponent(groups, FREQUENCY_EXPONENT)
            lo, hi = fit.law.fit.interval
            out.append({"engine": engine, "frequency": col.removesuffix("_Hz"), "exponent": fit.law.exponent,
                        "low": lo, "high": hi, "half_width": fit.law.half_width, "points": fit.law.fit.n,
                        "holds_1/6": fit.contains_expected})
    return pd.DataFrame(out)


def computed_family(store: Path, seeds) -> pd.DataFrame:
    """The 10 kPa packings' computed 3 lambda/4 family: effective-mass-weighted centroid of the free modes whose
    shape is best 3 lambda/4 with MAC >= FAMILY_MAC, and the mode the eigen-solve names."""
    from demxval.metrics import network as nw
    from demxval.scenarios.packing import read_packing
    from demxval.studies.packings import packing_scene

    rows = []
    for seed in seeds:
        sc = packing_scene("ci", "10kpa", int(seed.removeprefix("s")))
        hits = [p for p in sorted((store / "packings").glob("*-compress.json"))
                if json.loads(p.read_text()).get("scenario_name") == sc.meta.name]
        if not hits:
            continue
        pk, model = read_packing(hits[0]), nw.contact_model(sc)
        m = nw.normal_modes(pk, model, servo="free")
        k = nw.mode_names("free").index(MODE)
        fam = (np.argmax(m.mac, axis=1) == k) & (m.mac[:, k] >= FAMILY_MAC)
        w = m.effective_mass[fam]
        rows.append({"seed": seed, "computed_named_Hz": m.axial_frequencies().get(MODE, math.nan),
                     "computed_family_Hz": float((w * m.frequencies[fam]).sum() / w.sum()) if w.sum() > 0 else math.nan,
                     "computed_members": int(fam.sum())})
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results")
    ap.add_argument("--packings", help="the study's store: add the 10 kPa packings' computed family")
    args = ap.parse_args(argv)
    rows = rows_of(json.loads(Path(args.results).read_text()))
    pd.set_option("display.width", 200)
    print(rows.to_string(index=False, float_format=lambda v: f"{v:.5g}"))
    print()
    print(exponents(rows).to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    if args.packings:
        comp = computed_family(Path(args.packings), sorted(set(rows.seed)))
        first = rows[rows.step == "10kpa"][["engine", "seed", "named_Hz", "family_Hz"]]
        print()
        print(first.merge(comp, on="seed").to_string(index=False, float_format=lambda v: f"{v:.5g}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
