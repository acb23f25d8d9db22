"""pybullet adapter: golden settings, mapping, capability refusals, real runs of the pair scenes."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import GOLDEN_SCENES

from demxval.adapters import get_adapter, staged
from demxval.adapters.pybullet import mapping as pybullet_mapping
from demxval.adapters.base import EngineInfo, ReadError, UnsupportedFeatures, execute
from demxval.adapters.pybullet.adapter import RUNNER, SETTINGS_FILE, runner_source
from demxval.scenarios import load_scenario

GOLDEN = Path(__file__).parent / "golden" / "pybullet"
REGEN = os.environ.get("DEMXVAL_REGEN_GOLDEN") == "1"

# Tolerances, each stated once.
#: golden settings against freshly mapped ones: closed-form formulas plus a small least-squares fit
#: (mapping.pybullet_per_body_values) whose round-off is cond(A) eps: the phantom weight (1e-6)
#: makes cond(A) up to 6.8e5 in the library's scenes, so 1.5e-10 relative, and the fit moves by
#: 3e-12 .. 6e-12 between numpy/BLAS builds (measured: numpy 2.4.6 against the files' build). 1e-8
#: is ~70x that bound and 100x below the smallest real mapping change (>= 1e-6).
GOLDEN_RTOL = 1e-8
#: engine force against m dv/dt, relative to F_max: the same impulse seen twice, apart only by the
#: rounding of a velocity difference (|v| eps / |dv| ~ 1e-13; measured 7e-15).
ROUNDOFF_TOL = 1e-9
#: total momentum of the pair: Bullet applies equal and opposite impulses; what is left is the
#: rounding of ~100 additions of doubles (~1e-14 of m v0).
MOMENTUM_TOL = 1e-12
#: measured peaks against the linear, backward-Euler prediction (linear peak x e_num^(1/2)): the
#: sampled maximum misses the true one by <= (omega dt)^2 / 8 and a pair's one-step late onset
#: adds <= (omega dt)^2 / 2 of the energy, both <= 0.2 % at T_c / 50.
PEAK_TOL = 1e-2


@pytest.fixture(scope="module")
def adapter():
    return get_adapter("pybullet")


def run(adapter, info, sc, workdir: Path):
    """Translate, execute and read one scene; fails the test on any engine failure."""
    rec = execute(adapter.translate(sc), info, workdir, timeout=300)
    assert rec.status == "ok", f"{rec.message}\n{rec.log_tail}"
    return adapter.read_results(sc, workdir)


def close_json(got, want, where="settings"):
    """Assert two parsed JSON documents are equal, floats within GOLDEN_RTOL."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(want), f"{where}: keys {sorted(got)} != {sorted(want)}"
        for k in want:
            close_json(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{where}: lengths differ"
        for i, (g, w) in enumerate(zip(got, want)):
            close_json(g, w, f"{where}[{i}]")
    elif isinstance(want, float) and not isinstance(want, bool):
        assert math.isclose(got, want, rel_tol=GOLDEN_RTOL, abs_tol=0.0), f"{where}: {got!r} != {want!r}"
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


# ----------------------------------------------------------------------------- pure translation
@pytest.mark.parametrize("name", GOLDEN_SCENES)
def test_golden_settings(adapter, name):
    sc = load_scenario(name)
    if adapter.support("periodic").level == "unsupported" and any(sc.domain.periodic):
        with pytest.raises(UnsupportedFeatures):
            adapter.translate(sc)
        return
    text = adapter.translate(sc).files[SETTINGS_FILE]
    golden = GOLDEN / f"{name}.settings.json"
    if REGEN:
        golden.parent.mkdir(parents=True, exist_ok=True)
        golden.write_text(text)
    assert golden.exists(), f"{golden} missing: regenerate with DEMXVAL_REGEN_GOLDEN=1 pytest {__file__}"
    close_json(json.loads(text), json.loads(golden.read_text()))


def test_job_is_the_fixed_runner_the_scene_and_the_settings(adapter):
    sc = load_scenario("pair-elastic")
    job = adapter.translate(sc)
    assert set(job.files) == {RUNNER, staged.RULES, "scenario.json", SETTINGS_FILE}
    assert job.files["scenario.json"] == sc.canonical_json()
    assert job.files[RUNNER] == runner_source()
    assert job.argv == ("{engine}", RUNNER, "scenario.json", SETTINGS_FILE)
    assert "probe0.csv" in job.outputs and "done.json" in job.outputs


def test_periodic_scene_is_refused_before_anything_is_written(adapter, tmp_path):
    sc = load_scenario("pair-elastic")
    periodic = sc.with_changes(domain={**sc.domain.model_dump(mode="json"), "periodic": [True, False, True]})
    assert "periodic" in periodic.features()
    workdir = tmp_path / "job"
    with pytest.raises(UnsupportedFeatures) as err:
        execute(adapter.translate(periodic), EngineInfo("pybullet", ("python3",), "?"), workdir)
    assert err.value.features == ["periodic"]
    # write_inputs is the build after the check (translate's, or the harness's once per run)
    assert not workdir.exists()


def test_capabilities_cover_every_feature_name(adapter):
    from demxval.scenarios.model import FEATURES

    assert set(adapter.capabilities) == set(FEATURES)
    assert adapter.support("hertz_mindlin").level == "approximated"
    assert adapter.support("periodic").level == "unsupported"
    assert all(s.reason for s in adapter.capabilities.values() if s.level != "exact")


def settings_of(adapter, sc) -> dict:
    return json.loads(adapter.translate(sc).files[SETTINGS_FILE])


def test_only_what_the_scene_needs(adapter):
    s = settings_of(adapter, load_scenario("pair-elastic"))
    dyn = s["particle_kinds"][0]["dynamics"]
    assert set(dyn) == {"lateralFriction", "restitution", "linearDamping", "angularDamping",
                        "contactStiffness", "contactDamping"}
    assert dyn["contactDamping"] == 0.0 and dyn["restitution"] == 0.0 and s["walls"] == []
    assert math.isclose(dyn["lateralFriction"] ** 2, 0.22, rel_tol=1e-15)
    sc = load_scenario("plane-elastic")
    rolling = sc.with_changes(contact={"friction": 0.22, "rolling": {"coefficient": 0.01}})
    s = settings_of(adapter, rolling)
    assert "rollingFriction" in s["particle_kinds"][0]["dynamics"] and "rollingFriction" in s["walls"][0]["dynamics"]
    wall_kind = next(c for c in s["contact_kinds"] if c["label"] == "p0-w0")
    assert math.isclose(wall_kind["rolling"], 0.01 * 4e-4, rel_tol=1e-12)  # mu_r R* with R* = R for a wall


@pytest.mark.parametrize("name", ["pair-elastic", "plane-elastic", "pair-bidisperse", "pair-damped"])
def test_fit_matches_every_contact_kind_that_occurs(adapter, name):
    s = settings_of(adapter, load_scenario(name))
    present = [c for c in s["contact_kinds"] if c["present"]]
    assert len(present) == 1
    c = present[0]
    assert math.isclose(c["stiffness"], c["stiffness_target"], rel_tol=1e-9)
    assert math.isclose(c["damping"], c["damping_target"], rel_tol=1e-9, abs_tol=0.0) or c["damping_target"] == 0.0
    k_bodies = [s["particle_kinds"][i]["dynamics"]["contactStiffness"] if i < len(s["particle_kinds"])
                else s["walls"][i - len(s["particle_kinds"])]["dynamics"]["contactStiffness"] for i in c["bodies"]]
    assert math.isclose(1.0 / (1.0 / k_bodies[0] + 1.0 / k_bodies[1]), c["stiffness_target"], rel_tol=1e-9)


def test_mapping_formulas():
    m, t_c, v = 3.3e-7, 3.4e-6, 0.2
    k = pybullet_mapping.pybullet_linear_stiffness(m, t_c)
    assert math.isclose(math.pi * math.sqrt(m / k), t_c, rel_tol=1e-14)
    d_ratio, f_ratio = pybullet_mapping.pybullet_hertz_peak_ratios()
    assert round(d_ratio, 3) == 0.937 and round(f_ratio, 3) == 0.854
    delta, force = pybullet_mapping.pybullet_linear_peaks(k, m, v)
    assert math.isclose(0.5 * k * delta**2, 0.5 * m * v**2, rel_tol=1e-14) and math.isclose(force, k * delta)
    zeta = pybullet_mapping.pybullet_damping_ratio(0.9501)
    assert math.isclose(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), 0.9501, rel_tol=1e-14)
    c = pybullet_mapping.pybullet_contact_damping(k, m, zeta)
    assert math.isclose(c / (2 * math.sqrt(k * m)), zeta)
    for wh in (1e-3, 1e-2):  # small steps: e -> exp(-pi omega dt / 2), duration -> pi / omega
        assert math.isclose(pybullet_mapping.pybullet_numerical_restitution(wh), math.exp(-math.pi * wh / 2), rel_tol=wh)
        assert math.isclose(pybullet_mapping.pybullet_numerical_duration(1.0, wh), math.pi, rel_tol=wh**2)
    assert pybullet_mapping.pybullet_body_rolling(0.1, 0.25) == pytest.approx(0.2)
    with pytest.raises(ValueError):
        pybullet_mapping.pybullet_body_rolling(0.1, 0.0)


def test_per_body_fit_is_exact_where_the_scene_allows():
    # one sphere kind (body 0) on one plane (body 1): the phantom 0-0 row fixes the split
    values = pybullet_mapping.pybullet_per_body_values(2, [(0, 0), (0, 1)], [2.0, 3.0], [1e-6, 1.0])
    assert values[0] + values[1] == pytest.approx(3.0, rel=1e-12)
    assert values[0] == pytest.approx(1.0, rel=1e-6)
    assert pybullet_mapping.pybullet_per_body_values(3, [(0, 1)], [0.0], [1.0]) == [0.0, 0.0, 0.0]


# ----------------------------------------------------------------------------- discovery, reading
def test_discovery_reports_unusable_and_missing_interpreters(adapter, monkeypatch):
    monkeypatch.setenv(adapter.env_var, "/nonexistent/python3")
    info = adapter.discover()
    assert not info.available and "not installed" in info.missing and adapter.install_hint in info.missing
    if Path("/usr/bin/python3").exists():
        monkeypatch.setenv(adapter.env_var, "/usr/bin/python3")
        info = adapter.discover()
        if not info.available:  # Debian's python has no pybullet here
            assert "cannot import pybullet" in info.missing and adapter.install_hint in info.missing


def test_missing_output_is_a_read_error(adapter, tmp_path):
    with pytest.raises(ReadError, match="done.json"):
        adapter.read_results(load_scenario("pair-elastic"), tmp_path)


# ----------------------------------------------------------------------------- real runs
def overlap_and_normal_force(sc, res):
    """Overlap [m] and normal contact force on particle 0 [N] per row (pair or sphere-plane)."""
    p0 = res.particle(0)
    x0, f0 = p0[["x", "y", "z"]].to_numpy(), p0[["fx", "fy", "fz"]].to_numpy()
    r0 = sc.particles[0].radius
    if sc.walls:
        w = sc.walls[0]
        return r0 - w.sign * (x0[:, w.axis] - w.offset), f0 @ np.array(w.normal)
    x1 = res.particle(1)[["x", "y", "z"]].to_numpy()
    d = x0 - x1
    dist = np.linalg.norm(d, axis=1)
    return r0 + sc.particles[1].radius - dist, np.einsum("ij,ij->i", f0, d / dist[:, None])


def contact_duration(t, overlap):
    """Time between the interpolated zero crossings of the overlap (one contact in the record)."""
    inside = np.flatnonzero(overlap > 0)
    i0, i1 = inside[0], inside[-1]
    start = t[i0 - 1] + (t[i0] - t[i0 - 1]) * -overlap[i0 - 1] / (overlap[i0] - overlap[i0 - 1])
    end = t[i1] + (t[i1 + 1] - t[i1]) * overlap[i1] / (overlap[i1] - overlap[i1 + 1])
    return end - start


def normal_restitution(sc, res):
    """Rebound over approach normal speed from the first and last rows (free flight)."""
    v0 = res.particle(0)[["vx", "vy", "vz"]].to_numpy()
    if sc.walls:
        n = np.array(sc.walls[0].normal)
        return (v0[-1] @ n) / -(v0[0] @ n)
    v1 = res.particle(1)[["vx", "vy", "vz"]].to_numpy()
    n = np.array(sc.particles[1].position) - np.array(sc.particles[0].position)
    n /= np.linalg.norm(n)
    return ((v1[-1] - v0[-1]) @ n) / ((v0[0] - v1[0]) @ n)


def check_impact(sc, res, record_property):
    """Bounce, force = m dv/dt, duration near the mapped target; report errors against Hertz."""
    kind = next(c for c in res.meta["contact_kinds"] if c["present"])
    t = res.particle(0)["time"].to_numpy()
    overlap, fn = overlap_and_normal_force(sc, res)
    e = normal_restitution(sc, res)
    assert 0.5 < e < 1.0, f"no clean bounce: restitution {e}"
    for i in range(len(sc.particles)):
        p = res.particle(i)
        dv = np.diff(p[["vx", "vy", "vz"]].to_numpy(), axis=0) * sc.particle_mass(i) / sc.dt
        assert np.abs(dv - p[["fx", "fy", "fz"]].to_numpy()[:-1]).max() <= ROUNDOFF_TOL * fn.max()
    # duration: onset and end are each resolved to within a step (a pair's force starts one step
    # after the overlap does); backward Euler lengthens the contact by only (omega dt)^2 / 3
    duration = contact_duration(t, overlap)
    assert abs(duration - kind["hertz_time"]) <= 2 * sc.dt
    e_num = kind["numerical_restitution"]
    assert fn.max() == pytest.approx(kind["linear_f_max"] * math.sqrt(e_num), rel=PEAK_TOL)
    assert overlap.max() == pytest.approx(kind["linear_delta_max"] * math.sqrt(e_num), rel=PEAK_TOL)
    report = {"restitution": e, "restitution_backward_euler": e_num,
              "f_max_vs_hertz": fn.max() / kind["hertz_f_max"] - 1,
              "delta_max_vs_hertz": overlap.max() / kind["hertz_delta_max"] - 1,
              "duration_vs_target": duration / kind["hertz_time"] - 1, "wall_time": res.meta["wall_time"]}
    for key, value in report.items():
        record_property(key, float(value))  # a plain float: pytest-xdist sends properties between processes
    print(sc.meta.name, {k: round(float(v), 5) for k, v in report.items()})
    return report


@pytest.mark.pybullet
def test_pair_elastic_bounces_conserves_momentum_and_lasts_the_hertz_time(adapter, pybullet, tmp_path,
                                                                          record_property):
    sc = load_scenario("pair-elastic")
    res = run(adapter, pybullet, sc, tmp_path)
    assert len(res.particles) == 2 * (sc.n_steps + 1) and res.meta["engine_steps"] == sc.n_steps + 1
    mom = sum(sc.particle_mass(i) * res.particle(i)[["vx", "vy", "vz"]].to_numpy() for i in range(2))
    p_scale = sc.particle_mass(0) * abs(sc.particles[0].velocity[0])
    assert np.abs(mom - mom[0]).max() <= MOMENTUM_TOL * p_scale
    check_impact(sc, res, record_property)


@pytest.mark.pybullet
def test_plane_elastic_bounces_and_lasts_the_hertz_time(adapter, pybullet, tmp_path, record_property):
    sc = load_scenario("plane-elastic")
    res = check_impact(sc, run(adapter, pybullet, sc, tmp_path), record_property)
    # a sphere-plane contact is exactly Bullet's backward Euler (no late onset): 4 digits measured
    assert res["restitution"] == pytest.approx(res["restitution_backward_euler"], rel=1e-3)


@pytest.mark.pybullet
def test_oblique_spinning_impact_friction_torque_and_wall_force(adapter, pybullet, tmp_path):
    base = load_scenario("plane-elastic")
    p0 = base.particles[0].model_dump(mode="json")
    p0.update(velocity=[0.3, -0.2, 0.05], angular_velocity=[0.0, 0.0, 300.0])
    fields = ["position", "velocity", "angular_velocity", "force", "torque"]
    sc = base.with_changes(particles=[p0], probes=[{"kind": "particles", "fields": fields},
                                                   {"kind": "walls", "fields": ["force"], "every": 2}])
    res = run(adapter, pybullet, sc, tmp_path)
    f = res.particles[["fx", "fy", "fz"]].to_numpy()
    v = res.particles[["vx", "vy", "vz"]].to_numpy()
    assert np.abs(np.diff(v, axis=0) * sc.particle_mass(0) / sc.dt - f[:-1]).max() <= ROUNDOFF_TOL * np.abs(f).max()
    lever = np.cross([0.0, -p0["radius"], 0.0], f)  # friction acts at the contact point below the centre
    torque = res.particles[["tx", "ty", "tz"]].to_numpy()
    assert np.abs(torque - lever).max() <= ROUNDOFF_TOL * np.abs(torque).max()
    sliding = np.hypot(f[:, 0], f[:, 2]) / np.where(f[:, 1] > 0, f[:, 1], np.inf)
    assert sliding.max() == pytest.approx(0.22, rel=1e-9)  # Coulomb limit mu = 0.22 while sliding
    wall = res.walls.set_index("step")[["fx", "fy", "fz"]]
    assert list(res.walls["wall"].unique()) == ["floor"]
    np.testing.assert_allclose(wall.to_numpy(), -f[wall.index.to_numpy()], rtol=0, atol=0)


@pytest.mark.pybullet
def test_gravity_and_drag_are_applied_as_body_forces(adapter, pybullet, tmp_path):
    base = load_scenario("plane-elastic")
    sc = base.with_changes(gravity={"acceleration": [0.0, -9.81, 0.0]}, drag={"coefficient": 1e-7})
    res = run(adapter, pybullet, sc, tmp_path)
    m, gamma = sc.particle_mass(0), 1e-7
    travel = 2 * 0.2 * sc.dt  # a sphere-plane contact point exists from the step into overlap
    first_contact = int(np.argmax(res.particles["y"].to_numpy() - 4e-4 <= travel))
    free = res.particles.iloc[:first_contact]  # the approach, before any contact force
    v = free[["vx", "vy", "vz"]].to_numpy()
    want = m * np.array([0.0, -9.81, 0.0]) - gamma * v
    assert np.abs(free[["fx", "fy", "fz"]].to_numpy() - want).max() <= ROUNDOFF_TOL * np.abs(want).max()
    assert np.abs(np.diff(v, axis=0) - sc.dt * want[:-1] / m).max() <= 1e-15  # semi-implicit Euler


@pytest.mark.pybullet
@pytest.mark.parametrize("name", ["pair-elastic", "plane-elastic"])
def test_restitution_follows_backward_euler_over_dt(adapter, pybullet, tmp_path, name, record_property):
    """Measured rebound against (1 + (omega dt)^2)^(-pi / (2 atan(omega dt))) at T_c/25 .. T_c/400.

    Tolerance (omega dt)^2: a pair's free flight into overlap in the step before its contact
    point exists stores up to k (v dt)^2 / 2 of unpaid energy, (omega dt)^2 / 2 of the kinetic one.
    """
    base, rows = load_scenario(name), []
    for n in (25, 50, 100, 200, 400):
        sc = base.with_changes(timestep={"fraction": 1.0 / n, "of": "hertz"})
        res = run(adapter, pybullet, sc, tmp_path / str(n))
        kind = next(c for c in res.meta["contact_kinds"] if c["present"])
        omega_dt = math.pi / kind["steps_per_contact"]
        e = normal_restitution(sc, res)
        assert abs(e - kind["numerical_restitution"]) <= omega_dt**2
        rows.append((n, round(float(e), 5)))
    assert [e for _, e in rows] == sorted(e for _, e in rows)  # less dissipation at smaller dt
    record_property("restitution_vs_steps_per_contact", rows)
    print(name, rows)


@pytest.mark.pybullet
def test_incomplete_output_and_crashed_runner_are_read_errors(adapter, pybullet, tmp_path):
    sc = load_scenario("pair-elastic")
    run(adapter, pybullet, sc, tmp_path / "ok")
    with pytest.raises(ReadError, match="another scene"):
        adapter.read_results(load_scenario("pair-damped"), tmp_path / "ok")
    csv = tmp_path / "ok" / "probe0.csv"
    csv.write_text("".join(csv.read_text().splitlines(keepends=True)[:50]))
    with pytest.raises(ReadError, match="incomplete run"):
        adapter.read_results(sc, tmp_path / "ok")
    job = adapter.translate(sc)
    settings = json.loads(job.files[SETTINGS_FILE])
    settings["particle_kind"] = [0]  # one particle fewer than the scene: the runner must refuse
    bad = type(job)(job.engine, {**job.files, SETTINGS_FILE: json.dumps(settings)}, job.argv, job.outputs)
    rec = execute(bad, pybullet, tmp_path / "bad")
    assert rec.status == "failed" and "does not match" in rec.log_tail
    with pytest.raises(ReadError):
        adapter.read_results(sc, tmp_path / "bad")
