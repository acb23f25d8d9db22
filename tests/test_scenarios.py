"""Scenario format: loading, SI conversion, identity, features, and one test per kind of bad input."""

from __future__ import annotations

import copy
import json
import tomllib

import pytest

from demxval.scenarios import ScenarioError, library_names, library_path, load_scenario, scenario_from_dict
from demxval.scenarios import physics


def base(name: str = "pair-elastic") -> dict:
    return tomllib.loads(library_path(name).read_text())


def problems(mutate, name: str = "pair-elastic") -> str:
    """Apply ``mutate`` to a library scene and return the validation message (must fail)."""
    data = copy.deepcopy(base(name))
    mutate(data)
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, "test")
    return "\n".join(err.value.problems)


def test_library_scenarios_load_and_are_distinct():
    names = library_names()
    assert {"pair-elastic", "pair-damped", "pair-bidisperse", "plane-elastic"} <= set(names)
    hashes = {load_scenario(n).content_hash() for n in names}
    assert len(hashes) == len(names)


def test_unit_strings_become_si_floats():
    sc = load_scenario("pair-elastic")
    glass = sc.material("glass")
    assert glass.youngs_modulus == 65e9 and glass.density == 2500.0
    assert sc.particles[0].radius == pytest.approx(4e-4, rel=1e-15)
    assert sc.particles[0].velocity[0] == pytest.approx(0.1, rel=1e-15)
    assert sc.domain.hi[0] == pytest.approx(2e-3, rel=1e-15)


def test_canonical_json_round_trips_to_the_same_hash():
    sc = load_scenario("plane-elastic")
    again = scenario_from_dict(json.loads(sc.canonical_json()))
    assert again == sc and again.content_hash() == sc.content_hash()


def test_cached_derived_values_stay_out_of_identity_and_follow_changes():
    """dt, the contact times and the canonical JSON are cached on the frozen scene: asking for them
    changes neither its dump, its equality nor its hash, and a changed copy computes its own."""
    sc = load_scenario("pair-elastic")
    fresh = load_scenario("pair-elastic")
    dt, blob = sc.dt, sc.canonical_json()
    assert sc.model_dump(mode="json") == fresh.model_dump(mode="json") and sc == fresh
    assert blob == fresh.canonical_json() and sc.content_hash() == fresh.content_hash()
    half = sc.with_changes(timestep={"fraction": sc.timestep.fraction / 2, "of": sc.timestep.of})
    assert half.dt == pytest.approx(dt / 2, rel=1e-12) and half.content_hash() != sc.content_hash()


def test_hash_changes_with_any_parameter():
    sc = load_scenario("pair-elastic")
    changed = sc.with_changes(contact={"model": "hertz_mindlin", "friction": 0.3})
    assert changed.content_hash() != sc.content_hash()


def test_unit_string_and_number_give_the_same_scene():
    data = base()
    data["materials"][0]["youngs_modulus"] = 65e9
    data["materials"][0]["density"] = 2500
    assert scenario_from_dict(data).content_hash() == load_scenario("pair-elastic").content_hash()


def test_features_list_only_what_the_scene_uses():
    assert load_scenario("pair-elastic").features() == {"sphere", "hertz_mindlin"}
    assert "wall.plane" in load_scenario("plane-elastic").features()
    assert "damping.tensile_allowed" in load_scenario("pair-damped").features()
    assert "polydisperse" in load_scenario("pair-bidisperse").features()


def test_timestep_fraction_of_hertz_time():
    sc = load_scenario("pair-elastic")
    glass = sc.material("glass")
    y = physics.effective_youngs_modulus(65e9, 0.25, 65e9, 0.25)
    m = physics.sphere_mass(4e-4, glass.density)
    t_c = physics.hertz_contact_time(y, 2e-4, m / 2, 0.2)
    assert sc.hertz_time() == pytest.approx(t_c, rel=1e-12)
    assert sc.dt == pytest.approx(0.02 * t_c, rel=1e-12)


def test_paper_restitution_is_its_beta():
    # NOTES.md: beta = 0.0163 is e = 0.9501
    assert physics.beta_from_restitution(0.9501) == pytest.approx(0.0163, abs=5e-5)
    assert physics.restitution_from_beta(physics.beta_from_restitution(0.9501)) == pytest.approx(0.9501)


# ---------------------------------------------------------------------------- bad input
def test_unknown_field_is_named():
    msg = problems(lambda d: d["contact"].update(frictoin=0.3))
    assert "contact.frictoin" in msg and "unknown field" in msg


def test_negative_radius():
    msg = problems(lambda d: d["particles"][1].update(radius="-0.4 mm"))
    assert "particles[1].radius" in msg and "greater than 0" in msg


def test_poisson_ratio_at_one_half():
    msg = problems(lambda d: d["materials"][0].update(poisson_ratio=0.5))
    assert "materials[0].poisson_ratio = 0.5" in msg and "less than 0.5" in msg


def test_missing_material():
    msg = problems(lambda d: d["particles"][0].update(material="steel"))
    assert "particles[0].material = 'steel'" in msg and "glass" in msg


def test_particle_outside_the_box():
    msg = problems(lambda d: d["particles"][0].update(position=[1.9e-3, 0.0, 0.0]))
    assert "particles[0].position" in msg and "outside the domain along x" in msg


def test_overlapping_particles_at_start():
    msg = problems(lambda d: d["particles"][0].update(position=[-3.9e-4, 0.0, 0.0]))
    assert "particles[0] and particles[1] overlap" in msg


def test_particle_overlapping_a_wall():
    msg = problems(lambda d: d["particles"][0].update(position=[0.0, 3e-4, 0.0]), "plane-elastic")
    assert "walls[0]" in msg and "overlaps" in msg


def test_timestep_above_rayleigh_limit_without_stability_study():
    msg = problems(lambda d: d["timestep"].update(fraction=0.5))
    assert "exceeds the Rayleigh time" in msg and "stability_study" in msg


def test_timestep_above_rayleigh_limit_allowed_in_a_stability_study():
    data = base()
    data["timestep"].update(fraction=0.5, stability_study=True)
    assert scenario_from_dict(data).dt > scenario_from_dict(base()).rayleigh_time()


def test_wrong_unit_string():
    msg = problems(lambda d: d["materials"][0].update(youngs_modulus="65 GPa/s"))
    assert "materials[0].youngs_modulus = '65 GPa/s'" in msg and "Pa" in msg


def test_unparseable_unit_string():
    msg = problems(lambda d: d["particles"][0].update(radius="0.4 furlongs per fortnight squared"))
    assert "particles[0].radius" in msg


def test_unitless_string():
    msg = problems(lambda d: d["materials"][0].update(density="2500"))
    assert "materials[0].density" in msg and "no unit" in msg


def test_restitution_above_one():
    msg = problems(lambda d: d["contact"].update(damping={"restitution": 1.2}))
    assert "contact.damping.restitution = 1.2" in msg


def test_negative_friction():
    msg = problems(lambda d: d["contact"].update(friction=-0.1))
    assert "contact.friction = -0.1" in msg


def test_timestep_needs_one_form():
    msg = problems(lambda d: d["timestep"].update(value=1e-9))
    assert "timestep" in msg and "exactly one" in msg


def test_unknown_probe_field():
    msg = problems(lambda d: d["probes"][0].update(fields=["spin"]))
    assert "probes[0]" in msg and "'spin'" in msg and "angular_velocity" in msg


def test_oblique_wall_normal():
    msg = problems(lambda d: d["walls"][0].update(normal=[0, 1, 1]), "plane-elastic")
    assert "walls[0].normal" in msg and "axis-aligned" in msg


def test_wall_normal_to_a_periodic_axis():
    msg = problems(lambda d: d["domain"].update(periodic=[False, True, False]), "plane-elastic")
    assert "walls[0].normal" in msg and "periodic" in msg


def test_empty_domain():
    msg = problems(lambda d: d["domain"].update(hi=[-3e-3, 2e-3, 2e-3]))
    assert "domain.hi[0]" in msg


def test_hertz_timestep_without_any_approach():
    def still(d):
        for p in d["particles"]:
            p["velocity"] = [0.0, 0.0, 0.0]

    msg = problems(still)
    assert "impact_velocity" in msg


def test_missing_section():
    msg = problems(lambda d: d.pop("contact"))
    assert "contact: required field is missing" in msg


def test_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[meta\nname = 1")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "absent.toml")
