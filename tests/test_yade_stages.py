"""YADE staged protocols in a periodic cell: settings, the servo and motion laws, packings, reloads."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import require_engine
from engine_helpers import from_packing, run
from demxval.adapters import get_adapter
from demxval.adapters.yade import mapping as yade_mapping
from demxval.adapters.base import ReadError
from demxval.adapters.yade.adapter import OUTPUTS, YadeAdapter, yade_settings
from demxval.scenarios import load_scenario, scenario_from_dict
from demxval.scenarios.packing import read_packing, write_packing
from demxval.reports.tolerances import WALL_STRESS

GOLDEN = Path(__file__).parent / "golden" / "yade"
REGEN = os.environ.get("DEMXVAL_REGEN_GOLDEN") == "1"
SMOKE = "oedo-smoke-10kpa"
#: the wall stress at the end of a packing stage against its target
STRESS_RTOL = WALL_STRESS.rel
#: Identities that hold to round-off: a servo velocity recomputed from the recorded force, a
#: tangential drift v t over 200 steps.
ROUND_OFF = 1e-9
#: Wall positions are differences of ~1e-2 m coordinates, exact to a few of their ulps (1.7e-18 m):
#: a step of the servo or the motion formula is compared to that absolute precision.
POSITION_ULPS = 1e-17
#: Reloaded packing, step 0: the same positions give the same elastic forces (the wall box's face
#: is its centre -/+ half-thickness: a few ulps of 1e-2 m on overlaps of ~1e-8 m, i.e. ~1e-9);
#: what differs is the dashpots'. The reloaded servo wall starts at rest where the writing run
#: moved it at k (sigma - stress), up to k x 0.5 % x 10 kPa = 1e-3 m/s within the compress
#: stage's stress_error, and the beads start from v(n) where the writing run's forces saw
#: v(n - 1/2) (the library protocol stops at a mean speed of 3e-3 m/s, not at rest):
#: c_n v / F_n <= 2 beta sqrt(m k_n) v / F_n ~ 1e-3 for a 0.3 mm bead carrying ~1e-2 N at
#: 1e-3 m/s. Measured: top 7e-7 and 2e-5, bottom (fixed) 2.5e-10 and 1.1e-6.
RELOAD_STRESS_RTOL = 1e-3
#: Deepest overlap a 10 kPa glass packing may show, as a fraction of the radius: Hertz contacts
#: carry ~1e-3 N at delta / R ~ 1e-4; a contact the collider missed would let beads pass into
#: each other (ENGINE-NOTES saw 7e-6 m, 2e-2 R) and show here.
MAX_OVERLAP = 1e-3
#: the walls probe of the scenes started from a packing: records every 100 steps
WALL_RECORDS = [{"kind": "walls", "fields": ["force"], "every": 100}]


# ----------------------------------------------------------------------------- scenes
def staged_scene() -> dict:
    """Four beads in a periodic cell under every kind of wall control (a golden-settings scene)."""
    centres = ((5e-4, 5e-4, 5e-4), (1.5e-3, 5e-4, 1.5e-3), (5e-4, 1.2e-3, 1.5e-3), (1.5e-3, 1.2e-3, 5e-4))
    beads = [{"position": list(c), "radius": 3e-4, "material": "glass"} for c in centres]
    return {
        "meta": {"name": "staged-controls", "description": "every wall control of a protocol"},
        "domain": {"lo": [0.0, -1e-3, 0.0], "hi": [2e-3, 4e-3, 2e-3], "periodic": [True, False, True]},
        "materials": [{"name": "glass", "youngs_modulus": 6.5e10, "poisson_ratio": 0.25, "density": 2500.0}],
        "particles": beads,
        "walls": [{"name": "bottom", "point": [0.0, 0.0, 0.0], "normal": [0, 1, 0], "material": "glass"},
                  {"name": "top", "point": [0.0, 3e-3, 0.0], "normal": [0, -1, 0], "material": "glass"}],
        "contact": {"friction": 0.22, "damping": {"restitution": 0.9501, "tensile": "clamped"}},
        "timestep": {"value": 8e-8},
        "stages": [
            {"name": "approach", "kind": "settle", "duration": 1e-4, "walls": {"top": {"motion": {"velocity": 0.5}}},
             "until": {"min_stress": 100.0, "check_every": 50}},
            {"name": "compress", "kind": "compress", "duration": 2e-4, "record_every": 10,
             "walls": {"top": {"servo": {"stress": 1e4, "max_velocity": 0.1}}},
             "until": {"stress_error": 0.01, "mean_speed": 1e-3, "check_every": 100}},
            {"name": "drive", "kind": "drive", "duration": 1e-4,
             "walls": {"bottom": {"motion": {"amplitude": 1e-8, "frequency": 2e4}},
                       "top": {"servo": {"stress": 1e4, "max_velocity": 0.1, "gain": 2e-6}}}},
            {"name": "shear", "kind": "shear", "duration": 1e-4,
             "walls": {"top": {"motion": {"tangential_velocity": [0.01, 0.0, 0.0]}}}},
        ],
        "probes": [{"kind": "walls", "fields": ["force"], "every": 10}],
    }


def wall_stress(sc, res, name: str) -> np.ndarray:
    """Normal stress on wall ``name`` at each of its rows of the walls table."""
    w = sc.wall(name)
    rows = res.walls[res.walls["wall"] == name]
    return -w.sign * rows["f" + "xyz"[w.axis]].to_numpy() / sc.cross_section(w)


def max_overlap(pk) -> float:
    """Deepest bead-bead overlap of a packing over the smaller radius (minimum image on periodic axes)."""
    from scipy.spatial import cKDTree

    ext = pk.box_hi - pk.box_lo
    per = np.array(pk.periodic)
    pos = np.where(per, np.mod(pk.position - pk.box_lo, ext), pk.position - pk.box_lo + ext)
    tree = cKDTree(pos, boxsize=np.where(per, ext, 10 * ext))
    worst = 0.0
    for i, j in tree.query_pairs(2 * pk.radius.max()):
        d = pos[i] - pos[j]
        d -= np.where(per, ext * np.round(d / ext), 0.0)
        worst = max(worst, (pk.radius[i] + pk.radius[j] - np.linalg.norm(d)) / min(pk.radius[i], pk.radius[j]))
    return worst


# ----------------------------------------------------------------------------- settings (no engine)
def test_golden_settings_of_a_staged_scene():
    text = YadeAdapter().write_inputs(scenario_from_dict(staged_scene(), "test")).files["settings.json"]
    golden = GOLDEN / "staged-controls.settings.json"
    if REGEN:
        golden.write_text(text)
    assert golden.exists(), f"{golden} missing: regenerate with DEMXVAL_REGEN_GOLDEN=1 pytest {__file__}"
    assert text == golden.read_text(), f"settings differ from {golden} (DEMXVAL_REGEN_GOLDEN=1 accepts)"


def test_periodic_cell_and_box_walls():
    sc = scenario_from_dict(staged_scene(), "test")
    s = yade_settings(sc)
    assert s["cell"]["size"] == [2e-3, 3 * 5e-3, 2e-3] and s["cell"]["periodic"] == [True, False, True]
    assert s["collider"]["verlet_dist"] == pytest.approx(0.05 * 3e-4, rel=1e-15)
    bottom, top = s["walls"]
    assert top["box"]["center"][1] - top["box"]["half_extents"][1] == pytest.approx(3e-3, abs=1e-18)
    assert bottom["box"]["center"][1] + bottom["box"]["half_extents"][1] == 0.0
    assert min(bottom["box"]["half_extents"][0], bottom["box"]["half_extents"][2]) >= 50 * 2e-3
    assert (top["sign"], top["area"]) == (-1.0, 4e-6)
    assert s["wall_geometry"]["shape"] == "box" and "initial_velocities" not in s
    assert s["leapfrog_start"] == "forces"


def test_protocol_settings_carry_the_contract():
    sc = scenario_from_dict(staged_scene(), "test")
    approach, compress, drive, shear = yade_settings(sc)["stages"]
    assert approach["until"] == {"min_stress": 100.0, "check_every": 50}
    assert approach["steps"] == sc.stage_steps(sc.stages[0]) and approach["kind"] == "settle"
    assert approach["record_every"] == approach["steps"] // 100 and compress["record_every"] == 10
    assert compress["walls"] == [{"wall": 1, "servo": {"stress": 1e4, "k": 0.1 / 1e4, "max_velocity": 0.1}}]
    assert drive["walls"][0] == {"wall": 0, "motion": {"velocity": 0.0, "tangential_velocity": [0.0, 0.0, 0.0],
                                                       "amplitude": 1e-8, "frequency": 2e4}}
    assert drive["walls"][1]["servo"]["k"] == 2e-6
    assert shear["walls"] == [{"wall": 1, "motion": {"velocity": 0.0, "tangential_velocity": [0.01, 0.0, 0.0]}}]


def test_box_wall_material_restores_hertz():
    """Y*(p, w') = sqrt(2) Y*(p, w) and G*(p, w') = sqrt(2) G*(p, w): k_n, k_t of R* = R/2 become R* = R's."""
    def y_star(e1, n1, e2, n2):
        return 1 / ((1 - n1**2) / e1 + (1 - n2**2) / e2)

    def g_star(e1, n1, e2, n2):
        return 1 / ((2 - n1) * 2 * (1 + n1) / e1 + (2 - n2) * 2 * (1 + n2) / e2)

    for wall in ((65e9, 0.25), (30e9, 0.3), (65e9, 0.1)):
        e, nu = yade_mapping.yade_box_wall_material(65e9, 0.25, *wall)
        assert y_star(65e9, 0.25, e, nu) == pytest.approx(math.sqrt(2) * y_star(65e9, 0.25, *wall), rel=1e-13)
        assert g_star(65e9, 0.25, e, nu) == pytest.approx(math.sqrt(2) * g_star(65e9, 0.25, *wall), rel=1e-13)
    e, nu = yade_mapping.yade_box_wall_material(65e9, 0.25, 65e9, 0.25)
    assert nu == pytest.approx(0.25, rel=1e-14) and e == pytest.approx(65e9 / (math.sqrt(2) - 1), rel=1e-14)
    with pytest.raises(ValueError, match="too stiff"):
        yade_mapping.yade_box_wall_material(65e9, 0.25, 210e9, 0.3)


def test_periodic_walls_need_one_particle_material():
    data = staged_scene()
    data["materials"].append(dict(data["materials"][0], name="steel", youngs_modulus=2e11))
    data["particles"][0]["material"] = "steel"
    with pytest.raises(ValueError, match="one particle material"):
        YadeAdapter().write_inputs(scenario_from_dict(data, "test"))


def test_staged_features_are_declared_with_reasons():
    adapter = YadeAdapter()
    for feature in ("periodic", "stages", "wall.servo", "wall.motion", "wall.oscillation", "wall.shear",
                    "stage.until"):
        support = adapter.support(feature)
        assert support.level == "exact" and support.reason, feature
    assert adapter.check(scenario_from_dict(staged_scene(), "test")) == {}


def test_missing_stage_states_are_a_read_error(tmp_path):
    sc = scenario_from_dict(staged_scene(), "test")
    steps = [sc.stage_steps(st) for st in sc.stages]
    ends = np.cumsum(steps).tolist()
    stages = [{"name": st.name, "kind": st.kind, "start_step": e - n, "end_step": e, "ended_by": "duration"}
              for st, n, e in zip(sc.stages, steps, ends)]
    (tmp_path / OUTPUTS["done"]).write_text(json.dumps({"steps": ends[-1] - 1, "dt": sc.dt, "stages": stages}))
    with pytest.raises(ReadError, match="stages end at"):
        YadeAdapter().read_results(sc, tmp_path)
    stages[1]["start_step"] += 1
    (tmp_path / OUTPUTS["done"]).write_text(json.dumps({"steps": ends[-1], "dt": sc.dt, "stages": stages}))
    with pytest.raises(ReadError, match="does not follow on"):
        YadeAdapter().read_results(sc, tmp_path)


# ----------------------------------------------------------------------------- real runs
@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """The library's smoke packing, built once by YADE: (scene, results, its packing file)."""
    info = require_engine("yade")
    sc = load_scenario(SMOKE)
    workdir = tmp_path_factory.mktemp("yade-smoke")
    res, _ = run(get_adapter("yade"), info, sc, workdir)
    path = write_packing(workdir / "packing.json", res.packings[sc.stages[-1].name])
    return sc, res, path


@pytest.mark.yade
def test_smoke_packing_reaches_its_stress(smoke):
    sc, res, _ = smoke
    last = sc.stages[-1]
    target = last.walls["top"].servo.stress
    pk = res.packings[last.name]
    top = next(w for w in pk.walls if w["name"] == "top")
    end = res.walls[(res.walls["stage"] == last.name)]
    final = wall_stress(sc, res, "top")[-1]
    assert end["step"].iloc[-1] == res.meta["stages"][-1]["end_step"]
    assert top["stress"] == pytest.approx(final, rel=1e-15)
    assert final == pytest.approx(target, rel=STRESS_RTOL)
    ext = pk.box_hi - pk.box_lo
    phi = (4 / 3 * np.pi * pk.radius**3).sum() / (ext[0] * ext[2] * (top["point"][1] - pk.walls[0]["point"][1]))
    print(f"\nYADE {SMOKE}: stress {final:.6g} Pa ({final / target - 1:+.2e}), phi = {phi:.4f}, "
          f"{res.meta['n_steps']} steps, {res.meta['wall_time']:.1f} s ({res.meta['cpu_time']:.1f} s CPU), "
          f"stages {res.meta['stages']}")
    assert 0.5 < phi < 0.7
    assert max_overlap(pk) < MAX_OVERLAP


@pytest.mark.yade
def test_library_stages_end_as_they_report(smoke):
    sc, res, _ = smoke
    for st, spec in zip(res.meta["stages"], sc.stages):
        steps = st["end_step"] - st["start_step"]
        if st["ended_by"] == "until":
            assert steps < sc.stage_steps(spec) and steps % spec.until.check_every == 0
        else:
            assert steps == sc.stage_steps(spec)


@pytest.mark.yade
def test_until_criteria_stop_stages_early(smoke, yade, tmp_path):
    """min_stress, stress_error + mean_speed: each stage stops at its first check where all hold."""
    sc, _, path = smoke
    target = sc.stages[-1].walls["top"].servo.stress
    stages = [
        {"name": "push", "kind": "strain", "duration": 2000 * sc.dt, "record_every": 5,
         "walls": {"top": {"motion": {"velocity": 1e-2}}}, "until": {"min_stress": 1.05 * target, "check_every": 5}},
        {"name": "hold", "kind": "compress", "duration": 2000 * sc.dt,
         "walls": {"top": {"servo": {"stress": target, "max_velocity": 0.1}}},
         "until": {"stress_error": 0.5, "mean_speed": 1.0, "check_every": 7}},
        {"name": "rest", "kind": "relax", "duration": 20 * sc.dt, "until": {"mean_speed": 1e-12, "check_every": 4}},
    ]
    re = from_packing(path, stages, WALL_RECORDS)
    out, _ = run(get_adapter("yade"), yade, re, tmp_path)
    push, hold, rest = out.meta["stages"]
    assert (push["ended_by"], hold["ended_by"], rest["ended_by"]) == ("until", "until", "duration")
    assert hold["end_step"] - hold["start_step"] == 7 and rest["end_step"] - rest["start_step"] == 20
    rows = out.walls[(out.walls["wall"] == "top") & (out.walls["stage"] == "push")]
    sigma = -re.wall("top").sign * rows["fy"].to_numpy() / re.cross_section(re.wall("top"))
    assert sigma[-1] >= 1.05 * target and np.all(sigma[:-1] < 1.05 * target)  # records every 5 = checks
    assert push["end_step"] % 5 == 0 and push["end_step"] < 2000


@pytest.mark.yade
def test_a_yade_packing_reloads_with_the_same_positions_and_stress(smoke, yade, tmp_path):
    sc, _, path = smoke
    pk = read_packing(path)
    servo = sc.stages[-1].walls["top"].servo.model_dump()
    hold = [{"name": "hold", "kind": "compress", "duration": 50 * sc.dt, "walls": {"top": {"servo": servo}}}]
    re = from_packing(path, hold, [{"kind": "particles", "fields": ["position", "velocity"], "every": 25}])
    out, _ = run(get_adapter("yade"), yade, re, tmp_path)
    first = out.particles[out.particles["step"] == 0].sort_values("id")
    assert np.array_equal(first[["x", "y", "z"]].to_numpy(), pk.position)  # bit for bit
    assert np.allclose(first[["vx", "vy", "vz"]].to_numpy(), pk.velocity, rtol=0, atol=1e-12)
    written = {w["name"]: w["stress"] for w in pk.walls}
    top, bottom = wall_stress(re, out, "top")[0], wall_stress(re, out, "bottom")[0]
    print(f"\nreloaded wall stress at step 0 against the packing's: top {top / written['top'] - 1:+.2e}, "
          f"bottom {bottom / written['bottom'] - 1:+.2e}")
    assert top == pytest.approx(written["top"], rel=RELOAD_STRESS_RTOL)
    assert bottom == pytest.approx(written["bottom"], rel=RELOAD_STRESS_RTOL)
    assert out.packings["hold"].meta["engine"] == "yade" and out.meta["stages"][0]["ended_by"] == "duration"


@pytest.mark.yade
def test_servo_and_motion_laws_step_by_step(smoke, yade, tmp_path):
    """x_w(n+1) - x_w(n) = dt clamp(k (stress - sigma(n)), +-vmax) for a servo (free and clamped);
    d(t) = v t + A sin(2 pi f t) and the tangential drift for moving walls, from the stage start."""
    sc, _, path = smoke
    target = sc.stages[-1].walls["top"].servo.stress
    free = {"stress": target, "max_velocity": 1.0, "gain": 2e-6}  # |k (stress - sigma)| < 1 m/s
    clamped = {"stress": 2 * target, "max_velocity": 1e-4, "gain": 2e-6}  # k target = 0.02 m/s > vmax
    shake = {"amplitude": 2e-9, "frequency": 3e4, "tangential_velocity": [0.0, 0.0, 1e-3]}
    stages = [{"name": name, "kind": "compress", "duration": 100 * sc.dt, "record_every": 1,
               "walls": {"top": {"servo": servo}}} for name, servo in (("free", free), ("clamped", clamped))]
    stages.append({"name": "shake", "kind": "drive", "duration": 200 * sc.dt, "record_every": 1,
                   "walls": {"bottom": {"motion": shake}, "top": {"motion": {"velocity": 1e-3}}}})
    re = from_packing(path, stages, WALL_RECORDS)
    out, _ = run(get_adapter("yade"), yade, re, tmp_path)
    top = out.walls["wall"] == "top"
    for name, servo in (("free", free), ("clamped", clamped)):
        rows = out.walls[top & (out.walls["stage"] == name)]
        w = re.wall("top")
        sigma = -w.sign * rows["fy"].to_numpy() / re.cross_section(w)
        v = np.clip(servo["gain"] * (servo["stress"] - sigma), -servo["max_velocity"], servo["max_velocity"])
        steps = np.diff(rows["position"].to_numpy())
        assert np.allclose(steps, v[:-1] * re.dt, rtol=ROUND_OFF, atol=POSITION_ULPS), name
        assert np.all(np.abs(v) < 1.0) if name == "free" else np.all(v == clamped["max_velocity"]), name
    for wall, law in (("bottom", lambda t: shake["amplitude"] * np.sin(2 * np.pi * shake["frequency"] * t)),
                      ("top", lambda t: 1e-3 * t)):
        rows = out.walls[(out.walls["wall"] == wall) & (out.walls["stage"] == "shake")]
        t = (rows["step"].to_numpy() - rows["step"].iloc[0]) * re.dt
        d = rows["position"].to_numpy() - rows["position"].iloc[0]
        assert np.allclose(d, law(t), rtol=0, atol=POSITION_ULPS), wall
    bottom = next(w for w in out.packings["shake"].walls if w["name"] == "bottom")
    shift = bottom["point"][2] - read_packing(path).walls[0]["point"][2]
    assert shift == pytest.approx(1e-3 * 200 * re.dt, rel=ROUND_OFF)
    fz = out.walls[(out.walls["wall"] == "bottom") & (out.walls["stage"] == "shake")]["fz"].to_numpy()
    assert fz[-1] < fz[0]  # the beads' friction holds the wall back: its force turns against the motion (+z)


@pytest.mark.yade
@pytest.mark.liggghts
def test_servo_hold_agrees_with_liggghts(smoke, yade, liggghts, tmp_path):
    """The same packing file, the same short servo hold: the wall stress within 1 % on both engines."""
    sc, _, path = smoke
    servo = sc.stages[-1].walls["top"].servo.model_dump()
    hold = [{"name": "hold", "kind": "compress", "duration": 2000 * sc.dt, "walls": {"top": {"servo": servo}}}]
    re = from_packing(path, hold, WALL_RECORDS)
    got = {}
    for engine, info in (("yade", yade), ("liggghts", liggghts)):
        out, _ = run(get_adapter(engine), info, re, tmp_path / engine)
        got[engine] = next(w["stress"] for w in out.packings["hold"].walls if w["name"] == "top")
    print(f"\nhold from a YADE packing: wall stress YADE {got['yade']:.6g} Pa, LIGGGHTS {got['liggghts']:.6g} Pa")
    assert got["yade"] == pytest.approx(got["liggghts"], rel=STRESS_RTOL)
