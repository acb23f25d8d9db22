"""Benchmark (not a test): the cost estimate against the measured times, per matrix and engine.

    python3 bench/bench_cost.py [--suite quick] [--store S] [--history H] [--engines E,..] [--workers 2]

Runs a suite's matrices (as ``demxval report`` does: one local pool for all; no report is written) and,
for each matrix, shows side by side:

- *printed*: the estimate the harness prints before the matrix starts, calibrated on the store's
  runs at that moment (and on those of ``--history``, a store of earlier runs);
- *leave one out*: after the suite, each run estimated from every other run of the store (and of
  ``--history``): what a store holding the rest would have printed;
- *measured*: the engine seconds its new runs took (sum per engine) and the matrix wall time.

The load average is printed before and after: other work on the machine slows the engines.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

from demxval.adapters import ENGINES
from demxval.backends import SharedBackend
from demxval.cost import CostModel, estimate, past_runs
from demxval.matrix import _slots, _spec, run_matrix
from demxval.runner import discover_all, prepare
from demxval.store import RunStore
from demxval.studies import get_study
from demxval.studies.packings import run_packings


#: a quarter of the packings suite: two stresses, two seeds (each run has a sibling of another seed)
CI_SUBSET = partial(run_packings, size="ci", tags=("55kpa", "113kpa"), seeds=(1, 2))


class Recorder:
    """``run_cells`` for a study: runs each matrix and keeps what it needs for the table."""

    def __init__(self, store: Path, history: Path | None, workers: int):
        self.store, self.history, self.workers, self.matrices = store, history, workers, []
        self.backend = SharedBackend("pool", workers=workers, log_dir=store / ".logs")  # as demxval report has it

    def model(self, exclude: str = "") -> CostModel:
        runs = past_runs(self.store) + (past_runs(self.history) if self.history else [])
        return CostModel([r for r in runs if not exclude or r.key != exclude])

    def __call__(self, cells):
        rs = RunStore(self.store)
        preps = [prepare(c.scenario, c.engine, c.variant, stage=c.stage, upstream=c.upstream) for c in cells]
        todo = {p.key: p for p in preps if p.early is None and not rs.is_complete(rs.folder(p.identity), p.key)}
        model = self.model()
        printed = estimate([_spec(p, 1) for p in todo.values()], _slots("pool", self.workers, 1), model)
        t0 = time.perf_counter()
        outs = run_matrix(cells, self.store, 3600, backend=self.backend, yes=True, quiet=True, cost_model=model)
        wall = time.perf_counter() - t0
        new = [o for o in outs if o.key in todo and not o.reused and o.record.wall_time]
        self.matrices.append({"name": cells[0].scenario.meta.name if cells else "-", "todo": todo, "printed": printed,
                              "wall": wall, "new": new})
        return outs


def left_out(rec: Recorder, m: dict) -> tuple[dict[str, float], float]:
    """Each run of a matrix estimated from every other run (itself left out): seconds per engine, wall."""
    runs = rec.model().history
    per: dict[str, float] = {}
    longest = 0.0
    for p in m["todo"].values():
        s = CostModel([r for r in runs if r.key != p.key]).seconds(_spec(p, 1))
        per[p.engine] = per.get(p.engine, 0.0) + s
        longest = max(longest, s)
    return per, max(longest, sum(per.values()) / max(1, m["printed"].slots))


def table(rec: Recorder) -> str:
    """Per matrix and engine: runs, printed and leave-one-out estimates, measured; then the wall times."""
    lines = [f"{'matrix (first scene)':28s} {'engine':9s} {'runs':>5s} {'printed [s]':>12s} {'left out [s]':>12s} "
             f"{'measured [s]':>12s} {'printed/meas.':>13s} {'left out/meas.':>14s}"]
    for m in rec.matrices:
        per, loo_wall = left_out(rec, m)
        measured: dict[str, float] = {}
        for o in m["new"]:
            measured[o.engine] = measured.get(o.engine, 0.0) + o.record.wall_time
        rows = [(engine, e["runs"], e["seconds"], per[engine], measured.get(engine, float("nan")))
                for engine, e in sorted(m["printed"].per_engine.items())]
        rows.append(("(wall)", m["printed"].runs, m["printed"].wall_seconds, loo_wall, m["wall"]))
        for engine, runs, printed, loo, got in rows:
            lines.append(f"{m['name'][:28]:28s} {engine:9s} {runs:5d} {printed:12.1f} {loo:12.1f} {got:12.1f} "
                         f"{printed / got:13.2f} {loo / got:14.2f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="quick", help="a registered suite, or ci-subset: the packings suite at ci size "
                                                   "on 55 and 113 kPa, seeds 1 and 2 (12 of its 39 packing runs, and 6 of its 12 moduli runs)")
    ap.add_argument("--store", default=None, help="run store (default: a fresh temporary one)")
    ap.add_argument("--history", default=None, help="a store of earlier runs to calibrate on as well")
    ap.add_argument("--engines", default=",".join(ENGINES))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    engines = args.engines.split(",")
    discover_all(engines)
    print(f"suite {args.suite}, engines {','.join(engines)}, pool of {args.workers}, "
          f"load average before {os.getloadavg()[0]:.2f}", flush=True)
    with tempfile.TemporaryDirectory(prefix="demxval-bench-cost-") as tmp:
        store = Path(args.store or Path(tmp) / "store").resolve()
        rec = Recorder(store, Path(args.history).resolve() if args.history else None, args.workers)
        t0 = time.perf_counter()
        study = CI_SUBSET if args.suite == "ci-subset" else get_study(args.suite).run
        with rec.backend:
            study(engines, rec, store)
        total = time.perf_counter() - t0
        print(table(rec))
    print(f"suite wall {total:.1f} s; load average after {os.getloadavg()[0]:.2f} (1 min), "
          f"{os.getloadavg()[1]:.2f} (5 min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
