"""Kratos adapter: the job's files (no engine), mappings, failure paths, real pair and plane impacts."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from demxval.adapters.base import EngineInfo, ReadError, UnsupportedFeatures, execute
from demxval.adapters.kratos import KratosAdapter, inputs, mapping
from demxval.adapters.kratos.adapter import driver_text
from demxval.adapters.text import CSV_EXACT
from demxval.metrics.contact import measure_contact
from demxval.reports.tolerances import HERTZ_PEAKS, RESTITUTION
from demxval.scenarios import load_scenario, physics, scenario_from_dict

DRIVER_PATH = Path(__file__).parents[1] / "adapters" / "kratos" / "engine_scripts" / inputs.DRIVER
#: identities that hold to round-off (a few ulps of the quantities involved)
ROUND_OFF = 1e-12
#: the same equations integrated the same way (Kratos' leapfrog started at v(-1/2) is velocity
#: Verlet): LIGGGHTS and Kratos rows agree to ~1e-12 relative (measured 2-5e-12 on the pair scenes)
SAME_EQUATIONS = 1e-10


@pytest.fixture
def adapter():
    return KratosAdapter()


def scene(name: str, **changes):
    """A library scene, with top-level sections replaced."""
    data = json.loads(load_scenario(name).canonical_json())
    data.update(changes)
    return scenario_from_dict(data, f"{name} (test)")


def run(adapter, sc, info, workdir, variant=None):
    """Translate, execute, read; the run must succeed."""
    rec = execute(adapter.translate(sc, variant), info, workdir, timeout=120)
    assert rec.status == "ok", f"{rec.message}\n{rec.log_tail}"
    return adapter.read_results(sc, workdir)


# ----------------------------------------------------------------------------- the job (no engine)
def test_job_is_the_fixed_driver_plus_data(adapter):
    job = adapter.translate(load_scenario("pair-elastic"))
    assert job.files[inputs.DRIVER] == DRIVER_PATH.read_text() == driver_text()
    assert job.argv == ("{engine}", inputs.DRIVER, "scenario.json", "settings.json")
    assert set(job.files) >= {inputs.MODEL_PART, inputs.WALLS_PART, inputs.MATERIALS, inputs.PARAMETERS,
                              *inputs.EMPTY_PARTS, "stage_rules.py"}
    assert job.env == {"OMP_NUM_THREADS": "1"}


def test_no_scenario_string_reaches_a_kratos_file(adapter):
    """Material and wall names become m<k> / P<k> / W<j>: a user's string never enters Kratos' files."""
    sc = load_scenario("plane-oblique")
    job = adapter.translate(sc)
    for name in (inputs.MODEL_PART, inputs.WALLS_PART, inputs.MATERIALS, inputs.PARAMETERS):
        assert "glass" not in job.files[name] and "floor" not in job.files[name], name


def test_model_part_holds_every_particle_exactly(adapter):
    sc = load_scenario("pair-bidisperse")
    text = adapter.translate(sc).files[inputs.MODEL_PART]
    nodes = text.split("Begin Nodes\n")[1].split("End Nodes")[0].split()
    radii = text.split("Begin NodalData RADIUS\n")[1].split("End NodalData")[0].split()
    for i, p in enumerate(sc.particles):
        assert [float(v) for v in nodes[4 * i + 1: 4 * i + 4]] == list(p.position)  # repr: exact round trip
        assert float(radii[3 * i + 2]) == p.radius
    assert "Begin Elements SphericParticle3D" in text


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_plane_is_one_triangle_whose_edges_are_far_from_the_domain(adapter, axis):
    sc = load_scenario("plane-elastic")
    text = adapter.translate(sc).files[inputs.WALLS_PART]
    assert text.count("RigidFace3D3N") == 1 and "Begin SubModelPart W1" in text and "  1 0 1 2 3\n" in text
    (tri,) = mapping.kratos_plane_triangles(axis, 1e-3, sc.domain.lo, sc.domain.hi)
    corners = np.array(tri)
    assert np.all(corners[:, axis] == 1e-3)
    u, w = [k for k in range(3) if k != axis]
    lo, hi = np.array(sc.domain.lo), np.array(sc.domain.hi)
    span = mapping.PLANE_MARGIN * (hi - lo).max()
    # every point of the domain's footprint is inside the triangle, at least ~span from each edge
    a, b, c = corners[:, [u, w]]
    for p in [(lo[u], lo[w]), (lo[u], hi[w]), (hi[u], lo[w]), (hi[u], hi[w])]:
        for e0, e1 in ((a, b), (b, c), (c, a)):
            edge, rel = e1 - e0, np.subtract(p, e0)
            dist = (edge[0] * rel[1] - edge[1] * rel[0]) / np.linalg.norm(edge)  # > 0: inside (counter-clockwise)
            assert dist > 0.5 * span


def test_damping_mapped_and_native(adapter):
    sc = load_scenario("pair-damped")
    mapped = json.loads(adapter.translate(sc).files["settings.json"])
    native = json.loads(adapter.translate(sc, "native_damping").files["settings.json"])
    assert mapped["damping_gamma"] == mapping.kratos_damping_gamma(0.9501) and "damping_gamma" not in native
    rel = json.loads(adapter.translate(sc).files[inputs.MATERIALS])["material_relations"][0]["Variables"]
    assert rel["COEFFICIENT_OF_RESTITUTION"] == 0.9501 and rel["STATIC_FRICTION"] == rel["DYNAMIC_FRICTION"] == 0.22
    elastic = json.loads(adapter.translate(load_scenario("pair-elastic")).files["settings.json"])
    assert elastic["damping_gamma"] == 0.0


def test_mapping_formulas():
    assert mapping.kratos_damping_gamma(0.9501) == pytest.approx(0.014872, abs=5e-7)  # sqrt(5/6) * 0.016292
    assert mapping.kratos_damping_gamma(None) == 0.0 and mapping.kratos_damping_gamma(1.0) == 0.0
    assert mapping.kratos_damping_gamma(0.0) == math.sqrt(5.0 / 6.0)
    assert mapping.kratos_native_restitution(None) == 1.0 and mapping.kratos_native_restitution(0.5) == 0.5
    with pytest.raises(ValueError, match="restitution"):
        mapping.kratos_native_restitution(1.5)
    with pytest.raises(ValueError, match="friction"):
        mapping.kratos_friction(-0.1)
    with pytest.raises(ValueError, match="axis"):
        mapping.kratos_plane_triangles(3, 0.0, (0, 0, 0), (1, 1, 1))
    assert mapping.kratos_initial_half_step_velocity(1.0, -9.81, 1e-3) == 1.0 + 0.5 * 9.81e-3
    assert mapping.kratos_full_step_velocity(1.0, 2.0, 4.0, 1e-3) == 1.0 + 0.25e-3


def test_gravity_starts_the_leapfrog_half_a_step_back(adapter):
    sc = scene("pair-elastic", gravity={"acceleration": [0.0, -9.81, 0.0]})
    s = json.loads(adapter.translate(sc).files["settings.json"])
    assert s["velocities"][0] == [0.1, 0.5 * 9.81 * sc.dt, 0.0]
    params = json.loads(adapter.translate(sc).files[inputs.PARAMETERS])
    assert (params["GravityX"], params["GravityY"], params["GravityZ"]) == (0.0, -9.81, 0.0)
    assert params["MaxTimeStep"] == sc.dt and params["TranslationalIntegrationScheme"] == "Symplectic_Euler"


def rolling_pair(damping=None, radii=(4e-4, 4e-4)):
    """pair-spin with opposite spins (a relative rolling of 2000 rad/s), rolling mu_r = 0.01, every field probed."""
    base = load_scenario("pair-spin")
    parts = base.model_dump(mode="json")["particles"]
    parts[1]["angular_velocity"] = [0.0, 0.0, -1000.0]
    for p, r in zip(parts, radii):
        p["radius"] = r
    contact = base.contact.model_dump(mode="json") | {"damping": damping, "rolling": {"coefficient": 0.01}}
    probes = [{"kind": "particles", "fields": ["position", "velocity", "angular_velocity", "force", "torque"],
               "every": 1}]
    return base.with_changes(particles=parts, contact=contact, probes=probes)


def test_rolling_maps_to_the_constant_torque_model(adapter):
    job = adapter.translate(rolling_pair())
    rel = json.loads(job.files[inputs.MATERIALS])["material_relations"][0]["Variables"]
    assert rel["DEM_ROLLING_FRICTION_MODEL_NAME"] == "DEMRollingFrictionModelConstantTorque"
    assert (rel["ROLLING_FRICTION"], rel["ROLLING_FRICTION_WITH_WALLS"]) == mapping.kratos_rolling_friction(0.01) == (0.005, 0.01)
    assert json.loads(job.files[inputs.PARAMETERS])["RollingFrictionOption"] is True
    assert json.loads(adapter.translate(load_scenario("pair-spin")).files[inputs.PARAMETERS])["RollingFrictionOption"] is False
    with pytest.raises(UnsupportedFeatures, match="contact.rolling"):
        adapter.translate(rolling_pair(radii=(4e-4, 3e-4)))
    with pytest.raises(ValueError, match="rolling"):
        mapping.kratos_rolling_friction(-1.0)


def test_contacts_at_start_are_flagged_approximated(adapter):
    """A scene starting in contact (a packing's small overlaps pass validation) is flagged: the driver's leapfrog
    start has body forces only. Library scenes start apart; the check's own counting on a stand-in scene."""
    from types import SimpleNamespace

    from demxval.adapters.kratos.adapter import LIMITS

    touching = next(lim for lim in LIMITS if lim.name == "contact_at_start")
    assert all(touching.applies(load_scenario(n)) is None for n in ("pair-elastic", "plane-elastic", "pair-bidisperse"))
    beads = [SimpleNamespace(position=(0.0, 1e-3, 0.0)), SimpleNamespace(position=(7.9e-4, 1e-3, 0.0)),
             SimpleNamespace(position=(5e-3, 3.9e-4, 0.0))]
    floor = SimpleNamespace(axis=1, sign=1.0, offset=0.0)
    stand_in = SimpleNamespace(particles=beads, radii=lambda: np.full(3, 4e-4), walls=[floor], stages=())
    assert touching.applies(stand_in) == "2 contact(s) at t = 0"


def test_the_oedometric_scene_translates_and_no_feature_is_refused(adapter):
    """Periodic boundaries, stages, layers and the stage-end contact table run: no feature is left out."""
    assert [f for f, s in adapter.capabilities.items() if s.level == "unsupported"] == []
    assert adapter.assess(load_scenario("oedo-smoke-10kpa")).unsupported == []
    assert json.loads(adapter.translate(scene("pair-elastic", drag={"coefficient": 1e-7})).files["settings.json"])["drag"] == 1e-7
    assert adapter.check(load_scenario("pair-damped")).keys() == {"damping.tensile_allowed", "hertz_mindlin"}


def test_missing_or_garbled_output_is_a_read_error(adapter, tmp_path):
    sc = load_scenario("pair-elastic")
    with pytest.raises(ReadError, match="did not complete"):
        adapter.read_results(sc, tmp_path)
    done = tmp_path / inputs.OUTPUTS["done"]
    done.write_text(json.dumps({"steps": sc.n_steps, "dt": sc.dt * 2}))
    with pytest.raises(ReadError, match="ran at dt"):
        adapter.read_results(sc, tmp_path)
    done.write_text(json.dumps({"steps": sc.n_steps, "dt": sc.dt}))
    with pytest.raises(ReadError, match="missing"):
        adapter.read_results(sc, tmp_path)
    (tmp_path / inputs.OUTPUTS["particles"]).write_text("step,id,x\n0,0,1.0\n")
    with pytest.raises(ReadError, match="columns"):
        adapter.read_results(sc, tmp_path)
    done.write_text("{not json")
    with pytest.raises(ReadError, match="not JSON"):
        adapter.read_results(sc, tmp_path)


def test_bad_interpreter_is_not_installed_or_unusable(monkeypatch, adapter, tmp_path):
    monkeypatch.setenv("DEMXVAL_KRATOS_PYTHON", "/nonexistent/python")
    info = KratosAdapter().discover()
    assert not info.available and info.missing.startswith("not installed") and "scripts/setup.sh" in info.missing
    monkeypatch.setenv("DEMXVAL_KRATOS_PYTHON", sys.executable)  # a python without Kratos
    info = KratosAdapter().discover()
    assert not info.available and info.missing.startswith("found but unusable")
    rec = execute(adapter.translate(load_scenario("pair-elastic")), EngineInfo("kratos", ("/bin/false",)), tmp_path)
    assert rec.status == "failed" and rec.returncode != 0


def test_driver_refuses_python_sockets(tmp_path):
    """The driver's audit hook makes a Python-level network socket raise."""
    rules = Path(__file__).parents[1] / "adapters" / "engine_scripts"
    code = (f"import runpy, sys; sys.path.insert(0, {str(rules)!r}); "
            f"m = runpy.run_path({str(DRIVER_PATH)!r}); m['forbid_network'](); "
            "import socket; socket.socket(socket.AF_INET, socket.SOCK_STREAM)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert proc.returncode != 0 and "opens no network socket" in proc.stderr


# ----------------------------------------------------------------------------- the real engine
@pytest.mark.kratos
def test_discovery_reports_the_version(kratos):
    assert kratos.version == "10.4.4"


@pytest.mark.kratos
@pytest.mark.parametrize("name", ["pair-elastic", "pair-bidisperse", "plane-elastic"])
def test_elastic_impact_matches_closed_form_hertz(kratos, adapter, tmp_path, name):
    sc = load_scenario(name)  # dt = T_c/50
    m = measure_contact(sc, run(adapter, sc, kratos, tmp_path))
    p = sc.particles
    mat = sc.material(p[0].material)
    other = sc.material(sc.walls[0].material if sc.walls else p[1].material)
    y = physics.effective_youngs_modulus(mat.youngs_modulus, mat.poisson_ratio, other.youngs_modulus, other.poisson_ratio)
    if sc.walls:
        r, ms, v = p[0].radius, sc.particle_mass(0), abs(p[0].velocity[1])
    else:
        r = physics.effective_radius(p[0].radius, p[1].radius)
        ms = physics.effective_mass(sc.particle_mass(0), sc.particle_mass(1))
        v = float(np.linalg.norm(np.subtract(p[0].velocity, p[1].velocity)))
    d = physics.hertz_max_overlap(y, r, ms, v)
    refs = {"max_normal_force": physics.hertz_force(y, r, d), "max_overlap": d,
            "contact_duration": physics.hertz_contact_time(y, r, ms, v)}
    errs = {k: m[k].value / ref - 1.0 for k, ref in refs.items()}
    print(f"\nkratos {name} vs closed-form Hertz: " + " ".join(f"{k} {e:+.2e}" for k, e in errs.items()))
    assert all(abs(e) < HERTZ_PEAKS.rel for e in errs.values()), errs


@pytest.mark.kratos
def test_rows_hold_positions_and_the_forces_computed_from_them(kratos, adapter, tmp_path):
    """Row n: |F(n)| is Hertz of x(n)'s overlap, and x(n+1) - x(n) = v(n) dt + F(n) dt^2 / 2m (velocity Verlet)."""
    sc = load_scenario("pair-elastic")
    res = run(adapter, sc, kratos, tmp_path)
    p0, p1 = res.particle(0), res.particle(1)
    assert list(p0["step"]) == list(range(sc.n_steps + 1))
    d = 8e-4 - (p1["x"] - p0["x"]).to_numpy()
    touching = d > 0
    assert touching.sum() > 40 and np.all(p0["fx"].to_numpy()[~touching] == 0.0)
    k = 4.0 / 3.0 * physics.effective_youngs_modulus(65e9, 0.25, 65e9, 0.25) * math.sqrt(2e-4)
    d_force = (-p0["fx"].to_numpy()[touching] / k) ** (2.0 / 3.0)
    assert np.allclose(d_force, d[touching], rtol=ROUND_OFF, atol=1e-18)  # overlap round-off ~ulp(8e-4 m)
    dx = np.diff(p0["x"].to_numpy())
    step = (p0["vx"] * sc.dt + 0.5 * p0["fx"] / sc.particle_mass(0) * sc.dt**2).to_numpy()[:-1]
    assert np.allclose(dx, step, rtol=0, atol=ROUND_OFF * 4e-4)


@pytest.mark.kratos
def test_gravity_wall_reaction_and_torque_arm(kratos, adapter, tmp_path):
    """plane-oblique under gravity: F = m g in flight, the wall probe sees minus the contact force,
    and the wall's torque arm is R - delta (the declared difference from LIGGGHTS' R - delta/2)."""
    data = json.loads(load_scenario("plane-oblique").canonical_json())
    data["probes"][0]["fields"] = ["position", "velocity", "force", "torque"]
    data["probes"].append({"kind": "walls", "fields": ["force"], "every": 2})
    data["gravity"] = {"acceleration": [0.0, -9.81, 0.0]}
    sc = scenario_from_dict(data, "plane-oblique under gravity")
    res = run(adapter, sc, kratos, tmp_path)
    p, m, r = res.particle(0), sc.particle_mass(0), sc.particles[0].radius
    assert p["fy"].iloc[0] == pytest.approx(-9.81 * m, rel=ROUND_OFF)
    w = res.walls
    contact = p.set_index("step").loc[w["step"], "fy"].to_numpy() + 9.81 * m
    assert contact.max() > 0.01 and np.allclose(w["fy"].to_numpy(), -contact, rtol=0, atol=ROUND_OFF * contact.max())
    d = (r - p["y"]).to_numpy()
    slide = (d > 0) & (np.abs(p["fx"].to_numpy()) > 1e-3)
    assert slide.sum() > 20
    assert np.allclose(p["tz"].to_numpy()[slide], (r - d[slide]) * p["fx"].to_numpy()[slide], rtol=ROUND_OFF, atol=0)


@pytest.mark.kratos
@pytest.mark.liggghts
def test_gravity_and_drag_in_free_flight_are_liggghts(kratos, liggghts, tmp_path):
    """One bead under gravity and drag: F(n) = m g - gamma v(n-1/2) to round-off for n >= 1 (the velocity fix viscous
    sees; F(0) from v(0)), and LIGGGHTS' trajectory up to the leapfrog start's second-order drag term (gamma dt / m)^2."""
    from demxval.adapters import get_adapter

    data = json.loads(load_scenario("pair-elastic").canonical_json())
    data.update(particles=data["particles"][:1], gravity={"acceleration": [0.0, -9.81, 0.0]},
                drag={"coefficient": 1e-7}, timestep={"value": 1e-7}, run={"duration": 1e-5})
    sc = scenario_from_dict(data, "free flight")
    res = run(KratosAdapter(), sc, kratos, tmp_path / "k")
    raw = pd.read_csv(tmp_path / "k" / inputs.OUTPUTS["particles"], **CSV_EXACT)
    m = sc.particle_mass(0)
    later = raw["step"] > 0
    assert np.allclose(raw["fy"][later], m * -9.81 - 1e-7 * raw["vy_half"][later], rtol=ROUND_OFF, atol=0)
    assert np.allclose(raw["fx"][later], -1e-7 * raw["vx_half"][later], rtol=ROUND_OFF, atol=0)
    assert raw["fx"].iloc[0] == -1e-7 * 0.1 and raw["fy"].iloc[0] == m * -9.81
    k, lig = res.particle(0), run(get_adapter("liggghts"), sc, liggghts, tmp_path / "l").particle(0)
    gamma_dt_m = 1e-7 * sc.dt / m
    for col in ("x", "y", "vx", "vy"):
        scale = np.abs(lig[col].to_numpy()).max()
        assert np.abs(k[col].to_numpy() - lig[col].to_numpy()).max() <= 10 * gamma_dt_m**2 * scale + ROUND_OFF * scale, col


@pytest.mark.kratos
def test_damped_pair_restitution_mapped_and_native(kratos, tmp_path):
    sc = load_scenario("pair-damped-clamped")
    e = {}
    for mode, variant in (("mapped", None), ("native", "native_damping")):
        e[mode] = measure_contact(sc, run(KratosAdapter(), sc, kratos, tmp_path / mode, variant))["normal_restitution"].value
    print(f"\nKratos restitution at e = 0.9501, dt = T_c/50: mapped {e['mapped']:.6f}, native {e['native']:.6f}")
    assert e["mapped"] == pytest.approx(0.9501, rel=RESTITUTION.rel)
    assert e["mapped"] > 0.9501  # the clamp removes the attractive tail: less energy lost
    assert e["native"] < e["mapped"]  # Thornton's fit damps 5 % more


@pytest.mark.kratos
@pytest.mark.liggghts
def test_clamped_damped_pair_agrees_with_liggghts_row_by_row(kratos, liggghts, tmp_path):
    from demxval.adapters import get_adapter

    sc = load_scenario("pair-damped-clamped")
    k = run(KratosAdapter(), sc, kratos, tmp_path / "k").particles
    lig = run(get_adapter("liggghts"), sc, liggghts, tmp_path / "l").particles
    for col in ("x", "vx", "fx"):
        scale = np.abs(lig[col].to_numpy()).max()
        assert np.abs(k[col].to_numpy() - lig[col].to_numpy()).max() <= SAME_EQUATIONS * scale, col


@pytest.mark.kratos
@pytest.mark.liggghts
def test_elastic_rolling_torque_is_liggghts_cdt(kratos, liggghts, tmp_path):
    """Opposite spins, no damping: Kratos' constant torque (mu_r/2 between equal beads) is LIGGGHTS' cdt
    up to the contact geometry's O(delta/R) (measured 2.9e-4 of the torque at the peak overlap, delta/R = 5.8e-4)."""
    from demxval.adapters import get_adapter

    sc = rolling_pair()
    k = run(KratosAdapter(), sc, kratos, tmp_path / "k").particle(0)
    lig = run(get_adapter("liggghts"), sc, liggghts, tmp_path / "l").particle(0)
    touching = lig["tz"].abs().to_numpy() > 0
    assert touching.sum() > 40
    d_over_r = (8e-4 - 2 * lig["x"].abs()).max() / 4e-4
    assert np.allclose(k["tz"].to_numpy()[touching], lig["tz"].to_numpy()[touching], rtol=d_over_r, atol=0)
    spin_loss = 1000.0 - lig["wz"].iloc[-1]  # bead 0 spins at +1000 rad/s
    assert spin_loss > 1.0  # the rolling torque slowed the spin...
    assert abs(k["wz"].iloc[-1] - lig["wz"].iloc[-1]) < d_over_r * abs(spin_loss)  # ...by the same amount


@pytest.mark.kratos
def test_an_exception_in_kratos_is_a_failed_run_with_its_log_tail(kratos, adapter, tmp_path):
    """A Kratos error raised in its Python layer (an unknown integration scheme) fails the run."""
    job = adapter.translate(load_scenario("pair-elastic"))
    params = json.loads(job.files[inputs.PARAMETERS])
    params["TranslationalIntegrationScheme"] = "No_Such_Scheme"
    rec = execute(dataclasses.replace(job, files=dict(job.files, **{inputs.PARAMETERS: json.dumps(params)})),
                  kratos, tmp_path)
    assert rec.status == "failed" and rec.returncode == 1
    assert "Traceback" in rec.log_tail and "integration scheme not defined" in rec.log_tail
    with pytest.raises(ReadError, match="did not complete"):
        adapter.read_results(load_scenario("pair-elastic"), tmp_path)


@pytest.mark.kratos
def test_a_pair_far_beyond_the_critical_timestep_is_blown_up_by_the_step_guard(kratos, tmp_path):
    """Two beads at 52 m/s (5 % peak overlap) at dt = 5 T_R: the first contact step throws them apart by many
    radii; the driver stops there and the harness files the run as "blew up" with the guard's reason and step."""
    from demxval.runner import run_scenario
    from demxval.scenarios.extremes import at_rayleigh, get_family

    sc = at_rayleigh(dict(get_family("high-speed", [0.05]).members())[0.05], 5.0)
    out = run_scenario(sc, "kratos", tmp_path / "store", timeout=120)
    assert out.record.status == "blew up", out.record.message
    assert "smallest radii) in step" in out.record.message and out.results is None
    assert out.record.returncode == 3  # stage_rules.EXIT_BLEW_UP: the driver's own stop, not a crash


@pytest.mark.kratos
def test_the_periodic_packing_probe_that_crashed_kratos_is_blown_up(kratos, adapter, tmp_path):
    """stability-smoke's packing-stiffness probe at dt = 2 T_R (6.4e-7 s) ended with SIGSEGV in Kratos' periodic
    search (beads tens of periods outside the box); the step guard stops it first, as a blow-up."""
    from demxval.scenarios.extremes import at_rayleigh, get_family

    sc = at_rayleigh(dict(get_family("packing-stiffness", [6.5e10]).members())[6.5e10], 2.0)
    rec = execute(adapter.translate(sc), kratos, tmp_path, timeout=120)
    assert rec.status == "failed" and rec.returncode == 3, rec.log_tail
    events = adapter.log_events(sc, tmp_path)
    assert events and events[0].blow_up and "beyond the driver's limit of 1 smallest radius" in events[0].message


@pytest.mark.kratos
def test_a_bead_leaving_the_box_is_a_blow_up(kratos, adapter, tmp_path):
    base = load_scenario("pair-elastic")
    parts = base.model_dump(mode="json")["particles"]
    parts[0]["velocity"], parts[1]["velocity"] = [0.0, 0.0, 0.0], [100.0, 0.0, 0.0]
    sc = base.with_changes(particles=parts, timestep={"value": 1e-8}, run={"duration": 3e-5})
    rec = execute(adapter.translate(sc), kratos, tmp_path, timeout=120)
    assert rec.status == "failed" and "blew up" in rec.log_tail
    events = adapter.log_events(sc, tmp_path)
    assert events and events[0].blow_up and "left the domain" in events[0].message
    raw = pd.read_csv(tmp_path / inputs.OUTPUTS["particles"], **CSV_EXACT)
    assert raw["step"].max() < sc.n_steps
