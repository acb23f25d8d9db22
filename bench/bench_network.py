"""Benchmark (not a test): the normal-mode solver (metrics/network.py) on real packing files.

Per packing: contacts and assembly, the static column estimate, the eigen-solve with the servo
wall free (the modes up to the automatic f_max) and held, and the predicted H1 of the probe's pair
by modal superposition over the held-walls modes (1 kHz steps over the band). Packing files are
the neutral files a resonance run writes into its store (``<store>/packings/*-compress.json``);
the scene (materials, contact, servo) is the library's ``oedo-<size>-<tag>`` named in the file.

    python3 bench/bench_network.py STORE/packings/*-compress.json
    python3 bench/bench_network.py --loaded STORE/packings/*-compress.json

Run it with ``OPENBLAS_NUM_THREADS=1`` to time one core (the machine's other runs share the rest).
``--loaded``: the whole solve with one BLAS thread (what the study uses, metrics/resonance.py) and with
BLAS's default threads, side by side, on a quiet machine and while one busy process per core stands in for
the engines that hold the cores while the harness solves; it prints the ratios.
"""

from __future__ import annotations

import re
import sys
import time

import numpy as np

from demxval.metrics import network as nw
from demxval.scenarios.packing import read_packing
from demxval.studies.packings import packing_scene


def scene_of(packing):
    """The preparation scene a packing file came from (``oedo-<size>-<tag>-s<seed>``)."""
    m = re.fullmatch(r"oedo-(\w+)-(\d+kpa)-s(\d+)", str(packing.meta.get("scenario_name")))
    if m is None:
        raise SystemExit(f"not a packing of the oedometric library scenes: {packing.meta.get('scenario_name')!r}")
    return packing_scene(m[1], m[2], int(m[3]))


def bench(path: str) -> dict:
    """Wall times [s] of each step on one packing file, and what they produced."""
    pk = read_packing(path)
    model = nw.contact_model(scene_of(pk))
    t = time.perf_counter()
    net = nw.network(pk, model)
    assembly = time.perf_counter() - t
    t = time.perf_counter()
    f1 = nw.column_estimate(net)
    estimate = time.perf_counter() - t
    free = nw.normal_modes(pk, model, servo="free", net=net)
    fixed = nw.normal_modes(pk, model, servo="fixed", net=net, f_max=free.f_max)
    walls = {w["name"]: w["point"][1] for w in pk.walls}
    ly = walls["top"] - walls["bottom"]
    edges = [walls["bottom"] + c * ly + s for c in (0.2, 0.4) for s in (-2e-4, 2e-4)]
    t = time.perf_counter()
    nw.predicted_h1(pk, model, np.arange(3e3, 0.95 * free.f_max, 1e3), edges=edges, min_beads=1, modes=fixed)
    h1 = time.perf_counter() - t
    return {"name": pk.meta.get("scenario_name"), "beads": len(pk.radius), "dof": free.n_dof,
            "contacts": len(net.contacts), "assembly": assembly, "estimate": estimate, "f_max": free.f_max,
            "modes": len(free.frequencies), "free": free.solve_seconds, "fixed": fixed.solve_seconds, "h1": h1,
            "axial": free.axial_frequencies(), "estimate_lambda4": f1}


def _spin(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def loaded(paths: list[str]) -> int:
    """Wall time of the solve per BLAS thread count, quiet and with every core busy; the ratios."""
    import multiprocessing as mp
    import os

    from threadpoolctl import threadpool_limits

    print(f"{'packing':22s} {'load':>6s} {'1 thread s':>10s} {'default s':>9s} {'default/1':>9s}")
    for path in paths:
        for load in (False, True):
            spin = [mp.Process(target=_spin, args=(600.0,)) for _ in range(os.cpu_count() or 1)] if load else []
            for p in spin:
                p.start()
            try:
                times = []
                for limit in (1, None):
                    with threadpool_limits(limits=limit, user_api="blas"):
                        t = time.perf_counter()
                        r = bench(path)
                        times.append(time.perf_counter() - t)
            finally:
                for p in spin:
                    p.terminate()
            print(f"{r['name']:22s} {'busy' if load else 'quiet':>6s} {times[0]:10.2f} {times[1]:9.2f} "
                  f"{times[1] / times[0]:9.2f}")
    return 0


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    if argv[0] == "--loaded":
        return loaded(argv[1:])
    print(f"{'packing':22s} {'beads':>5s} {'dof':>5s} {'contacts':>8s} {'assembly':>8s} {'modes':>5s} "
          f"{'f_max kHz':>9s} {'free s':>7s} {'fixed s':>7s} {'H1 s':>6s}  axial modes (servo free), kHz")
    for path in argv:
        r = bench(path)
        ax = ", ".join(f"{k} {v / 1e3:.2f}" for k, v in r["axial"].items())
        print(f"{r['name']:22s} {r['beads']:5d} {r['dof']:5d} {r['contacts']:8d} {r['assembly']:8.2f} {r['modes']:5d} "
              f"{r['f_max'] / 1e3:9.1f} {r['free']:7.2f} {r['fixed']:7.2f} {r['h1']:6.2f}  {ax}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
