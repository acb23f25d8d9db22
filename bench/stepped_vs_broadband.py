"""Measurement (not a test): the ring-up stepped sine against broadband at one stress (issue 20 item 4).

Runs, through the study's machinery and run store, the packing of ``--size`` at ``--tag`` (the shared
packer's, exactly the resonance study's), the study's broadband chirp (and its 0.3x linearity twin), then the
ring-up stepped sine (:class:`demxval.studies.resonance.RingUp`) around 3 lambda/4 at each ``--factors``
multiple of the chirp's amplitude, on every ``--engines`` (one run at a time); and, with ``--ringdown``, the
chirp with that much ring-down (the check that the study's 0.8 ms lets the peak ring out). Prints one
markdown table: per engine and factor, the stepped f0 (complex single-mode fit) over the full window and the
last 40 periods, against the broadband peak (the report's) and the same complex fit through the broadband
H1 over the stepped points' band, the linear-background fit beside, and how long the broadband record runs
after the chirp passes the peak, in ring-up times (the ring-down a Fourier transfer function needs).

    python bench/stepped_vs_broadband.py --size smoke --tag 10kpa --engines liggghts,lammps \\
        --factors 0.3,1 --points 5 --ringdown 4e-3 --store /tmp/stepped/store
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from demxval import studies
from demxval.studies import Study
from demxval.studies.resonance import CHIRP, SMOKE_PROTOCOL, ProbeProtocol, ResonancePlan, RingUp, run_resonance

MODE = "3 lambda/4"
#: the name the study registry imports this script's study by (run as a script, it is __main__)
MODULE = "stepped_vs_broadband"


def _linearity(factor: float | None) -> tuple[float, ...]:
    """The chirp's 0.3x run, and one at the stepped drive's multiple where that is another one below 1x."""
    return tuple(sorted({0.3} | ({factor} if factor is not None and factor < 1.0 else set())))


def plan_for(size: str, tag: str, factor: float | None, ringdown: float | None = None, points: int = 5) -> ResonancePlan:
    """The study's chirp at ``tag`` (and its 0.3x twin), and the ring-up stepped sine at ``factor`` (None: none)."""
    chirp = CHIRP if ringdown is None else CHIRP.model_copy(update={"ringdown": ringdown})
    return ResonancePlan(size, (tag,), chirp, halve_dt="none", restress=False, moduli=False, stepped=None,
                         continuous_on=(), linearity=_linearity(factor) if ringdown is None else (), mode_periods=0,
                         stepped_modes=(MODE,), ringup=None if factor is None else RingUp(factor=factor, points=points),
                         protocol=SMOKE_PROTOCOL if size == "smoke" else ProbeProtocol())


def bb_fit(probed, engine: str, role: str, band: tuple[float, float]):
    """(report's peak f, Q; the complex single-mode fit of the broadband H1 over ``band``) of one run."""
    from demxval.metrics.peaks import fit_single_mode

    peaks = probed.measured["peaks"]
    row = peaks[(peaks.engine == engine) & (peaks.role == role) & (peaks["mode"] == MODE)]
    if row.empty:
        return math.nan, math.nan, None
    _, b = probed.measured["broadband"][(role, probed.plan.tags[0], engine)]
    tf = b.transfer
    keep = (tf.frequency >= band[0]) & (tf.frequency <= band[1])
    try:
        fit = fit_single_mode(tf.frequency[keep], tf.h1[keep])
    except ValueError:
        fit = None
    return float(row.frequency_Hz.iloc[0]), float(row.Q.iloc[0]), fit


def run(args) -> None:
    here = sys.modules[MODULE]
    store = Path(args.store)
    results = {}
    for factor in [float(x) for x in args.factors.split(",")] + ([None] if args.ringdown else []):
        plan = plan_for(args.size, args.tag, factor, args.ringdown if factor is None else None, args.points)
        key = f"stepped-vs-bb-{factor}"

        def write(probed, engines, out, factor=factor):
            results[factor] = probed
            Path(out).mkdir(parents=True, exist_ok=True)
            return Path(out) / "none.html"

        setattr(here, "STUDY", Study(key, lambda e, r, s, plan=plan: run_resonance(e, r, s, plan), write))
        studies.REGISTRY[key] = f"{MODULE}:STUDY"
        studies.run_study(key, store / "report", store, engines=args.engines.split(","), workers=1, yes=True,
                          quiet=True)
    print(table(results, args.engines.split(",")))


def table(results: dict, engines: list[str]) -> str:
    """The markdown table (module docstring)."""
    from demxval.metrics.resonance import ringup_peaks

    chirp_rate = (CHIRP.stop - CHIRP.start) / CHIRP.duration
    lines = ["| engine | stepped drive | points, periods (discard after rise) | stepped f0 [Hz] (Q) | f0, last 40 periods | "
             "40 vs full | broadband peak [Hz] (Q) | stepped vs broadband | linear-background fit: f0, vs broadband | "
             "complex fit of H1 over the band | record after the chirp passes f0 [ring-up times] |", "|" + "---|" * 11]
    long_bb = results.get(None)
    for factor, probed in results.items():
        if factor is None:
            continue
        rp = ringup_peaks(probed.measured)
        r = probed.plan.ringup
        for engine in engines:
            g = rp[rp.engine == engine] if not rp.empty else rp
            if g.empty:
                lines.append(f"| {engine} | x{factor:g} | not measured | | | | | | | |")
                continue
            s = g.iloc[0]
            pts = probed.measured["ringup"]
            fp = sorted(set(pts[(pts.engine == engine)].frequency_Hz))
            band = (fp[0] * 0.999, fp[-1] * 1.001)
            role = "broadband" if factor == 1.0 else f"linearity:{factor:g}"
            if role not in set(probed.measured["peaks"].role):
                role = "broadband"
            fb, qb, fit = bb_fit(probed, engine, role, band)
            d = fb / s.frequency_Hz - 1.0
            q = s.get("Q", math.nan)
            disc, ana = r.periods(q if math.isfinite(q) else 50)
            # the chirp passes fb at t = (fb - start) / rate; the rest of the chirp and the ring-down follow
            after = (CHIRP.duration - (fb - CHIRP.start) / chirp_rate + probed.plan.broadband.ringdown) * math.pi * fb / q
            lin = ringup_peaks(probed.measured, "linear")
            lin = lin[lin.engine == engine].iloc[0]
            cf = (f"{fit.frequency.value:.0f} +- {fit.frequency.uncertainty:.0f} (Q {fit.quality.value:.1f}): "
                  f"{fit.frequency.value / s.frequency_Hz - 1:+.2%}" if fit is not None else "no fit")
            lines.append(f"| {engine} | x{factor:g} (strain {s.drive_strain:.2g}) | {int(s.points)}, {s.periods:.0f} "
                         f"| {s.frequency_Hz:.0f} +- {s.frequency_sd_Hz:.0f} ({q:.1f}) | {s.check_frequency_Hz:.0f} +- "
                         f"{s.check_frequency_sd_Hz:.0f} | {s.window_change:+.3%} | {fb:.0f} ({qb:.1f}) [{role}] | "
                         f"{d:+.2%} | {lin.frequency_Hz:.0f} +- {lin.frequency_sd_Hz:.0f} (Q {lin.Q:.1f}): "
                         f"{fb / lin.frequency_Hz - 1:+.2%}; 40 vs full {lin.window_change:+.3%} | {cf} | {after:.1f} (e^-x = {math.exp(-after):.1%}) |")
    if long_bb is not None:
        pk = long_bb.measured["peaks"]
        for engine in engines:
            row = pk[(pk.engine == engine) & (pk["mode"] == MODE) & (pk.role == "broadband")]
            if not row.empty:
                lines.append(f"\nbroadband with {long_bb.plan.broadband.ringdown * 1e3:g} ms ring-down, {engine}: "
                             f"{row.frequency_Hz.iloc[0]:.0f} +- {row.frequency_sd_Hz.iloc[0]:.0f} Hz (Q {row.Q.iloc[0]:.1f})")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="smoke")
    ap.add_argument("--tag", default="10kpa")
    ap.add_argument("--engines", default="liggghts,lammps")
    ap.add_argument("--factors", default="0.3,1")
    ap.add_argument("--points", type=int, default=5)
    ap.add_argument("--ringdown", type=float, default=None)
    ap.add_argument("--store", default="/tmp/stepped/store")
    run(ap.parse_args(argv))


if __name__ == "__main__":
    sys.modules.setdefault(MODULE, sys.modules["__main__"])
    main()
