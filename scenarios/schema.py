"""A JSON Schema of the scenario file format, generated from the models (``demxval schema``).

Editors validate TOML against it as it is typed: taplo and the Even Better TOML extension read a
``#:schema ./scenario.schema.json`` first line (docs/scenario-format.md). The schema is the input
form of a file: a quantity is a number (SI) or a string "<number> <unit>" (the unit's dimension is
checked on load, not by the schema), particles may come from ``[[particle_sets]]`` or ``[packing]``
instead of ``[[particles]]``, and a ``[family]`` may expand the file; ``sources`` and
``meta.family`` are written by the loader, never by hand, so they are not in it. What only the
loader can check (geometry, references between sections, units' dimensions, timestep limits) it
still checks: the schema catches names, types and ranges while typing.
"""

from __future__ import annotations

import copy

from pydantic.json_schema import GenerateJsonSchema

from .families import Family
from .generate import ParticleSet
from .model import Scenario
from .units import DIMENSIONS, ToSI

SCHEMA_ID = "https://demxval.invalid/scenario.schema.json"
#: a number then a unit (what the strict unit reader accepts, in short): the unit starts with a letter or "1/"
QUANTITY_PATTERN = r"^\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d{1,3})?\s*(1\s*/\s*)?[A-Za-z\u00b5\u03bc_].*$"
#: the models' "exactly one of" rules, as schema constraints on their definitions
ONE_OF = {
    "Wall": [{"required": ["material"], "not": {"properties": {"rigid": {"const": True}}, "required": ["rigid"]}},
             {"required": ["rigid"], "properties": {"rigid": {"const": True}}, "not": {"required": ["material"]}}],
    "Timestep": [{"required": ["value"], "not": {"required": ["fraction"]}},
                 {"required": ["fraction", "of"], "not": {"required": ["value"]}}],
    "Vary": [{"required": ["field"], "not": {"required": ["parameter"]}},
             {"required": ["parameter"], "not": {"required": ["field"]}}],
}


class _InputSchema(GenerateJsonSchema):
    """Pydantic's schema generator, with each quantity field as "a number (SI) or a unit string"."""

    def function_before_schema(self, schema):
        inner = super().function_before_schema(schema)
        func = schema.get("function", {}).get("function")
        if not isinstance(func, ToSI):
            return inner
        _, unit = DIMENSIONS[func.kind]
        text = {"type": "string", "pattern": QUANTITY_PATTERN,
                "description": f"a {func.kind.replace('_', ' ')} with its unit, e.g. '1 {unit}'"}
        return {"anyOf": [inner, text], "description": f"{func.kind.replace('_', ' ')}: a number in {unit} "
                                                       f"(SI) or a string with a unit"}


#: pydantic's names of numeric bounds -> JSON Schema's
_BOUNDS = {"gt": "exclusiveMinimum", "ge": "minimum", "lt": "exclusiveMaximum", "le": "maximum"}


def _bounds_to_numbers(node) -> None:
    """Move the numeric bounds pydantic leaves under its own names (``ge``, ``lt``...) beside a
    quantity's ``anyOf`` onto its number branch, and rename them on a plain number (a strict
    :data:`.model.Real`, whose bounds pydantic does not translate) (in place)."""
    if isinstance(node, dict):
        if "anyOf" in node and any(k in node for k in _BOUNDS):
            for branch in node["anyOf"]:
                if branch.get("type") in ("number", "integer"):
                    branch.update({_BOUNDS[k]: node[k] for k in _BOUNDS if k in node})
            for k in _BOUNDS:
                node.pop(k, None)
        elif node.get("type") in ("number", "integer") and any(k in node for k in _BOUNDS):
            for k in _BOUNDS:
                if k in node:
                    node[_BOUNDS[k]] = node.pop(k)
        for v in node.values():
            _bounds_to_numbers(v)
    elif isinstance(node, list):
        for v in node:
            _bounds_to_numbers(v)


def _without(schema: dict, *names: str) -> dict:
    schema["properties"] = {k: v for k, v in schema["properties"].items() if k not in names}
    schema["required"] = [r for r in schema.get("required", []) if r not in names]
    return schema


def scenario_schema() -> dict:
    """The JSON Schema (draft 2020-12) of a scenario file, as a dict."""
    gen = _InputSchema
    root = copy.deepcopy(Scenario.model_json_schema(schema_generator=gen))
    defs = root.setdefault("$defs", {})
    for name, model in (("ParticleSet", ParticleSet), ("Family", Family)):
        sub = model.model_json_schema(schema_generator=gen, ref_template="#/$defs/{model}")
        defs.update(sub.pop("$defs", {}))
        defs[name] = sub
    _without(root, "sources", "particles")
    root["properties"]["particles"] = Scenario.model_json_schema(schema_generator=gen)["properties"]["particles"]
    root["properties"]["particle_sets"] = {"type": "array", "items": {"$ref": "#/$defs/ParticleSet"},
                                           "description": "generated spheres (docs/scenario-format.md)"}
    root["properties"]["packing"] = {
        "type": "object", "additionalProperties": False, "required": ["file"],
        "properties": {"file": {"type": "string"}, "velocities": {"enum": ["keep", "zero"], "default": "keep"}},
        "description": "spheres and wall positions from a demxval-packing/1 file"}
    root["properties"]["family"] = {"$ref": "#/$defs/Family", "description": "expand the file into members"}
    root["anyOf"] = [{"required": ["particles"]}, {"required": ["particle_sets"]}, {"required": ["packing"]}]
    _without(defs["Meta"], "family")
    for name, rules in ONE_OF.items():
        defs[name]["oneOf"] = rules
    defs["Vary"]["allOf"] = [{"oneOf": [{"required": ["values"], "not": {"required": ["range"]}},
                                        {"required": ["range"], "not": {"required": ["values"]}}]}]
    for name in ("Swept", "FamilyTag"):
        defs.pop(name, None)
    _bounds_to_numbers(root)
    import pydantic

    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": SCHEMA_ID,
            "$comment": f"generated by demxval schema with pydantic {'.'.join(pydantic.VERSION.split('.')[:2])}",
            **root, "title": "demxval scenario", "description": "One DEM experiment, engine-agnostic, SI units "
            "(docs/scenario-format.md). Generated by `demxval schema`."}
