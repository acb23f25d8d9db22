"""pybullet staged protocols: settings, the servo and motion laws step by step, until, packings."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from demxval.adapters import get_adapter, staged
from demxval.adapters.pybullet import mapping as pybullet_mapping
from demxval.adapters.base import UnsupportedFeatures, execute
from demxval.adapters.pybullet.adapter import SETTINGS_FILE, STAGE_OUTPUT
from demxval.scenarios import load_scenario, scenario_from_dict
from demxval.reports.tolerances import WALL_STRESS
from demxval.scenarios.packing import read_packing, write_packing
from demxval.studies.packings import BOX, small_box

#: A servo step recomputed from the recorded force: the same doubles through the same formula,
#: apart from the wall position's rounding (a few ulps of ~1e-3 m, 1e-18 m, against steps of 1e-8 m).
ROUND_OFF = 1e-9
#: Wall positions are sums of ~1e-8 m steps on ~1e-3 m coordinates: exact to a few ulps (2e-19 m).
POSITION_ULPS = 1e-17
#: the wall stress at the end of a packing stage against its target
STRESS_RTOL = WALL_STRESS.rel
TARGET = 1e4  # Pa, the small scene's servo stress
FREE = {"stress": TARGET, "max_velocity": 0.5}  # default gain: |k (stress - sigma)| < vmax once touching
CLAMPED = {"stress": 3 * TARGET, "max_velocity": 1e-3, "gain": 1e-5}  # k * 2 TARGET = 0.2 m/s >> vmax
DRIVE = {"velocity": 1e-3, "amplitude": 1e-8, "frequency": 2e4}


def small_scene() -> dict:
    """Eight beads in two touching layers on the bottom wall, a top wall just above them, gravity."""
    beads = [{"position": [5e-4 + 1e-3 * (i % 2), 3e-4 + 6e-4 * (i // 4), 5e-4 + 1e-3 * ((i // 2) % 2)],
              "radius": 3e-4, "material": "glass"} for i in range(8)]
    return {
        "meta": {"name": "pybullet-stages", "description": "every wall control pybullet has"},
        "domain": {"lo": [0.0, -1e-3, 0.0], "hi": [2e-3, 4e-3, 2e-3]},
        "materials": [{"name": "glass", "youngs_modulus": 6.5e10, "poisson_ratio": 0.25, "density": 2500.0}],
        "particles": beads,
        "walls": [{"name": "bottom", "point": [0.0, 0.0, 0.0], "normal": [0, 1, 0], "material": "glass"},
                  {"name": "top", "point": [0.0, 1.25e-3, 0.0], "normal": [0, -1, 0], "material": "glass"}],
        "contact": {"friction": 0.22, "damping": {"restitution": 0.5, "tensile": "clamped"}},
        "gravity": {"acceleration": [0.0, -9.81, 0.0]},
        "timestep": {"value": 1e-7, "impact_velocity": 0.1},
        "stages": [
            {"name": "approach", "kind": "settle", "duration": 2e-4, "record_every": 1,
             "walls": {"top": {"motion": {"velocity": 1.0}}}, "until": {"min_stress": 1e3, "check_every": 10}},
            {"name": "free", "kind": "compress", "duration": 5e-4, "record_every": 1,
             "walls": {"top": {"servo": FREE}}, "until": {"stress_error": 0.01, "check_every": 50}},
            {"name": "clamped", "kind": "compress", "duration": 2e-5, "record_every": 1,
             "walls": {"top": {"servo": CLAMPED}}},
            {"name": "drive", "kind": "drive", "duration": 1e-4, "record_every": 1,
             "walls": {"bottom": {"motion": DRIVE}}},
        ],
        "probes": [{"kind": "walls", "fields": ["force"], "every": 10},
                   {"kind": "particles", "fields": ["position", "velocity"], "every": 100}],
    }


def stress(sc, rows) -> np.ndarray:
    """Normal stress on the wall of these wall-table rows."""
    w = sc.wall(rows["wall"].iloc[0])
    return -w.sign * rows["f" + "xyz"[w.axis]].to_numpy() / sc.cross_section(w)


def rows_of(res, wall: str, stage: str):
    return res.walls[(res.walls["wall"] == wall) & (res.walls["stage"] == stage)]


# ----------------------------------------------------------------------------- settings (no engine)
def test_staged_settings_carry_the_contract():
    sc = load_scenario(BOX)
    job = get_adapter("pybullet").translate(sc)
    s = json.loads(job.files[SETTINGS_FILE])
    assert s["stages"] == json.loads(json.dumps(staged.stages_settings(sc)))
    assert [(w["sign"], w["area"]) for w in s["walls"]] == [(w.sign, sc.cross_section(w)) for w in sc.walls]
    assert [p["kind"] for p in s["probes"]] == []  # the protocol records its own walls
    assert set(STAGE_OUTPUT.values()) <= set(job.outputs)
    bt = s["breaking_threshold"]
    assert bt["stage_speed"] == [18.8, 0.62]
    assert s["engine_parameters"]["contactBreakingThreshold"] == max(bt["floor"], 18.8 * bt["per_speed"])


def test_breaking_threshold_formula():
    r, dt = 3e-4, 8e-8
    assert pybullet_mapping.pybullet_contact_breaking_threshold(4e-4) == 8e-4
    assert pybullet_mapping.pybullet_breaking_per_speed(r, dt) == pytest.approx(2 * dt / (math.sqrt(3) * r), rel=1e-15)
    fast = pybullet_mapping.pybullet_contact_breaking_threshold(4e-4, r, 20.0, dt)
    assert fast == pytest.approx(20.0 * 2 * dt / (math.sqrt(3) * r), rel=1e-15) and fast > 8e-4


def test_periodic_and_shear_are_refused():
    adapter = get_adapter("pybullet")
    with pytest.raises(UnsupportedFeatures) as err:
        adapter.translate(load_scenario("oedo-smoke-55kpa"))
    # every reason at once: the feature, and the limit its Hertz mapping needs (no closing speed at t = 0)
    assert err.value.features[0] == "periodic" and err.value.features[1].startswith("timestep.impact_velocity")
    data = small_scene()
    data["stages"].append({"name": "shear", "kind": "shear", "duration": 1e-5,
                           "walls": {"top": {"motion": {"tangential_velocity": [0.01, 0.0, 0.0]}}}})
    with pytest.raises(UnsupportedFeatures) as err:
        adapter.translate(scenario_from_dict(data, "test"))
    assert err.value.features == ["wall.shear"]


# ----------------------------------------------------------------------------- real runs
@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The small scene run once: (scene, results, its folder)."""
    from conftest import require_engine

    info = require_engine("pybullet")
    sc = scenario_from_dict(small_scene(), "test")
    workdir = tmp_path_factory.mktemp("pybullet-stages")
    adapter = get_adapter("pybullet")
    rec = execute(adapter.translate(sc), info, workdir, timeout=300)
    assert rec.status == "ok", f"{rec.message}\n{rec.log_tail}"
    return sc, adapter.read_results(sc, workdir), workdir


@pytest.mark.pybullet
def test_servo_law_step_by_step(small):
    """x_w(n+1) - x_w(n) = dt clamp(k (stress - sigma(n)), +-vmax), sigma(n) from the force of step n."""
    sc, res, _ = small
    for name, servo in (("free", FREE), ("clamped", CLAMPED)):
        rows = rows_of(res, "top", name)
        k = servo.get("gain", servo["max_velocity"] / servo["stress"])
        v = np.clip(k * (servo["stress"] - stress(sc, rows)), -servo["max_velocity"], servo["max_velocity"])
        steps = np.diff(rows["position"].to_numpy())
        assert np.allclose(steps, v[:-1] * sc.dt, rtol=ROUND_OFF, atol=POSITION_ULPS), name
        if name == "free":
            assert np.all(np.abs(v[-10:]) < servo["max_velocity"])  # in the linear range at the end
        else:
            assert np.all(v == servo["max_velocity"])


@pytest.mark.pybullet
def test_motion_formula_from_the_stage_start(small):
    """d(t) = v t (approach) and v t + A sin(2 pi f t) (drive), t from the stage's first step."""
    sc, res, _ = small
    for wall, stage, law in (("top", "approach", lambda t: 1.0 * t),
                             ("bottom", "drive", lambda t: DRIVE["velocity"] * t + DRIVE["amplitude"] *
                              np.sin(2 * np.pi * DRIVE["frequency"] * t))):
        rows = rows_of(res, wall, stage)
        t = (rows["step"].to_numpy() - rows["step"].iloc[0]) * sc.dt
        d = rows["position"].to_numpy() - rows["position"].iloc[0]
        assert np.allclose(d, law(t), rtol=0, atol=POSITION_ULPS), stage
    held = rows_of(res, "top", "drive")["position"].to_numpy()
    assert np.all(held == held[0])  # a wall a stage does not control stays where it is


@pytest.mark.pybullet
def test_until_fires_at_the_first_check_where_it_holds(small):
    sc, res, _ = small
    stages = {st["name"]: st for st in res.meta["stages"]}
    assert [st["ended_by"] for st in res.meta["stages"]] == ["until", "until", "duration", "duration"]
    approach = rows_of(res, "top", "approach")
    sigma = stress(sc, approach)
    checks = approach["step"].to_numpy() - stages["approach"]["start_step"]
    at_check = (checks > 0) & (checks % 10 == 0)
    assert sigma[-1] >= 1e3 and np.all(sigma[at_check][:-1] < 1e3)
    free = rows_of(res, "top", "free")
    steps = stages["free"]["end_step"] - stages["free"]["start_step"]
    assert steps % 50 == 0 and abs(stress(sc, free)[-1] / TARGET - 1) < 0.01
    assert res.meta["n_steps"] == res.meta["stages"][-1]["end_step"]


@pytest.mark.pybullet
def test_stage_end_states_are_packings_that_reload(small, tmp_path):
    """Each stage's end: a packing with the last record's wall stress and position, written and read back."""
    sc, res, _ = small
    assert list(res.packings) == [st.name for st in sc.stages]
    for st in res.meta["stages"]:
        pk = res.packings[st["name"]]
        assert pk.meta["engine"] == "pybullet" and pk.meta["step"] == st["end_step"]
        for w in sc.walls:
            last = rows_of(res, w.name, st["name"]).iloc[-1]
            got = next(x for x in pk.walls if x["name"] == w.name)
            assert last["step"] == st["end_step"] and got["stress"] == stress(sc, rows_of(res, w.name, st["name"]))[-1]
            assert (got["point"][w.axis] - w.offset) * w.sign == pytest.approx(last["position"], abs=POSITION_ULPS)
        back = read_packing(write_packing(tmp_path / f"{st['name']}.json", pk))
        assert np.array_equal(back.position, pk.position) and np.array_equal(back.velocity, pk.velocity)
    end = res.packings["drive"]
    rows = res.particles[res.particles["step"] == res.meta["stages"][-1]["end_step"]]
    if len(rows):  # the particle probe's row of the last step, if it falls on one
        assert np.array_equal(rows[["x", "y", "z"]].to_numpy(), end.position)


def test_a_packed_bead_may_press_into_a_side_wall_on_the_domain_face():
    """A walled box's packing reloads: its beads press into the side walls, which stand on the domain's faces."""
    sc = load_scenario(BOX)
    data = json.loads(sc.canonical_json())
    i = int(np.argmin(sc.positions()[:, 0] - sc.radii()))  # the bead nearest the x = 0 wall
    data["particles"][i]["position"][0] = data["particles"][i]["radius"] - 1e-7  # 1e-7 m into it
    with pytest.raises(ValueError, match="outside the domain"):
        scenario_from_dict(data, "test")
    data["sources"] = [{"kind": "packing"}]
    assert scenario_from_dict(data, "test").particles[i].position[0] < data["particles"][i]["radius"]


@pytest.mark.pybullet
def test_box_packing_reaches_its_stress(tmp_path):
    """The library's walled box, reduced to 40 beads, on pybullet: the approach then the servo with
    its until; it ends by until, the top wall within 1 % of 55 kPa, and the packing reloads."""
    from conftest import require_engine

    info = require_engine("pybullet")
    sc = small_box()
    adapter = get_adapter("pybullet")
    rec = execute(adapter.translate(sc), info, tmp_path / "run", timeout=600)
    assert rec.status == "ok", f"{rec.message}\n{rec.log_tail}"
    res = adapter.read_results(sc, tmp_path / "run")
    last = sc.stages[-1]
    assert res.meta["stages"][-1]["ended_by"] == "until"
    top = next(w for w in res.packings[last.name].walls if w["name"] == "top")
    assert top["stress"] == pytest.approx(last.walls["top"].servo.stress, rel=STRESS_RTOL)
    path = write_packing(tmp_path / "box.json", res.packings[last.name])
    data = json.loads(sc.canonical_json())
    for key in ("particles", "sources"):
        data.pop(key)
    data.update(packing={"file": path.name}, stages=[{"name": "hold", "kind": "relax", "duration": 10 * sc.dt}])
    again = scenario_from_dict(data, "test", path.parent)
    assert np.array_equal(again.positions(), read_packing(path).position)
