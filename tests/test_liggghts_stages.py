"""LIGGGHTS staged protocols: golden decks, what a stage emits, and real-engine packings and restarts."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from conftest import GOLDEN_SCENES, require_engine
from engine_helpers import run
from demxval.adapters import get_adapter
from demxval.adapters import lammps_family as lf
from demxval.adapters.liggghts import mapping as liggghts_mapping
from demxval.scenarios import library_names, load_scenario, scenario_from_dict
from demxval.scenarios.loader import library_path
from demxval.scenarios.packing import read_packing, write_packing
from demxval.reports.tolerances import WALL_STRESS

GOLDEN = Path(__file__).parent / "golden" / "liggghts"
REGEN = os.environ.get("DEMXVAL_REGEN_GOLDEN") == "1"
STAGED = [n for n in library_names() if "[[stages]]" in library_path(n).read_text()]
#: the CI packing (200 beads): one stress is enough, every stress runs the same deck
SMOKE = "oedo-smoke-55kpa"

# Tolerances, each stated once.
#: the wall stress at the end of a packing against the servo's target
STRESS_TOL = WALL_STRESS.rel
#: a restart starts from the written positions and velocities but without the tangential contact
#: history (a packing file does not keep it) and with the servo wall at rest: measured -2e-5 at
#: step 0, within 4e-3 over a 2000-step hold as the contacts re-seat
RESTART_TOL = WALL_STRESS.rel


@pytest.fixture(scope="module")
def adapter():
    return get_adapter("liggghts")


def wall_stress(sc, row) -> float:
    """Normal stress on a wall from one walls-table row (compressive positive)."""
    w = sc.wall(row["wall"])
    return -w.sign * row[("fx", "fy", "fz")[w.axis]] / sc.cross_section(w)


# ----------------------------------------------------------------------------- (a) golden decks
@pytest.mark.parametrize("name", [n for n in STAGED if n in GOLDEN_SCENES])
def test_golden_staged_deck(adapter, name):
    """Deck, meshes and particle data of every staged library scene with golden files (the
    paper-size ones have none: their deck is the ci deck's with other numbers)."""
    job = adapter.translate(load_scenario(name))
    assert set(job.files) == {"in.liggghts", "particles.data", "wall1.stl"}
    for fname, text in job.files.items():
        golden = GOLDEN / f"{name}.{fname}"
        if REGEN:
            golden.write_text(text)
        assert golden.exists(), f"{golden} missing: regenerate with DEMXVAL_REGEN_GOLDEN=1 pytest {__file__}"
        assert text == golden.read_text(), f"{fname} of {name} differs from {golden} (DEMXVAL_REGEN_GOLDEN=1 to accept)"


# ----------------------------------------------------------------------------- (b) what a stage emits
def three_stage_scene(**changes):
    """A column of two touching beads on a fixed bottom wall, 5 um below a top wall that stage 0
    leaves alone, stage 1 servoes and stage 2 shears; ``changes`` replace top-level sections."""
    data = {
        "meta": {"name": "three-stages"},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": [2e-3, 2e-3, 2e-3], "periodic": [True, False, True]},
        "materials": [{"name": "glass", "youngs_modulus": 65e9, "poisson_ratio": 0.25, "density": 2500.0}],
        "particles": [{"position": [1e-3, 3e-4, 1e-3], "radius": 3e-4, "material": "glass"},
                      {"position": [1e-3, 9.00001e-4, 1e-3], "radius": 3e-4, "material": "glass"}],
        "walls": [{"name": "bottom", "point": [0.0, 0.0, 0.0], "normal": [0, 1, 0], "material": "glass"},
                  {"name": "top", "point": [0.0, 1.205e-3, 0.0], "normal": [0, -1, 0], "material": "glass"}],
        "contact": {"friction": 0.22, "damping": {"restitution": 0.9}},
        "timestep": {"value": 8e-8},
        "stages": [
            {"name": "rest", "kind": "relax", "duration": 8e-6},
            {"name": "load", "kind": "compress", "duration": 8e-5,
             "walls": {"top": {"servo": {"stress": 1e3, "max_velocity": 0.1}}},
             "until": {"min_stress": 500.0, "check_every": 50}},
            {"name": "shear", "kind": "shear", "duration": 8e-6,
             "walls": {"top": {"motion": {"tangential_velocity": [0.01, 0.0, 0.0]}}}},
        ],
        "probes": [{"kind": "walls", "fields": ["force"], "every": 10}],
    }
    data.update(changes)
    return scenario_from_dict(data, "three-stages")


def test_stages_emit_only_their_walls(adapter):
    deck = adapter.translate(three_stage_scene()).files["in.liggghts"]
    lines = deck.splitlines()
    # the bottom wall never moves: a primitive plane, no mesh, no mover, no velocity
    assert any(ln.startswith("fix wall0 all wall/gran") and "primitive" in ln for ln in lines)
    assert "mesh0" not in deck and "move0" not in deck and "dx_w0v" not in deck
    # the top wall: one mesh, one mover; a term per stage that drives it, none for stage 0
    assert [ln for ln in lines if "move/mesh" in ln] == [
        "fix move1 all move/mesh mesh mesh1 linear/variable v_dx_w1vx v_dx_w1vy v_dx_w1vz"]
    assert "(v_dx_k==0)" not in deck
    vx, vy, vz = (next(ln for ln in lines if ln.startswith(f"variable dx_w1v{a} ")) for a in "xyz")
    assert "(v_dx_k==1)" in vy and "(v_dx_k==2)" not in vy  # servo along the normal in stage 1 only
    assert vx == "variable dx_w1vx equal (v_dx_k==2)*(0.01)" and vz == "variable dx_w1vz equal 0.0"
    # each stage selects itself and checks only its own condition
    assert [ln for ln in lines if ln.startswith("variable dx_k ")][1:] == [f"variable dx_k equal {k}" for k in range(3)]
    assert [ln for ln in lines if ln.startswith("variable dx_done")] == [
        "variable dx_done equal ((-c_dx_fw1[2]/4e-06)>=500.0)"]
    # every run after the set-up `run 0` skips the set-up (no force recomputation between stages)
    runs = [ln for ln in lines if ln.startswith("run ")]
    assert runs[0] == "run 0 post no" and all(r.endswith(" pre no post no") for r in runs[1:])


def test_pair_decks_have_no_stage_commands(adapter):
    for name in sorted(set(library_names()) - set(STAGED)):
        deck = adapter.translate(load_scenario(name)).files["in.liggghts"]
        assert "mesh" not in deck and "dx_" not in deck and "label" not in deck, name


def test_servo_clamp_is_exact():
    """The clamp formula picks x itself inside the limits (no round-off), the limit outside."""
    text = liggghts_mapping.liggghts_clamp_expression("(x)", 0.1)
    for x in (0.1 / 3, -0.0999, 0.25, -7.0, 0.1, -0.1):
        got = eval(text.replace("x", repr(x)).replace("&&", " and "))  # same operators in Python
        assert got == min(max(x, -0.1), 0.1)


def test_two_moving_walls_split_the_stored_force(adapter):
    stages = [{"name": "s", "kind": "strain", "duration": 8e-6,
               "walls": {"bottom": {"motion": {"velocity": 0.01}}, "top": {"motion": {"velocity": 0.01}}}}]
    job = adapter.translate(three_stage_scene(stages=stages))  # two meshes on one axis: masked force sums
    assert "variable dx_m0y atom f_force_walls[2]*(y<0.5*(f_mesh0[8]+f_mesh1[8]))" in job.files["in.liggghts"]
    assert {"wall0.stl", "wall1.stl"} <= set(job.files)


# ----------------------------------------------------------------------------- (c) real engine
@pytest.fixture(scope="module")
def smoke(adapter, tmp_path_factory):
    """The CI packing, run once for the module: (scenario, results, wall time)."""
    info = require_engine("liggghts")
    sc = load_scenario(SMOKE)
    res, rec = run(adapter, info, sc, tmp_path_factory.mktemp("smoke"), timeout=120)
    return sc, res, rec.wall_time


@pytest.mark.liggghts
def test_smoke_packing_reaches_its_stress(smoke, tmp_path):
    sc, res, wall_time = smoke
    stages = res.meta["stages"]
    assert [s["name"] for s in stages] == [st.name for st in sc.stages]
    assert stages[-1]["ended_by"] == "until"  # on target and at rest before its duration
    assert res.meta["n_steps"] == stages[-1]["end_step"] < sc.n_steps  # the steps run, not the longest possible
    target = sc.stages[-1].walls["top"].servo.stress
    pk = res.packings["compress"]
    top = next(w for w in pk.walls if w["name"] == "top")
    assert abs(top["stress"] / target - 1) < STRESS_TOL
    last = res.walls[(res.walls["stage"] == "compress") & (res.walls["step"] == stages[-1]["end_step"])]
    assert {r["wall"]: wall_stress(sc, r) for _, r in last.iterrows()}["top"] == pytest.approx(top["stress"], rel=1e-15)
    # the packing round-trips its file bit for bit
    back = read_packing(write_packing(tmp_path / "pk.json", pk))
    for field in ("position", "velocity", "angular_velocity", "radius"):
        assert np.array_equal(getattr(back, field), getattr(pk, field)), field
    assert back.walls == pk.walls and back.meta == pk.meta
    print(f"{SMOKE}: {stages[-1]['end_step']} steps in {wall_time:.1f} s, wall stress {top['stress']:.1f} Pa")


@pytest.mark.liggghts
def test_walls_table_follows_the_stages(smoke):
    sc, res, _ = smoke
    walls = res.walls
    for st, meta in zip(sc.stages, res.meta["stages"]):
        rows = walls[walls["stage"] == st.name]
        steps = sorted(set(rows["step"]))
        assert steps[0] == meta["start_step"] and steps[-1] == meta["end_step"]
        every = lf.record_every(sc, st)
        assert all((s - meta["start_step"]) % every == 0 for s in steps[1:-1])
    top = walls[walls["wall"] == "top"]
    assert top["position"].iloc[0] == 0.0 and top["position"].iloc[-1] > 0  # moved into the particles
    assert (walls[walls["wall"] == "bottom"]["position"] == 0.0).all()


@pytest.mark.liggghts
def test_until_stops_a_stage_early(adapter, liggghts, tmp_path):
    sc = three_stage_scene()
    res, _ = run(adapter, liggghts, sc, tmp_path)
    rest, load, _ = res.meta["stages"]
    assert rest["ended_by"] == "duration" and rest["end_step"] - rest["start_step"] == sc.stage_steps(sc.stages[0])
    assert load["ended_by"] == "until" and load["end_step"] - load["start_step"] < sc.stage_steps(sc.stages[1])
    assert (load["end_step"] - load["start_step"]) % sc.stages[1].until.check_every == 0
    assert res.packings["load"].walls[1]["stress"] >= 500.0
    # shear: the top wall's point moves in x at 0.01 m/s, not along its normal
    x0, x1 = res.packings["load"].walls[1]["point"][0], res.packings["shear"].walls[1]["point"][0]
    assert x1 - x0 == pytest.approx(0.01 * sc.stage_steps(sc.stages[2]) * sc.dt, rel=1e-9)
    assert res.packings["shear"].walls[1]["point"][1] == res.packings["load"].walls[1]["point"][1]


@pytest.mark.liggghts
def test_stages_shorter_than_their_record_interval(adapter, liggghts, tmp_path):
    """No record falls inside the stages (the record dump is opened but never written): the walls table
    holds each stage's start and end."""
    sc = three_stage_scene(stages=[{"name": "rest", "kind": "relax", "duration": 100 * 8e-8, "record_every": 1000}])
    res, _ = run(adapter, liggghts, sc, tmp_path)
    assert sorted(set(res.walls["step"])) == [0, 100]


@pytest.mark.liggghts
def test_motion_follows_its_formula(adapter, liggghts, tmp_path):
    """A drive stage: the wall sits on d(t) = v t + A sin(2 pi f t) at every record, and moves in
    its plane at the tangential velocity (measured: 6e-18 m off d, round-off of the summed steps)."""
    motion = {"velocity": 1e-3, "amplitude": 1e-6, "frequency": 2e4, "tangential_velocity": [0.0, 0.0, 2e-3]}
    sc = three_stage_scene(stages=[{"name": "drive", "kind": "drive", "duration": 2000 * 8e-8, "record_every": 50,
                                    "walls": {"top": {"motion": motion}}}])
    res, _ = run(adapter, liggghts, sc, tmp_path)
    top = res.walls[res.walls["wall"] == "top"]
    t = top["step"].to_numpy() * sc.dt
    d = 1e-3 * t + 1e-6 * np.sin(2 * np.pi * 2e4 * t)
    assert len(top) == 2000 // 50 + 1
    np.testing.assert_allclose(top["position"].to_numpy(), d, rtol=0, atol=1e-16)  # 1e-10 of the amplitude
    point = res.packings["drive"].walls[1]["point"]
    assert point[0] == 0.0 and point[2] == pytest.approx(2e-3 * 2000 * sc.dt, rel=1e-12)


@pytest.mark.liggghts
def test_restart_from_a_liggghts_packing(adapter, smoke, tmp_path):
    """A packing LIGGGHTS wrote loads back through [packing] and restarts at the same state."""
    sc, res, _ = smoke
    pk = res.packings["compress"]
    write_packing(tmp_path / "packing.json", pk)
    target = sc.stages[-1].walls["top"].servo.stress
    servo = sc.stages[-1].walls["top"].servo.model_dump(mode="json")
    data = sc.model_dump(mode="json")
    for key in ("particles", "sources", "run"):
        data.pop(key)
    data["meta"]["name"] = "oedo-smoke-restart"
    data["packing"] = {"file": "packing.json"}
    data["stages"] = [{"name": "hold", "kind": "compress", "duration": 2000 * sc.dt, "record_every": 500,
                       "walls": {"top": {"servo": servo}}}]
    data["probes"] = [{"kind": "particles", "fields": ["position"], "every": 1000}]
    again = scenario_from_dict(data, "restart", tmp_path)
    assert np.array_equal(again.positions(), pk.position)  # the file keeps every digit
    out, _ = run(adapter, require_engine("liggghts"), again, tmp_path / "run")
    first = out.particles[out.particles["step"] == 0].sort_values("id")
    assert np.array_equal(first[["x", "y", "z"]].to_numpy(), pk.position)
    held = next(w for w in out.packings["hold"].walls if w["name"] == "top")["stress"]
    start = out.walls[(out.walls["step"] == 0) & (out.walls["wall"] == "top")].iloc[0]
    assert wall_stress(again, start) == pytest.approx(next(w for w in pk.walls if w["name"] == "top")["stress"],
                                                      rel=RESTART_TOL)
    assert abs(held / target - 1) < RESTART_TOL
