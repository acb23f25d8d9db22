"""Bad input in the packing fields (stages, servo, particle sets, packing files): each refused before any
engine starts, with a message that names the field and its value."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

from demxval.scenarios import ScenarioError, library_path, load_scenario, scenario_from_dict
from demxval.scenarios.packing import Packing, write_packing

SCENE = "oedo-smoke-55kpa"


@pytest.fixture(scope="module")
def base() -> dict:
    return tomllib.loads(library_path(SCENE).read_text())


def _problems(data: dict) -> str:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data, "bad.toml", library_path(SCENE).parent)
    return "\n".join(info.value.problems)


def _servo(data: dict) -> dict:
    return data["stages"][1]["walls"]["top"]["servo"]


@pytest.mark.parametrize("field, value, expected", [
    ("stress", "-55 kPa", "stages[1].walls.top.servo.stress = '-55 kPa': Input should be greater than 0"),
    ("stress", 0.0, "stages[1].walls.top.servo.stress = 0.0: Input should be greater than 0"),
    ("max_velocity", 0, "stages[1].walls.top.servo.max_velocity = 0: Input should be greater than 0"),
    ("max_velocity", "0 m/s", "stages[1].walls.top.servo.max_velocity = '0 m/s'"),
    ("gain", -1.0, "stages[1].walls.top.servo.gain = -1.0"),
    ("stress", "55 kg", "stages[1].walls.top.servo.stress = '55 kg': Value error, '55 kg' is not a pressure"),
])
def test_bad_servo(base, field, value, expected):
    data = copy.deepcopy(base)
    _servo(data)[field] = value
    assert expected.replace("Value error, ", "") in _problems(data)


@pytest.mark.parametrize("fractions, expected", [
    ([0.5, 0.4], "particle_sets[0].fractions = [0.5, 0.4]: they sum to 0.9, not 1"),
    ([1.0], "particle_sets[0].fractions = [1.0]: 1 values for 2 radii"),
    ([-0.5, 1.5], "particle_sets[0].fractions[0] = -0.5: Input should be greater than 0"),
])
def test_size_fractions(base, fractions, expected):
    data = copy.deepcopy(base)
    data["particle_sets"][0]["fractions"] = fractions
    assert expected in _problems(data)


def test_unknown_stage_kind(base):
    data = copy.deepcopy(base)
    data["stages"][1]["kind"] = "squash"
    msg = _problems(data)
    assert "stages[1].kind = 'squash': unknown stage kind; allowed: ['settle', 'compress'" in msg
    assert "'walls'" not in msg  # names the field, does not dump the whole stage


def test_stage_kind_without_its_wall_control(base):
    data = copy.deepcopy(base)
    data["stages"][1]["kind"] = "shear"
    assert "stages[1]: stage 'compress' of kind 'shear' needs a wall moving in its plane" in _problems(data)


def test_stage_names_an_unknown_wall(base):
    data = copy.deepcopy(base)
    data["stages"][1]["walls"] = {"lid": data["stages"][1]["walls"]["top"]}
    assert "stages[1].walls.lid: no such wall; walls: ['bottom', 'top']" in _problems(data)


def _packing_of(scene: str, lo_shift: float = 0.0) -> Packing:
    sc = load_scenario(scene)
    lo = np.array(sc.domain.lo) + lo_shift
    return Packing(lo, np.array(sc.domain.hi), tuple(sc.domain.periodic), [p.material for p in sc.particles],
                   sc.radii(), sc.positions(), np.zeros((len(sc.particles), 3)), np.zeros((len(sc.particles), 3)),
                   [{"name": w.name, "point": list(w.point), "normal": list(w.normal), "stress": None} for w in sc.walls],
                   {"scenario_name": scene})


def _with_packing(tmp_path, base: dict, packing: Packing, name: str = "other.json") -> str:
    write_packing(tmp_path / name, packing)
    data = copy.deepcopy(base)
    data.pop("particle_sets")
    data["packing"] = {"file": name}
    toml = tmp_path / "scene.toml"
    toml.write_text(_toml(data))
    with pytest.raises(ScenarioError) as info:
        load_scenario(toml)
    return str(info.value)


def test_packing_from_another_scenes_box(tmp_path, base):
    msg = _with_packing(tmp_path, base, _packing_of("oedo-ci-55kpa"))  # ci: 5 mm cross-section, smoke 2.5 mm
    assert "packing.file = 'other.json'" in msg and "a packing from another scene?" in msg
    assert "is not this scene's domain" in msg


def test_packing_file_missing_or_garbled(tmp_path, base):
    data = copy.deepcopy(base)
    data.pop("particle_sets")
    data["packing"] = {"file": "nowhere.json"}
    with pytest.raises(ScenarioError, match=r"packing.file = 'nowhere.json': .*cannot read a packing file"):
        scenario_from_dict(data, "bad.toml", tmp_path)
    (tmp_path / "garbled.json").write_text('{"format": "something-else"}')
    data["packing"] = {"file": "garbled.json"}
    with pytest.raises(ScenarioError, match=r"packing.file = 'garbled.json': .*format 'something-else'"):
        scenario_from_dict(data, "bad.toml", tmp_path)
    data["packing"] = {"file": "garbled.json", "velocities": "random"}
    with pytest.raises(ScenarioError, match=r"packing.velocities = 'random': allowed 'keep' or 'zero'"):
        scenario_from_dict(data, "bad.toml", tmp_path)


def test_packing_overlaps_are_allowed_up_to_a_bound(tmp_path, base):
    pk = _packing_of(SCENE)
    r = 4e-4
    pk.material, pk.radius = pk.material[:2], np.array([r, r])
    pk.velocity, pk.angular_velocity = pk.velocity[:2], pk.angular_velocity[:2]
    pk.position = np.array([[1e-3, 5e-3, 1e-3], [1e-3 + 2 * r * (1 - 0.001), 5e-3, 1e-3]])  # 0.2 % of R: compressed
    write_packing(tmp_path / "ok.json", pk)
    data = copy.deepcopy(base)
    data.pop("particle_sets")
    data["packing"] = {"file": "ok.json"}
    sc = scenario_from_dict(data, "ok.toml", tmp_path)
    assert len(sc.particles) == len(pk.radius)
    pk.position[1] = pk.position[0] + [2 * r * 0.9, 0, 0]  # 20 % of R: not a packing of these beads
    msg = _with_packing(tmp_path, base, pk, "bad.json")
    assert "particles[0] and particles[1] overlap at t = 0" in msg


def _toml(data: dict) -> str:
    """A small TOML writer for the dicts of these tests (tables, arrays of tables, inline values)."""
    import json

    def value(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return json.dumps(v)

    out = []
    for key, v in data.items():
        if isinstance(v, dict):
            out += [f"[{key}]"] + [f"{k} = {value(x)}" for k, x in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                out += [f"[[{key}]]"] + [f"{k} = {value(x)}" for k, x in item.items()]
        else:
            out.append(f"{key} = {value(v)}")
    return "\n".join(out) + "\n"
