"""LAMMPS adapter: golden decks, only-what-a-scene-needs, real-engine Hertz impacts, LIGGGHTS agreement."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import GOLDEN_SCENES
from engine_helpers import (check_bad_binary, check_engine_error, check_hertz_convergence, check_missing_binary,
                            check_truncated_output, run)

from demxval.adapters import get_adapter
from demxval.adapters.lammps import mapping as lammps_mapping
from demxval.adapters import lammps_family as lf
from demxval.adapters.base import ReadError, UnsupportedFeatures
from demxval.adapters.mpi import mpi_env
from demxval.adapters.lammps.adapter import missing_styles
from demxval.metrics.contact import compare, hertz_contact, histories, measure_contact, reference_for
from demxval.scenarios import load_scenario, physics
from demxval.reports.tolerances import CROSS_ENGINE, HERTZ_PEAKS, RESTITUTION

GOLDEN = Path(__file__).parent / "golden" / "lammps"
REGEN = os.environ.get("DEMXVAL_REGEN_GOLDEN") == "1"

# Tolerances, each stated once.
#: closed-form Hertz against the engine at dt = T_c/50 (measured 2.8e-4 pair, 3.0e-4 plane on F_max)
HERTZ_TOL = HERTZ_PEAKS.rel
#: the engine's force against Hertz at the engine's own overlap: the same formula, apart only by
#: round-off (overlap from 17-digit positions; measured 2e-16 of F_max).
ROUNDOFF_TOL = 1e-9
#: LAMMPS against LIGGGHTS, head-on, same dt (damping mapped exactly; measured <= 5e-16 of the peaks)
ENGINES_TOL = CROSS_ENGINE.rel
#: LAMMPS against LIGGGHTS, oblique sticking contact: LAMMPS takes a spin's surface velocity at R,
#: LIGGGHTS at R - delta/2, an O(delta_max / R) = 5.8e-4 difference (measured 3.8e-4 pair, 8e-4 plane).
TANGENTIAL_TOL = 2e-3
#: the mapped restitution against the scene's e (measured 1.2e-4 at T_c/50)
RESTITUTION_TOL = RESTITUTION.rel


@pytest.fixture(scope="module")
def adapter():
    return get_adapter("lammps")


def full_scene():
    """plane-elastic with every optional part LAMMPS has: a second (smaller) bead, spin, clamped
    damping, gravity, drag, periodic x and z, every particle field and the wall force probed."""
    base = load_scenario("plane-elastic")
    parts = base.model_dump(mode="json")["particles"]
    parts[0].update(velocity=[0.01, -0.2, 0.0], angular_velocity=[0.0, 0.0, 50.0])
    parts.append(dict(position=[1e-3, 3.1e-4, 0.0], radius=3e-4, velocity=[0.0, -0.1, 0.0], material="glass"))
    return base.with_changes(
        contact={"friction": 0.22, "damping": {"restitution": 0.9, "tensile": "clamped"}},
        gravity={"acceleration": [0.0, -9.81, 0.0]},
        drag={"coefficient": 1e-7},
        domain={"lo": [-2e-3, -1e-3, -2e-3], "hi": [2e-3, 3e-3, 2e-3], "periodic": [True, False, True]},
        particles=parts,
        probes=[{"kind": "particles", "fields": list(lf.DUMP_ATTRIBUTES), "every": 1},
                {"kind": "walls", "fields": ["force"], "every": 2}],
    )


STEEL = {"name": "steel", "youngs_modulus": 2e11, "poisson_ratio": 0.3, "density": 7800.0}


def steel_scenes():
    """A glass bead on a steel floor under an untouched glass roof, and a glass-steel pair."""
    plane = load_scenario("plane-elastic")
    floor = {"name": "floor", "point": [0.0, 0.0, 0.0], "normal": [0, 1, 0], "material": "steel"}
    roof = {"name": "roof", "point": [0.0, 2e-3, 0.0], "normal": [0, -1, 0], "material": "glass"}
    on_steel = plane.with_changes(materials=[plane.materials[0], STEEL], walls=[floor, roof],
                                  probes=[*plane.probes, {"kind": "walls", "fields": ["force"]}])
    pair = load_scenario("pair-elastic")
    parts = pair.model_dump(mode="json")["particles"]
    parts[1]["material"] = "steel"
    return on_steel, pair.with_changes(materials=[pair.materials[0], STEEL], particles=parts)


def deck(adapter, sc, variant=None) -> str:
    return adapter.translate(sc, variant).files["in.lammps"]


def line(text: str, start: str) -> str:
    return next(ln for ln in text.splitlines() if ln.startswith(start))


# ----------------------------------------------------------------------------- (a) golden files
@pytest.mark.parametrize("name", GOLDEN_SCENES)
def test_golden_deck(adapter, name):
    job = adapter.translate(load_scenario(name))
    assert set(job.files) == {"in.lammps", lf.DATA_FILE}
    for fname, text in job.files.items():
        golden = GOLDEN / f"{name}.{fname}"
        if REGEN:
            golden.parent.mkdir(parents=True, exist_ok=True)
            golden.write_text(text)
        assert golden.exists(), f"{golden} missing: regenerate with DEMXVAL_REGEN_GOLDEN=1 pytest {__file__}"
        assert text == golden.read_text(), f"{fname} of {name} differs from {golden} (DEMXVAL_REGEN_GOLDEN=1 to accept)"


def test_job_shape(adapter):
    job = adapter.translate(load_scenario("pair-elastic"))
    assert job.argv[0] == "{engine}" and "-in" in job.argv and "in.lammps" in job.argv
    assert job.outputs == ("probe0.dump",) and job.env == mpi_env()  # adapters/mpi.py: no listener


# ----------------------------------------------------------------------------- (b) what is emitted
OPTIONAL = ("fix gravity", "viscous", "wall/gran", "damping", "limit_damping", "rolling", "contacts", "group")


def test_minimal_deck_has_no_optional_commands(adapter):
    text = deck(adapter, load_scenario("pair-elastic"))
    for word in OPTIONAL:
        assert word not in text, word
    assert "boundary f f f" in text and "comm_modify vel yes" in text
    assert line(text, "pair_coeff") == "pair_coeff 1 1 hertz/material 65000000000.0 0.0 0.25 tangential mindlin NULL 0.0 0.22"
    assert 'format line "%d %.17g' in text


def test_full_deck_has_each_part(adapter):
    sc = full_scene()
    assert set(adapter.check(sc)) == {"damping.tensile_clamped"}  # approximated: damped sliding
    text = deck(adapter, sc)
    for word in ("fix gravity", "viscous", "wall/gran", "damping tsuji", "limit_damping", "contacts"):
        assert word in text, word
    wall = line(text, "fix wall0")
    assert wall.startswith("fix wall0 all wall/gran granular hertz 46222222222.22221 ")
    assert wall.endswith(" 0.22 limit_damping yplane 0.0 NULL contacts")
    assert line(text, "pair_coeff").endswith(" 0.22 limit_damping")
    assert "boundary p f p" in text and "fix drag all viscous 1e-07" in text
    assert "fix gravity all gravity 9.81 vector 0.0 -1.0 0.0" in text
    assert "dump probe1 all custom 2 probe1.dump id f_wall0[2] f_wall0[3] f_wall0[4]" in text


def test_rolling_is_refused_before_writing(adapter):
    sc = load_scenario("pair-elastic").with_changes(contact={"friction": 0.22, "rolling": {"coefficient": 0.01}})
    assert adapter.support("rolling.constant_directional_torque").level == "unsupported"
    assert "spring-dashpot-slider" in adapter.support("rolling.constant_directional_torque").reason
    with pytest.raises(UnsupportedFeatures, match="rolling.constant_directional_torque"):
        adapter.translate(sc)
    # write_inputs is the build after the check (translate's, or the harness's once per run): translate
    # is where a scene is refused (tests/test_parse_once.py counts one check per run)


def test_no_scenario_strings_in_deck(adapter):
    sc = full_scene()
    for text in adapter.translate(sc).files.values():
        for s in filter(None, (sc.meta.name, sc.meta.description, "glass", "floor")):
            assert s not in text


def test_damping_words(adapter):
    sc = load_scenario("pair-damped")
    d = lammps_mapping.lammps_tsuji_restitution(0.9501)
    x = lammps_mapping.lammps_tangential_damping_factor(physics.effective_youngs_modulus(65e9, 0.25, 65e9, 0.25),
                                                 physics.effective_shear_modulus(65e9, 0.25, 65e9, 0.25))
    expect = f"pair_coeff 1 1 hertz/material 65000000000.0 {d!r} 0.25 damping tsuji tangential mindlin NULL {x!r} 0.22"
    assert line(deck(adapter, sc), "pair_coeff") == expect  # tensile allowed: no limit_damping
    native = line(deck(adapter, sc, "native_damping"), "pair_coeff")
    assert native == expect.replace(repr(d), "0.9501")
    with pytest.raises(ValueError, match="no variant"):
        adapter.translate(sc, "nonsense")


def test_undamped_restitution_one_is_no_damping(adapter):
    sc = load_scenario("pair-damped").with_changes(contact={"friction": 0.22, "damping": {"restitution": 1.0}})
    assert line(deck(adapter, sc), "pair_coeff") == line(deck(adapter, load_scenario("pair-elastic")), "pair_coeff")


def test_restitution_out_of_tsuji_reach_is_unsupported(adapter):
    sc = load_scenario("pair-damped").with_changes(contact={"friction": 0.22, "damping": {"restitution": 0.05}})
    with pytest.raises(UnsupportedFeatures, match="tsuji"):
        adapter.translate(sc)


def test_mixed_materials_are_explicit(adapter):
    on_steel, pair = steel_scenes()
    y = physics.effective_youngs_modulus(65e9, 0.25, 2e11, 0.3)
    g = physics.effective_shear_modulus(65e9, 0.25, 2e11, 0.3)
    text = deck(adapter, pair)
    assert line(text, "pair_coeff 1 2") == (f"pair_coeff 1 2 hertz {4 / 3 * y!r} 0.0 tangential mindlin "
                                            f"{8 * g!r} 0.0 0.22")
    assert line(text, "pair_coeff 2 2").startswith("pair_coeff 2 2 hertz/material 200000000000.0 0.0 0.3 ")
    assert "group" not in text  # no walls: no groups
    walls = deck(adapter, on_steel)
    assert f"fix wall0 all wall/gran granular hertz {4 / 3 * y!r} 0.0 " in walls  # one particle type: all
    assert " yplane NULL 0.002 contacts" in line(walls, "fix wall1")


def test_walls_per_particle_type():
    """Two particle materials: one fix per wall and type, each on its type's group."""
    on_steel, _ = steel_scenes()
    parts = on_steel.model_dump(mode="json")["particles"]
    parts.append(dict(position=[1e-3, 5e-4, 0.0], radius=3e-4, material="steel"))
    sc = on_steel.with_changes(particles=parts)
    text = deck(get_adapter("lammps"), sc)
    assert "group type1 type 1\ngroup type2 type 2\n" in text
    assert line(text, "fix wall0_1").startswith("fix wall0_1 type1 wall/gran granular hertz ")
    assert line(text, "fix wall0_2").startswith("fix wall0_2 type2 wall/gran granular hertz ")
    assert "f_wall1_2[4]" in line(text, "dump probe1")


def test_tsuji_mapping():
    for e in (0.2, 0.5, 0.9, 0.9501, 0.99, 0.9999):
        d = lammps_mapping.lammps_tsuji_restitution(e)
        alpha = lammps_mapping.lammps_tsuji_alpha(d)
        assert abs(alpha / (math.sqrt(5.0) * physics.beta_from_restitution(e)) - 1.0) < 1e-10
    assert abs(lammps_mapping.lammps_tsuji_restitution(0.9501) - 0.929335) < 1e-6
    assert 1.0 < lammps_mapping.lammps_tsuji_restitution(0.9999) < 1.00066  # LAMMPS takes d > 1 as is
    assert lammps_mapping.lammps_tsuji_alpha(1.0) == pytest.approx(3e-4, abs=1e-12)  # d = 1 still damps
    for bad in (1.0, 0.05, 1.5, 0.0):
        with pytest.raises(ValueError):
            lammps_mapping.lammps_tsuji_restitution(bad)


def test_tangential_damping_factor():
    y = physics.effective_youngs_modulus(65e9, 0.25, 65e9, 0.25)
    g = physics.effective_shear_modulus(65e9, 0.25, 65e9, 0.25)
    x = lammps_mapping.lammps_tangential_damping_factor(y, g)
    assert x == pytest.approx(2.0 * math.sqrt(0.75 / 3.5), rel=1e-15) and round(x, 5) == 0.92582
    assert x == pytest.approx(math.sqrt(8 * g / (2 * y)), rel=1e-15)  # sqrt(S_t / S_n)


def test_missing_styles_names_what_lacks():
    ok = "* Pair styles:\n\ngranular   lj/cut\n\n* Fix styles\n\nwall/gran nve/sphere viscous gravity\n\n* Compute styles:\n"
    assert missing_styles(ok) == []
    no_gran = ok.replace("granular", "lj/class2").replace("wall/gran ", "")
    assert missing_styles(no_gran) == ["pair style granular", "fix style wall/gran"]


def test_missing_output_is_a_read_error(adapter, tmp_path):
    with pytest.raises(ReadError, match="wrote no probe0.dump"):
        adapter.read_results(load_scenario("pair-elastic"), tmp_path)


# ----------------------------------------------------------------------------- (c) real engine
def hertz_errors(sc, res) -> dict[str, float]:
    """Relative errors of F_max, delta_max (parabola peaks) and duration against closed-form Hertz."""
    names = {"max_normal_force": "F_max", "max_overlap": "delta_max", "contact_duration": "t_c"}
    return {names[c.name]: c.relative_error for c in compare(measure_contact(sc, res), reference_for(sc))
            if c.name in names}


def check_force_law(sc, res):
    """The engine's force at each step is 4/3 Y* sqrt(R*) delta^1.5 at that step's overlap."""
    h = histories(sc, res)
    expect = hertz_contact(sc).stiffness * np.clip(h.overlap, 0.0, None) ** 1.5
    assert (h.overlap > 0).sum() > 20
    assert np.max(np.abs(h.force - expect)) <= ROUNDOFF_TOL * expect.max()


def rebound(res) -> float:
    p0, p1 = res.particle(0), res.particle(1)
    return (p1["vx"].iloc[-1] - p0["vx"].iloc[-1]) / (p0["vx"].iloc[0] - p1["vx"].iloc[0])


@pytest.mark.lammps
@pytest.mark.parametrize("name", ["pair-elastic", "plane-elastic", "pair-bidisperse"])
def test_elastic_hertz(adapter, lammps, tmp_path, name):
    """F_max, delta_max, t_c within 0.1 % of closed-form Hertz at T_c/50 (plane: R* = R, m* = m)."""
    sc = load_scenario(name)
    res, rec = run(adapter, lammps, sc, tmp_path)
    assert list(res.particle(0)["step"]) == list(range(sc.n_steps + 1))
    assert res.meta["version"] == lammps.version
    check_force_law(sc, res)
    assert abs(measure_contact(sc, res)["normal_restitution"].value - 1.0) < HERTZ_TOL  # elastic
    for key, err in hertz_errors(sc, res).items():
        assert abs(err) < HERTZ_TOL, (key, err)


@pytest.mark.lammps
@pytest.mark.liggghts
@pytest.mark.parametrize("name", ["pair-elastic", "plane-elastic", "pair-bidisperse", "pair-damped"])
def test_agrees_with_liggghts(adapter, lammps, liggghts, tmp_path, name):
    """Per-step positions, velocities and forces as LIGGGHTS' at the same dt, to round-off."""
    sc = load_scenario(name)
    ours, _ = run(adapter, lammps, sc, tmp_path / "lammps")
    theirs, _ = run(get_adapter("liggghts"), liggghts, sc, tmp_path / "liggghts")
    a, b = ours.particles, theirs.particles
    assert list(a["step"]) == list(b["step"]) and list(a["id"]) == list(b["id"])
    start = np.tile(sc.positions(), (sc.n_steps + 1, 1))
    for cols in (["x", "y", "z"], ["vx", "vy", "vz"], ["fx", "fy", "fz"]):
        scale = np.abs(b[cols].to_numpy() - (start if cols[0] == "x" else 0.0)).max()  # motion, not offset
        diff = np.abs(a[cols].to_numpy() - b[cols].to_numpy()).max()
        print(f"{name} {cols[0][:1]}: max |LAMMPS - LIGGGHTS| / scale = {diff / scale:.1e}")
        assert diff <= ENGINES_TOL * scale, (cols, diff / scale)


def periodic_pair():
    """pair-elastic with x periodic and the beads meeting across the x boundary."""
    base = load_scenario("pair-elastic")
    parts = base.model_dump(mode="json")["particles"]
    parts[0]["position"], parts[1]["position"] = [-1.5999e-3, 0.0, 0.0], [1.5999e-3, 0.0, 0.0]
    parts[0]["velocity"], parts[1]["velocity"] = [-0.1, 0.0, 0.0], [0.1, 0.0, 0.0]
    return base.with_changes(particles=parts, domain={**base.domain.model_dump(), "periodic": [True, False, False]},
                             timestep={"fraction": 0.02, "of": "hertz", "impact_velocity": 0.2})


@pytest.mark.lammps
def test_contact_across_periodic_boundary(adapter, lammps, tmp_path):
    """Ghost atoms carry velocities (comm_modify vel yes): the impact is Hertz across the boundary."""
    sc = periodic_pair()
    assert "boundary p f f" in deck(adapter, sc)
    res, _ = run(adapter, lammps, sc, tmp_path)
    check_force_law(sc, res)
    for key, err in hertz_errors(sc, res).items():
        assert abs(err) < HERTZ_TOL, (key, err)


@pytest.mark.lammps
@pytest.mark.liggghts
def test_body_forces_agree_with_liggghts(adapter, lammps, liggghts, tmp_path):
    """Gravity and drag (lammps_family's fix gravity / viscous) on a bead bouncing on the floor."""
    sc = load_scenario("plane-elastic").with_changes(gravity={"acceleration": [0.0, -9.81, 0.0]},
                                                     drag={"coefficient": 1e-5})
    a = run(adapter, lammps, sc, tmp_path / "lammps")[0].particles
    b = run(get_adapter("liggghts"), liggghts, sc, tmp_path / "liggghts")[0].particles
    for col in ("vy", "fy"):
        assert np.abs(a[col] - b[col]).max() <= ENGINES_TOL * np.abs(b[col]).max(), col
    m = sc.particle_mass(0)
    free = b["fy"].iloc[0]  # before the contact: the body forces alone
    assert free == pytest.approx(-9.81 * m + 1e-5 * 0.2, rel=1e-12) and a["fy"].iloc[0] == free


def oblique(name: str, restitution) -> object:
    """A sticking oblique impact (mu = 10): tangential closing speed 0.04 m/s."""
    base = load_scenario(name)
    parts = base.model_dump(mode="json")["particles"]
    if len(parts) == 2:
        parts[0]["velocity"], parts[1]["velocity"] = [0.1, 0.02, 0.0], [-0.1, -0.02, 0.0]
    else:
        parts[0]["velocity"] = [0.04, -0.2, 0.0]
    contact = {"friction": 10.0}
    if restitution is not None:
        contact["damping"] = {"restitution": restitution}
    return base.with_changes(particles=parts, contact=contact, probes=[
        {"kind": "particles", "fields": ["position", "velocity", "angular_velocity", "force", "torque"]}])


@pytest.mark.lammps
@pytest.mark.liggghts
@pytest.mark.parametrize("name", ["pair-elastic", "plane-elastic"])
@pytest.mark.parametrize("restitution", [None, 0.9501])
def test_tangential_agrees_with_liggghts(adapter, lammps, liggghts, tmp_path, name, restitution):
    """Mindlin stiffness 8 G* and the tangential damping factor x = 2 sqrt(G*/Y*) (x = 1 is 5e-2 off)."""
    sc = oblique(name, restitution)
    a = run(adapter, lammps, sc, tmp_path / "lammps")[0].particles
    b = run(get_adapter("liggghts"), liggghts, sc, tmp_path / "liggghts")[0].particles
    axis = "fx" if name == "plane-elastic" else "fy"  # the tangential force
    for col in (axis, "tz", "wz"):
        rel = np.abs(a[col] - b[col]).max() / np.abs(b[col]).max()
        print(f"{name} e={restitution} {col}: {rel:.1e}")
        assert rel < TANGENTIAL_TOL, (col, rel)


@pytest.mark.lammps
def test_damped_restitution(adapter, lammps, tmp_path):
    """Mapped tsuji input rebounds at the scene's e; LAMMPS' own input (native) as its fit predicts."""
    sc = load_scenario("pair-damped")
    e = sc.contact.damping.restitution
    mapped = rebound(run(adapter, lammps, sc, tmp_path / "mapped")[0])
    native = rebound(run(adapter, lammps, sc, tmp_path / "native", "native_damping")[0])
    predicted = physics.restitution_from_beta(lammps_mapping.lammps_tsuji_alpha(e) / math.sqrt(5.0))
    print(f"restitution for e = {e}: mapped {mapped:.6f}, native {native:.6f} (fit predicts {predicted:.6f})")
    assert abs(mapped / e - 1.0) < RESTITUTION_TOL
    assert abs(native / predicted - 1.0) < RESTITUTION_TOL and native > e + 0.01


@pytest.mark.lammps
@pytest.mark.parametrize("name", ["pair-damped", "plane-elastic"])
@pytest.mark.parametrize("tensile", ["allowed", "clamped"])
def test_tensile_damping(adapter, lammps, tmp_path, name, tensile):
    """At e = 0.3 the damped force turns attractive before separation unless limit_damping clamps it."""
    sc = load_scenario(name).with_changes(
        contact={"friction": 0.22, "damping": {"restitution": 0.3, "tensile": tensile}})
    h = histories(sc, run(adapter, lammps, sc, tmp_path)[0])
    in_contact = h.force[h.overlap > 0]
    if tensile == "allowed":
        assert in_contact.min() < -1e-3 * in_contact.max()
    else:
        assert in_contact.min() >= 0.0


@pytest.mark.lammps
def test_other_materials(adapter, lammps, tmp_path):
    """A glass bead on a steel floor, and a glass-steel pair: Hertz with Y*(glass, steel)."""
    on_steel, pair = steel_scenes()
    res, _ = run(adapter, lammps, on_steel, tmp_path / "plane")
    p0, r = res.particle(0), on_steel.particles[0].radius
    overlap = r - p0["y"].to_numpy()  # on the floor (y = 0); the roof is never touched
    k = 4.0 / 3.0 * physics.effective_youngs_modulus(65e9, 0.25, 2e11, 0.3) * math.sqrt(r)  # R* = R
    expect = k * np.clip(overlap, 0.0, None) ** 1.5
    assert (overlap > 0).sum() > 20
    assert np.max(np.abs(p0["fy"].to_numpy() - expect)) <= ROUNDOFF_TOL * expect.max()
    walls = res.walls
    assert list(walls["wall"][:2]) == ["floor", "roof"]
    assert (walls.query("wall == 'roof'")[["fx", "fy", "fz"]] == 0).all().all()
    res, _ = run(adapter, lammps, pair, tmp_path / "pair")
    check_force_law(pair, res)


@pytest.mark.lammps
def test_wall_probe_is_the_reaction(adapter, lammps, tmp_path):
    sc = load_scenario("plane-elastic").with_changes(
        probes=[{"kind": "particles", "fields": ["position", "force"]},
                {"kind": "walls", "fields": ["force"], "every": 2}])
    res, _ = run(adapter, lammps, sc, tmp_path)
    walls = res.walls.set_index("step")
    assert list(walls.index) == list(range(0, sc.n_steps + 1, 2)) and set(walls["wall"]) == {"floor"}
    p0 = res.particle(0).set_index("step").loc[walls.index]
    assert walls["fy"].min() < 0  # pushed down by the bead
    np.testing.assert_allclose(walls[["fx", "fy", "fz"]].to_numpy(), -p0[["fx", "fy", "fz"]].to_numpy(),
                               rtol=0, atol=ROUNDOFF_TOL * abs(walls["fy"]).max())


@pytest.mark.lammps
def test_full_scene_runs(adapter, lammps, tmp_path):
    sc = full_scene()
    res, _ = run(adapter, lammps, sc, tmp_path)
    p0 = res.particle(0)
    assert set(res.particles.columns) >= {"wx", "wy", "wz", "tx", "ty", "tz"}
    assert p0["wz"].iloc[0] == 50.0 and p0["wz"].iloc[-1] != 50.0  # spin read, then changed by friction
    assert p0["vy"].iloc[-1] > 0  # bounced off the floor
    assert np.isfinite(res.particles.drop(columns=["id", "step"]).to_numpy()).all()
    assert res.walls["fy"].min() < 0 and len(res.walls) == sc.n_steps // 2 + 1


@pytest.mark.lammps
@pytest.mark.slow
@pytest.mark.parametrize("name", ["pair-elastic", "plane-elastic"])
def test_hertz_convergence(adapter, lammps, tmp_path, name):
    """Errors vs closed-form Hertz at T_c/25 ... T_c/400 fall as dt^2 (printed with -s)."""
    check_hertz_convergence(adapter, lammps, tmp_path, name, hertz_errors, HERTZ_TOL)


# ----------------------------------------------------------------------------- (d) failures
def test_missing_binary_is_not_installed(adapter, monkeypatch):
    check_missing_binary(adapter, monkeypatch)


def test_bad_binary_fails_cleanly(adapter, monkeypatch, tmp_path):
    check_bad_binary(adapter, monkeypatch, tmp_path)


@pytest.mark.lammps
def test_engine_error_is_failed_with_log_tail(adapter, lammps, tmp_path):
    check_engine_error(adapter, lammps, tmp_path)


@pytest.mark.lammps
def test_truncated_output_is_a_read_error(adapter, lammps, tmp_path):
    check_truncated_output(adapter, lammps, tmp_path)


@pytest.mark.lammps
def test_version(lammps):
    assert lammps.version.startswith("LAMMPS (") and lammps.version.endswith(")")
