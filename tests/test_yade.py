"""YADE adapter: golden settings, mappings, no network socket, real Hertz impacts, failure paths."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import GOLDEN_SCENES

from demxval.adapters import staged
from demxval.adapters.yade import mapping as yade_mapping
from demxval.adapters.base import EngineInfo, ReadError, UnsupportedFeatures, execute
from demxval.adapters.text import CSV_EXACT
from demxval.adapters.yade.adapter import OUTPUTS, RUNNER, YadeAdapter, runner_text, yade_settings
from demxval.metrics.contact import measure_contact
from demxval.scenarios import load_scenario, physics, scenario_from_dict
from demxval.reports.tolerances import HERTZ_PEAKS, RESTITUTION

GOLDEN = Path(__file__).parent / "golden" / "yade"
RUNNER_PATH = Path(__file__).parents[1] / "adapters" / "yade" / "engine_scripts" / RUNNER
REGEN = os.environ.get("DEMXVAL_REGEN_GOLDEN") == "1"
#: closed-form Hertz at dt = T_c/50 (leapfrog; measured 2-3e-4 here)
HERTZ_RTOL = HERTZ_PEAKS.rel
#: restitution of the damped pair: YADE clamps the damped normal force at zero, which alone
#: raises e by 5.3e-4 relative (0.95061 against 0.95010, scipy); discretisation adds ~2e-4
RESTITUTION_RTOL = RESTITUTION.rel
#: Identities that hold to round-off (a few ulps of the quantities involved).
ROUND_OFF = 1e-12


@pytest.fixture
def adapter():
    return YadeAdapter()


def run(adapter, sc, info, workdir, variant=None):
    """Translate, execute, read; the run must succeed."""
    rec = execute(adapter.translate(sc, variant), info, workdir, timeout=300)
    assert rec.status == "ok", f"{rec.message}\n{rec.log_tail}"
    return adapter.read_results(sc, workdir)


def at_dt_fraction(name: str, k: int):
    """A library scene with dt = T_c / k."""
    return load_scenario(name).with_changes(timestep={"fraction": 1.0 / k, "of": "hertz"})


def hertz_closed_form(sc):
    """(F_max, delta_max, t_c) of the scene's head-on impact from physics.hertz_*."""
    p = sc.particles
    m = sc.material(p[0].material)
    other = sc.material(sc.walls[0].material if sc.walls else p[1].material)
    y = physics.effective_youngs_modulus(m.youngs_modulus, m.poisson_ratio, other.youngs_modulus, other.poisson_ratio)
    if sc.walls:
        r, ms, v = p[0].radius, sc.particle_mass(0), float(np.linalg.norm(p[0].velocity))
    else:
        r = physics.effective_radius(p[0].radius, p[1].radius)
        ms = physics.effective_mass(sc.particle_mass(0), sc.particle_mass(1))
        v = float(np.linalg.norm(np.subtract(p[0].velocity, p[1].velocity)))
    d = physics.hertz_max_overlap(y, r, ms, v)
    return physics.hertz_force(y, r, d), d, physics.hertz_contact_time(y, r, ms, v)


def gravity_drag_scene():
    """One bead in free flight with gravity and drag (no contact)."""
    data = json.loads(load_scenario("pair-elastic").canonical_json())
    data["particles"] = data["particles"][:1]
    data["gravity"] = {"acceleration": [0.0, -9.81, 0.0]}
    data["drag"] = {"coefficient": 1e-7}
    data["timestep"] = {"value": 1e-7}
    data["run"] = {"duration": 1e-5}
    return load_scenario_dict(data)


def load_scenario_dict(data):
    return scenario_from_dict(data, "test")


# ----------------------------------------------------------------------------- golden settings
@pytest.mark.parametrize("name", GOLDEN_SCENES)
def test_golden_settings(adapter, name):
    text = adapter.write_inputs(load_scenario(name)).files["settings.json"]
    golden = GOLDEN / f"{name}.settings.json"
    if REGEN:
        golden.parent.mkdir(parents=True, exist_ok=True)
        golden.write_text(text)
    assert golden.exists(), f"{golden} missing: regenerate with DEMXVAL_REGEN_GOLDEN=1 pytest {__file__}"
    assert text == golden.read_text(), f"settings of {name} differ from {golden} (DEMXVAL_REGEN_GOLDEN=1 accepts)"


def test_job_is_the_fixed_runner_plus_data(adapter):
    sc = load_scenario("pair-damped")
    job = adapter.write_inputs(sc)
    assert set(job.files) == {RUNNER, staged.RULES, "scenario.json", "settings.json"}
    assert job.files[RUNNER] == runner_text() == RUNNER_PATH.read_text()
    assert job.files["scenario.json"] == sc.canonical_json()
    assert job.argv == ("{engine}", RUNNER, "scenario.json", "settings.json")
    assert job.env == {"OMP_NUM_THREADS": "1"}
    settings = json.loads(job.files["settings.json"])
    assert settings["dt"] == sc.dt and settings["n_steps"] == sc.n_steps  # repr round-trips


def test_minimal_scene_settings_have_no_optional_entries(adapter):
    settings = json.loads(adapter.write_inputs(load_scenario("pair-elastic")).files["settings.json"])
    assert set(settings) == {"format", "dt", "n_steps", "friction_angle", "collider", "record", "output"}
    assert settings["collider"] == {"verlet_dist": 0.0}
    assert settings["friction_angle"] == math.atan(0.22)


def test_optional_entries_appear_only_when_used():
    sc = gravity_drag_scene()
    s = yade_settings(sc)
    assert s["gravity"] == [0.0, -9.81, 0.0] and "walls" not in s and "damping" not in s
    (group,) = s["drag"]
    assert group["ids"] == [0]
    assert 6 * math.pi * group["nu"] * sc.particles[0].radius == pytest.approx(1e-7, rel=1e-15)
    v0, m = sc.particles[0].velocity, sc.particle_mass(0)
    assert s["initial_velocities"][0][1] == v0[1] - 0.5 * sc.dt * (-9.81 - 1e-7 * v0[1] / m)
    plane = yade_settings(load_scenario("plane-elastic"))
    (wall,) = plane["walls"]
    assert (wall["axis"], wall["position"], wall["material"]) == (1, 0.0, "glass")
    assert plane["wall_geometry"] == {"hertzian": True}
    assert all(v[1] == 0.0 for v in wall["vertices"])


def test_damping_entries_mapped_and_native():
    sc = load_scenario("pair-damped")
    beta = physics.beta_from_restitution(0.9501)
    betan = math.sqrt(5 / 6) * beta
    assert yade_settings(sc)["damping"] == {"betan": betan, "betas": betan}
    assert yade_settings(sc, "native")["damping"] == {"en": 0.9501, "es": 0.9501}
    native = YadeAdapter().translate(sc, "native_damping").files["settings.json"]
    assert json.loads(native)["damping"] == {"en": 0.9501, "es": 0.9501}
    with pytest.raises(ValueError, match="no variant"):
        YadeAdapter().translate(sc, "tsuji")


def test_drag_groups_per_radius_give_gamma_exactly():
    data = json.loads(load_scenario("pair-bidisperse").canonical_json())
    data["drag"] = {"coefficient": 1e-7}
    sc = load_scenario_dict(data)
    groups = yade_settings(sc)["drag"]
    assert [g["ids"] for g in groups] == [[0], [1]]
    for g in groups:
        r = sc.particles[g["ids"][0]].radius
        assert 6 * math.pi * g["nu"] * r == pytest.approx(1e-7, rel=1e-15)


def test_unsupported_features_are_refused_before_writing(adapter):
    data = json.loads(load_scenario("pair-elastic").canonical_json())
    data["contact"]["rolling"] = {"coefficient": 0.01}
    with pytest.raises(UnsupportedFeatures, match="rolling.constant_directional_torque"):
        adapter.translate(load_scenario_dict(data))


def test_tensile_allowed_is_flagged_approximated(adapter):
    approx = adapter.check(load_scenario("pair-damped"))
    assert list(approx) == ["damping.tensile_allowed"]
    assert "clamps" in approx["damping.tensile_allowed"].reason


# ----------------------------------------------------------------------------- mappings
def test_mapping_formulas():
    e = 0.9501
    assert yade_mapping.yade_betan(e) == pytest.approx(0.014872032855259636, rel=1e-12)
    assert yade_mapping.yade_betas(e) == yade_mapping.yade_betan(e)
    assert yade_mapping.yade_betan(1.0) == 0.0
    assert yade_mapping.yade_friction_angle(0.22) == math.atan(0.22)
    assert yade_mapping.yade_drag_nu(1e-7, 4e-4) * 6 * math.pi * 4e-4 == pytest.approx(1e-7, rel=1e-15)
    r_wall = yade_mapping.yade_plane_effective_radius(4e-4, hertzian=False, shape="wall")
    assert r_wall == pytest.approx(2e-4, rel=1e-15)
    assert yade_mapping.yade_plane_effective_radius(4e-4, hertzian=False) == pytest.approx(8e-4 / 3, rel=1e-15)
    assert yade_mapping.yade_plane_effective_radius(4e-4) == pytest.approx(4e-4 * (1 - 1e-8), rel=1e-15)
    v_half = yade_mapping.yade_initial_half_step_velocity(0.1, -9.81, 1e-7)
    assert yade_mapping.yade_full_step_velocity(v_half, -9.81, 1.0, 1e-7) == pytest.approx(0.1, rel=1e-15)


def test_plane_facet_covers_the_domain():
    sc = load_scenario("plane-elastic")
    verts = np.array(yade_mapping.yade_plane_facet(1, sc.domain.lo, sc.domain.hi))
    assert np.all(verts[:, 1] == 0.0)
    centre = verts.mean(axis=0)  # equilateral: incentre = centroid
    side = np.linalg.norm(verts[1] - verts[0])
    r_in = side / (2 * math.sqrt(3))
    lo, hi = sc.domain.lo, sc.domain.hi
    corners = [(x, 0.0, z) for x in (lo[0], hi[0]) for z in (lo[2], hi[2])]
    assert max(np.linalg.norm(np.subtract(c, centre)) for c in corners) < r_in / 50


# ----------------------------------------------------------------------------- reading
def test_missing_or_garbled_output_is_a_read_error(adapter, tmp_path):
    sc = load_scenario("pair-elastic")
    with pytest.raises(ReadError, match="did not complete"):
        adapter.read_results(sc, tmp_path)
    (tmp_path / OUTPUTS["done"]).write_text(json.dumps({"steps": sc.n_steps, "dt": sc.dt * 2}))
    with pytest.raises(ReadError, match="ran at dt"):
        adapter.read_results(sc, tmp_path)
    (tmp_path / OUTPUTS["done"]).write_text(json.dumps({"steps": sc.n_steps, "dt": sc.dt}))
    with pytest.raises(ReadError, match="missing"):
        adapter.read_results(sc, tmp_path)
    (tmp_path / OUTPUTS["particles"]).write_text("step,id,x\n0,0,1.0\n")
    with pytest.raises(ReadError, match="columns"):
        adapter.read_results(sc, tmp_path)
    (tmp_path / OUTPUTS["done"]).write_text("{not json")
    with pytest.raises(ReadError, match="not JSON"):
        adapter.read_results(sc, tmp_path)


# ----------------------------------------------------------------------------- discovery, failures
def test_bad_interpreter_is_not_installed_or_unusable(monkeypatch):
    monkeypatch.setenv("DEMXVAL_YADE_PYTHON", "/nonexistent/python3")
    info = YadeAdapter().discover()
    assert not info.available and info.missing.startswith("not installed")
    assert "apt-get install -y yade" in info.missing
    monkeypatch.setenv("DEMXVAL_YADE_PYTHON", shutil.which("false") or "/bin/false")
    info = YadeAdapter().discover()
    assert not info.available and info.missing.startswith("found but unusable")


def test_bad_interpreter_run_is_failed_not_an_exception(adapter, tmp_path):
    job = adapter.translate(load_scenario("pair-elastic"))
    rec = execute(job, EngineInfo("yade", ("/nonexistent/python3",)), tmp_path / "a")
    assert rec.status == "failed" and "could not start" in rec.message
    rec = execute(job, EngineInfo("yade", (shutil.which("false") or "/bin/false",)), tmp_path / "b")
    assert rec.status == "failed" and rec.returncode != 0
    with pytest.raises(ReadError):
        adapter.read_results(load_scenario("pair-elastic"), tmp_path / "b")


def test_runner_refuses_python_sockets(tmp_path):
    """The runner's audit hook makes a Python-level network socket raise (subprocess: hooks stay)."""
    rules = RUNNER_PATH.parents[2] / "engine_scripts"  # stage_rules.py, copied beside the runner in a job
    code = (f"import runpy, sys; sys.path.insert(0, {str(rules)!r}); "
            f"m = runpy.run_path({str(RUNNER_PATH)!r}); m['forbid_network'](); "
            "import socket; socket.socket(socket.AF_INET, socket.SOCK_STREAM)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                          timeout=60)
    assert proc.returncode != 0 and "opens no network socket" in proc.stderr


@pytest.mark.yade
def test_discovery_reports_the_version(yade):
    assert re.fullmatch(r"\d{4}\.\d{2}\w*", yade.version), yade.version


@pytest.mark.yade
def test_runner_failure_exits_nonzero_with_traceback(yade, adapter, tmp_path):
    job = adapter.translate(load_scenario("pair-elastic"))
    bad = job.files["settings.json"].replace("demxval-yade-settings/1", "x")
    files = dict(job.files, **{"settings.json": bad})
    rec = execute(dataclasses.replace(job, files=files), yade, tmp_path)
    assert rec.status == "failed" and rec.returncode != 0
    assert "Traceback" in rec.log_tail and "settings format" in rec.log_tail
    assert not (tmp_path / OUTPUTS["done"]).exists()


# ----------------------------------------------------------------------------- no network socket
NET_CALL = re.compile(r"^(?:\d+\s+)?(socket|bind|listen|accept4?|connect)\((.*)$")


def network_offences(trace: str) -> list[str]:
    """strace lines that open a non-Unix socket, connect outside AF_UNIX, or bind/listen/accept.

    Allowed: glibc's client lookups of the user database over a Unix socket (``socket(AF_UNIX``
    + ``connect`` to nscd), which cannot make the process reachable.
    """
    bad = []
    for line in trace.splitlines():
        m = NET_CALL.match(line.strip())
        if not m:
            continue
        call, args = m.groups()
        unix = args.startswith("AF_UNIX") if call == "socket" else "sa_family=AF_UNIX" in args
        if call in ("socket", "connect") and unix:
            continue
        bad.append(line)
    return bad


#: What strace saw when /usr/bin/yade was run once (in `unshare -n`, killed at once): the
#: detector must flag it.
YADE_LAUNCHER_TRACE = """\
16529 socket(AF_UNIX, SOCK_STREAM|SOCK_CLOEXEC|SOCK_NONBLOCK, 0) = 3
16529 connect(3, {sa_family=AF_UNIX, sun_path="/var/run/nscd/socket"}, 110) = -1 ENOENT (No such file or directory)
16529 socket(AF_INET, SOCK_STREAM|SOCK_CLOEXEC, IPPROTO_IP) = 4
16529 bind(4, {sa_family=AF_INET, sin_port=htons(9000), sin_addr=inet_addr("0.0.0.0")}, 16) = 0
16529 listen(4, 5)                      = 0
16529 socket(AF_INET, SOCK_STREAM|SOCK_CLOEXEC, IPPROTO_IP) = 5
16529 bind(5, {sa_family=AF_INET, sin_port=htons(21000), sin_addr=inet_addr("0.0.0.0")}, 16) = 0
16529 listen(5, 5)                      = 0
"""


def test_socket_detector_catches_the_yade_launcher():
    bad = network_offences(YADE_LAUNCHER_TRACE)
    assert len(bad) == 6 and all("AF_INET" in b or "listen" in b for b in bad)
    assert network_offences("\n".join(YADE_LAUNCHER_TRACE.splitlines()[:2])) == []


def strace_prefix(trace: Path) -> tuple[str, ...]:
    """strace argv that follows every thread and child; skip (fail under CI) if it cannot trace."""
    exe = shutil.which("strace")
    ok = exe and subprocess.run([exe, "-f", "-o", os.devnull, "true"], capture_output=True).returncode == 0
    if not ok:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("strace is required under CI to prove YADE opens no socket: "
                        "apt-get install -y strace")
        pytest.skip("strace missing or not permitted (apt-get install -y strace)")
    calls = "trace=execve,socket,bind,listen,accept,accept4,connect"
    return (exe, "-f", "-qq", "-e", calls, "-o", str(trace))


@pytest.mark.yade
def test_yade_run_and_probe_open_no_socket(yade, adapter, tmp_path):
    trace = tmp_path / "run.strace"
    traced = EngineInfo("yade", strace_prefix(trace) + yade.argv, yade.version)
    rec = execute(adapter.translate(load_scenario("plane-elastic")), traced, tmp_path / "run")
    assert rec.status == "ok", rec.log_tail
    text = trace.read_text()
    assert "execve(" in text, "strace did not trace the engine"
    assert network_offences(text) == []
    probe_trace = tmp_path / "probe.strace"
    assert adapter.probe_version(strace_prefix(probe_trace) + yade.argv) == yade.version
    assert network_offences(probe_trace.read_text()) == []


# ----------------------------------------------------------------------------- real runs
@pytest.mark.yade
@pytest.mark.parametrize("name", ["pair-elastic", "plane-elastic"])
def test_elastic_impact_matches_closed_form_hertz(yade, adapter, tmp_path, name):
    sc = at_dt_fraction(name, 50)
    res = run(adapter, sc, yade, tmp_path)
    m = measure_contact(sc, res)
    f_max, d_max, t_c = hertz_closed_form(sc)
    for key, ref in [("max_normal_force", f_max), ("max_overlap", d_max), ("contact_duration", t_c)]:
        assert m[key].value == pytest.approx(ref, rel=HERTZ_RTOL), key


@pytest.mark.yade
def test_rows_hold_positions_and_the_forces_computed_from_them(yade, adapter, tmp_path):
    """Row n: |F(n)| is Hertz of the overlap of x(n), and x(n+1) - x(n) = v(n) dt + F(n) dt^2 / 2m."""
    sc = load_scenario("pair-elastic")
    res = run(adapter, sc, yade, tmp_path)
    p0, p1 = res.particle(0), res.particle(1)
    assert list(p0["step"]) == list(range(sc.n_steps + 1))
    assert np.allclose(p0["time"], p0["step"] * sc.dt, rtol=1e-15)
    d = 8e-4 - (p1["x"] - p0["x"]).to_numpy()
    touching = d > 0
    assert touching.sum() > 40 and np.all(p0["fx"].to_numpy()[~touching] == 0.0)
    # overlap implied by the force, against the overlap of the same row's positions; the overlap is a
    # difference of ~8e-4 m coordinates, so its own round-off is ~ulp(8e-4 m) = 1e-19 m
    k = 4.0 / 3.0 * physics.effective_youngs_modulus(65e9, 0.25, 65e9, 0.25) * math.sqrt(2e-4)
    d_force = (-p0["fx"].to_numpy()[touching] / k) ** (2.0 / 3.0)
    assert np.allclose(d_force, d[touching], rtol=ROUND_OFF, atol=1e-18)
    dx = np.diff(p0["x"].to_numpy())
    step = (p0["vx"] * sc.dt + 0.5 * p0["fx"] / sc.particle_mass(0) * sc.dt**2).to_numpy()[:-1]
    assert np.allclose(dx, step, rtol=0, atol=ROUND_OFF * 4e-4)
    assert res.meta["velocity_staggering"].startswith("full step")


@pytest.mark.yade
def test_gravity_and_drag_follow_velocity_verlet(yade, adapter, tmp_path):
    """Free flight: forces are m g - gamma v(n-1/2), and positions obey velocity Verlet exactly."""
    sc = gravity_drag_scene()
    res = run(adapter, sc, yade, tmp_path)
    raw = pd.read_csv(tmp_path / OUTPUTS["particles"], **CSV_EXACT)
    m = sc.particle_mass(0)
    assert np.allclose(raw["fy"], m * -9.81 - 1e-7 * raw["vy_half"], rtol=ROUND_OFF, atol=0)
    assert np.allclose(raw["fx"], -1e-7 * raw["vx_half"], rtol=ROUND_OFF, atol=0)
    p = res.particle(0)
    # v(0) comes back from the leapfrog start up to the drag's second-order term, ~ (gamma dt / m)^2
    assert p["vx"][0] == pytest.approx(0.1, rel=1e-12) and p["vy"][0] == pytest.approx(0.0, abs=1e-13)
    dy = np.diff(p["y"].to_numpy())
    step = (p["vy"] * sc.dt + 0.5 * p["fy"] / m * sc.dt**2).to_numpy()[:-1]
    assert np.allclose(dy, step, rtol=0, atol=1e-20)


@pytest.mark.yade
def test_wall_probe_sees_the_reaction(yade, adapter, tmp_path):
    data = json.loads(load_scenario("plane-elastic").canonical_json())
    data["probes"].append({"kind": "walls", "fields": ["force"], "every": 2})
    sc = load_scenario_dict(data)
    res = run(adapter, sc, yade, tmp_path)
    w = res.walls
    assert set(w["wall"]) == {"floor"} and list(w["step"]) == list(range(0, sc.n_steps + 1, 2))
    fp = res.particle(0).set_index("step").loc[w["step"], "fy"].to_numpy()
    assert fp.max() > 0.1 and np.allclose(w["fy"].to_numpy(), -fp, rtol=ROUND_OFF, atol=0)


@pytest.mark.yade
def test_plane_contact_point_is_at_mid_overlap(yade, adapter, tmp_path):
    """Oblique impact on a plane: torque = (R - delta/2) x tangential force, as in LIGGGHTS."""
    data = json.loads(load_scenario("plane-oblique").canonical_json())
    data["probes"][0]["fields"] = ["position", "force", "torque"]
    sc = load_scenario_dict(data)
    p = run(adapter, sc, yade, tmp_path).particle(0)
    r = sc.particles[0].radius
    d = (r - p["y"]).to_numpy()
    touching = d > 0
    assert touching.sum() > 40 and np.abs(p["fx"].to_numpy()[touching]).max() > 1e-3
    arm = r - 0.5 * d[touching]
    tz, fx = p["tz"].to_numpy()[touching], p["fx"].to_numpy()[touching]
    assert np.allclose(tz, arm * fx, rtol=ROUND_OFF, atol=0)


@pytest.mark.yade
def test_damped_pair_restitution_with_the_explicit_mapping(yade, tmp_path):
    sc = load_scenario("pair-damped")
    e = {}
    for mode, variant in (("mapped", None), ("native", "native_damping")):
        res = run(YadeAdapter(), sc, yade, tmp_path / mode, variant)
        assert ("en" in res.meta["engine_parameters"]["damping"]) == (variant is not None)
        e[mode] = measure_contact(sc, res)["normal_restitution"].value
    print(f"\nYADE restitution at e = 0.9501, dt = T_c/50: mapped betan {e['mapped']:.6f}, "
          f"native en {e['native']:.6f}")
    assert e["mapped"] == pytest.approx(0.9501, rel=RESTITUTION_RTOL)
    assert e["mapped"] > 0.9501  # the clamp removes the attractive tail: less energy lost
    assert e["native"] < e["mapped"]  # Thornton's fit damps 5 % more
