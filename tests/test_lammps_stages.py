"""LAMMPS staged protocols: servo and moving region walls, until loops, packings out and back in."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from conftest import require_engine
from engine_helpers import from_packing, run
from demxval.adapters import get_adapter
from demxval.adapters.lammps import mapping as lammps_mapping
from demxval.adapters.base import ReadError
from demxval.adapters.lammps_family import STAGES_FILE, record_every
from demxval.scenarios import load_scenario, physics
from demxval.scenarios.packing import write_packing
from demxval.reports.tolerances import RESTITUTION, WALL_STRESS

SMOKE = "oedo-smoke-10kpa"

# Tolerances, each stated once.
#: the wall stress at the end of a packing against the servo's target
STRESS_TOL = WALL_STRESS.rel
#: the engine's wall force against Hertz at the engine's own overlap: the same formula, apart only by
#: round-off (overlap from 17-digit positions and the wall's displacement formula)
ROUNDOFF_TOL = 1e-9
#: closed-form rebound of an elastic bead struck by a wall moving at u: it leaves at 2 u; velocity
#: Verlet at T_c/50 (the plane-elastic timestep) conserves the contact's energy to ~1e-4
REBOUND_TOL = 1e-3
#: the mapped tsuji restitution against the scene's e (measured 1.2e-4 at T_c/50)
RESTITUTION_TOL = RESTITUTION.rel
#: LAMMPS against LIGGGHTS after a short hold from the same packing (two runs of one packing; what is
#: left of the pair tests' round-off agreement: LIGGGHTS' R - delta/2 lever arm for spins, ~1e-4)
ENGINES_STRESS_TOL = WALL_STRESS.rel


@pytest.fixture(scope="module")
def adapter():
    return get_adapter("lammps")


def top_stress(pk) -> float:
    return next(w["stress"] for w in pk.walls if w["name"] == "top")


@pytest.fixture(scope="module")
def smoke(adapter, tmp_path_factory):
    """The library smoke packing run once on LAMMPS: (scene, results, record, packing file)."""
    info = require_engine("lammps")
    sc = load_scenario(SMOKE)
    work = tmp_path_factory.mktemp("smoke")
    res, rec = run(adapter, info, sc, work / "run")
    stage = sc.stages[-1].name
    path = write_packing(work / "smoke.packing.json", res.packings[stage])
    steps = res.meta["steps"]
    print(f"\n{SMOKE}: {steps} steps in {rec.wall_time:.1f} s = {steps * len(sc.particles) / rec.wall_time:.3g} "
          f"particle-steps/s; stages {res.meta['stages']}; top stress {top_stress(res.packings[stage]):.6g} Pa")
    return sc, res, rec, path


def packed(smoke):
    """The smoke run's packing file, if the run packed it (else skip: the smoke test fails for it)."""
    sc, res, _, path = smoke
    stage = sc.stages[-1]
    if abs(top_stress(res.packings[stage.name]) / stage.walls["top"].servo.stress - 1.0) >= STRESS_TOL:
        pytest.skip(f"{SMOKE} did not reach its stress (see test_smoke_packing_reaches_its_stress)")
    return path


# ----------------------------------------------------------------------------- (a) no engine
def test_capabilities_are_declared_with_reasons(adapter):
    for feature in ("stages", "wall.servo", "wall.motion", "wall.oscillation", "wall.shear", "stage.until"):
        s = adapter.support(feature)
        assert s.level in ("exact", "approximated") and s.reason, feature
    assert "no servo fix" in adapter.support("wall.servo").reason


@pytest.mark.parametrize("x", [-3.0, -0.1, -0.05, -1e-300, 0.0, 1e-12, 0.0999, 0.1, 0.25])
def test_clamp_expression_is_an_exact_clamp(x):
    """The formula's operators (abs, comparisons as 0/1) read the same in Python."""
    expr = lammps_mapping.lammps_clamp_expression("(X)", 0.1).replace("X", repr(x))
    assert eval(expr) == min(max(x, -0.1), 0.1)


def test_staged_deck_emits_only_what_each_stage_needs(adapter):
    sc = load_scenario(SMOKE)
    text = adapter.translate(sc).files["in.lammps"]
    assert "region w1 plane 0.0 " in text and "move NULL v_w1y NULL" in text  # top wall: a moving region
    assert "fix wall0 all wall/gran granular " in text and "yplane 0.0 NULL contacts" in text  # bottom: fixed
    assert "ave/time" in text and "min(" not in text and "max(" not in text
    assert "jump SELF s1_until" in text and "write_dump all custom stage1.dump" in text
    hold = sc.with_changes(stages=[{"name": "hold", "kind": "relax", "duration": 1e-5}])
    plain = adapter.translate(hold).files["in.lammps"]
    for word in ("region", "ave/time", "jump", "label", "wall/gran/region"):
        assert word not in plain, word
    job = adapter.translate(sc)
    assert job.outputs[:3] == (STAGES_FILE, "stage0.dump", "stage1.dump")


def test_record_every_default():
    sc = load_scenario(SMOKE)
    st = sc.stages[0]
    assert record_every(sc, st) == max(1, sc.stage_steps(st) // 100)


def test_missing_or_incomplete_stage_log_is_a_read_error(adapter, tmp_path):
    sc = load_scenario(SMOKE)
    with pytest.raises(ReadError, match="wrote no stages.txt"):
        adapter.read_results(sc, tmp_path)
    zeros = " ".join(["0"] * 8)
    (tmp_path / STAGES_FILE).write_text(f"start 0 {zeros}\nend 0 0 200 until {zeros}\n")
    with pytest.raises(ReadError, match="1 of 2 stages ended"):
        adapter.read_results(sc, tmp_path)


# ----------------------------------------------------------------------------- (b) real engine
def moving_floor():
    """plane-elastic seen from the bead: the bead at rest, the floor moving up into it at 0.2 m/s."""
    base = load_scenario("plane-elastic")
    parts = base.model_dump(mode="json")["particles"]
    parts[0]["velocity"] = [0.0, 0.0, 0.0]
    return base.with_changes(
        particles=parts, run=None, timestep={"value": base.dt},
        stages=[{"name": "lift", "kind": "strain", "duration": base.run.duration, "record_every": 1,
                 "walls": {"floor": {"motion": {"velocity": 0.2}}}}],
        probes=[{"kind": "particles", "fields": ["position", "velocity", "force"]}])


@pytest.mark.lammps
def test_moving_region_wall_is_hertz_sphere_on_plane(adapter, lammps, tmp_path):
    """F = 4/3 Y* sqrt(R) delta^1.5 (R* = R) at the overlap with the moved plane; rebound at 2 u."""
    sc = moving_floor()
    res, _ = run(adapter, lammps, sc, tmp_path)
    p = res.particle(0)
    walls = res.walls.set_index("step")
    d = walls.loc[p["step"], "position"].to_numpy()
    t = p["step"].to_numpy() * sc.dt
    assert np.array_equal(d, 0.2 * t) or np.abs(d - 0.2 * t).max() < 1e-20  # the motion formula
    r = sc.particles[0].radius
    overlap = r - (p["y"].to_numpy() - d)
    k = 4.0 / 3.0 * physics.effective_youngs_modulus(65e9, 0.25, 65e9, 0.25) * math.sqrt(r)
    expect = k * np.clip(overlap, 0.0, None) ** 1.5
    assert (overlap > 0).sum() > 20 and overlap[-1] < 0  # a whole contact
    assert np.max(np.abs(p["fy"].to_numpy() - expect)) <= ROUNDOFF_TOL * expect.max()
    np.testing.assert_allclose(walls.loc[p["step"], "fy"].to_numpy(), -p["fy"].to_numpy(), rtol=0,
                               atol=ROUNDOFF_TOL * expect.max())  # the walls table is the reaction
    assert abs(p["vy"].iloc[-1] / 0.4 - 1.0) < REBOUND_TOL


@pytest.mark.lammps
def test_stage_shorter_than_its_record_interval(adapter, lammps, tmp_path):
    """No record falls inside the stage (the record dump is opened but never written): the walls table
    holds the stage's start and end."""
    sc = moving_floor()
    short = sc.stages[0].model_copy(update={"duration": 50 * sc.dt, "record_every": 1000}).model_dump(mode="json")
    res, _ = run(adapter, lammps, sc.with_changes(stages=[short]), tmp_path)
    assert sorted(set(res.walls["step"])) == [0, 50]


@pytest.mark.lammps
def test_wall_damping_is_the_mapped_one_in_a_later_stage(adapter, lammps, tmp_path):
    """This LAMMPS re-applies Tsuji's polynomial to fix wall/gran's damping at every init: the
    deck inits once, so a contact in the third stage still rebounds at the scene's e."""
    base = moving_floor()
    e = 0.9501
    wait = {"name": "wait", "kind": "relax", "duration": 10 * base.dt}
    sc = base.with_changes(contact={"friction": 0.22, "damping": {"restitution": e}},
                           stages=[wait, {**wait, "name": "still"}, base.stages[0].model_dump(mode="json")])
    assert "damping tsuji" in adapter.translate(sc).files["in.lammps"]
    assert adapter.translate(sc).files["in.lammps"].count("\nrun 0 ") == 1
    res, _ = run(adapter, lammps, sc, tmp_path)
    v = res.particle(0)["vy"].iloc[-1]
    restitution = v / 0.2 - 1.0  # the bead leaves at u (1 + e) from a wall moving at u
    print(f"rebound off a wall moving in the third stage: e = {restitution:.6f} (scene {e})")
    assert abs(restitution / e - 1.0) < RESTITUTION_TOL


@pytest.mark.lammps
def test_smoke_packing_reaches_its_stress(smoke):
    sc, res, _, _ = smoke
    stage = sc.stages[-1]
    target = stage.walls["top"].servo.stress
    pk = res.packings[stage.name]
    assert abs(top_stress(pk) / target - 1.0) < STRESS_TOL
    assert pk.meta["engine"] == "lammps" and pk.meta["stage"] == stage.name and pk.meta["step"] == res.meta["steps"]
    last = res.walls[res.walls["stage"] == stage.name].iloc[-2:]  # the end record, bottom and top
    assert list(last["step"]) == [pk.meta["step"]] * 2


@pytest.mark.lammps
def test_until_ends_stages_at_a_check(smoke):
    """Stages stop at the first check (every check_every steps from their start) where all conditions hold."""
    sc, res, _, _ = smoke
    info = res.meta["stages"]
    assert [s["name"] for s in info] == [s.name for s in sc.stages]
    assert info[0]["start_step"] == 0 and all(a["end_step"] == b["start_step"] for a, b in pairwise(info))
    for st, s in zip(sc.stages, info):
        length = s["end_step"] - s["start_step"]
        if s["ended_by"] == "until":
            assert length % st.until.check_every == 0 and length <= sc.stage_steps(st)
        else:
            assert length == sc.stage_steps(st)
    assert any(s["ended_by"] == "until" and s["end_step"] - s["start_step"] < sc.stage_steps(st)
               for st, s in zip(sc.stages, info))
    for st, s in zip(sc.stages, info):  # where a stage stopped early, its conditions hold there
        if s["ended_by"] == "until":
            assert_until_holds(sc, st, res.packings[st.name])
    assert set(res.walls["stage"]) == {s.name for s in sc.stages}


def assert_until_holds(sc, stage, pk):
    u, stress = stage.until, {w["name"]: w["stress"] for w in pk.walls}
    if u.mean_speed is not None:
        m = np.array([sc.particle_mass(i) for i in range(len(pk.radius))])
        assert math.sqrt((m * (pk.velocity**2).sum(axis=1)).sum() / m.sum()) < u.mean_speed
    for name, ctl in stage.walls.items():
        if u.stress_error is not None and ctl.servo is not None:
            assert abs(stress[name] / ctl.servo.stress - 1.0) < u.stress_error
        if u.min_stress is not None and (ctl.servo is not None or ctl.motion is not None):
            assert stress[name] >= u.min_stress


@pytest.mark.lammps
def test_packing_reloads_with_identical_positions(adapter, smoke, tmp_path):
    sc, res, _, path = smoke
    pk = res.packings[sc.stages[-1].name]
    again = from_packing(path, [{"name": "hold", "kind": "relax", "duration": 100 * sc.dt}],
                         probes=[{"kind": "particles", "fields": ["position", "velocity", "angular_velocity"],
                                  "every": 100}])
    out, _ = run(adapter, require_engine("lammps"), again, tmp_path)
    first = out.particles[out.particles["step"] == 0].sort_values("id")
    assert np.array_equal(first[["x", "y", "z"]].to_numpy(), pk.position)
    assert np.array_equal(first[["vx", "vy", "vz"]].to_numpy(), pk.velocity)
    assert np.array_equal(first[["wx", "wy", "wz"]].to_numpy(), pk.angular_velocity)
    assert again.wall("top").point == tuple(next(w["point"] for w in pk.walls if w["name"] == "top"))


@pytest.mark.lammps
def test_servo_and_motion_follow_the_contract(adapter, smoke, tmp_path):
    """Servo: d(n+1) - d(n) = dt clamp(k (sigma - sigma_w(n)), v_max) with the force of step n;
    motion: d = v t + A sin(2 pi f t) from the stage start; the packing's wall point is where it went."""
    sc, path = smoke[0], packed(smoke)
    k, vmax, target = 2e-6, 0.1, 11e3
    stages = [{"name": "servo", "kind": "compress", "duration": 300 * sc.dt, "record_every": 1,
               "walls": {"top": {"servo": {"stress": target, "max_velocity": vmax, "gain": k}}}},
              {"name": "drive", "kind": "drive", "duration": 200 * sc.dt, "record_every": 1,
               "walls": {"top": {"motion": {"velocity": 0.01, "amplitude": 1e-7, "frequency": 1e4}}}}]
    again = from_packing(path, stages)
    res, _ = run(adapter, require_engine("lammps"), again, tmp_path)
    top = res.walls[res.walls["wall"] == "top"]
    servo, drive = top[top["stage"] == "servo"], top[top["stage"] == "drive"]
    d = servo["position"].to_numpy()
    sigma = servo["fy"].to_numpy() / again.cross_section(again.wall("top"))
    want = again.dt * np.clip(k * (target - sigma[:-1]), -vmax, vmax)
    assert len(d) == 301 and np.abs(want).max() < vmax * again.dt  # the servo was not clamped
    assert np.max(np.abs(np.diff(d) - want)) <= 1e-9 * np.abs(want).max() + 8 * np.spacing(np.abs(d).max())
    t = (drive["step"].to_numpy() - drive["step"].iloc[0]) * again.dt
    expect = d[-1] + 0.01 * t + 1e-7 * np.sin(2 * np.pi * 1e4 * t)
    assert np.max(np.abs(drive["position"].to_numpy() - expect)) <= 4 * np.spacing(expect.max())
    point = res.packings["drive"].walls[1]["point"]
    assert point[1] == pytest.approx(again.wall("top").point[1] - expect[-1], rel=0, abs=1e-17)


@pytest.mark.lammps
def test_shear_moves_the_wall_in_its_plane(adapter, smoke, tmp_path):
    """A tangential motion: the packing's wall point moves by v t, the particles drag the wall back.

    The tuned protocol stops at a mean bead speed of ~3e-3 m/s, not at rest: over the stage the beads
    move farther than the wall, so the wall force alone has no sign (it came out +1.4e-3 N). The wall's own share is the
    difference from the same stage with the wall at rest, from the same packing on the same engine.
    """
    sc, path = smoke[0], packed(smoke)
    n, v = 400, 1e-3
    shear = {"name": "shear", "kind": "shear", "duration": n * sc.dt, "record_every": 10}
    again = from_packing(path, [shear | {"walls": {"top": {"motion": {"tangential_velocity": [v, 0.0, 0.0]}}}}])
    still = from_packing(path, [shear | {"kind": "relax"}])
    res, _ = run(adapter, require_engine("lammps"), again, tmp_path / "shear")
    ref, _ = run(adapter, require_engine("lammps"), still, tmp_path / "still")
    top = next(w for w in res.packings["shear"].walls if w["name"] == "top")
    assert top["point"][0] == pytest.approx(v * n * again.dt, rel=1e-12)
    assert top["point"][1] == again.wall("top").point[1]

    def fx(r):
        return r.walls[(r.walls["wall"] == "top") & (r.walls["stage"] == "shear")]["fx"].to_numpy()

    drag = fx(res) - fx(ref)
    assert drag[0] == pytest.approx(0.0, abs=1e-3 * abs(drag[-1]))  # same state before the wall moves
    # the wall's start is a velocity step: the contacts' tangential springs load before the first layer
    # follows (the peak of the first records), the layer rings, then the drag grows as the strain does
    late = drag[len(drag) // 2:]
    assert drag.mean() < 0 and drag[-1] < 0 and np.polyfit(np.arange(len(late)), late, 1)[0] < 0, drag


@pytest.mark.lammps
@pytest.mark.liggghts
def test_hold_agrees_with_liggghts(adapter, smoke, tmp_path):
    """The same packing file held with fixed walls on LAMMPS and LIGGGHTS: the same wall stresses."""
    other = get_adapter("liggghts")
    if other.support("stages").level == "unsupported":
        pytest.skip(f"the LIGGGHTS adapter does not run stages yet ({other.support('stages').reason})")
    info = require_engine("liggghts")
    sc, path = smoke[0], packed(smoke)
    hold = from_packing(path, [{"name": "hold", "kind": "relax", "duration": 2000 * sc.dt}])
    ours, _ = run(adapter, require_engine("lammps"), hold, tmp_path / "lammps")
    theirs, _ = run(other, info, hold, tmp_path / "liggghts")
    a, b = ours.packings["hold"], theirs.packings["hold"]
    for wa, wb in zip(a.walls, b.walls):
        print(f"{wa['name']}: LAMMPS {wa['stress']:.8g} Pa, LIGGGHTS {wb['stress']:.8g} Pa")
        assert wa["name"] == wb["name"] and abs(wa["stress"] / wb["stress"] - 1.0) < ENGINES_STRESS_TOL
