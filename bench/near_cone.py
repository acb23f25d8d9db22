"""Measurement (not a test): the near-cone fraction of a preparation's packing, as the engine left it.

The scene is a one-off copy of the packings study's preparation (``packing_scene(size, tag, seed)``,
the scene ``demxval report --suite resonance-ci`` prepares its smoke packings with) whose stages all
ask for the contact table (``contacts = true``). Asking changes the scene's content key, so the copy
is named ``<name>-contacts`` and the library scene is left alone; with the same seed, walls,
contact, timestep and stages the engine's run is the same run step for step, the table only is
added (this script checks the end state against the library scene's run when ``--compare``).

Per stage it prints the contacts, those with |Fn| > 0, and the fraction (and count) with
|Ft| > 0.98 mu |Fn| (:func:`demxval.metrics.cone.near_cone_fraction`), over all contacts and
over particle-particle contacts alone.

With ``--condition FINAL_STRAIN`` the preparation's compress packing is then loaded (at rest, no
tangential history) into the resonance study's probe scene without a drive
(:func:`demxval.studies.resonance.probe_scene` with ``ProbeProtocol(condition=Conditioning(
final_strain=...))``: equilibrate with drag, settle, the condition stage, its rest), every stage
asking for the table: the fraction after reloading, after settling and after conditioning.

    python3 bench/near_cone.py [--engine liggghts] [--size smoke] [--tag 10kpa] [--seed 1]
                               [--workdir DIR] [--compare] [--condition 1e-8]
"""

from __future__ import annotations

import argparse
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from demxval.adapters import get_adapter
from demxval.adapters.base import execute
from demxval.metrics.cone import near_cone_fraction
from demxval.scenarios import library_path, scenario_from_dict
from demxval.scenarios.packing import write_packing
from demxval.scenarios.probing import Conditioning
from demxval.studies.packings import PREP_STAGE, packing_scene


def contacts_scene(size: str, tag: str, seed: int):
    """``packing_scene(size, tag, seed)`` with every stage asking for the contact table, renamed."""
    path = library_path(f"oedo-{size}-{tag}")
    data = tomllib.loads(path.read_text())
    for ps in data.get("particle_sets", ()):
        ps["seed"] = int(seed)
    data["meta"]["name"] = f"{data['meta']['name']}-s{seed}-contacts"
    for st in data["stages"]:
        st["contacts"] = True
    return scenario_from_dict(data, str(path), path.parent)


def conditioned_scene(prep, packing: Path, final_strain: float):
    """The study's probe scene of ``packing`` with the conditioning and no drive, every stage asking for the table."""
    from demxval.studies.resonance import ProbeProtocol, pair_probe, probe_scene

    # smoke size: 6 shape layers, as the resonance suites' smoke plans (>= 20 non-rattlers each)
    protocol = ProbeProtocol(condition=Conditioning(final_strain=final_strain), shape_layers=6)
    sc = probe_scene(prep, packing, f"{prep.meta.name}-conditioned", [], pair_probe(100), protocol)
    data = sc.model_dump(mode="json")
    for st in data["stages"]:
        st["contacts"] = True
    data.pop("particles")
    data.pop("sources", None)
    data["packing"] = {"file": packing.name, "velocities": "zero"}
    return scenario_from_dict(data, str(packing), packing.parent)


def report(res, sc) -> None:
    """Per stage: the contacts, and the near-cone fraction over all of them and between particles."""
    mu = sc.contact.friction
    for st in sc.stages:
        c = res.packings[st.name].contacts
        every, pp = near_cone_fraction(c, mu), near_cone_fraction(c, mu, walls=False)
        print(f"stage {st.name} (step {res.packings[st.name].meta['step']}): {len(c)} contacts "
              f"({int(np.count_nonzero(c.wall))} with walls), mu = {mu:g}")
        print(f"  near cone, all: {every[0].value:.4f} ({every[0].note})")
        print(f"  near cone, particle-particle: {pp[0].value:.4f} ({pp[0].note})")
        ratio = c.ft[c.fn > 0] / (mu * c.fn[c.fn > 0])
        print("  |Ft|/(mu|Fn|) quantiles 0.5 0.9 0.99 max: " +
              " ".join(f"{q:.4f}" for q in np.quantile(ratio, [0.5, 0.9, 0.99, 1.0])))


def run(adapter, sc, workdir: Path):
    """One run on the real engine: its results (raises with the log tail if it failed)."""
    if workdir.exists() and any(workdir.iterdir()):
        raise SystemExit(f"{workdir} is not empty (an engine run appends to its files): name a new --workdir")
    info = adapter.discover()
    if not info.available:
        raise SystemExit(f"{adapter.name} {info.missing}")
    rec = execute(adapter.translate(sc), info, workdir, timeout=3600)
    if rec.status != "ok":
        raise SystemExit(f"{adapter.name}: {rec.message}\n{rec.log_tail}")
    print(f"{adapter.name} {sc.meta.name}: {rec.wall_time:.1f} s")
    return adapter.read_results(sc, workdir)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engine", default="liggghts")
    ap.add_argument("--size", default="smoke")
    ap.add_argument("--tag", default="10kpa")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--compare", action="store_true", help="also run the library scene and compare end states")
    ap.add_argument("--condition", type=float, default=None, metavar="FINAL_STRAIN",
                    help="then reload the compress packing and condition it (the resonance probe's stages)")
    args = ap.parse_args(argv)
    adapter = get_adapter(args.engine)
    sc = contacts_scene(args.size, args.tag, args.seed)
    base = Path(args.workdir or tempfile.mkdtemp(prefix="near-cone-"))
    res = run(adapter, sc, base / "contacts")
    report(res, sc)
    if args.condition is not None:
        (base / "packings").mkdir(parents=True, exist_ok=True)
        path = write_packing(base / "packings" / f"{sc.meta.name}-{PREP_STAGE}.json", res.packings[PREP_STAGE])
        prep = packing_scene(args.size, args.tag, args.seed)
        cond = conditioned_scene(prep, path, args.condition)
        print(cond.meta.assumptions[-1])
        report(run(adapter, cond, base / "conditioned"), cond)
    if args.compare:
        plain = run(adapter, packing_scene(args.size, args.tag, args.seed), base / "plain")
        for st in sc.stages:
            a, b = res.packings[st.name], plain.packings[st.name]
            same = np.array_equal(a.position, b.position) and a.meta["step"] == b.meta["step"]
            print(f"stage {st.name}: end state {'identical' if same else 'DIFFERS'} to the library scene's run")


if __name__ == "__main__":
    main()
