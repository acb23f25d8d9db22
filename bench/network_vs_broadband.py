"""Benchmark (not a test): the computed normal modes (metrics/network.py) against an engine's broadband
peaks on the resonance study's own packings.

Runs, through the study's machinery and run store, the packings of ``SIZE`` at ``TAGS`` (the shared
packer's seed-1 packings, exactly the resonance study's), their moduli (ci size) and one broadband
probe per packing on ``ENGINE``; then per packing: the axial modes with the servo wall free and
held, the predicted pair-strain H1 with the servo's dashpot, the P-wave prediction
``(2n-1) sqrt(M/rho)/(4 l_y)``, and the engine's peaks (named by the study's comb, and all of them),
as a markdown table per stress, with the eigen-solve's and the broadband run's wall times.

    OPENBLAS_NUM_THREADS=1 python3 bench/network_vs_broadband.py --size ci --tags 10kpa,22kpa,55kpa,113kpa \\
        --store /tmp/store [--engine liggghts]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from demxval import studies
from demxval.metrics import network as nw
from demxval.scenarios.packing import read_packing
from demxval.studies import Study
from demxval.studies.packings import packing_file, packing_scene
from demxval.studies.resonance import CHIRP, ResonancePlan, run_resonance

NAMES = ("lambda/4", "3 lambda/4", "5 lambda/4")


def measured(probed, store: Path, tags) -> dict:
    """Per tag: the packing file, the moduli's M, the broadband peaks (all, and named), the run's wall time."""
    from demxval.metrics.moduli import constrained_modulus
    from demxval.metrics.probe import broadband

    out = {t: {} for t in tags}
    for o in probed.packings:
        tag = next(t for t in tags if f"-{t}-" in o.scenario.meta.name)
        out[tag]["packing"] = packing_file(o, store) if o.ok else None
    for o in probed.moduli:
        tag = next(t for t in tags if f"-{t}" in o.scenario.meta.name)
        try:
            out[tag]["M"] = constrained_modulus(o.scenario, o.results).value
        except ValueError:
            pass
    for role, tag, o in probed.probes:
        if role == "broadband" and o.ok:
            b = broadband(o.scenario, o.results)
            out[tag]["peaks"] = [p.frequency.value for p in b.peaks]
            out[tag]["named"] = ({n: p.frequency.value for n, p in zip(b.modes.names, b.modes.peaks) if p.ok}
                                 if b.modes is not None else {})
            out[tag]["wall"] = o.record.wall_time
    return out


def compare(size: str, tag: str, m: dict) -> str:
    """The markdown block of one stress."""
    pk = read_packing(m["packing"])
    model = nw.contact_model(packing_scene(size, tag, 1))
    t = time.perf_counter()
    net = nw.network(pk, model)
    free = nw.normal_modes(pk, model, servo="free", net=net)
    cost = time.perf_counter() - t
    walls = {w["name"]: w["point"][1] for w in pk.walls}
    ly = walls["top"] - walls["bottom"]
    pred = [None] * 3
    if "M" in m:
        area = float(np.prod((pk.box_hi - pk.box_lo)[[0, 2]]))
        rho = float(np.sum(4 / 3 * np.pi * pk.radius**3) / (area * ly)) * model.materials[pk.material[0]].density
        pred = nw.quarter_wave(m["M"], rho, ly).tolist()
    peaks, named = m.get("peaks", []), m.get("named", {})
    lines = [f"\n**{tag}**: {len(pk.radius)} beads ({len(net.bearing)} load-bearing), eigen-solve {cost:.1f} s "
             f"({len(free.frequencies)} modes up to {free.f_max / 1e3:.1f} kHz); broadband run "
             f"{m.get('wall', float('nan')):.0f} s; measured peaks {', '.join(f'{p / 1e3:.2f}' for p in peaks)} kHz\n",
             "| mode | computed kHz | MAC, eff. mass | measured, named so | nearest measured peak | P-wave prediction |",
             "|---|---|---|---|---|---|"]
    rel = lambda a, b: f"{b / 1e3:.2f} ({(a / b - 1) * 100:+.1f} %)" if a and b else "-"
    for k, n in enumerate(NAMES):
        f = free.axial_frequencies().get(n)
        i = free.axial.get(n)
        near = min(peaks, key=lambda p: abs(p - f)) if f and peaks else None
        lines.append(f"| {n} | {f / 1e3 if f else float('nan'):.2f} | "
                     + (f"{free.mac[i].max():.2f}, {free.effective_mass[i]:.3f}" if i is not None else "-")
                     + f" | {rel(f, named.get(n))} | {rel(f, near)} | {rel(f, pred[k])} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="smoke")
    ap.add_argument("--tags", default="10kpa,55kpa")
    ap.add_argument("--store", required=True)
    ap.add_argument("--engine", default="liggghts")
    args = ap.parse_args(argv)
    tags = tuple(args.tags.split(","))
    plan = ResonancePlan(args.size, tags, CHIRP, halve_dt="none", restress=False, moduli=args.size != "smoke",
                         stepped=None, continuous_on=(), linearity=(), mode_periods=0)
    store = Path(args.store)
    got = {}

    def write(probed, engines, out):
        got.update(measured(probed, store, tags))
        return Path(out)

    here = sys.modules[__name__]
    here.STUDY = Study("network-vs-broadband", lambda e, run, st: run_resonance(e, run, st, plan), write)
    studies.REGISTRY["network-vs-broadband"] = f"{__name__}:STUDY"
    studies.run_study("network-vs-broadband", store / "report", store, engines=[args.engine], workers=1, yes=True)
    for tag in tags:
        if got.get(tag, {}).get("packing"):
            print(compare(args.size, tag, got[tag]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
