"""Measurement (not a test): Kratos' stage-end contact table against LIGGGHTS' on one packing.

The packing file (e.g. the compress packing of ``demxval report --suite packings-smoke``, in the run
store's ``packings/`` folder) is loaded at rest into the library scene ``--scene``'s set-up, its walls
held, and run for ``--steps`` steps in one ``relax`` stage that asks for the table, on both engines.
Printed: per engine the contacts (walls), the near-cone fraction (> 0.98 mu |Fn|); whether the contact
sets are the same; if so the relative |Fn| differences (median, max, max over contacts above 1e-3 of
the largest force; walls and pairs apart) and the |Ft| differences relative to |Fn|.

    python3 bench/kratos_contact_table.py PACKING.json [--steps 1] [--scene oedo-smoke-55kpa]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from demxval.adapters import get_adapter
from demxval.adapters.base import execute
from demxval.metrics.cone import near_cone_fraction
from demxval.scenarios import library_path, scenario_from_dict


def scene(packing: Path, steps: int, name: str):
    """The library scene's set-up with the packing's particles and one held stage of ``steps`` steps
    asking for the table (built twice: the scene's dt comes from its timestep rule)."""
    data = tomllib.loads(library_path(name).read_text())
    data.pop("particle_sets")

    def build(duration):
        data.update(packing={"file": packing.name},
                    stages=[{"name": "hold", "kind": "relax", "duration": duration, "contacts": True}])
        return scenario_from_dict(data, f"{name} from {packing}", packing.parent)

    return build(steps * build(1.0).dt)


def table(name: str, sc, workdir: Path):
    adapter = get_adapter(name)
    rec = execute(adapter.translate(sc), adapter.discover(), workdir, timeout=3600)
    if rec.status != "ok":
        sys.exit(f"{name} failed: {rec.message}\n{rec.log_tail}")
    return adapter.read_results(sc, workdir).packings["hold"].contacts


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("packing", type=Path)
    ap.add_argument("--steps", type=int, default=1)
    ap.add_argument("--scene", default="oedo-smoke-55kpa")
    args = ap.parse_args(argv)
    sc = scene(args.packing.resolve(), args.steps, args.scene)
    out = {}
    for name in ("liggghts", "kratos"):
        c = out[name] = table(name, sc, Path(tempfile.mkdtemp(prefix=f"contact-table-{name}-")))
        frac, count = near_cone_fraction(c, sc.contact.friction)
        print(f"{name}: {len(c)} contacts ({int(np.sum(c.j < 0))} on walls), near the cone {frac.value:.4f} "
              f"({count.value:.0f})")
    a, b = out["liggghts"], out["kratos"]
    sa, sb = set(zip(a.i.tolist(), a.j.tolist())), set(zip(b.i.tolist(), b.j.tolist()))
    print(f"contacts only on LIGGGHTS {len(sa - sb)}, only on Kratos {len(sb - sa)}")
    if sa != sb:
        return
    rel, dft = np.abs(b.fn / a.fn - 1), np.abs(b.ft - a.ft) / a.fn
    big, wall = a.fn > 1e-3 * a.fn.max(), a.j < 0
    print(f"|Fn| relative: median {np.median(rel):.3g}, max {rel.max():.3g}, max above 1e-3 of the largest "
          f"{rel[big].max():.3g}; walls max {rel[wall].max():.3g}, pairs (above 1e-3) max {rel[~wall & big].max():.3g}")
    print(f"|Ft| difference / |Fn|: median {np.median(dft):.3g}, max above 1e-3 of the largest {dft[big].max():.3g}")


if __name__ == "__main__":
    main()
