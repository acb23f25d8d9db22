"""Study (not a test): packing fraction of an oedometric packing against the timestep, per engine.

Runs the library's ``oedo-<size>-<stress>`` over the seeds at ``--fraction`` of the Rayleigh time
(the library's is 0.25) on the engines asked for, in the given store (runs are reused), and prints
each packing, then the mean and spread per engine and each engine's mean minus the first engine's
(the packings report's tables). docs/findings/packings.md quotes it for the 113 kPa difference of YADE.

    python3 bench/packing_timestep.py --stress 113kpa --seeds 1,2,3,4,5,6 --fraction 0.125 [--engines liggghts,yade]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from demxval.studies.packings import STRESSES, packing_scene
from demxval.reports.packings import engine_differences, packing_row, packing_summary
from demxval.matrix import Cell, run_matrix


def scene(size: str, tag: str, seed: int, fraction: float):
    """The seeded library scene at ``fraction`` of the Rayleigh time, named ``...-dt<fraction>-s<seed>``
    (the library's own scene, and so the packings suite's runs, at the library's fraction)."""
    sc = packing_scene(size, tag, seed)
    if sc.timestep.of == "rayleigh" and sc.timestep.fraction == fraction:
        return sc
    ts = sc.timestep.model_dump(mode="json")
    ts.update(fraction=fraction, of="rayleigh", value=None)
    meta = sc.meta.model_dump(mode="json")
    meta["name"] = meta["name"].replace(f"-s{seed}", f"-dt{fraction:g}-s{seed}")
    return sc.with_changes(timestep=ts, meta=meta)


def _seeds(text: str) -> list[int]:
    try:
        seeds = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds = {text!r}: comma-separated integers, e.g. 1,2,3") from None
    return seeds


def _fraction(text: str) -> float:
    value = float(text)
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"--fraction = {text}: a fraction of the Rayleigh time in (0, 1]")
    return value


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", default="ci", choices=("smoke", "ci", "paper"))
    p.add_argument("--stress", default="113kpa", choices=tuple(STRESSES))
    p.add_argument("--seeds", type=_seeds, default=[1, 2, 3])
    p.add_argument("--fraction", type=_fraction, default=0.125, help="timestep / Rayleigh time (library: 0.25)")
    p.add_argument("--engines", default="liggghts,yade")
    p.add_argument("--store", default="demxval-runs")
    p.add_argument("--workers", type=int, default=None)
    a = p.parse_args(argv)
    engines = a.engines.split(",")
    cells = [Cell(scene(a.size, a.stress, s, a.fraction), e, stage="packing")
             for s in a.seeds for e in engines]
    out = run_matrix(cells, Path(a.store), 3600, workers=a.workers, yes=True)
    rows = pd.DataFrame([packing_row(o) for o in out if o.ok])
    if rows.empty:
        print("no packing was made")
        return 1
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(rows[["scenario", "engine", "packing_fraction", "packing_fraction_core", "wall_stress_error"]].to_string())
        summary = packing_summary(rows)
        print(summary[["engine", "seeds", "packing_fraction_mean", "packing_fraction_std",
                       "packing_fraction_core_mean", "packing_fraction_core_std"]].to_string())
        print(engine_differences(summary, reference=engines[0])[
            ["quantity", "engine", "against", "difference", "standard_error"]].to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
