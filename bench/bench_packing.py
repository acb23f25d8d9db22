"""Benchmark (not a test): the oedometric packing on each engine, one after the other in one invocation.

For each engine: the steps the protocol took (its stages may end early), particle-steps per second
of the engine process, its wall time, and the harness's overhead as a fraction of the engine's
time: ``harness / engine`` with ``harness`` the rest of the run's wall time as this script sees
it (translation, starting the process, reading the results, re-reading them from the store to check
the committed copy, committing). Engine discovery (the version banner, once per process: 0.2 s for
LIGGGHTS and LAMMPS, 1.1 s for YADE) is measured apart and not counted.
Runs are serial (``backend="serial"``) so that no two engines share the machine while measured.

    python3 bench/bench_packing.py [--size ci] [--stress 55kpa] [--engines liggghts,yade,lammps]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from demxval.studies.packings import STRESSES, packing_engines, packing_scene
from demxval.runner import discover
from demxval.matrix import Cell, run_matrix


def bench(engines, size: str, tag: str, seed: int, store: Path, timeout: float) -> list[dict]:
    """One row per engine: status, particles, steps, engine and harness wall time, throughput."""
    sc = packing_scene(size, tag, seed)
    rows = []
    for engine in engines:
        t0 = time.perf_counter()
        discover(engine)  # once per process (the engine's version banner): not a per-run cost
        found = time.perf_counter() - t0
        t0 = time.perf_counter()
        (o,) = run_matrix([Cell(sc, engine, stage="packing")], store, timeout, backend="serial", quiet=True, yes=True)
        total = time.perf_counter() - t0
        stages = (o.results.meta.get("stages") if o.ok else None) or []
        steps = int(stages[-1]["end_step"]) if stages else 0
        engine_wall = o.record.wall_time or float("nan")
        rows.append({"engine": engine, "status": o.record.status, "version": o.record.version,
                     "particles": len(sc.particles), "steps": steps, "engine_s": engine_wall,
                     "psteps_per_s": len(sc.particles) * steps / engine_wall if steps else float("nan"),
                     "harness_s": total - engine_wall, "overhead": (total - engine_wall) / engine_wall,
                     "read_s": o.timings.get("read", float("nan")), "reread_s": o.timings.get("reread", float("nan")),
                     "store_s": o.timings.get("store", float("nan")),
                     "discover_s": found, "reused": o.reused,
                     "ended_by": ",".join(str(s.get("ended_by")) for s in stages)})
    return rows


def table(rows: list[dict]) -> str:
    """Fixed-width table of the rows."""
    head = ("engine", "status", "particles", "steps", "engine [s]", "p-steps/s", "harness [s]", "overhead",
            "read [s]", "store [s]", "re-read [s]", "discovery [s]", "stages ended by", "version")
    fmt = lambda x: f"{x:.3g}" if isinstance(x, float) else str(x)  # noqa: E731
    body = [(r["engine"], r["status"], r["particles"], r["steps"], fmt(r["engine_s"]), fmt(r["psteps_per_s"]),
             fmt(r["harness_s"]), f"{r['overhead']:.1%}", fmt(r["read_s"]), fmt(r["store_s"]), fmt(r["reread_s"]),
             fmt(r["discover_s"]),
             r["ended_by"], r["version"]) for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *body)]
    return "\n".join("  ".join(str(x).ljust(w) for x, w in zip(line, widths)) for line in (head, *body))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", default="ci", choices=("smoke", "ci", "paper"))
    p.add_argument("--stress", default="55kpa", choices=tuple(STRESSES))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--engines", default=",".join(packing_engines()))
    p.add_argument("--store", default=None, help="run store (default: a fresh temporary one, so nothing is reused)")
    p.add_argument("--timeout", type=float, default=3600.0)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="demxval-bench-") as tmp:
        rows = bench(args.engines.split(","), args.size, args.stress, args.seed, Path(args.store or tmp), args.timeout)
    print(f"oedo-{args.size}-{args.stress} seed {args.seed}, serial, one engine at a time")
    print(table(rows))
    return 0 if all(r["status"] == "ok" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
