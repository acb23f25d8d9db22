"""Round trip of the neutral packing file across engines: a packing written by each of LIGGGHTS,
LAMMPS and YADE, read back by each of them, starts with the file's positions to the last digit
and with the wall stress the writer measured (within WALL_STRESS).

The reader's stage holds both walls still for a few steps; the state and wall forces of its step
0 are those of the file's positions, so the wall stresses differ only by what the two engines
compute from the same overlaps and velocities (their wall contact laws and dashpots). Measured: the
three readers agree to ~1e-11 on each file; each reader's step-0 stress is 1e-8 to 1e-4 off the
writer's (the writer's force is of its last step's positions before their final update)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from demxval.reports.tolerances import WALL_STRESS
from demxval.runner import run_scenario
from demxval.scenarios import load_scenario, scenario_from_dict
from demxval.scenarios.packing import read_packing, write_packing

SCENE = "oedo-smoke-55kpa"
ENGINES = ("liggghts", "lammps", "yade")
#: steps the reader holds the packing (records at 0 and at the end)
HOLD_STEPS = 20


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return tmp_path_factory.mktemp("round-trip")


@pytest.fixture(scope="module")
def written(store):
    """Per writer engine: its smoke packing's file (made on first use)."""
    files = {}

    def make(engine):
        if engine not in files:
            out = run_scenario(load_scenario(SCENE), engine, store / "runs", stage="packing", timeout=600)
            assert out.ok, f"{engine}: {out.record.status} {out.record.message}\n{out.record.log_tail}"
            files[engine] = write_packing(store / f"{engine}.packing.json", out.results.packings["compress"])
        return files[engine]

    return make


def reader_scene(path):
    """The smoke scene started from a packing file, both walls still for HOLD_STEPS steps."""
    sc = load_scenario(SCENE)
    data = sc.model_dump(mode="json")
    for key in ("particles", "sources", "run"):
        data.pop(key, None)
    data["meta"]["name"] = f"{SCENE}-from-{path.stem}"
    data["packing"] = {"file": path.name}
    data["stages"] = [{"name": "hold", "kind": "relax", "duration": HOLD_STEPS * sc.dt, "record_every": HOLD_STEPS}]
    data["probes"] = [{"kind": "particles", "fields": ["position"], "every": HOLD_STEPS},
                      {"kind": "walls", "fields": ["force"], "every": HOLD_STEPS}]
    return scenario_from_dict(data, f"round trip of {path.name}", path.parent)


def step0_stress(sc, res, name: str) -> float:
    w = sc.wall(name)
    row = res.walls[(res.walls["wall"] == name) & (res.walls["step"] == res.walls["step"].min())].iloc[0]
    return -w.sign * row["f" + "xyz"[w.axis]] / sc.cross_section(w)


@pytest.mark.parametrize("writer, reader", list(itertools.product(ENGINES, ENGINES)))
def test_packing_file_round_trips_between_engines(writer, reader, written, store, request):
    request.getfixturevalue(writer), request.getfixturevalue(reader)
    path = written(writer)
    pk = read_packing(path)
    sc = reader_scene(path)
    out = run_scenario(sc, reader, store / "runs", stage="round-trip", timeout=300)
    assert out.ok, f"{out.record.status} {out.record.message}\n{out.record.log_tail}"
    p = out.results.particles
    first = p[p["step"] == p["step"].min()].sort_values("id")
    assert np.array_equal(first[["x", "y", "z"]].to_numpy(), pk.position)  # every digit the file keeps
    for w in pk.walls:
        got = step0_stress(sc, out.results, w["name"])
        print(f"\n{writer} -> {reader}: {w['name']} wall stress {got:.12g} Pa, file {w['stress']:.12g} Pa "
              f"({got / w['stress'] - 1:+.2e})")
        assert got == pytest.approx(w["stress"], rel=WALL_STRESS.rel)
