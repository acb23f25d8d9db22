"""Benchmark (not a test): the harness's overhead against the engines' time, from run stores already filled.

Per engine and kind of run (the scene name's first word: oedo, moduli, res...), summed over every finished run
in the stores given: the engine's seconds and the harness's (translating the scene, reading the results,
committing and re-reading them, as each run's provenance recorded them when it ran), and their ratio. Issue 20's
bound is 2 % of the engine time; a short run (a few seconds of engine time) pays the reading's fixed cost.

    python3 bench/harness_overhead.py STORE [STORE ...]
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

#: the provenance's timings that are the harness's, not the engine's
HARNESS = ("translate", "read", "store", "reread")


def costs(store: Path) -> dict:
    """(engine, kind) -> [runs, engine seconds, harness seconds] over the finished runs of ``store``."""
    out: dict = defaultdict(lambda: [0, 0.0, 0.0])
    for prov in sorted(Path(store).glob("*/*/provenance.json")):
        t = json.loads(prov.read_text()).get("timings", {})
        engine = float(t.get("engine", 0.0))
        if engine <= 0.0:
            continue
        row = out[(prov.parent.parent.name, prov.parent.name.split("-")[0])]
        row[0] += 1
        row[1] += engine
        row[2] += sum(float(t.get(k, 0.0)) for k in HARNESS)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stores", nargs="+", type=Path)
    args = ap.parse_args(argv)
    total: dict = defaultdict(lambda: [0, 0.0, 0.0])
    for store in args.stores:
        for key, (n, e, h) in costs(store).items():
            for k in (key, (key[0], "all")):
                total[k][0] += n
                total[k][1] += e
                total[k][2] += h
    print(f"{'engine':10s} {'kind':8s} {'runs':>5s} {'engine s':>10s} {'harness s':>10s} {'harness/engine':>15s}")
    for (engine, kind), (n, e, h) in sorted(total.items(), key=lambda kv: (kv[0][0], kv[0][1] == "all", kv[0][1])):
        print(f"{engine:10s} {kind:8s} {n:5d} {e:10.1f} {h:10.2f} {h / e:15.2%}")


if __name__ == "__main__":
    main()
