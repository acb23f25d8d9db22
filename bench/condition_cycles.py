"""Benchmark and measurement (not a test): how many conditioning cycles a packing needs (issue 20, item 1).

For each number of cycles N at full strain (0: no conditioning), the first stress's packing is probed by the
broadband chirp at the plan's amplitude and at larger ones (``--factors``, multiples of the chirp's velocity
amplitude); the report's linearity table gives, per engine, the 3 lambda/4 peak, its Q and the drive strain
where the peak leaves its small-amplitude value (the threshold). The engines' time per probe is printed
beside them: the conditioning's cost is the difference from N = 0.

    python3 bench/condition_cycles.py --size smoke --engines liggghts --cycles 0,20,80 --store DIR
    python3 bench/condition_cycles.py --size smoke --engines liggghts,lammps --cycles 20 --rest 2e-4,1e-3,3e-3 --factors "" --store DIR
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
    ap.add_argument("--rest", default="1e-3", help="rest after the ramp-down [s], a comma list to scan it")
    ap.add_argument("--factors", default="10,30,100", help="linearity factors ('' for the chirp alone)")
    ap.add_argument("--store", required=True)
    a = ap.parse_args(argv)
    factors = tuple(float(x) for x in a.factors.split(",") if x)
    engines = a.engines.split(",")
    rows = []
    combos = [(int(n), float(r)) for n in a.cycles.split(",") for r in a.rest.split(",")]
    for n, rest in combos:
        name = f"_condition-{n}-{rest:g}"
        PLANS[name] = plan_for(a.size, a.tag, n, a.ramp, a.final, factors, rest)
        attr = f"study_{len(PLANS)}"
        studies.REGISTRY[name] = f"{__name__}:{attr}"
        setattr(sys.modules[__name__], attr, study(name))
        out = Path(a.store) / f"report-N{n}-rest{rest:g}"
        done = run_study(name, out, Path(a.store) / "store", engines=engines, yes=True, quiet=True, timeout=3600)
        data = json.loads((out / "results.json").read_text())
        secs = {}
        for r in data["runs"]:
            if r["role"] in ("broadband",) and r["status"] == "ok":
                secs[r["engine"]] = r["wall_time_s"]
        lin = {r["engine"]: r for r in data.get("linearity", [])}
        cone = {(c["engine"], c["stage"]): c["near_cone_fraction"] for c in data.get("cone", [])}
        for p in data["peaks"]:
            if p["role"] == "broadband" and p["mode"] == "3 lambda/4":
                e, t = p["engine"], lin.get(p["engine"], {})
                rows.append({"N": n, "rest": rest, "engine": e, "f_3l4_Hz": p["frequency_Hz"], "Q_3l4": p["Q"],
                             "threshold": t.get("threshold"), "drive_strains": t.get("drive_strains", ""),
                             "departures": t.get("departures", ""), "probe_s": secs.get(e),
                             "cone": (cone.get((e, "settle")), cone.get((e, "condition-rest")))})
        print(f"N = {n}: {len(done.outcomes)} runs", file=sys.stderr)
    print(f"{'N':>4s} {'rest s':>7s} {'engine':9s} {'f(3l/4) Hz':>10s} {'Q':>6s} {'threshold':>10s} {'probe s':>8s} {'cone before/after':>17s}  drive strains: departures")
    for r in rows:
        print(f"{r['N']:4d} {r['rest']:7.1e} {r['engine']:9s} {r['f_3l4_Hz'] or float('nan'):10.0f} {r['Q_3l4'] or float('nan'):6.1f} "
              f"{r['threshold'] if r['threshold'] is not None else float('nan'):10.3g} {r['probe_s'] or float('nan'):8.1f} "
              f"{'/'.join('-' if c is None else f'{c:.3f}' for c in r['cone']):>17s}  "
              f"{r['drive_strains']}: {r['departures']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
