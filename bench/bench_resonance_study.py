"""Benchmark (not a test): a resonance study run twice into a fresh store, side by side.

Per invocation and engine: the runs, how many were run (not reused), the engines' time summed
over them, and the harness's per-run overhead (translating the scene, reading the results,
committing and re-reading them: the run's timings; a reused run's, as its provenance recorded
them when it ran) as a fraction of the engine time. The second invocation, same store, must
rerun nothing; its wall time over the first's is printed.

    python3 bench/bench_resonance_study.py [--suite resonance-ci] [--engines liggghts,lammps,yade,pybullet]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from demxval.studies import run_study


def _costs(o) -> tuple[float, float]:
    """(engine, harness) seconds of one run: this invocation's timings for a new run, its provenance
    (recorded when it ran: translation, engine and reading) for a reused one."""
    t = o.timings if not o.reused else (o.provenance or {}).get("timings", {})
    engine = float(t.get("engine", 0.0))
    harness = sum(float(t.get(k, 0.0)) for k in ("translate", "read", "store", "reread"))
    return engine, harness


def invocation(suite: str, engines: list[str], root: Path, n: int) -> dict:
    """One ``run_study`` into ``root``'s store: its wall time and, per engine, what its runs cost."""
    t0 = time.perf_counter()
    done = run_study(suite, root / f"report-{n}", root / "store", engines=engines, quiet=True, yes=True)
    wall = time.perf_counter() - t0
    runs = {o.key: o for o, _ in done.outcomes if o.key}
    per = {}
    for o in runs.values():
        row = per.setdefault(o.engine, {"runs": 0, "new": 0, "engine": 0.0, "harness": 0.0})
        engine, harness = _costs(o)
        row.update(runs=row["runs"] + 1, new=row["new"] + (not o.reused), engine=row["engine"] + engine,
                   harness=row["harness"] + harness)
    return {"wall": wall, "per_engine": per, "new": sum(r["new"] for r in per.values()),
            "failed": len(done.failures)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="resonance-ci")
    p.add_argument("--engines", default="liggghts,lammps,yade,pybullet")
    p.add_argument("--keep", help="folder of the store (<keep>/store) and reports (default: a temporary one); "
                                  "a store that already holds the study makes the first invocation a rerun too")
    args = p.parse_args(argv)
    engines = args.engines.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep or tmp)
        first, second = (invocation(args.suite, engines, root, n) for n in (1, 2))
    print(f"{args.suite} on {','.join(engines)}; {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f} at the end")
    print(f"{'invocation':10s} {'engine':9s} {'runs':>5s} {'new':>5s} {'engine [s]':>11s} {'harness [s]':>12s} "
          f"{'overhead':>9s}")
    for name, r in (("first", first), ("second", second)):
        for engine, e in sorted(r["per_engine"].items()):
            share = e["harness"] / e["engine"] if e["engine"] else float("nan")
            print(f"{name:10s} {engine:9s} {e['runs']:5d} {e['new']:5d} {e['engine']:11.1f} {e['harness']:12.2f} "
                  f"{share:9.2%}")
        print(f"{name:10s} wall {r['wall']:.1f} s, {r['new']} run(s) run, {r['failed']} failed")
    print(f"second / first wall time: {second['wall'] / first['wall']:.2%}; runs rerun on the second: {second['new']}")
    return 0 if second["new"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
