"""Benchmark (not a test): the cost estimate against the engine time of every part of a written report, offline.

    python3 bench/cost_by_part.py REPORT STORE [--model shipped|others]

Each part's runs are read from its results.json (``runs``: the ``run`` key prefix, for the stability part also
its sub-part), their size and steps from the store's provenance.json; each run is estimated as
``demxval.cost`` would before it starts, by the shipped figures (``shipped``: a fresh store) or by every run
of the store outside that part (``others``: a store holding the other parts) or every other run of the
store (``one-out``: a store holding everything but that run), and set beside the engine wall time
it took. Reused runs count: the time is the one stored when they ran. The load average of the machine at
that time is not known here; a loaded machine's runs take longer than the shipped figures say.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

from demxval.cost import CostModel, RunSpec, past_runs


def part_runs(report: Path) -> dict[str, set[str]]:
    """Part (and stability sub-part) -> the run key prefixes its results.json lists."""
    out: dict[str, set[str]] = defaultdict(set)
    for results in sorted(Path(report).glob("*/results.json")):
        for row in json.loads(results.read_text()).get("runs", []):
            if row.get("run") and row.get("status") in ("ok", "blew up"):
                name = results.parent.name + (f"/{row['part']}" if row.get("part") else "")
                out[name].add(row["run"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("report")
    ap.add_argument("store")
    ap.add_argument("--model", choices=("shipped", "others", "one-out"), default="shipped")
    a = ap.parse_args()
    history = past_runs(a.store)
    by_prefix = {r.key[:20]: r for r in history}
    print(f"{'part':34s} {'runs':>5s} {'estimated':>10s} {'measured':>10s} {'est/meas':>8s}")
    for part, keys in part_runs(Path(a.report)).items():
        runs = [by_prefix[k] for k in keys if k in by_prefix]
        def model(run):
            if a.model == "shipped":
                return CostModel([])
            if a.model == "one-out":
                return CostModel([r for r in history if r.key != run.key])
            return CostModel([r for r in history if r.key[:20] not in keys])

        est = sum(model(r).seconds(RunSpec(r.engine, r.particles, r.planned_steps, r.cores, r.stage, r.ends_early))
                  for r in runs)
        meas = sum(r.wall for r in runs)
        print(f"{part:34s} {len(runs):5d} {est:9.1f}s {meas:9.1f}s {est / meas if meas else float('nan'):8.2f}")


if __name__ == "__main__":
    main()
