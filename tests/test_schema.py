"""`demxval schema`: the JSON Schema of the scenario format, generated from the models, accepts every
library scene (and the repository's own scenes) and rejects bad ones, as the loader does."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

import jsonschema
import pydantic
import pytest

from demxval.cli import main
from demxval.scenarios import ScenarioError, library_names, library_path, scenarios_from_dict
from demxval.scenarios.schema import scenario_schema

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "scenario.schema.json"
OURS = sorted((ROOT / "tests" / "scenes").rglob("*.toml")) + sorted((ROOT / "examples").rglob("*.toml"))


@pytest.fixture(scope="module")
def validator():
    schema = scenario_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_documented_schema_is_the_generated_one(capsys):
    assert main(["schema"]) == 0
    printed = json.loads(capsys.readouterr().out)
    committed = json.loads(DOC.read_text())
    if committed["$comment"] != printed["$comment"]:  # another pydantic writes titles and order its own way
        pytest.skip(f"docs/scenario.schema.json is from {committed['$comment']}, here pydantic {pydantic.VERSION}")
    assert committed == printed, "docs/scenario.schema.json is stale: `demxval schema --out docs/scenario.schema.json`"


@pytest.mark.parametrize("name", library_names())
def test_schema_accepts_every_library_scene(validator, name):
    errors = list(validator.iter_errors(tomllib.loads(library_path(name).read_text())))
    assert not errors, [e.message for e in errors]


@pytest.mark.parametrize("path", OURS, ids=lambda p: p.name)
def test_schema_accepts_the_repository_scenes_families_and_rigid_walls(validator, path):
    assert not list(validator.iter_errors(tomllib.loads(path.read_text())))


def _bad(mutate):
    data = tomllib.loads(library_path("plane-elastic").read_text())
    mutate(data)
    return data


BAD = {
    "restitution above 1": (lambda d: d["contact"].update(damping={"restitution": 1.5}), "contact"),
    "misspelt field": (lambda d: d["contact"].update(frction=0.2), "contact"),
    "modulus without a unit": (lambda d: d["materials"][0].update(youngs_modulus="65"), "materials/0/youngs_modulus"),
    "negative modulus": (lambda d: d["materials"][0].update(youngs_modulus=-1.0), "materials/0/youngs_modulus"),
    "rigid wall with a material": (lambda d: d["walls"][0].update(rigid=True), "walls/0"),
    "value and fraction": (lambda d: d["timestep"].update(value=1e-8), "timestep"),
    "no particles at all": (lambda d: d.pop("particles"), ""),
    "family without values": (lambda d: d.update(family={"vary": [{"field": "contact.friction"}]}), "family/vary/0"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_schema_rejects_what_the_loader_rejects(validator, case):
    mutate, where = BAD[case]
    data = _bad(mutate)
    errors = list(validator.iter_errors(copy.deepcopy(data)))
    assert errors and any("/".join(map(str, e.absolute_path)).startswith(where) for e in errors), \
        [(e.message, list(e.absolute_path)) for e in errors]
    with pytest.raises(ScenarioError):
        scenarios_from_dict(data, case)
