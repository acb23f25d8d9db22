"""LIGGGHTS adapter: golden decks, only-what-a-scene-needs, real-engine Hertz impacts, failures."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from engine_helpers import (check_bad_binary, check_engine_error, check_hertz_convergence, check_missing_binary,
                            check_truncated_output, run)

from demxval.adapters import get_adapter
from demxval.adapters.liggghts import mapping as liggghts_mapping
from demxval.adapters import lammps_family as lf
from demxval.adapters.base import ReadError
from demxval.scenarios import library_names, load_scenario, physics
from demxval.scenarios.loader import library_path
from demxval.reports.tolerances import HERTZ_PEAKS

GOLDEN = Path(__file__).parent / "golden" / "liggghts"
REGEN = os.environ.get("DEMXVAL_REGEN_GOLDEN") == "1"

# Tolerances, each stated once.
#: closed-form Hertz against the engine at dt = T_c/50 (measured 2.8e-4 pair, 3.0e-4 plane on F_max)
HERTZ_TOL = HERTZ_PEAKS.rel
#: the engine's force against hertz_force() at the engine's own overlap: the same formula, apart
#: only by round-off (overlap from 17-digit positions, ~1e-14 relative; measured 4e-16 of F_max).
ROUNDOFF_TOL = 1e-9


@pytest.fixture(scope="module")
def adapter():
    return get_adapter("liggghts")


def full_scene():
    """plane-elastic with every optional part: a second (smaller) bead, spin, clamped damping,
    rolling, gravity, drag, periodic x and z, every particle field and the wall force probed."""
    base = load_scenario("plane-elastic")
    parts = base.model_dump(mode="json")["particles"]
    parts[0].update(velocity=[0.01, -0.2, 0.0], angular_velocity=[0.0, 0.0, 50.0])
    parts.append(dict(position=[1e-3, 3.1e-4, 0.0], radius=3e-4, velocity=[0.0, -0.1, 0.0], material="glass"))
    return base.with_changes(
        contact={"friction": 0.22, "damping": {"restitution": 0.9, "tensile": "clamped"},
                 "rolling": {"coefficient": 0.01}},
        gravity={"acceleration": [0.0, -9.81, 0.0]},
        drag={"coefficient": 1e-7},
        domain={"lo": [-2e-3, -1e-3, -2e-3], "hi": [2e-3, 3e-3, 2e-3], "periodic": [True, False, True]},
        particles=parts,
        probes=[{"kind": "particles", "fields": list(lf.DUMP_ATTRIBUTES), "every": 1},
                {"kind": "walls", "fields": ["force"], "every": 2}],
    )


def deck(adapter, sc) -> str:
    return adapter.translate(sc).files["in.liggghts"]


# ----------------------------------------------------------------------------- (a) golden files
#: single-run scenes (staged ones, with their meshes, are in test_liggghts_stages.py)
RUN_SCENES = [n for n in library_names() if "[[stages]]" not in library_path(n).read_text()]


@pytest.mark.parametrize("name", RUN_SCENES)
def test_golden_deck(adapter, name):
    job = adapter.translate(load_scenario(name))
    assert set(job.files) == {"in.liggghts", lf.DATA_FILE}
    for fname, text in job.files.items():
        golden = GOLDEN / f"{name}.{fname}"
        if REGEN:
            golden.parent.mkdir(parents=True, exist_ok=True)
            golden.write_text(text)
        assert golden.exists(), f"{golden} missing: regenerate with DEMXVAL_REGEN_GOLDEN=1 pytest {__file__}"
        assert text == golden.read_text(), f"{fname} of {name} differs from {golden} (DEMXVAL_REGEN_GOLDEN=1 to accept)"


def test_job_shape(adapter):
    job = adapter.translate(load_scenario("pair-elastic"))
    assert job.argv[0] == "{engine}" and "-in" in job.argv and "in.liggghts" in job.argv
    assert job.outputs == ("probe0.dump",)


# ----------------------------------------------------------------------------- (b) what is emitted
OPTIONAL = ("fix gravity", "rolling_friction", "wall/gran", "viscous", "limitForce",
            "coefficientRollingFriction", "store_force", "soft_particles")


def test_minimal_deck_has_no_optional_commands(adapter):
    text = deck(adapter, load_scenario("pair-elastic"))
    for word in OPTIONAL:
        assert word not in text, word
    assert "boundary f f f" in text and "hard_particles yes" in text
    assert "coefficientRestitution peratomtypepair 1 1.0\n" in text


def test_full_deck_has_each_part(adapter):
    sc = full_scene()
    assert adapter.check(sc) == {}  # every feature exact, none approximated or refused
    text = deck(adapter, sc)
    for word in OPTIONAL[:-1]:
        assert word in text, word
    lines = text.splitlines()
    pair = next(ln for ln in lines if ln.startswith("pair_style"))
    wall = next(ln for ln in lines if ln.startswith("fix wall0"))
    assert pair == "pair_style gran model hertz tangential history rolling_friction cdt limitForce on"
    assert wall.endswith("primitive type 1 yplane 0.0 store_force yes limitForce on")
    assert "boundary p f p" in text and "fix drag all viscous 1e-07" in text
    assert "fix gravity all gravity 9.81 vector 0.0 -1.0 0.0" in text


def test_no_scenario_strings_in_deck(adapter):
    sc = full_scene()
    job = adapter.translate(sc)
    for text in job.files.values():
        for s in filter(None, (sc.meta.name, sc.meta.description, "glass", "floor")):
            assert s not in text


def test_allowed_damping_has_no_limit_force(adapter):
    text = deck(adapter, load_scenario("pair-damped"))
    assert "limitForce" not in text and "coefficientRestitution peratomtypepair 1 0.9501" in text


def test_native_damping_variant_is_the_same_job(adapter):
    sc = load_scenario("pair-damped")
    assert adapter.translate(sc, "native_damping") == adapter.translate(sc)


def test_restitution_mapping():
    assert liggghts_mapping.liggghts_restitution(None) == 1.0
    assert physics.beta_from_restitution(liggghts_mapping.liggghts_restitution(None)) == 0.0
    assert liggghts_mapping.liggghts_restitution(0.9501) == 0.9501
    with pytest.raises(ValueError):
        liggghts_mapping.liggghts_restitution(1.5)


def test_data_file_round_trips_every_number():
    sc = full_scene()
    rows = lf.data_file(sc).split("Atoms\n\n")[1].split("\n\nVelocities\n\n")
    atoms = [list(map(float, ln.split())) for ln in rows[0].splitlines()]
    vels = [list(map(float, ln.split())) for ln in rows[1].splitlines()]
    for i, p in enumerate(sc.particles):
        assert atoms[i] == [i + 1, 1, 2 * p.radius, 2500.0, *p.position]
        assert vels[i] == [i + 1, *p.velocity, *p.angular_velocity]


def test_missing_output_is_a_read_error(adapter, tmp_path):
    with pytest.raises(ReadError, match="wrote no probe0.dump"):
        adapter.read_results(load_scenario("pair-elastic"), tmp_path)


# ----------------------------------------------------------------------------- (c) real engine
def parabola_peak(y: np.ndarray) -> float:
    """Maximum of a sampled curve: vertex of the parabola through the largest sample and its two
    neighbours (the sampled maximum alone is off by up to F'' dt^2 / 8, ~5e-4 at T_c/50)."""
    k = int(np.argmax(y))
    y0, y1, y2 = y[k - 1: k + 2]
    return float(y1 - (y0 - y2) ** 2 / (8.0 * (y0 - 2.0 * y1 + y2)))


def contact_duration(t: np.ndarray, delta: np.ndarray) -> float:
    """Time with positive overlap, its two ends interpolated linearly between samples."""
    idx = np.flatnonzero(delta > 0)
    i, j = idx[0], idx[-1]
    t0 = t[i - 1] + (t[i] - t[i - 1]) * -delta[i - 1] / (delta[i] - delta[i - 1])
    t1 = t[j] + (t[j + 1] - t[j]) * delta[j] / (delta[j] - delta[j + 1])
    return float(t1 - t0)


def impact(sc, res):
    """Hertz reference and engine curves of a head-on impact (pair or bead on the first wall).

    Returns (y_star, r_star, m_star, v, t, overlap, normal force on particle 0).
    """
    p0 = res.particle(0)
    g0 = sc.material(sc.particles[0].material)
    if sc.walls:
        w = sc.walls[0]
        other = sc.material(w.material)
        r_star, m_star = sc.particles[0].radius, sc.particle_mass(0)
        axis = "xyz"[w.axis]
        delta = sc.particles[0].radius - w.sign * (p0[axis].to_numpy() - w.offset)
        force = w.sign * p0["f" + axis].to_numpy()
        v = abs(sc.particles[0].velocity[w.axis])
    else:
        p1 = res.particle(1)
        other = sc.material(sc.particles[1].material)
        r_star = physics.effective_radius(sc.particles[0].radius, sc.particles[1].radius)
        m_star = physics.effective_mass(sc.particle_mass(0), sc.particle_mass(1))
        d = p1[["x", "y", "z"]].to_numpy() - p0[["x", "y", "z"]].to_numpy()
        dist = np.linalg.norm(d, axis=1)
        delta = sc.particles[0].radius + sc.particles[1].radius - dist
        force = -np.einsum("ij,ij->i", p0[["fx", "fy", "fz"]].to_numpy(), d / dist[:, None])
        v = float(np.linalg.norm(np.subtract(sc.particles[0].velocity, sc.particles[1].velocity)))
    y_star = physics.effective_youngs_modulus(g0.youngs_modulus, g0.poisson_ratio,
                                              other.youngs_modulus, other.poisson_ratio)
    return y_star, r_star, m_star, v, p0["time"].to_numpy(), delta, force


def hertz_errors(sc, res) -> dict[str, float]:
    """Relative errors of F_max, delta_max (parabola peaks) and contact duration vs closed form."""
    y, r, m, v, t, delta, force = impact(sc, res)
    d_max = physics.hertz_max_overlap(y, r, m, v)
    return {
        "F_max": parabola_peak(force) / physics.hertz_force(y, r, d_max) - 1.0,
        "delta_max": parabola_peak(delta) / d_max - 1.0,
        "t_c": contact_duration(t, delta) / physics.hertz_contact_time(y, r, m, v) - 1.0,
    }


def check_force_law(sc, res):
    """The engine's force at each step is Hertz at the overlap of that step's positions."""
    y, r, m, v, t, delta, force = impact(sc, res)
    expect = np.array([physics.hertz_force(y, r, d) for d in delta])
    assert (delta > 0).sum() > 20
    assert np.max(np.abs(force - expect)) <= ROUNDOFF_TOL * expect.max()


@pytest.mark.liggghts
def test_pair_elastic_hertz(adapter, liggghts, tmp_path):
    sc = load_scenario("pair-elastic")
    res, rec = run(adapter, liggghts, sc, tmp_path)
    p0, p1 = res.particle(0), res.particle(1)
    assert list(p0["step"]) == list(range(sc.n_steps + 1))
    m0, m1 = sc.particle_mass(0), sc.particle_mass(1)
    momentum = m0 * p0[["vx", "vy", "vz"]].to_numpy() + m1 * p1[["vx", "vy", "vz"]].to_numpy()
    assert np.max(np.abs(momentum - momentum[0])) <= 1e-12 * m0 * 0.1  # equal and opposite forces
    rebound = (p1["vx"].iloc[-1] - p0["vx"].iloc[-1]) / (p0["vx"].iloc[0] - p1["vx"].iloc[0])
    assert abs(rebound - 1.0) < HERTZ_TOL  # bounced, elastically: zero damping at e = 1
    check_force_law(sc, res)
    for key, err in hertz_errors(sc, res).items():
        assert abs(err) < HERTZ_TOL, (key, err)


@pytest.mark.liggghts
def test_plane_elastic_hertz(adapter, liggghts, tmp_path):
    sc = load_scenario("plane-elastic")
    res, rec = run(adapter, liggghts, sc, tmp_path)
    p0 = res.particle(0)
    assert p0["vy"].iloc[0] < 0 and abs(-p0["vy"].iloc[-1] / p0["vy"].iloc[0] - 1.0) < HERTZ_TOL
    check_force_law(sc, res)  # with R* = R and m* = m: the wall is a plane of infinite mass
    for key, err in hertz_errors(sc, res).items():
        assert abs(err) < HERTZ_TOL, (key, err)


@pytest.mark.liggghts
def test_walls_of_another_material(adapter, liggghts, tmp_path):
    """A steel floor (atom type 2) under a glass bead, and an untouched ceiling: Y* mixes both."""
    base = load_scenario("plane-elastic")
    steel = {"name": "steel", "youngs_modulus": 2e11, "poisson_ratio": 0.3, "density": 7800.0}
    floor = {"name": "floor", "point": [0.0, 0.0, 0.0], "normal": [0, 1, 0], "material": "steel"}
    roof = {"name": "roof", "point": [0.0, 2e-3, 0.0], "normal": [0, -1, 0], "material": "glass"}
    sc = base.with_changes(materials=[base.materials[0], steel], walls=[floor, roof],
                           probes=[*base.probes, {"kind": "walls", "fields": ["force"]}])
    text = deck(adapter, sc)
    assert "primitive type 2 yplane 0.0 " in text and "primitive type 1 yplane 0.002 " in text
    res, _ = run(adapter, liggghts, sc, tmp_path)
    check_force_law(sc, res)
    assert list(res.walls["wall"][:2]) == ["floor", "roof"] and (res.walls.query("wall == 'roof'")[
        ["fx", "fy", "fz"]] == 0).all().all()


@pytest.mark.liggghts
def test_damped_restitution(adapter, liggghts, tmp_path):
    sc = load_scenario("pair-damped")
    res, _ = run(adapter, liggghts, sc, tmp_path)
    p0, p1 = res.particle(0), res.particle(1)
    rebound = (p1["vx"].iloc[-1] - p0["vx"].iloc[-1]) / (p0["vx"].iloc[0] - p1["vx"].iloc[0])
    assert abs(rebound / sc.contact.damping.restitution - 1.0) < HERTZ_TOL


@pytest.mark.liggghts
@pytest.mark.parametrize("tensile", ["allowed", "clamped"])
def test_tensile_damping(adapter, liggghts, tmp_path, tensile):
    """At e = 0.3 the damped force turns attractive before separation unless clamped."""
    sc = load_scenario("pair-damped").with_changes(
        contact={"friction": 0.22, "damping": {"restitution": 0.3, "tensile": tensile}})
    res, _ = run(adapter, liggghts, sc, tmp_path)
    *_, delta, force = impact(sc, res)
    in_contact = force[delta > 0]
    if tensile == "allowed":
        assert in_contact.min() < -1e-3 * in_contact.max()
    else:
        assert in_contact.min() >= 0.0


@pytest.mark.liggghts
@pytest.mark.parametrize("name", ["pair-elastic", "plane-elastic"])
def test_rolling_torque_is_cdt(adapter, liggghts, tmp_path, name):
    """Frictionless contact of a spinning bead: the only torque is mu_r F_hertz R*, against the spin."""
    base = load_scenario(name)
    parts = base.model_dump(mode="json")["particles"]
    parts[0]["angular_velocity"] = [0.0, 0.0, 50.0]  # normal to the contact normal (x or y)
    mu_r = 0.01
    sc = base.with_changes(particles=parts, contact={"friction": 0.0, "rolling": {"coefficient": mu_r}},
                           probes=[{"kind": "particles", "fields": ["position", "force", "torque"]}])
    res, _ = run(adapter, liggghts, sc, tmp_path)
    y, r_star, *_, delta, force = impact(sc, res)
    torque = res.particle(0)["tz"].to_numpy()
    expect = -mu_r * np.array([physics.hertz_force(y, r_star, d) for d in delta]) * r_star
    assert (delta > 0).sum() > 20 and np.all(torque[delta <= 0] == 0.0)
    assert np.max(np.abs(torque - expect)) <= ROUNDOFF_TOL * np.abs(expect).max()


@pytest.mark.liggghts
def test_wall_probe_is_the_reaction(adapter, liggghts, tmp_path):
    sc = load_scenario("plane-elastic").with_changes(
        probes=[{"kind": "particles", "fields": ["position", "force"]},
                {"kind": "walls", "fields": ["force"], "every": 2}])
    res, _ = run(adapter, liggghts, sc, tmp_path)
    walls = res.walls.set_index("step")
    assert list(walls.index) == list(range(0, sc.n_steps + 1, 2)) and set(walls["wall"]) == {"floor"}
    p0 = res.particle(0).set_index("step").loc[walls.index]
    assert walls["fy"].min() < 0  # pushed down by the bead
    np.testing.assert_allclose(walls[["fx", "fy", "fz"]].to_numpy(), -p0[["fx", "fy", "fz"]].to_numpy(),
                               rtol=0, atol=ROUNDOFF_TOL * abs(walls["fy"]).max())


@pytest.mark.liggghts
def test_full_scene_runs(adapter, liggghts, tmp_path):
    sc = full_scene()
    res, _ = run(adapter, liggghts, sc, tmp_path)
    p0 = res.particle(0)
    assert set(res.particles.columns) >= {"wx", "wy", "wz", "tx", "ty", "tz"}
    assert p0["wz"].iloc[0] == 50.0 and p0["wz"].iloc[-1] < 50.0  # spin read, then braked
    assert p0["vy"].iloc[-1] > 0  # bounced off the floor
    assert np.isfinite(res.particles.drop(columns=["id", "step"]).to_numpy()).all()
    assert res.walls["fy"].min() < 0 and len(res.walls) == sc.n_steps // 2 + 1


@pytest.mark.liggghts
@pytest.mark.slow
@pytest.mark.parametrize("name", ["pair-elastic", "plane-elastic"])
def test_hertz_convergence(adapter, liggghts, tmp_path, name):
    """Errors vs closed-form Hertz at T_c/25 ... T_c/400 fall as dt^2 (printed with -s)."""
    check_hertz_convergence(adapter, liggghts, tmp_path, name, hertz_errors, HERTZ_TOL)


# ----------------------------------------------------------------------------- (d) failures
def test_missing_binary_is_not_installed(adapter, monkeypatch):
    check_missing_binary(adapter, monkeypatch)


def test_bad_binary_fails_cleanly(adapter, monkeypatch, tmp_path):
    check_bad_binary(adapter, monkeypatch, tmp_path)


@pytest.mark.liggghts
def test_engine_error_is_failed_with_log_tail(adapter, liggghts, tmp_path):
    check_engine_error(adapter, liggghts, tmp_path)


@pytest.mark.liggghts
def test_truncated_output_is_a_read_error(adapter, liggghts, tmp_path):
    check_truncated_output(adapter, liggghts, tmp_path)


@pytest.mark.liggghts
def test_version(liggghts):
    assert liggghts.version.startswith("LIGGGHTS-PUBLIC 3.")
