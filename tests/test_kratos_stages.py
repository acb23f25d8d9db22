"""Kratos staged protocols, periodic boundaries and layers probes: the settings (no engine), the servo law
and the wall motions step by step, stage ends, packings, and the same runs on LIGGGHTS."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import require_engine
from engine_helpers import from_packing, run
from demxval.adapters import get_adapter, staged
from demxval.adapters.kratos import inputs, mapping
from demxval.reports.tolerances import CROSS_ENGINE, CROSS_ENGINE_TANGENTIAL, WALL_STRESS
from demxval.scenarios import load_scenario, scenario_from_dict
from demxval.scenarios.layers import resolve
from demxval.scenarios.packing import read_packing, write_packing

#: a servo step recomputed from the recorded force: the same doubles through the same formula, apart from
#: the wall position's rounding (a few ulps of ~1e-3 m, 1e-18 m, against steps of ~1e-8 m)
ROUND_OFF = 1e-9
#: wall positions are the formula evaluated in another order (or sums of ~1e-8 m steps) on ~1e-3 m
#: coordinates: a few ulps (2e-19 m each)
POSITION_ULPS = 1e-17
#: a layer mean from the engine's cell sums against the mean of the dumped positions of its members: both
#: sums of the same doubles in other orders, relative to the coordinates (~1e-3 m)
LAYER_ROUND_OFF = 1e-14
#: two engines running the same equations the same way (the pair scenes agree to 1e-12): the wall forces of
#: a protocol, relative to the stage's largest force (measured 8e-9 over 6700 steps)
SAME_EQUATIONS = CROSS_ENGINE.rel
#: the wall's tangential force under shear from two engines: their tangential springs differ (Kratos rescales a
#: sticking contact's force as its overlap falls; capabilities' hertz_mindlin), so the tangential tolerance
SAME_SPRING_LAW = CROSS_ENGINE_TANGENTIAL.rel
#: the servo stress at the end of a stage against its target, and two engines' servos on one packing
STRESS_TOL = WALL_STRESS.rel

TARGET = 1e4  # Pa
FREE = {"stress": TARGET, "max_velocity": 0.5}
CLAMPED = {"stress": 3 * TARGET, "max_velocity": 1e-3, "gain": 1e-5}  # k * 2 TARGET = 0.2 m/s >> vmax
ENVELOPE = {"rise": 2e-5, "decay": 3e-5, "final": 0.1}  # over the drive stage's 1e-4 s
DRIVE = {"velocity": 1e-3, "amplitude": 1e-8, "frequency": 2e4, "envelope": ENVELOPE}
CHIRP = {"start": 1e4, "stop": 5e4, "velocity_amplitude": 2e-4}
SHEAR = 0.01  # m/s, the top wall in its plane


def small_scene() -> dict:
    """Eight beads in two layers on the bottom wall, a top wall above them, gravity: approach, two servos,
    a sinusoid and a chirp; a layers probe along y and a particle probe at the same steps."""
    beads = [{"position": [5e-4 + 1e-3 * (i % 2), 3e-4 + 6e-4 * (i // 4), 5e-4 + 1e-3 * ((i // 2) % 2)],
              "radius": 3e-4, "material": "glass"} for i in range(8)]
    return {
        "meta": {"name": "kratos-stages", "description": "every wall control"},
        "domain": {"lo": [0.0, -1e-3, 0.0], "hi": [2e-3, 4e-3, 2e-3]},
        "materials": [{"name": "glass", "youngs_modulus": 6.5e10, "poisson_ratio": 0.25, "density": 2500.0}],
        "particles": beads,
        "walls": [{"name": "bottom", "point": [0.0, 0.0, 0.0], "normal": [0, 1, 0], "material": "glass"},
                  {"name": "top", "point": [0.0, 1.25e-3, 0.0], "normal": [0, -1, 0], "material": "glass"}],
        "contact": {"friction": 0.22, "damping": {"restitution": 0.5, "tensile": "clamped"}},
        "gravity": {"acceleration": [0.0, -9.81, 0.0]},
        "drag": {"coefficient": 1e-7},
        "timestep": {"value": 1e-7, "impact_velocity": 0.1},
        "stages": [
            {"name": "approach", "kind": "settle", "duration": 2e-4, "record_every": 1,
             "walls": {"top": {"motion": {"velocity": 1.0}}}, "until": {"min_stress": 1e3, "check_every": 10}},
            {"name": "free", "kind": "compress", "duration": 5e-4, "record_every": 1,
             "walls": {"top": {"servo": FREE}}},
            {"name": "clamped", "kind": "compress", "duration": 2e-5, "record_every": 1,
             "walls": {"top": {"servo": CLAMPED}}},
            {"name": "drive", "kind": "drive", "duration": 1e-4, "record_every": 1,
             "walls": {"bottom": {"motion": DRIVE}}},
            {"name": "chirp", "kind": "drive", "duration": 1e-4, "record_every": 1, "drag": 1e-6,
             "walls": {"bottom": {"motion": {"chirp": CHIRP}}}},
            {"name": "shear", "kind": "shear", "duration": 5e-5, "record_every": 1,
             "walls": {"top": {"motion": {"tangential_velocity": [SHEAR, 0.0, 0.0]}}}},
        ],
        "probes": [{"kind": "particles", "fields": ["position", "velocity"], "every": 50},
                   {"kind": "layers", "axis": "y", "every": 50,
                    "layers": [{"center_fraction": 0.25, "half_width_fraction": 0.25},
                               {"center_fraction": 0.75, "half_width_fraction": 0.25}]}],
    }


def stress(sc, rows) -> np.ndarray:
    """Normal stress on the wall of these wall-table rows."""
    w = sc.wall(rows["wall"].iloc[0])
    return -w.sign * rows["f" + "xyz"[w.axis]].to_numpy() / sc.cross_section(w)


def rows_of(res, wall: str, stage: str):
    return res.walls[(res.walls["wall"] == wall) & (res.walls["stage"] == stage)]


# ----------------------------------------------------------------------------- settings (no engine)
def test_protocol_settings_carry_the_contract():
    sc = scenario_from_dict(small_scene(), "test")
    s = inputs.settings(sc)
    assert s["stages"] == staged.stages_settings(sc)  # the shared contract, not a Kratos copy of it
    assert [w["axis"] for w in s["wall_specs"]] == [1, 1] and [w["sign"] for w in s["wall_specs"]] == [1.0, -1.0]
    assert s["wall_specs"][1]["area"] == sc.cross_section(sc.wall("top"))
    assert s["velocities"] == [list(p.velocity) for p in sc.particles]  # the driver shifts from F(0) itself
    assert s["drag"] == 1e-7 and [st["drag"] for st in s["stages"]] == [1e-7] * 4 + [1e-6, 1e-7]
    assert set(s["output"].values()) >= {inputs.OUTPUTS["walls"], inputs.OUTPUTS["stages"], "layers1.csv"}
    assert "walls" not in s["record"]  # a protocol records its walls itself
    assert len(s["layers"]["cells"]) == 2 and s["layers"]["axis"] == 1


def test_periodic_box_reaches_beyond_the_walls_on_the_other_axes():
    lo, hi = mapping.kratos_periodic_box((0.0, -1e-3, 0.0), (2.5e-3, 25e-3, 2.5e-3), (True, False, True))
    assert lo[0] == lo[2] == 0.0 and hi[0] == hi[2] == 2.5e-3  # the domain on its periodic axes
    assert lo[1] == pytest.approx(-27e-3, rel=1e-15) and hi[1] == pytest.approx(51e-3, rel=1e-15)
    params = inputs.project_parameters(load_scenario("oedo-smoke-10kpa"))
    assert params["PeriodicDomainOption"] and params["BoundingBoxOption"]
    assert params["BoundingBoxEnlargementFactor"] == 1.0 and params["BoundingBoxMaxX"] == 2.5e-3
    assert not inputs.project_parameters(load_scenario("pair-elastic"))["PeriodicDomainOption"]


# ----------------------------------------------------------------------------- the protocol on Kratos
@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The small protocol run once on Kratos: (scene, results)."""
    info = require_engine("kratos")
    sc = scenario_from_dict(small_scene(), "test")
    res, _ = run(get_adapter("kratos"), info, sc, tmp_path_factory.mktemp("kratos-stages"))
    return sc, res


@pytest.mark.kratos
def test_servo_law_step_by_step(small):
    """x_w(n+1) - x_w(n) = dt clamp(k (stress - sigma(n)), +-vmax), sigma(n) from the face force of step n."""
    sc, res = small
    for name, servo in (("free", FREE), ("clamped", CLAMPED)):
        rows = rows_of(res, "top", name)
        k = servo.get("gain", servo["max_velocity"] / servo["stress"])
        v = np.clip(k * (servo["stress"] - stress(sc, rows)), -servo["max_velocity"], servo["max_velocity"])
        steps = np.diff(rows["position"].to_numpy())
        assert np.allclose(steps, v[:-1] * sc.dt, rtol=ROUND_OFF, atol=POSITION_ULPS), name
        raw = np.abs(k * (servo["stress"] - stress(sc, rows)))
        assert np.any(raw > servo["max_velocity"]) and np.any(raw < servo["max_velocity"]), name  # both branches


def envelope(t, e=ENVELOPE, duration=1e-4):
    """The envelope of scenarios.model.Envelope: a linear rise, a geometric decay to final over the last decay."""
    t0 = duration - e["decay"]
    return np.minimum(t / e["rise"], 1.0) * np.where(t > t0, e["final"] ** ((t - t0) / e["decay"]), 1.0)


def chirp_offset(t, c=CHIRP, duration=1e-4):
    """The chirp of scenarios.model.Chirp, d = V0 / (2 pi f(t)) sin(2 pi (f0 t + (f1 - f0) t^2 / 2T))."""
    f = c["start"] + (c["stop"] - c["start"]) * t / duration
    return c["velocity_amplitude"] / (2 * np.pi * f) * np.sin(
        2 * np.pi * (c["start"] * t + (c["stop"] - c["start"]) * t ** 2 / (2 * duration)))


@pytest.mark.kratos
def test_walls_follow_their_motion_to_round_off(small):
    """v t (approach), v t + A e(t) sin(2 pi f t) (drive, an envelope) and the chirp, t from the stage's first step."""
    sc, res = small
    laws = (("top", "approach", lambda t: 1.0 * t),
            ("bottom", "drive", lambda t: DRIVE["velocity"] * t + DRIVE["amplitude"] * envelope(t) *
             np.sin(2 * np.pi * DRIVE["frequency"] * t)),
            ("bottom", "chirp", chirp_offset))
    for wall, stage, law in laws:
        rows = rows_of(res, wall, stage)
        t = (rows["step"].to_numpy() - rows["step"].iloc[0]) * sc.dt
        d = rows["position"].to_numpy() - rows["position"].iloc[0]
        assert np.abs(d).max() > 1e3 * POSITION_ULPS, stage  # it moved
        assert np.allclose(d, law(t), rtol=0, atol=POSITION_ULPS), stage
    held = rows_of(res, "top", "drive")["position"].to_numpy()
    assert np.all(held == held[0])  # a wall a stage does not control stays where it is


@pytest.mark.kratos
def test_row_zero_holds_the_scene_start(small):
    """The beads start at rest, touching under gravity: the protocol's leapfrog starts half a kick of the
    total F(0) back, and row 0's full-step velocity is v(0) = 0 again (to the round-off of that half kick)."""
    sc, res = small
    first = res.particles[res.particles["step"] == 0]
    kick = 0.5 * sc.dt * 9.81  # the half kick's size (gravity; contacts add to it)
    assert np.abs(first[["vx", "vy", "vz"]].to_numpy()).max() <= 1e-12 * kick
    assert np.array_equal(first.sort_values("id")[["x", "y", "z"]].to_numpy(), sc.positions())


@pytest.mark.kratos
def test_stages_end_where_the_contract_says(small):
    sc, res = small
    done = res.meta["stages"]
    assert [st["ended_by"] for st in done] == ["until"] + ["duration"] * 5
    approach = rows_of(res, "top", "approach")
    sigma, local = stress(sc, approach), approach["step"].to_numpy()
    at_check = (local > 0) & (local % 10 == 0)
    assert sigma[-1] >= 1e3 and np.all(sigma[at_check][:-1] < 1e3)
    assert res.meta["n_steps"] == done[-1]["end_step"]


@pytest.mark.kratos
def test_stage_end_states_are_packings_that_reload(small, tmp_path):
    """Each stage's end: a packing with the last record's wall stress and position, written and read back;
    where the particle probe samples the end step, its positions."""
    sc, res = small
    assert list(res.packings) == [st.name for st in sc.stages]
    for st in res.meta["stages"]:
        pk = res.packings[st["name"]]
        assert pk.meta["engine"] == "kratos" and pk.meta["step"] == st["end_step"]
        for w in sc.walls:
            rows = rows_of(res, w.name, st["name"])
            got = next(x for x in pk.walls if x["name"] == w.name)
            assert rows["step"].iloc[-1] == st["end_step"] and got["stress"] == stress(sc, rows)[-1]
            assert (got["point"][w.axis] - w.offset) * w.sign == pytest.approx(rows["position"].iloc[-1], abs=POSITION_ULPS)
        back = read_packing(write_packing(tmp_path / f"{st['name']}.json", pk))
        assert np.array_equal(back.position, pk.position) and np.array_equal(back.velocity, pk.velocity)
        at = res.particles[res.particles["step"] == st["end_step"]]
        if len(at):
            assert np.array_equal(at.sort_values("id")[["x", "y", "z"]].to_numpy(), pk.position)
            assert np.allclose(at.sort_values("id")[["vx", "vy", "vz"]].to_numpy(), pk.velocity, rtol=1e-12, atol=0)


@pytest.mark.kratos
def test_layers_probe_is_the_mean_of_the_dumped_positions(small):
    """The driver's layer means, every 50 steps, against the means of the particle probe's positions of
    the harness's members at the same steps."""
    sc, res = small
    (series,) = res.layers
    probe = next(p for p in sc.probes if p.kind == "layers")
    _, members = resolve(sc, probe)
    assert np.array_equal(series.step, np.arange(0, res.meta["n_steps"] + 1, 50))
    for j, m in enumerate(members):
        ys = np.array([res.particles[res.particles["step"] == s].sort_values("id")["y"].to_numpy()[m].mean()
                       for s in series.step])
        assert np.allclose(series.position[:, j], ys, rtol=LAYER_ROUND_OFF, atol=0), j
    assert np.ptp(series.position[:, 1]) > 1e-7  # the top layer moved (0.7 um under the servo): not only step 0 compared


@pytest.mark.kratos
@pytest.mark.liggghts
def test_protocol_agrees_with_liggghts(small, tmp_path):
    """The same protocol on LIGGGHTS: the same stage ends, wall forces and end states (the same equations
    stepped the same way, servo and motions from the same contract)."""
    sc, res = small
    theirs, _ = run(get_adapter("liggghts"), require_engine("liggghts"), sc, tmp_path)
    assert [st["end_step"] for st in theirs.meta["stages"]] == [st["end_step"] for st in res.meta["stages"]]
    for st in sc.stages:
        for w in sc.walls:
            a, b = rows_of(res, w.name, st.name), rows_of(theirs, w.name, st.name)
            assert np.array_equal(a["step"].to_numpy(), b["step"].to_numpy())
            scale = np.abs(b["fy"].to_numpy()).max()
            assert np.abs(a["fy"].to_numpy() - b["fy"].to_numpy()).max() <= SAME_EQUATIONS * scale, (st.name, w.name)
            assert np.allclose(a["position"], b["position"], rtol=0, atol=SAME_EQUATIONS * 3e-4)  # of a bead radius
        gap = np.abs(res.packings[st.name].position - theirs.packings[st.name].position).max()
        assert gap <= SAME_EQUATIONS * 3e-4, st.name  # of a bead radius
    before = res.meta["stages"][-1]["start_step"]  # the shear's beads move by the tangential spring (below)
    va, vb = (r.particles[r.particles["step"] <= before].sort_values(["step", "id"])[["vx", "vy", "vz"]].to_numpy()
              for r in (res, theirs))
    assert np.abs(va - vb).max() <= SAME_EQUATIONS * np.abs(vb).max()  # full-step velocities, row 0 included
    a, b = (rows_of(r, "top", "shear")["fx"].to_numpy() for r in (res, theirs))
    assert np.abs(b).max() > 0.02 * np.abs(rows_of(theirs, "top", "shear")["fy"]).max()  # the wall drags the beads
    assert np.abs(a - b).max() <= SAME_SPRING_LAW * np.abs(b).max()
    point = res.packings["shear"].walls[1]["point"]
    assert point[0] == pytest.approx(SHEAR * 5e-5, rel=1e-12) and point[2] == 0.0


# ----------------------------------------------------------------------------- a servo on a packing
@pytest.fixture(scope="module")
def smoke_packing(tmp_path_factory):
    """oedo-smoke-10kpa packed by LIGGGHTS (the fastest engine: ~20 s), as a packing file."""
    info = require_engine("liggghts")
    sc = load_scenario("oedo-smoke-10kpa")
    work = tmp_path_factory.mktemp("smoke")
    res, _ = run(get_adapter("liggghts"), info, sc, work / "run")
    return write_packing(work / "smoke.packing.json", res.packings[sc.stages[-1].name])


@pytest.mark.kratos
@pytest.mark.liggghts
def test_servo_on_a_packing_reaches_its_stress_as_liggghts(kratos, smoke_packing, tmp_path):
    """The periodic smoke packing servoed from 10 to 11 kPa for 3000 steps on Kratos and LIGGGHTS (the same
    law): the top wall's stress over the last fifth of the stage is the target's on both, and the two agree."""
    target = 11e3
    sc = load_scenario("oedo-smoke-10kpa")
    stages = [{"name": "servo", "kind": "compress", "duration": 3000 * sc.dt, "record_every": 10,
               "walls": {"top": {"servo": {"stress": target, "max_velocity": 0.2}}}}]
    again = from_packing(smoke_packing, stages)
    ours, _ = run(get_adapter("kratos"), kratos, again, tmp_path / "kratos")
    theirs, _ = run(get_adapter("liggghts"), require_engine("liggghts"), again, tmp_path / "liggghts")
    means = {}
    for name, res in (("kratos", ours), ("liggghts", theirs)):
        s = stress(again, rows_of(res, "top", "servo"))
        means[name] = s[-len(s) // 5:].mean()
        assert abs(means[name] / target - 1.0) < STRESS_TOL, name
    print(f"\ntop wall over the last fifth: Kratos {means['kratos']:.6g} Pa, LIGGGHTS {means['liggghts']:.6g} Pa")
    assert abs(means["kratos"] / means["liggghts"] - 1.0) < STRESS_TOL


# ----------------------------------------------------------------------------- periodic boundaries
L = 2e-3


def periodic_scene(shift: float = 0.0) -> dict:
    """Periodic in x and z: a pair side by side along y that moves through the x = L face in contact (its
    beads cross it at steps ~15 and ~45 of its ~50-step contact), shifted by ``shift`` along x, and a
    head-on pair that meets across the x faces."""
    beads = [{"position": [L - 1e-6 + shift, -1.4001e-3, 0.0], "velocity": [1.0, 0.1, 0.0]},
             {"position": [L - 3e-6 + shift, -0.5999e-3, 0.0], "velocity": [1.0, -0.1, 0.0]},
             {"position": [L - 4.001e-4, 1.0e-3, 0.0], "velocity": [0.1, 0.0, 0.0]},
             {"position": [-L + 4.001e-4, 1.0e-3, 0.0], "velocity": [-0.1, 0.0, 0.0]}]
    return {
        "meta": {"name": "kratos-periodic", "description": "contacts across and through a periodic face"},
        "domain": {"lo": [-L, -L, -L], "hi": [L, L, L], "periodic": [True, False, True]},
        "materials": [{"name": "glass", "youngs_modulus": 6.5e10, "poisson_ratio": 0.25, "density": 2500.0}],
        "particles": [dict(b, radius=4e-4, material="glass") for b in beads],
        "contact": {"friction": 0.22, "damping": {"restitution": 0.9, "tensile": "clamped"}},
        "timestep": {"fraction": 0.02, "of": "hertz"},
        "run": {"duration": 8e-6},
        "probes": [{"kind": "particles", "fields": ["position", "velocity", "force"], "every": 1}],
    }


def forces(res, i):
    return res.particles[res.particles["id"] == i][["fx", "fy", "fz"]].to_numpy()


@pytest.mark.kratos
def test_a_pair_crossing_a_periodic_face_keeps_its_contact(kratos, tmp_path):
    """The same contact run through the x face and 0.1 mm inside it: the same forces (to round-off), so the
    contact and its tangential history survive both beads' wrap."""
    adapter = get_adapter("kratos")
    through, _ = run(adapter, kratos, scenario_from_dict(periodic_scene(), "test"), tmp_path / "through")
    inside, _ = run(adapter, kratos, scenario_from_dict(periodic_scene(-1e-4), "test"), tmp_path / "inside")
    for i in (0, 1):
        x = through.particles[through.particles["id"] == i]["x"].to_numpy()
        assert x[0] > 0 and x[-1] < 0  # wrapped to the other side
        f = forces(through, i)
        assert np.abs(f[:, 0]).max() > 1e-3 * np.abs(f).max()  # a tangential force rides on the contact
        assert np.abs(f - forces(inside, i)).max() <= 1e-12 * np.abs(f).max()


@pytest.mark.kratos
@pytest.mark.liggghts
def test_a_contact_across_the_periodic_face_is_liggghts(kratos, tmp_path):
    """The head-on pair meeting across the x faces: LIGGGHTS' forces and positions (normal contact: the same
    equations; the side-by-side pair's tangential force is Kratos' own, see capabilities' hertz_mindlin)."""
    sc = scenario_from_dict(periodic_scene(), "test")
    ours, _ = run(get_adapter("kratos"), kratos, sc, tmp_path / "kratos")
    theirs, _ = run(get_adapter("liggghts"), require_engine("liggghts"), sc, tmp_path / "liggghts")
    for i in (2, 3):
        f, g = forces(ours, i), forces(theirs, i)
        assert np.abs(g).max() > 0.05 and np.abs(f - g).max() <= SAME_EQUATIONS * np.abs(g).max()
        a, b = (r.particles[r.particles["id"] == i][["x", "y", "z"]].to_numpy() for r in (ours, theirs))
        assert np.abs(a - b).max() <= SAME_EQUATIONS * 4e-4


@pytest.mark.kratos
def test_layers_probe_without_stages(kratos, tmp_path):
    """The small scene's beads settling for 500 steps without a protocol: the same layer means (the driver's
    stage-less loop keeps the sampled positions as the protocol's does)."""
    data = small_scene()
    data.pop("stages")
    data["run"] = {"duration": 500 * 1e-7}
    sc = scenario_from_dict(data, "test")
    res, _ = run(get_adapter("kratos"), kratos, sc, tmp_path)
    (series,) = res.layers
    _, members = resolve(sc, next(p for p in sc.probes if p.kind == "layers"))
    assert np.array_equal(series.step, np.arange(0, sc.n_steps + 1, 50))
    for j, m in enumerate(members):
        ys = [res.particles[res.particles["step"] == s].sort_values("id")["y"].to_numpy()[m].mean() for s in series.step]
        assert np.allclose(series.position[:, j], ys, rtol=LAYER_ROUND_OFF, atol=0), j
    assert np.ptp(series.position[:, 1]) > 0  # the beads moved under gravity
