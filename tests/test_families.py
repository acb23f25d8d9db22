"""Families: one file expanding into members over values or ranges of fields and named parameters."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from demxval.cli import main
from demxval.scenarios import ScenarioError, library_path, load_scenario, load_scenarios, scenarios_from_dict
from demxval.scenarios.families import MAX_MEMBERS, range_values, Range
from demxval.scenarios.fields import field_unit, parse_path, set_path
from demxval.scenarios.model import Scenario

SCENES = Path(__file__).parent / "scenes"


def floor() -> dict:
    return tomllib.loads((SCENES / "rigid-floor.toml").read_text())


def family(*vary, **extra) -> dict:
    data = floor()
    data["contact"]["damping"] = {"restitution": 0.5}
    data["family"] = {"vary": list(vary), **extra}
    return data


def test_restitution_family_from_a_file(tmp_path):
    path = tmp_path / "e.toml"
    path.write_text('[family]\nname = "drop"\n[[family.vary]]\nfield = "contact.damping.restitution"\n'
                    'values = [0.0, 0.3, 1.0]\nlabel = "e"\n\n' + (SCENES / "rigid-floor.toml").read_text()
                    + '\n[contact.damping]\nrestitution = 0.5\n')
    members = load_scenarios(path)
    assert [m.meta.name for m in members] == ["drop-e0", "drop-e0.3", "drop-e1"]
    assert [m.contact.damping.restitution for m in members] == [0.0, 0.3, 1.0]
    tag = members[1].meta.family
    assert tag.name == "drop" and tag.swept[0].name == "contact.damping.restitution" and tag.swept[0].value == 0.3
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert "is a family of scenes" in str(err.value)


def test_ranges_linear_step_log_and_units():
    assert range_values(Range(start=0.1, stop=0.5, num=5)) == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])
    assert range_values(Range(start=5, stop=85, step=20)) == pytest.approx([5, 25, 45, 65, 85])
    assert range_values(Range(start=1e-3, stop=1e-1, num=3, spacing="log")) == pytest.approx([1e-3, 1e-2, 1e-1])
    assert range_values(Range(start="1 GPa", stop="100 GPa", num=2)) == ["1.0 GPa", "100.0 GPa"]
    members = scenarios_from_dict(family({"field": "materials[0].youngs_modulus",
                                          "range": {"start": "100 GPa", "stop": "300 GPa", "num": 3}}))
    assert [m.materials[0].youngs_modulus for m in members] == [100e9, 200e9, 300e9]
    assert members[0].meta.family.swept[0].unit == "Pa" and members[2].meta.family.swept[0].value == 300e9


def test_incidence_angle_sets_the_velocity_components_and_keeps_the_speed():
    base = load_scenario("plane-oblique")
    speed = float(np.linalg.norm(base.particles[0].velocity))
    data = tomllib.loads((library_path("plane-oblique")).read_text())
    data["family"] = {"vary": [{"parameter": "incidence_angle", "values": [5, "30 deg", f"{math.pi / 3!r} rad"]}]}
    members = scenarios_from_dict(data, "oblique")
    assert [m.meta.name for m in members] == ["plane-oblique-angle5", "plane-oblique-angle30", "plane-oblique-angle1.0472"]
    for m, deg in zip(members, (5.0, 30.0, 60.0)):
        v = np.array(m.particles[0].velocity)
        assert np.linalg.norm(v) == pytest.approx(speed, rel=1e-15)
        assert math.degrees(math.atan2(v[0], -v[1])) == pytest.approx(deg, rel=1e-12)
        assert m.meta.family.swept[0].value == pytest.approx(deg) and m.meta.family.swept[0].unit == "deg"
        gap = m.particles[0].position[1] - m.particles[0].radius
        assert m.run.duration > gap / -v[1] + 1.5 * m.hertz_time()  # the run covers approach and contact


def test_radius_keeps_the_gap_and_impact_speed_the_direction():
    data = family({"parameter": "radius", "values": ["0.5 mm", "1.5 mm"]})
    for m in scenarios_from_dict(data):
        p = m.particles[0]
        assert p.position[1] - p.radius == pytest.approx(0.5e-6, rel=1e-9)
    pair = tomllib.loads((library_path("pair-elastic")).read_text())
    pair["family"] = {"vary": [{"parameter": "impact_speed", "values": [0.05, 1.0]}]}
    slow, fast = scenarios_from_dict(pair)
    assert slow.particles[0].velocity[0] - slow.particles[1].velocity[0] == pytest.approx(0.05)
    assert fast.run.duration < slow.run.duration


def test_product_and_zip():
    e = {"field": "contact.damping.restitution", "values": [0.2, 0.8], "label": "e"}
    mu = {"field": "contact.friction", "values": [0.1, 0.5], "label": "mu"}
    grid = scenarios_from_dict(family(e, mu))
    assert [m.meta.name for m in grid] == ["rigid-floor-e0.2-mu0.1", "rigid-floor-e0.2-mu0.5",
                                           "rigid-floor-e0.8-mu0.1", "rigid-floor-e0.8-mu0.5"]
    pairs = scenarios_from_dict(family(e, mu, mode="zip"))
    assert [(m.contact.damping.restitution, m.contact.friction) for m in pairs] == [(0.2, 0.1), (0.8, 0.5)]


def test_every_bad_member_is_named_with_its_field():
    with pytest.raises(ScenarioError) as err:
        scenarios_from_dict(family({"field": "contact.damping.restitution", "values": [0.5, 1.5, -1], "label": "e"}),
                            "fam.toml")
    lines = err.value.problems
    assert len(lines) == 2 and lines[0].startswith("member rigid-floor-e1.5: contact.damping.restitution = 1.5")
    assert lines[1].startswith("member rigid-floor-e-1: contact.damping.restitution = -1")


@pytest.mark.parametrize("vary, expect", [
    ({"field": "contact.damping.restitution"}, "family.vary[0]: a vary table needs exactly one of values"),
    ({"parameter": "angle", "values": [1]}, "no such named parameter"),
    ({"field": "Contact..x", "values": [1]}, "is not a field name"),
    ({"field": "particles[3].radius", "values": [1e-3]}, "particles[3]: the file has 1 item(s)"),
    ({"parameter": "incidence_angle", "values": ["5 m"]}, "'5 m' is not an angle"),
    ({"field": "contact.friction", "values": ["0.3 m"]}, "contact.friction is a plain number"),
    ({"field": "contact.friction", "range": {"start": 0, "stop": 1, "num": MAX_MEMBERS + 1}}, "less than or equal"),
    ({"field": "contact.friction", "values": [0.1, 0.1]}, "have the same name"),
])
def test_bad_family_tables_are_named(vary, expect):
    with pytest.raises(ScenarioError) as err:
        scenarios_from_dict(family(vary), "fam.toml")
    assert expect in str(err.value)


def test_incidence_angle_needs_a_bead_on_a_plane():
    pair = tomllib.loads((library_path("pair-elastic")).read_text())
    pair["family"] = {"vary": [{"parameter": "incidence_angle", "values": [30]}]}
    with pytest.raises(ScenarioError) as err:
        scenarios_from_dict(pair, "pair.toml")
    assert "member pair-elastic-angle30: incidence_angle = 30.0: incidence_angle needs one particle and one wall" \
        in str(err.value)


def test_field_paths():
    assert parse_path("particles[*].velocity[1]") == ["particles", "*", "velocity", 1]
    assert field_unit(Scenario, "timestep.value") == "s" and field_unit(Scenario, "contact.friction") == ""
    data = {"particles": [{"radius": 1}, {"radius": 2}]}
    set_path(data, "particles[*].radius", 3)
    set_path(data, "contact.damping.restitution", 0.1)
    assert data == {"particles": [{"radius": 3}, {"radius": 3}], "contact": {"damping": {"restitution": 0.1}}}


def test_validate_prints_every_member(tmp_path, capsys):
    path = tmp_path / "fam.toml"
    text = (SCENES / "rigid-floor.toml").read_text()
    path.write_text('[family]\n[[family.vary]]\nparameter = "impact_speed"\nvalues = ["0.1 m/s", "1 m/s"]\n\n' + text)
    assert main(["validate", str(path)]) == 0
    out = capsys.readouterr().out
    assert "family 'rigid-floor' of 2 members" in out and "member rigid-floor-v0.1" in out and "rigid-floor-v1" in out
    bad = tmp_path / "bad.toml"
    bad.write_text(path.read_text().replace('"1 m/s"', '"-1 m/s"'))
    assert main(["validate", str(bad)]) == 1
    assert "member rigid-floor-v-1: impact_speed = -1.0: allowed > 0 m/s" in capsys.readouterr().err


# ----------------------------------------------------------------------------- untrusted input (issue 13's rules)
@pytest.mark.parametrize("vary, expect", [
    ({"field": "contact.friction", "values": list(range(10**6))}, "family.vary[0].values = [0, 1, 2, 3, 4, 5, ...]: "
                                                                  "Tuple should have at most 500 items"),
    ({"field": "contact.friction", "values": [True]}, "family.vary[0].values[0] = True: expected a number"),
    ({"field": "contact.friction", "values": [float("nan")]}, "family.vary[0].values[0] = nan: nan is not a finite"),
    ({"field": "contact.friction", "values": ["1e999"]}, "'1e999': inf is not a finite number"),
    ({"field": "contact.friction", "values": ["0.1" * 100]}, "is longer than 64 characters"),
    ({"field": "contact.friction", "range": {"start": 0, "stop": 1, "num": True}}, "family.vary[0].range.num = True"),
    ({"field": "contact.friction", "range": {"start": -1e300, "stop": 1e300, "step": 1e-300}},
     "family.vary[0].range.start = -1e+300: -1e+300 is out of range"),
    ({"field": "contact.friction", "range": {"start": 0, "stop": 1, "step": 1e-12}},
     "range: 1e+12 values; a family has at most 500 members"),
    ({"field": "x\n::error::", "values": [1]}, "family.vary[0]: 'x\\n::error::': 'x\\n::error::' is not a field name"),
])
def test_family_tables_are_read_strictly(vary, expect):
    with pytest.raises(ScenarioError) as err:
        scenarios_from_dict(family(vary), "fam.toml")
    assert expect in str(err.value)
    assert not any(line.startswith("::") for line in str(err.value).splitlines())


def test_a_huge_grid_is_refused_before_it_is_built():
    big = {"field": "contact.friction", "values": [0.1 * k for k in range(400)]}
    with pytest.raises(ScenarioError) as err:
        scenarios_from_dict(family(big, big, big, big), "fam.toml")
    assert "family.vary: 400 x 400 x 400 x 400 = 25600000000 members; at most 500" in str(err.value)


def test_many_bad_members_are_counted_not_all_listed():
    with pytest.raises(ScenarioError) as err:
        scenarios_from_dict(family({"field": "contact.friction", "values": [-1.0 - k for k in range(100)]}), "f.toml")
    assert len(err.value.problems) == 21 and "80 more invalid member(s) not shown" in err.value.problems[-1]


@pytest.mark.parametrize("mutate, expect", [
    (lambda d: d.update(family=5), "family = 5: a table"),
    (lambda d: d.update(meta=[float("inf")]), "meta = [inf]: a table"),
    (lambda d: d["meta"].update(name="X" * 5000), "meta.name = 'XXXX"),
])
def test_a_family_file_that_is_not_a_scene_is_named(mutate, expect):
    data = family({"field": "contact.friction", "values": [0.1]})
    mutate(data)
    with pytest.raises(ScenarioError) as err:
        scenarios_from_dict(data, "fam.toml")
    assert expect in str(err.value) and len(str(err.value)) < 2000


def test_the_family_tag_is_as_strict_as_any_field():
    data = floor()
    data["meta"]["family"] = {"name": "x", "swept": [{"name": "a", "label": "a", "value": float("inf")},
                                                     {"name": "a", "label": "a", "value": True, "unit": "x" * 30}]}
    with pytest.raises(ScenarioError) as err:
        scenarios_from_dict(data)
    assert "meta.family.swept[0].value = inf" in str(err.value) and "meta.family.swept[1].value = True" in str(err.value)
    assert "meta.family.swept[1].unit" in str(err.value)


# ----------------------------------------------------------------------------- validated in what they vary
def _whole(data: dict) -> list[Scenario]:
    """The members as they were validated before: each one whole, on its own."""
    from demxval.scenarios.families import apply_parameters, combinations, family_of, member_plan
    from demxval.scenarios.loader import scenario_from_dict

    fam = family_of(data)
    return [apply_parameters(scenario_from_dict(member, name), transforms, name)
            for name, member, transforms in (member_plan(data, fam, v) for v in combinations(fam))]


def _library_family(name: str, *vary) -> dict:
    data = tomllib.loads(library_path(name).read_text())
    data["family"] = {"name": f"{name}-fam", "vary": list(vary)}
    return data


@pytest.mark.parametrize("data", [
    _library_family("oedo-smoke-10kpa", {"field": "contact.friction", "values": [0.1, 0.5]},
                    {"field": "timestep.fraction", "values": [0.05, 0.2]}),  # generated particles
    _library_family("oedo-smoke-10kpa", {"field": "stages[1].walls.top.servo.stress", "values": [5000, 20000]}),
    _library_family("oedo-smoke-10kpa", {"field": "materials[0].density", "values": [2000, 3000]}),
    _library_family("plane-oblique", {"field": "contact.damping.restitution", "values": [0.2, 0.9]},
                    {"parameter": "incidence_angle", "values": [10, 60]}),
    _library_family("plane-oblique", {"field": "walls[0].point[1]", "values": [0.0, -0.001]}),
    _library_family("pair-elastic", {"field": "run.duration", "values": ["20 us", "40 us"]}),
], ids=["oedo-friction-dt", "oedo-servo", "oedo-density", "oblique-e-angle", "oblique-wall", "pair-duration"])
def test_members_validated_in_part_are_the_members_validated_whole(data):
    """A member validated only in the sections it varies is the member validated whole: the same
    canonical JSON (the run store's keys), features, timestep and steps."""
    fast, whole = scenarios_from_dict(data, "fam"), _whole(data)
    assert [m.canonical_json() for m in fast] == [m.canonical_json() for m in whole]
    assert [(m.content_hash(), m.features(), m.dt, m.n_steps) for m in fast] == \
        [(m.content_hash(), m.features(), m.dt, m.n_steps) for m in whole]
    assert fast == whole


@pytest.mark.parametrize("vary, error", [
    ({"field": "contact.friction", "values": [0.3, -1.0]}, "contact.friction = -1.0"),
    ({"field": "timestep.fraction", "values": [0.1, 2.0]}, "exceeds the Rayleigh time"),
    ({"field": "walls[1].point[1]", "values": [0.024, 0.03]}, "the plane lies outside the domain"),
])
def test_bad_member_validated_in_part_has_the_errors_of_the_member_alone(vary, error):
    data = _library_family("oedo-smoke-10kpa", vary)
    bad = f"oedo-smoke-10kpa-fam-{vary['field'].split('.')[-1].split('[')[0]}{vary['values'][1]:g}"
    with pytest.raises(ScenarioError) as err:
        scenarios_from_dict(data, "fam")
    from demxval.scenarios.families import combinations, family_of, member_plan
    from demxval.scenarios.loader import scenario_from_dict

    name, member, _ = member_plan(data, family_of(data), combinations(family_of(data))[1])
    assert name == bad
    with pytest.raises(ScenarioError) as alone:
        scenario_from_dict(member, "alone")
    assert err.value.problems == [f"member {bad}: {p}" for p in alone.value.problems]
    assert error in err.value.problems[0]


def test_canonical_json_is_the_sorted_dump():
    """The canonical JSON assembled from its pieces (the particles' shared) is the sorted compact dump
    (of the scene's identity: the stated tolerances are not part of it)."""
    import json

    for name in ["pair-elastic", "plane-oblique", "oedo-smoke-10kpa", "oedo-box-smoke-55kpa"]:
        sc = load_scenario(name)
        whole = json.dumps(sc.model_dump(mode="json", exclude={"tolerances"}), sort_keys=True, separators=(",", ":"))
        assert sc.canonical_json() == whole


def test_family_of_large_scene_shares_particles():
    """Members of a family that does not vary the particles share their base's (so 500 members of
    20,000 particles validate in seconds and are not refused as 10^7 particles)."""
    data = _library_family("oedo-smoke-10kpa", {"field": "contact.friction",
                                                "range": {"start": 0.1, "stop": 0.6, "num": 20}})
    members = scenarios_from_dict(data, "fam")
    assert all(m.particles is members[0].particles for m in members)
    assert len({m.content_hash() for m in members}) == 20
