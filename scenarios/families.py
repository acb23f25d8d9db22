"""Families of scenes: one file whose ``[family]`` table expands it into members over listed values or ranges.

The rest of the file is the base scene. Each ``[[family.vary]]`` names what varies, a ``field``
path into the file (:mod:`.fields`: ``contact.damping.restitution``, ``particles[*].radius``) or a
named ``parameter`` (:data:`.transforms.PARAMETERS`: ``incidence_angle`` sets the velocity
components), and its ``values`` (a list) or ``range`` (``{start, stop, num}`` or ``{start, stop,
step}``, linear or log spacing). Several vary tables combine as a grid (``mode = "product"``) or
side by side (``mode = "zip"``). Each member is named by its values (``<family>-<label><value>``),
validated on its own (an error names the member and the field) and carries a
:class:`~.model.FamilyTag` in its meta, from which reports draw the family as one curve.
See docs/scenario-format.md (Families).
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .fields import field_converter, parse_path, set_path
from .loader import ScenarioError, format_validation_error, scenario_from_dict
from .model import Scenario
from .transforms import PARAMETERS
from .units import to_si

#: most members a family may have
MAX_MEMBERS = 500
Number = float | int
Value = Number | str
_QUANTITY = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d{1,3})?)\s*(.*?)\s*")
_LABEL = r"^[a-z][a-z0-9_]{0,19}$"
_ANGLE_UNITS = {"deg": 1.0, "degree": 1.0, "degrees": 1.0, "rad": 180.0 / math.pi, "radian": 180.0 / math.pi,
                "radians": 180.0 / math.pi}


class _Spec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Range(_Spec):
    """``start`` to ``stop`` (both included) in ``num`` values or by ``step``; ``spacing`` linear or log."""

    start: Value
    stop: Value
    num: Annotated[int, Field(ge=2, le=MAX_MEMBERS)] | None = None
    step: Value | None = None
    spacing: Literal["linear", "log"] = "linear"

    @model_validator(mode="after")
    def _one(self) -> "Range":
        if (self.num is None) == (self.step is None):
            raise ValueError("a range needs exactly one of num (how many values) or step")
        if self.spacing == "log" and self.num is None:
            raise ValueError("a log range needs num, not step")
        return self


class Vary(_Spec):
    """One varied quantity: a field path or a named parameter, and its values or range."""

    field: str | None = None
    parameter: str | None = None
    values: Annotated[tuple[Value, ...], Field(min_length=1, max_length=MAX_MEMBERS)] | None = None
    range: Range | None = None
    label: Annotated[str, Field(pattern=_LABEL)] | None = None

    @model_validator(mode="after")
    def _one_each(self) -> "Vary":
        if (self.field is None) == (self.parameter is None):
            raise ValueError("a vary table needs exactly one of field (a path into the file) or parameter "
                             f"(one of {sorted(PARAMETERS)})")
        if (self.values is None) == (self.range is None):
            raise ValueError("a vary table needs exactly one of values (a list) or range")
        if self.parameter is not None and self.parameter not in PARAMETERS:
            raise ValueError(f"parameter = {self.parameter!r}: no such named parameter; known: {sorted(PARAMETERS)}")
        if self.field is not None:
            parse_path(self.field)
        return self

    @property
    def what(self) -> str:
        return self.field or self.parameter

    @property
    def short(self) -> str:
        """The label in member names: given, else the parameter's, else the field's last name."""
        if self.label:
            return self.label
        if self.parameter:
            return PARAMETERS[self.parameter].label
        return next(s for s in reversed(parse_path(self.field)) if isinstance(s, str) and s != "*")


class Family(_Spec):
    """The ``[family]`` table."""

    name: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_.-]{0,59}$")] | None = None
    mode: Literal["product", "zip"] = "product"
    vary: Annotated[tuple[Vary, ...], Field(min_length=1, max_length=4)]


# ----------------------------------------------------------------------------- values
def split_quantity(value: Value) -> tuple[float, str]:
    """``(magnitude, unit)`` of a number (unit '') or a string ``"<number> <unit>"``."""
    if isinstance(value, bool):
        raise ValueError(f"{value!r} is not a number")
    if isinstance(value, (int, float)):
        x = float(value)
        if not math.isfinite(x):
            raise ValueError(f"{value!r} is not a finite number")
        return x, ""
    m = _QUANTITY.fullmatch(value) if isinstance(value, str) and len(value) <= 64 else None
    if m is None:
        raise ValueError(f"{value!r} is not a number or a number with a unit ('0.2 m/s')")
    return float(m.group(1)), m.group(2)


def range_values(r: Range) -> list[Value]:
    """The values of a range, in the unit of ``start`` (unit strings stay strings)."""
    a, unit = split_quantity(r.start)
    b, unit_b = split_quantity(r.stop)
    if unit_b != unit:
        raise ValueError(f"range: start {r.start!r} and stop {r.stop!r} must be in the same unit")
    if r.num is not None:
        if r.spacing == "log":
            if not (a > 0 and b > 0):
                raise ValueError(f"a log range needs start and stop > 0 (got {a!r}, {b!r})")
            xs = np.geomspace(a, b, r.num)
        else:
            xs = np.linspace(a, b, r.num)
    else:
        h, unit_h = split_quantity(r.step)
        if unit_h != unit or h == 0.0 or (b - a) / h < 0:
            raise ValueError(f"range: step {r.step!r} must be non-zero, in the unit of start, towards stop")
        n = int(math.floor((b - a) / h + 1e-9)) + 1
        if n > MAX_MEMBERS:
            raise ValueError(f"range: {n} values; a family has at most {MAX_MEMBERS} members")
        xs = a + h * np.arange(n)
    return [float(x) if not unit else f"{float(x)!r} {unit}" for x in xs]


def _values(v: Vary) -> list[Value]:
    return list(v.values) if v.values is not None else range_values(v.range)


def _parameter_value(v: Vary, value: Value) -> float:
    """A named parameter's value in its unit (degrees for the angle, SI otherwise)."""
    p = PARAMETERS[v.parameter]
    if p.unit == "deg":
        x, unit = split_quantity(value)
        if unit and unit not in _ANGLE_UNITS:
            raise ValueError(f"{value!r} is not an angle (deg or rad)")
        return x * _ANGLE_UNITS.get(unit, 1.0)
    if p.unit == "":
        x, unit = split_quantity(value)
        if unit:
            raise ValueError(f"{value!r}: {v.parameter} is a plain number")
        return x
    return to_si(value, {"m/s": "velocity", "m": "length"}[p.unit])


def _field_value(v: Vary, value: Value) -> tuple[float, str]:
    """A field's value in SI and its unit (from the model), as the member will have it."""
    conv = field_converter(Scenario, v.field)
    if conv is not None:
        return conv(value), conv.unit
    x, given = split_quantity(value)
    if given:
        raise ValueError(f"{value!r}: {v.field} is a plain number (no unit)")
    return x, ""


def _fmt(x: float) -> str:
    """A value as it appears in a member name: shortest %g form, no '+'."""
    return f"{x:.6g}".replace("+", "")


# ----------------------------------------------------------------------------- expansion
def family_of(data: dict) -> Family | None:
    """The validated ``[family]`` table of a file's tables (None if it has none); ``ValueError`` naming the field."""
    raw = data.get("family")
    if raw is None:
        return None
    try:
        return Family.model_validate(raw)
    except ValidationError as err:
        lines = [line if line.startswith("family") else f"family.{line}" for line in format_validation_error(err)]
        raise ValueError("; ".join(lines).replace("family.(scenario)", "family")) from None


def combinations(fam: Family) -> list[tuple[Value, ...]]:
    """The members' values, one tuple per member (one value per vary table)."""
    lists = [_values(v) for v in fam.vary]
    if fam.mode == "zip":
        if len({len(x) for x in lists}) != 1:
            raise ValueError(f"family.mode = 'zip' needs vary tables of equal length (got {[len(x) for x in lists]})")
        combos = list(zip(*lists))
    else:
        combos = list(itertools.product(*lists))
    if len(combos) > MAX_MEMBERS:
        raise ValueError(f"family: {len(combos)} members; at most {MAX_MEMBERS}")
    return combos


def member_plan(data: dict, fam: Family, values: tuple[Value, ...]) -> tuple[str, dict, list]:
    """One member: its name, its tables (fields set, meta tagged) and the named parameters to apply.

    Raises
    ------
    ValueError
        For a value that cannot be read, naming the vary table.
    """
    base = data.get("meta", {}).get("name", "family") if isinstance(data.get("meta"), dict) else "family"
    family_name = fam.name or str(base)
    member = copy.deepcopy({k: v for k, v in data.items() if k != "family"})
    swept, transforms, parts = [], [], []
    for k, (v, value) in enumerate(zip(fam.vary, values)):
        try:
            if v.field is not None:
                si, unit = _field_value(v, value)
                set_path(member, v.field, value)
            else:
                si, unit = _parameter_value(v, value), PARAMETERS[v.parameter].unit
                transforms.append((v.parameter, si))
        except ValueError as err:
            raise ValueError(f"family.vary[{k}] ({v.what}) value {value!r}: {err}") from None
        swept.append({"name": v.what, "label": v.short, "value": si, "unit": unit})
        parts.append(f"{v.short}{_fmt(split_quantity(value)[0])}")
    name = f"{family_name}-{'-'.join(parts)}"
    meta = dict(member.get("meta") or {})
    meta.update(name=name, family={"name": family_name, "swept": swept})
    member["meta"] = meta
    return name, member, transforms


def apply_parameters(sc: Scenario, transforms: list[tuple[str, float]], source: str) -> Scenario:
    """The validated member with its named parameters applied in order; :class:`ScenarioError` naming
    the parameter (and the field, when the transformed scene is invalid)."""
    for name, value in transforms:
        try:
            sc = PARAMETERS[name].apply(sc, value)
        except ValidationError as err:
            raise ScenarioError(source, [f"{name} = {value!r} gives an invalid scene: {p}"
                                         for p in format_validation_error(err)]) from None
        except ValueError as err:
            raise ScenarioError(source, [f"{name} = {value!r}: {str(err).splitlines()[0]}"]) from None
    return sc


def scenarios_from_dict(data: dict, source: str = "<dict>", base_dir=None) -> list[Scenario]:
    """The scenes of a file's tables: its members if it has a ``[family]``, else the one scene.

    Every member is validated; the first invalid one raises :class:`ScenarioError` whose source
    names the member (``file [member <name>]``) and whose lines name the field.
    """
    if not isinstance(data, dict) or "family" not in data:
        return [scenario_from_dict(data, source, base_dir)]
    try:
        fam = family_of(data)
        combos = combinations(fam)
        plans = [member_plan(data, fam, values) for values in combos]
    except ValueError as err:
        raise ScenarioError(source, [str(err)]) from None
    out, problems = [], []
    for name, member, transforms in plans:
        where = f"{source} [member {name}]"
        try:
            out.append(apply_parameters(scenario_from_dict(member, where, base_dir), transforms, where))
        except ScenarioError as err:  # every member is checked: all the bad ones are named at once
            problems += [f"member {name}: {p}" for p in err.problems]
    if problems:
        raise ScenarioError(source, problems)
    names = [sc.meta.name for sc in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ScenarioError(source, [f"family: members {dup} have the same name (repeated values?)"])
    return out


def load_scenarios(path) -> list[Scenario]:
    """The scenes of a scenario file (a family's members, or the one scene), or of a library name."""
    from pathlib import Path

    from .loader import library_names, library_path, read_scenario_tables

    p = Path(path)
    if not p.exists() and p.suffix == "" and len(p.parts) == 1 and str(path) in library_names():
        p = library_path(str(path))
    data = read_scenario_tables(p)
    if "family" not in data:
        from .loader import load_scenario

        return [load_scenario(p)]
    return scenarios_from_dict(data, str(p), p.parent)
