"""A scenario file is untrusted input (issue 13): each way a hostile scene broke validation, refused
quickly with a message that names the field, and what already held kept so."""

from __future__ import annotations

import copy
import subprocess
import sys
import time
import tomllib

import pytest

from demxval.adapters.lammps import mapping as lammps_mapping
from demxval.adapters.liggghts import mapping as liggghts_mapping
from demxval.adapters.text import num
from demxval.scenarios import ScenarioError, library_path, scenario_from_dict
from demxval.scenarios.units import to_si

#: a refusal is immediate; this is generous for a loaded 2-core machine
QUICK = 2.0


def base(name: str = "pair-elastic") -> dict:
    return tomllib.loads(library_path(name).read_text())


def set_path(data: dict, path: tuple, value) -> dict:
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return data


def refused(name: str, path: tuple, value) -> str:
    """The problems of library scene ``name`` with ``path`` set to ``value`` (must be refused, quickly)."""
    data = set_path(copy.deepcopy(base(name)), path, value)
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, "test", library_path(name).parent)
    assert time.perf_counter() - t0 < QUICK
    return "\n".join(err.value.problems)


def validate_in_subprocess(tmp_path, text: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    """``demxval validate`` on a scenario file in its own process, killed after ``timeout`` s (a hang
    in pint's C code cannot be interrupted from Python)."""
    path = tmp_path / "scene.toml"
    path.write_text(text)
    try:
        return subprocess.run([sys.executable, "-m", "demxval.cli", "validate", str(path)], capture_output=True,
                              text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"demxval validate still running after {timeout:g} s")


# ----------------------------------------------------------------------------- issue item 1
@pytest.mark.parametrize("radius", ["9**9**9 mm", "10**10**8 mm"])
def test_exponent_towers_are_refused_at_once(tmp_path, radius):
    text = library_path("pair-elastic").read_text().replace('radius = "0.4 mm"', f'radius = "{radius}"', 1)
    t0 = time.perf_counter()
    proc = validate_in_subprocess(tmp_path, text)
    assert proc.returncode == 1, proc.stderr
    assert f"particles[0].radius = '{radius}'" in proc.stderr and "a number, then units" in proc.stderr
    assert time.perf_counter() - t0 < 20


# ----------------------------------------------------------------------------- issue item 2
def test_long_unit_strings_are_refused_in_bounded_time(tmp_path):
    text = library_path("pair-elastic").read_text().replace('radius = "0.4 mm"', f'radius = "0.4 mm{"a" * 100_000}"', 1)
    proc = validate_in_subprocess(tmp_path, text, timeout=20)
    assert proc.returncode == 1 and "too long for a length" in proc.stderr
    assert len(proc.stderr) < 2000  # the 100 kB value is not echoed


@pytest.mark.parametrize("text", ["0.4 mm # x", '"x" 0.4 mm', "0.4 mm)", "0.4 mm mm2 (", "0.4 mm\nx", "1 2 mm",
                                  "0x10 mm", "1_000 mm", "nan mm", "inf mm", "1e400 mm", "mm", "0.4 m**99"])
def test_junk_around_a_unit_is_refused(text):
    with pytest.raises(ValueError):
        to_si(text, "length")


@pytest.mark.parametrize("text, si", [("0.4 mm", 4e-4), ("2500 kg/m^3", 2500.0), ("1e-7 kg/s", 1e-7), ("6 us", 6e-6),
                                      ("65 GPa", 65e9), ("-0.1 m/s", -0.1), ("9.81 m/s**2", 9.81), ("2 rad/s", 2.0),
                                      ("5 Hz", 5.0), ("1 kg*m^-3", 1.0), ("3 m s^-1", 3.0), (" 55 kPa ", 55e3)])
def test_what_held_unit_strings_still_read(text, si):
    kind = {"mm": "length", "kg/m^3": "density", "kg/s": "damping", "us": "time", "GPa": "pressure", "m/s": "velocity",
            "m/s**2": "acceleration", "rad/s": "angular_velocity", "Hz": "frequency", "kg*m^-3": "density",
            "m s^-1": "velocity", "kPa": "pressure"}[text.strip().split(" ", 1)[1]]
    assert to_si(text, kind) == pytest.approx(si, rel=1e-15)


# ----------------------------------------------------------------------------- issue item 7
NON_FINITE = [float("inf"), float("-inf"), float("nan"), 1e400, "nan m/s", "inf m/s", "1e400 m/s"]


@pytest.mark.parametrize("name, path", [
    ("pair-elastic", ("particles", 0, "velocity", 0)),
    ("pair-spin", ("particles", 0, "angular_velocity", 1)),
    ("plane-elastic", ("walls", 0, "point", 1)),
    ("pair-elastic", ("contact", "friction")),
    ("oedo-smoke-55kpa", ("drag", "coefficient")),
    ("pair-elastic", ("domain", "hi", 0)),
    ("oedo-smoke-55kpa", ("stages", 1, "walls", "top", "servo", "stress")),
    ("oedo-smoke-55kpa", ("stages", 1, "walls", "top", "servo", "gain")),
    ("oedo-smoke-55kpa", ("stages", 0, "walls", "top", "motion", "velocity")),
    ("oedo-smoke-55kpa", ("stages", 1, "until", "mean_speed")),
    ("oedo-smoke-55kpa", ("stages", 1, "until", "stress_error")),
    ("pair-elastic", ("materials", 0, "youngs_modulus")),
    ("pair-elastic", ("timestep", "fraction")),
])
@pytest.mark.parametrize("value", NON_FINITE)
def test_inf_and_nan_are_refused_everywhere(name, path, value):
    field = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")
    assert field in refused(name, path, value)


def test_gravity_inf_is_refused():
    data = base()
    data["gravity"] = {"acceleration": [0.0, float("-inf"), 0.0]}
    with pytest.raises(ScenarioError, match=r"gravity.acceleration\[1\] = -inf"):
        scenario_from_dict(data)


@pytest.mark.parametrize("make", [
    lambda: liggghts_mapping.liggghts_servo_velocity_expression("s", float("nan"), 1e-5, 0.1),
    lambda: liggghts_mapping.liggghts_servo_velocity_expression("s", 55e3, float("inf"), 0.1),
    lambda: liggghts_mapping.liggghts_wall_stress_expression("f", 1.0, float("inf")),
    lambda: liggghts_mapping.liggghts_motion_velocity_expression(float("nan"), 0.0, None, 1e-7, "0"),
    lambda: liggghts_mapping.liggghts_clamp_expression("x", float("inf")),
    lambda: lammps_mapping.lammps_servo_velocity_expression("s", float("nan"), 1e-5, 0.1),
    lambda: lammps_mapping.lammps_wall_stress_expression("f", -1.0, float("nan")),
    lambda: lammps_mapping.lammps_motion_expression(float("inf"), 0.0, None, "t"),
    lambda: lammps_mapping.lammps_motion_expression(0.0, 1e-5, float("inf"), "t"),
])
def test_staged_wall_formulas_go_through_the_finite_formatter(make):
    with pytest.raises(ValueError, match="non-finite"):
        make()


def test_the_formatter_is_the_shortest_round_trip():
    assert num(0.1) == "0.1" and num(65e9) == "65000000000.0" and float(num(1 / 3)) == 1 / 3


@pytest.mark.parametrize("name, path, value, expected", [
    ("pair-elastic", ("contact", "friction"), True, "contact.friction = True: expected a number"),
    ("pair-elastic", ("materials", 0, "poisson_ratio"), "0.25", "materials[0].poisson_ratio = '0.25'"),
    ("pair-elastic", ("probes", 0, "every"), True, "probes[0].every = True: Input should be a valid integer"),
    ("pair-elastic", ("probes", 0, "every"), 2.0, "probes[0].every = 2.0: Input should be a valid integer"),
    ("pair-elastic", ("probes", 0, "every"), 10**30, "probes[0].every = 1000000000000000000000000000000: Input should "
                                                     "be less than or equal to 2147483647"),
    ("pair-elastic", ("timestep", "stability_study"), 1, "timestep.stability_study = 1: Input should be a valid boolean"),
    ("oedo-smoke-55kpa", ("domain", "periodic", 0), 1, "domain.periodic[0] = 1: Input should be a valid boolean"),
    ("oedo-smoke-55kpa", ("particle_sets", 0, "count"), 200.0, "particle_sets[0].count = 200.0: Input should be a "
                                                               "valid integer"),
    ("oedo-smoke-55kpa", ("particle_sets", 0, "seed"), True, "particle_sets[0].seed = True"),
    ("oedo-smoke-55kpa", ("stages", 1, "record_every"), 10**30, "stages[1].record_every = 1000000000000000000000000000000"),
    ("oedo-smoke-55kpa", ("stages", 1, "until", "check_every"), 1.5, "stages[1].until.check_every = 1.5"),
])
def test_wrong_types_are_not_coerced(name, path, value, expected):
    assert expected in refused(name, path, value)


@pytest.mark.parametrize("name, path, value, expected", [
    ("pair-elastic", ("run", "duration"), 1e300, "run.duration = 1e+300: 1e+300 is out of range"),
    ("pair-elastic", ("run", "duration"), 1e20, "run.duration = 1e+20 s is 1.47e+27 steps"),
    ("oedo-smoke-55kpa", ("stages", 1, "duration"), "1e9 s", "stages[1].duration = 1000000000.0 s is"),
    ("pair-elastic", ("timestep", "impact_velocity"), "1e200 m/s", "timestep.impact_velocity = '1e200 m/s'"),
    ("oedo-smoke-55kpa", ("particle_sets", 0, "max_attempts"), 10**12, "particle_sets[0].max_attempts = 1000000000000: "
                                                                       "Input should be less than or equal to 10000"),
    ("oedo-smoke-55kpa", ("particle_sets", 0, "count"), 10**7, "particle_sets[0].count = 10000000: Input should be "
                                                               "less than or equal to 100000"),
])
def test_absurd_counts_name_the_field(name, path, value, expected):
    assert expected in refused(name, path, value)


def test_records_are_bounded():
    data = base()
    data["run"]["duration"] = "0.1 s"  # 1.5e6 steps at dt = T_c/50: fine, but not a record per step
    msg = "\n".join(pytest.raises(ScenarioError, scenario_from_dict, data).value.problems)
    assert "probes[0].every = 1:" in msg and "record less often" in msg


def test_crowded_particle_set_with_many_attempts_fails_quickly():
    data = set_path(base("oedo-smoke-55kpa"), ("particle_sets", 0, "count"), 100_000)
    data["particle_sets"][0]["max_attempts"] = 10_000
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match=r"particle_sets\[0\]: could place only"):
        scenario_from_dict(data)
    assert time.perf_counter() - t0 < 10 * QUICK


@pytest.mark.parametrize("path, value", [(("meta", "description"), "x" * 100_000),
                                         (("meta", "assumptions"), ["x"] * 1000),
                                         (("meta", "assumptions"), ["x" * 5000])])
def test_string_lengths_are_capped(path, value):
    msg = refused("pair-elastic", path, value)
    assert f"meta.{path[1]}" in msg and len(msg) < 500
