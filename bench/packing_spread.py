"""Seed-to-seed spread of the invariance study's packings: the ensemble the invariance tolerances are
drawn from (reports/tolerances.py, INVARIANCE_FRACTION and friends).

A packing and its twin (translated, permuted, turned) part after a few collisions, so they are two
samples of one ensemble: what bounds their difference is the spread between samples, measured here
as the spread between seeds of the same scene. Prints per engine the mean and sample standard
deviation of the packing fraction and the coordination over the seeds, and 3 sqrt(2) sigma (the
difference two samples stay within with 99.7 % probability, if normal).

    python3 bench/packing_spread.py --scene box-40 --seeds 1-8 --engines liggghts,lammps,yade
    python3 bench/packing_spread.py --scene smoke --seeds 1-6 --engines liggghts
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    try:
        seeds = list(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a seed range like 1-8") from None
    if not seeds or seeds[0] < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: seeds are 1 or more, low-high")
    return seeds


def scene(name: str, seed: int):
    """The invariance study's packing ``name`` generated from ``seed``."""
    from demxval.studies.packings import packing_scene, small_box

    if name == "smoke":
        return packing_scene("smoke", "55kpa", seed)
    if name.startswith("box-"):
        return small_box(int(name.removeprefix("box-")), seed=seed)
    raise SystemExit(f"unknown scene {name!r}: smoke or box-<count>")


def main(argv=None) -> int:
    from demxval.matrix import Cell, run_matrix
    from demxval.reports.invariance import packing_values

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="box-40")
    p.add_argument("--seeds", type=_seeds, default=_seeds("1-8"))
    p.add_argument("--engines", default="liggghts")
    p.add_argument("--store", default="demxval-runs")
    a = p.parse_args(argv)
    engines = a.engines.split(",")
    cells = [Cell(scene(a.scene, s), e, stage="packing") for s in a.seeds for e in engines]
    outs = run_matrix(cells, a.store, 3600.0, quiet=True)
    print(f"{a.scene}, seeds {a.seeds[0]}-{a.seeds[-1]}")
    print("| engine | seeds | packing fraction | 3 sqrt(2) sigma | coordination | 3 sqrt(2) sigma |")
    print("|---|---|---|---|---|---|")
    for e in engines:
        rows = [packing_values(o) for o in outs if o.engine == e and o.ok]
        phi = np.array([r["packing_fraction"] for r in rows])
        z = np.array([r["coordination"] for r in rows])
        if len(rows) < 2:
            print(f"| {e} | {len(rows)} | (too few runs) | | | |")
            continue
        k = 3 * math.sqrt(2)
        print(f"| {e} | {len(rows)} | {phi.mean():.4f} +- {phi.std(ddof=1):.4f} | {k * phi.std(ddof=1):.4f} "
              f"| {z.mean():.3f} +- {z.std(ddof=1):.3f} | {k * z.std(ddof=1):.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
