"""Benchmark (not a test): one matrix of small LIGGGHTS runs through the serial, local-pool and Dask
backends, side by side, and the harness overhead per run as a fraction of engine time.

    python3 bench/bench_backends.py [--workers 2] [--no-dask] [--repeat-scenes 1] [--matrix packings-smoke]

Each backend runs the same cells into a fresh store. "Engine" is the engine process's wall time
(``RunRecord.wall_time``: from Popen to exit, so the engine's own start-up counts as engine time);
the harness parts are measured in the worker (translate, read and check the output, write the
records and rename into the store) and in the parent (re-reading the results from the store).
"Overhead per run, all in" is ``(matrix wall x runs at once - engine time) / runs``: everything
that is not an engine running, worker start-up and dispatch included; "after the first start"
leaves out the time to the first engine start (the parent checking the cells, and pool workers
starting Python and importing the harness).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from demxval.backends import machine_cores, make_backend
from demxval.runner import discover, discover_all
from demxval.scenarios import load_scenario
from demxval.matrix import Cell, run_matrix
from demxval.scenarios.transforms import at_fraction
from demxval.studies import get_study
from demxval.studies.packings import packing_engines
from demxval.studies.pairs import DT_FRACTIONS

SCENES = ("pair-elastic", "plane-elastic", "pair-bidisperse", "pair-damped")


def cells(repeat: int = 1) -> list[Cell]:
    """4 scenes x 5 timesteps (20 runs), times ``repeat`` with longer runs for repeats > 1."""
    out = []
    for k in range(repeat):
        for name in SCENES:
            base = load_scenario(name)
            if k:
                base = base.with_changes(run={"duration": base.run.duration * (1 + k)})
            out += [Cell(at_fraction(base, f), "liggghts") for f in DT_FRACTIONS]
    return out


def run(matrix, store: Path, backend, workers: int) -> dict:
    """Run the matrix once (fresh store), then again (everything reused); the figures of both.

    ``matrix`` is a list of cells, or a study's name (its matrices run one after the other, as
    ``demxval report --suite`` runs them)."""
    def run_cells(cells, be=backend, quiet_workers=workers):
        return run_matrix(cells, store, 600, workers=quiet_workers if be != "serial" else None, backend=be,
                          quiet=True, yes=True)

    def go(be):
        if isinstance(matrix, str):
            return get_study(matrix).run(packing_engines(), lambda cells: run_cells(cells, be), store).outcomes
        return run_cells(matrix, be)

    t0, t0_unix = time.perf_counter(), time.time()
    outs = [o for o in go(backend) if o.record.status != "unsupported"]
    wall = time.perf_counter() - t0
    t1 = time.perf_counter()
    again = [o for o in go("serial") if o.record.status != "unsupported"]
    rerun = time.perf_counter() - t1
    bad = [o for o in outs if not o.ok]
    if bad:
        sys.exit(f"{len(bad)} run(s) failed, e.g. {bad[0].record.status}: {bad[0].record.message}")
    assert all(o.reused for o in again)
    first = min(o.provenance["start_unix"] for o in outs) - t0_unix
    return {"outs": outs, "wall": wall, "rerun": rerun, "first": first}


def median(outs, part: str) -> float:
    return statistics.median(o.timings.get(part, 0.0) for o in outs)


def rows(res: dict, slots: int) -> dict[str, float]:
    """The figures of one backend."""
    outs, n = res["outs"], len(res["outs"])
    engine = sum(o.record.wall_time for o in outs)
    parts = {p: median(outs, p) for p in ("translate", "engine", "read", "store", "reread", "total")}
    measured = ("translate", "engine", "read", "store")
    other = statistics.median(o.timings["total"] - sum(o.timings.get(p, 0.0) for p in measured) for o in outs)
    harness = parts["translate"] + parts["read"] + parts["store"] + parts["reread"] + other
    all_in = (res["wall"] * slots - engine) / n
    steady = (res["wall"] - res["first"]) * slots
    return {
        "matrix wall [s]": res["wall"],
        "to the first engine start [s]": res["first"],
        "engine time, sum [s]": engine,
        "engine per run, median [ms]": 1e3 * parts["engine"],
        "translate per run [ms]": 1e3 * parts["translate"],
        "read + check per run [ms]": 1e3 * parts["read"],
        "store (records, rename) [ms]": 1e3 * parts["store"],
        "re-read in parent [ms]": 1e3 * parts["reread"],
        "other in worker [ms]": 1e3 * other,
        "harness per run [ms]": 1e3 * harness,
        "harness / engine": harness / parts["engine"],
        "overhead per run, all in [ms]": 1e3 * all_in,
        "all-in overhead / engine": all_in * n / engine,
        "same, after the first start": (steady - engine) / engine,
        "rerun, all reused [s]": res["rerun"],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=min(2, machine_cores()))
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--repeat-scenes", type=int, default=1, help="more (and longer) runs: 20 x this")
    ap.add_argument("--matrix", default="pairs", choices=("pairs", "packings-smoke"),
                    help="20 LIGGGHTS pair runs (default), or the packings-smoke study (its packings on LIGGGHTS, "
                         "YADE and LAMMPS, then the moduli of the shared packing)")
    args = ap.parse_args(argv)
    info = discover("liggghts")
    if not info.available:
        sys.exit(f"liggghts: {info.missing}")
    discover_all(packing_engines())  # once per process: not part of any backend's matrix wall
    matrix = cells(args.repeat_scenes) if args.matrix == "pairs" else args.matrix
    what = f"{len(matrix)} LIGGGHTS runs ({info.version})" if args.matrix == "pairs" else \
        f"the {args.matrix} study on {', '.join(packing_engines())}"
    print(f"{what}, {machine_cores()} cores, {args.workers} workers, load average before {os.getloadavg()[0]:.2f}")
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="demxval-bench-") as tmp:
        results["serial"] = rows(run(matrix, Path(tmp) / "serial", "serial", 1), 1)
        results[f"pool({args.workers})"] = rows(run(matrix, Path(tmp) / "pool", "pool", args.workers), args.workers)
        if not args.no_dask:
            t0 = time.perf_counter()
            with make_backend("dask", workers=args.workers) as dask:
                start = time.perf_counter() - t0
                res = run(matrix, Path(tmp) / "dask", dask, args.workers)
                results[f"dask({args.workers})"] = rows(res, args.workers)
            print(f"(the dask LocalCluster took {start:.2f} s to start, not counted in its matrix wall; "
                  "pool workers start inside the matrix wall)")
    names = list(results)
    print(f"{'':32s}" + "".join(f"{n:>12s}" for n in names))
    for label in results["serial"]:
        print(f"{label:32s}" + "".join(f"{results[n][label]:12.3g}" for n in names))
    base = results["serial"]["matrix wall [s]"]
    print(f"{'speed-up against serial':32s}" + "".join(f"{base / results[n]['matrix wall [s]']:12.3g}" for n in names))
    steady = {n: results[n]["matrix wall [s]"] - results[n]["to the first engine start [s]"] for n in names}
    print(f"{'same, after the first start':32s}" + "".join(f"{steady['serial'] / steady[n]:12.3g}" for n in names))
    print(f"load average after {os.getloadavg()[0]:.2f} (other work on the machine slows the parallel columns)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
