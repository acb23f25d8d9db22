"""Benchmark (not a test): what layers probes and a stage drag cost inside each engine, on a ci-size packing.

The packing: LIGGGHTS' compress stage of oedo-ci-55kpa (900 beads, periodic in x and z; run through the
run store, so ``--store`` reuses it), driven by a chirp of the top wall for ``--steps`` steps. pybullet
has no periodic boundaries: it drives LIGGGHTS' packing of the walled box oedo-box-ci-55kpa instead
(900 beads too; pybullet's softer linear contacts let it relax a little, which costs nothing here).
Per engine the same drive runs with no probe but a final wall record, with the paper's 2 layers
(0.2 and 0.4 of the height +- 0.2 mm), with 0.2 mm slabs over the whole height (~55 non-empty), each
sampled every ``--every`` steps, and with no probe but a stage drag of its own (1e-3 kg/s).
Times are the engines' own integration loops (LIGGGHTS and LAMMPS "Loop time", the Python runners'
wall_time: start-up and reading excluded, the same in every variant), the best of ``--repeats``;
the ratios are each variant's loop time over the plain one's. On a shared machine separate runs
differ by more than the layers cost, so the Python runners also time their layer sums themselves
(their share of the CPU time of the same run's loop), and ``--instructions`` counts what LIGGGHTS
and LAMMPS do.

With ``--instructions STEPS`` LIGGGHTS and LAMMPS also run under callgrind: instruction counts are what
a variant costs whatever else the machine runs.

    python3 bench/bench_layers.py [--engines liggghts,lammps,yade,pybullet] [--steps 3000] [--store DIR]
                                  [--instructions 500]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

from demxval.adapters import get_adapter
from demxval.adapters.base import EngineInfo, execute
from demxval.runner import run_scenario
from demxval.scenarios import Scenario, load_scenario, scenario_from_dict
from demxval.scenarios.packing import write_packing

ENGINES = ("liggghts", "lammps", "yade", "pybullet")
#: the packing each engine drives (pybullet: the walled box; it has no periodic boundaries)
PACKING = {"pybullet": "oedo-box-ci-55kpa"}
DEFAULT_PACKING = "oedo-ci-55kpa"
CHIRP = {"start": "5 kHz", "stop": "60 kHz", "velocity_amplitude": "1e-4 m/s"}
_LOOP = re.compile(r"^Loop time of ([0-9.eE+-]+) on", re.M)
_COLLECTED = re.compile(r"Collected : ([0-9]+)")


def packing_path(name: str, store: Path, timeout: float) -> Path:
    """LIGGGHTS' packing of library scene ``name`` (its last stage), from the run store, as a packing
    file named by the run's key beside the store's runs."""
    out = run_scenario(load_scenario(name), "liggghts", store, stage="packing", timeout=timeout)
    if not out.ok:
        raise SystemExit(f"the LIGGGHTS packing of {name} failed: {out.record.status} {out.record.message}")
    path = store / "bench-layers-packings" / f"{out.key}.json"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        write_packing(path, out.results.packings[out.scenario.stages[-1].name])
    return path


def variants(name: str, path: Path, steps: int, every: int) -> dict[str, Scenario]:
    """The drive of the packing in ``path`` with each probe set: plain, 2 layers, slabs, stage drag."""
    prep = load_scenario(name)
    data = prep.model_dump(mode="json")
    for key in ("particles", "sources", "stages", "probes", "run"):
        data.pop(key, None)
    stage = {"name": "drive", "kind": "drive", "duration": steps * prep.dt, "record_every": steps,
             "walls": {"top": {"motion": {"chirp": CHIRP}}}}
    walls = {"kind": "walls", "fields": ["force"], "every": steps}
    layers = {"2 layers": [{"center_fraction": f, "half_width": "0.2 mm"} for f in (0.2, 0.4)]}
    probes = {"plain": [walls], "2 layers": [walls, {"kind": "layers", "axis": "y", "every": every,
                                                    "layers": layers["2 layers"]}],
              "slabs": [walls, {"kind": "layers", "axis": "y", "every": every, "slabs": {"width": "0.2 mm"}}],
              "stage drag": [walls]}
    out = {}
    for label, pr in probes.items():
        st = dict(stage, drag="1e-3 kg/s") if label == "stage drag" else stage
        out[label] = scenario_from_dict({**data, "packing": {"file": path.name, "velocities": "zero"},
                                         "stages": [st], "probes": pr}, f"{name} {label}", path.parent)
    return out


def loop_time(engine: str, workdir: Path) -> float:
    """The engine's own integration time of a finished run [s]."""
    if engine in ("liggghts", "lammps"):
        return sum(float(x) for x in _LOOP.findall((workdir / "stdout.log").read_text()))
    return float(_done(engine, workdir)["wall_time_s" if engine == "yade" else "wall_time"])


def layer_share(engine: str, workdir: Path) -> float:
    """A Python runner's CPU time in its layer sums over the CPU time of its loop (the same process,
    so neither counts the time the machine gave to others)."""
    done = _done(engine, workdir)
    if engine == "yade":
        return float(done["layer_cpu_time_s"]) / float(done["cpu_time_s"])
    return float(done["layer_cpu_time"]) / float(done["cpu_time"])


def _done(engine: str, workdir: Path) -> dict:
    return json.loads((workdir / ("yade_done.json" if engine == "yade" else "done.json")).read_text())


def instructions(workdir: Path) -> int:
    """Instructions callgrind counted in a run (its summary line in stderr.log)."""
    return int(_COLLECTED.search((workdir / "stderr.log").read_text()).group(1))


def run_once(adapter, info, sc: Scenario, folder: Path) -> None:
    """Run and read one variant (a failed run or unreadable output stops the benchmark)."""
    rec = execute(adapter.translate(sc), info, folder, timeout=7200)
    if rec.status != "ok":
        raise SystemExit(f"{adapter.name} {sc.meta.name}: {rec.status} {rec.message}\n{rec.log_tail}")
    adapter.read_results(sc, folder)


def bench(engine: str, scenes: dict[str, Scenario], work: Path, repeats: int) -> dict:
    """Best loop time of each variant over ``repeats`` rounds (the variants interleaved in each round,
    so that a change in the machine's load hits them alike), and the slabs the slab variant read."""
    adapter = get_adapter(engine)
    info = adapter.discover()
    row = {"engine": engine, "particles": len(scenes["plain"].particles), "steps": scenes["plain"].n_steps}
    times, shares = {label: [] for label in scenes}, {"2 layers": [], "slabs": []}
    for r in range(repeats):
        for label, sc in scenes.items():
            folder = work / engine / f"{label.replace(' ', '-')}-{r}"
            run_once(adapter, info, sc, folder)
            times[label].append(loop_time(engine, folder))
            if label in shares and engine in ("yade", "pybullet"):
                shares[label].append(layer_share(engine, folder))
    row["n_slabs"] = adapter.read_results(scenes["slabs"], folder.parent / "slabs-0").layers[0].position.shape[1]
    row.update({label: min(t) for label, t in times.items()})
    row["spread"] = max(max(t) / min(t) for t in times.values())
    row["shares"] = {label: min(v) for label, v in shares.items() if v}
    return row


def count_instructions(engine: str, scenes: dict[str, Scenario], work: Path) -> dict:
    """Each variant's instruction count under callgrind (LIGGGHTS, LAMMPS): what it costs whatever the load.

    The extra instructions of a variant over the plain drive, divided by the plain drive's own
    integration (its count less that of the same drive cut to one step), is its overhead per step."""
    adapter = get_adapter(engine)
    info = adapter.discover()
    grind = EngineInfo(engine, ("valgrind", "--tool=callgrind", "--callgrind-out-file=callgrind.out", *info.argv),
                       info.version)
    counts = {}
    one = scenes["plain"].with_changes(stages=[scenes["plain"].stages[0].model_copy(
        update={"duration": scenes["plain"].dt}).model_dump(mode="json")])
    for label, sc in {**scenes, "one step": one}.items():
        folder = work / f"{engine}-callgrind" / label.replace(" ", "-")
        run_once(adapter, grind, sc, folder)
        counts[label] = instructions(folder)
    loop = counts["plain"] - counts.pop("one step")
    return {"engine": engine, **{label: (n - counts["plain"]) / loop for label, n in counts.items() if label != "plain"},
            "plain": loop}


def table(rows: list[dict], every: int) -> str:
    """Loop times and their ratios to the plain drive, one line per engine."""
    head = ("engine", "particles", "steps", "plain [s]", "2 layers [s]", "slabs [s]", "stage drag [s]",
            "2 layers / plain", "slabs / plain", "drag / plain", "worst max/min of repeats")
    body = [(r["engine"], r["particles"], r["steps"], *(f"{r[k]:.3f}" for k in ("plain", "2 layers", "slabs", "stage drag")),
             *(f"{r[k] / r['plain']:.3f}" for k in ("2 layers", "slabs", "stage drag")), f"{r['spread']:.2f}")
            for r in rows]
    lines = _aligned(head, body)
    lines.append(f"layers sampled every {every} steps; slabs per engine: " +
                 ", ".join(f"{r['engine']} {r['n_slabs']}" for r in rows))
    lines += [f"{r['engine']}: CPU time in the runner's layer sums / its loop's (same process, best of the repeats): "
              + ", ".join(f"{label} {100 * v:.3f} %" for label, v in r["shares"].items()) for r in rows if r["shares"]]
    return "\n".join(lines)


def instruction_table(rows: list[dict]) -> str:
    """Overheads per step from instruction counts, one line per engine."""
    head = ("engine", "plain: instructions of the loop", "2 layers", "slabs", "stage drag")
    body = [(r["engine"], f"{r['plain']:.4g}", *(f"{100 * r[k]:+.2f} %" for k in ("2 layers", "slabs", "stage drag")))
            for r in rows]
    return "\n".join(_aligned(head, body))


def _aligned(head, body) -> list[str]:
    widths = [max(len(str(x)) for x in col) for col in zip(head, *body)]
    return ["  ".join(str(x).ljust(w) for x, w in zip(line, widths)) for line in (head, *body)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--engines", default=",".join(ENGINES))
    p.add_argument("--steps", type=int, default=3000, help="steps of the drive (pybullet: --pybullet-steps)")
    p.add_argument("--pybullet-steps", type=int, default=200, help="pybullet takes ~0.15 s per step at 900 beads")
    p.add_argument("--every", type=int, default=20)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--instructions", type=int, default=0, metavar="STEPS",
                   help="also count instructions under callgrind over STEPS steps (LIGGGHTS, LAMMPS; ~50x slower)")
    p.add_argument("--store", default=None, help="run store for the packings (default: a temporary one)")
    args = p.parse_args(argv)
    rows, counted = [], []
    with tempfile.TemporaryDirectory(prefix="demxval-bench-layers-") as tmp:
        store = Path(args.store or Path(tmp) / "store")
        for engine in args.engines.split(","):
            name = PACKING.get(engine, DEFAULT_PACKING)
            path = packing_path(name, store, 3600.0)
            steps = args.pybullet_steps if engine == "pybullet" else args.steps
            rows.append(bench(engine, variants(name, path, steps, args.every), Path(tmp) / "runs", args.repeats))
            if args.instructions and engine in ("liggghts", "lammps"):
                counted.append(count_instructions(engine, variants(name, path, args.instructions, args.every),
                                                  Path(tmp) / "runs"))
            print(f"{engine}: done", file=sys.stderr, flush=True)
    print(f"engine loop times, best of {args.repeats} (a shared machine: see the spread)")
    print(table(rows, args.every))
    if counted:
        print(f"\ninstructions (callgrind, {args.instructions} steps): extra per step over the plain drive")
        print(instruction_table(counted))
    return 0


if __name__ == "__main__":
    sys.exit(main())
