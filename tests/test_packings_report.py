"""The packings report on synthetic outcomes (lattice packings, linear stress-strain records): tables,
verdicts, the power-law fit, the files written; no engine."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from runs_helpers import strict_json
from packing_helpers import lattice, moduli_results

from demxval.adapters.base import RunRecord
from demxval.adapters.results import Results
from demxval.studies.packings import moduli_scene
from demxval.reports.packings import PackingsResult, write_packing_report
from demxval.runner import Outcome
from demxval.scenarios import scenario_from_dict
from demxval.scenarios.packing import write_packing

STRESSES = (10e3, 22e3, 55e3, 113e3)


def _outcome(sc, engine, results, wall=2.0):
    rec = RunRecord(engine, "ok", version="test", wall_time=wall, steps=1000)
    return Outcome(sc, engine, rec, results=results, key=f"{engine}{sc.content_hash()}"[:20],
                   provenance={"timings": {"translate": 0.01, "engine": wall, "read": 0.03}})


def _outcomes(tmp_path):
    out = []
    for stress in STRESSES:
        tag = f"{stress / 1e3:g}kpa"
        for engine, delta in (("liggghts", 1e-7), ("lammps", 1.02e-7)):
            for seed in (1, 2, 3):
                sc, pk, _ = lattice(delta=delta * (1 + 0.01 * seed), stress=stress, name=f"oedo-lat-{tag}-s{seed}")
                out.append(_outcome(sc, engine, Results(engine, None, meta={}, packings={"compress": pk})))
        prep, pk, _ = lattice(stress=stress, name=f"oedo-lat-{tag}-s1")
        msc = moduli_scene(prep, write_packing(tmp_path / f"{tag}.json", pk))
        for engine, scale in (("liggghts", 1.0), ("lammps", 1.01)):
            m, g = 2.7e8 * scale * (stress / 55e3) ** (1 / 3), 5e7 * (stress / 55e3) ** (1 / 3)
            res = moduli_results(msc, m, g, stress, noise=1.0, seed=int(stress))
            res.packings["hold"] = pk
            out.append(_outcome(msc, engine, res))
    return out


def boxed(stress: float, engine: str, delta: float):
    """A lattice in a walled box (``oedo-box-lat-...``): side walls on the domain's x and z faces, each
    overlapping its layer of beads as the bottom and top walls do."""
    sc, pk, lat = lattice(delta=delta, stress=stress, name=f"oedo-box-lat-{stress / 1e3:g}kpa-s1")
    inset = lat.r - lat.delta_w
    lo = [-inset, sc.domain.lo[1], -inset]
    hi = [(lat.n[0] - 1) * lat.a + inset, sc.domain.hi[1], (lat.n[2] - 1) * lat.a + inset]
    data = sc.model_dump(mode="json")
    data["domain"] = {"lo": lo, "hi": hi, "periodic": [False, False, False]}
    data["particles"][0]["position"] = [(lo[0] + hi[0]) / 2, data["particles"][0]["position"][1], (lo[2] + hi[2]) / 2]
    side = [{"name": f"side{'xyz'[k]}{'lo' if sign > 0 else 'hi'}", "point": [(lo if sign > 0 else hi)[i] if i == k else 0.0
                                                                       for i in range(3)],
             "normal": [sign if i == k else 0 for i in range(3)], "material": "glass"}
            for k in (0, 2) for sign in (1, -1)]
    data["walls"] += side
    box = scenario_from_dict(data, sc.meta.name)
    pk = dataclasses.replace(pk, box_lo=np.array(lo), box_hi=np.array(hi), periodic=(False, False, False),
                             walls=pk.walls + [{k: w[k] for k in ("name", "point", "normal")} for w in side])
    return _outcome(box, engine, Results(engine, None, meta={}, packings={"compress": pk}))


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    outcomes = _outcomes(tmp) + [boxed(55e3, e, d) for e, d in (("liggghts", 1e-7), ("pybullet", 1.05e-7))]
    path = write_packing_report(PackingsResult(tuple(outcomes), ("liggghts", "lammps", "yade", "pybullet")), tmp / "out")
    return path, strict_json(tmp / "out" / "results.json")


def test_report_files_and_sections(report):
    path, data = report
    text = path.read_text()
    for title in ("Packing fraction and coordination", "Engine mean differences", "Moduli of the shared packings",
                  "Stress-strain records", "Run cost", "Tolerances and why"):
        assert title in text
    assert (path.parent / "results.csv").read_text().startswith("scenario,")
    assert {r["engine"] for r in data["engines"]} == {"liggghts", "lammps", "yade", "pybullet"}
    assert "Walled boxes" in text


def test_walled_boxes_are_their_own_rows(report):
    """A box's packing is summarised apart from the periodic cells' (size "box-lat"), with its core box."""
    _, data = report
    boxes = [r for r in data["packing_summary"] if r["size"] == "box-lat"]
    assert {r["engine"] for r in boxes} == {"liggghts", "pybullet"}
    assert all(0.3 < r["packing_fraction_core_box_mean"] < 0.53 for r in boxes)  # a simple cubic lattice: pi / 6
    diffs = {r["quantity"]: r for r in data["engine_differences"] if r["size"] == "box-lat"}
    assert set(diffs) == {"packing_fraction", "packing_fraction_core", "packing_fraction_core_box"}
    assert all(r["engine"] == "pybullet" and r["verdict"] == "agree" for r in diffs.values())
    periodic = [r for r in data["engine_differences"] if r["size"] == "lat"]
    assert periodic and all(r["quantity"] != "packing_fraction_core_box" for r in periodic)


def test_summary_spread_and_engine_verdicts(report):
    _, data = report
    summary = [r for r in data["packing_summary"] if r["stress"] == 55e3 and r["size"] == "lat"]
    assert {r["seeds"] for r in summary} == {3}
    assert all(0.0 < r["packing_fraction_std"] < 1e-4 for r in summary)  # overlaps of 1e-7 m barely change phi
    diffs = [r for r in data["engine_differences"] if r["quantity"] == "packing_fraction" and r["size"] == "lat"]
    assert len(diffs) == len(STRESSES) and all(r["verdict"] == "agree" for r in diffs)
    assert all(r["wall_stress_verdict"] == "pass" for r in data["packings"])


def test_moduli_power_law_references_and_agreement(report):
    _, data = report
    laws = {(r["engine"], r["modulus"]): r for r in data["power_laws"]}
    law = laws[("liggghts", "constrained_modulus")]
    assert law["exponent"] == pytest.approx(1 / 3, abs=0.01) and law["verdict"] == "pass"
    agree = {(r["stress"], r["quantity"]): r for r in data["moduli_agreement"]}
    assert agree[(55e3, "constrained_modulus")]["rel_difference"] == pytest.approx(0.01, abs=0.002)
    assert agree[(55e3, "constrained_modulus")]["verdict"] == "agree"
    refs = [r["reference"] for r in data["references"]]
    assert sum(r.startswith("paper") for r in refs) == 2 and any(r.startswith("Walton rough") for r in refs)
    cost = data["cost"]
    assert {c["engine"] for c in cost} == {"liggghts", "lammps", "pybullet"}
    assert cost[0]["harness_overhead_median"] == pytest.approx(0.02)
