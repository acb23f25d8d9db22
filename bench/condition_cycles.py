"""Benchmark and measurement (not a test): how many conditioning cycles a packing needs (issue 20, item 1).

For each number of cycles N at full strain (0: no conditioning), the first stress's packing is probed by the
broadband chirp at the plan's amplitude and at larger ones (``--factors``, multiples of the chirp's velocity
amplitude); the report's linearity table gives, per engine, the 3 lambda/4 peak, its Q and the drive strain
where the peak leaves its small-amplitude value (the threshold). The engines' time per probe is printed
beside them: the conditioning's cost is the difference from N = 0.

    python3 bench/condition_cycles.py --size smoke --engines liggghts --cycles 0,20,80 --store DIR
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from demxval import studies
from demxval.scenarios.probing import Conditioning
from demxval.studies import Study, run_study
from demxval.studies.resonance import CHIRP, ProbeProtocol, ResonancePlan, run_resonance, write

PLANS: dict = {}


def plan_for(size: str, tag: str, cycles: int, ramp: int, final: float, factors: tuple[float, ...],
             rest: float) -> ResonancePlan:
    """The measuring plan: one packing, broadband at each factor, conditioned with ``cycles`` (0: none)."""
    cond = (Conditioning(cycles=cycles, ramp_cycles=ramp, final_strain=final, rest=rest, rise_cycles=min(2, cycles))
            if cycles else None)
    layers = 6 if size == "smoke" else 11
    return ResonancePlan(size, (tag,), CHIRP, halve_dt="none", restress=False, moduli=False, stepped=None,
                         continuous_on=(), linearity=factors, mode_periods=0,
                         protocol=ProbeProtocol(shape_layers=layers, condition=cond))


def study(name: str) -> Study:
    plan = PLANS[name]
    return Study(name, lambda engines, run_cells, store: run_resonance(engines, run_cells, store, plan), write)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="smoke")
    ap.add_argument("--tag", default="10kpa")
    ap.add_argument("--engines", default="liggghts")
    ap.add_argument("--cycles", default="0,20,80")
    ap.add_argument("--ramp", type=int, default=20)
    ap.add_argument("--final", type=float, default=5e-9)
    ap.add_argument("--rest", type=float, default=1e-3)
    ap.add_argument("--factors", default="10,30,100")
    ap.add_argument("--store", required=True)
    a = ap.parse_args(argv)
    factors = tuple(float(x) for x in a.factors.split(","))
    engines = a.engines.split(",")
    rows = []
    for n in (int(x) for x in a.cycles.split(",")):
        name = f"_condition-{n}"
        PLANS[name] = plan_for(a.size, a.tag, n, a.ramp, a.final, factors, a.rest)
        studies.REGISTRY[name] = f"{__name__}:study_{n}"
        setattr(sys.modules[__name__], f"study_{n}", study(name))
        out = Path(a.store) / f"report-N{n}"
        done = run_study(name, out, Path(a.store) / "store", engines=engines, yes=True, quiet=True, timeout=3600)
        data = json.loads((out / "results.json").read_text())
        secs = {}
        for r in data["runs"]:
            if r["role"] in ("broadband",) and r["status"] == "ok":
                secs[r["engine"]] = r["wall_time_s"]
        for r in data.get("linearity", []):
            rows.append({"N": n, **{k: r.get(k) for k in ("engine", "f_3l4_Hz", "Q_3l4", "threshold", "bracket",
                                                           "drive_strains", "departures")},
                         "probe_s": secs.get(r["engine"])})
        print(f"N = {n}: {len(done.outcomes)} runs", file=sys.stderr)
    print(f"{'N':>4s} {'engine':9s} {'f(3l/4) Hz':>10s} {'Q':>6s} {'threshold':>10s} {'probe s':>8s}  drive strains: departures")
    for r in rows:
        print(f"{r['N']:4d} {r['engine']:9s} {r['f_3l4_Hz'] or float('nan'):10.0f} {r['Q_3l4'] or float('nan'):6.1f} "
              f"{r['threshold'] if r['threshold'] is not None else float('nan'):10.3g} {r['probe_s'] or float('nan'):8.1f}  "
              f"{r['drive_strains']}: {r['departures']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
