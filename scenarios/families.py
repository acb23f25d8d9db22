"""Families of scenes: one file whose ``[family]`` table expands it into members over listed values or ranges.

The rest of the file is the base scene. Each ``[[family.vary]]`` names what varies, a ``field``
path into the file (:mod:`.fields`: ``contact.damping.restitution``, ``particles[*].radius``) or a
named ``parameter`` (:data:`.transforms.PARAMETERS`: ``incidence_angle`` sets the velocity
components), and its ``values`` (a list) or ``range`` (``{start, stop, num}`` or ``{start, stop,
step}``, linear or log spacing). Several vary tables combine as a grid (``mode = "product"``) or
side by side (``mode = "zip"``). Each member is named by its values (``<family>-<label><value>``),
validated (an error names the member and the field) and carries a :class:`~.model.FamilyTag` in its
meta, from which reports draw the family as one curve. A family that varies neither the particles
nor what generates them validates its first member whole and each other member only in the
sections it varies (:func:`validated_member`): 500 members of 20,000 particles in seconds, not hours.
See docs/scenario-format.md (Families).
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

from .fields import MAX_PATH, field_converter, parse_path, set_path
from .errors import FieldErrors
from .loader import INTERNAL, ScenarioError, format_validation_error, scenario_from_dict
from .model import MAX_PARTICLES, MAX_SWEPT, MAX_TEXT, Int, Meta, Scenario
from .show import shown
from .transforms import PARAMETERS
from .units import MAX_UNIT_STRING, NUMBER, finite_number, to_si

#: most members a family may have
MAX_MEMBERS = 500
#: most particles over all members of a family (members x particles of a member): ten library-size
#: packings' worth, so one file cannot ask for hours of validation
MAX_FAMILY_PARTICLES = 10 * MAX_PARTICLES
#: most invalid members whose problems are listed (the rest are counted)
MAX_NAMED = 20
_QUANTITY = re.compile(rf"\s*({NUMBER})\s*(.*?)\s*")
_LABEL = r"^[a-z][a-z0-9_]{0,19}$"


def _value(v: object) -> float | str:
    """A family value as given: a finite number (never a bool) or a short string (read later)."""
    if isinstance(v, str):
        if len(v) > MAX_UNIT_STRING:
            raise ValueError(f"{shown(v)} is longer than {MAX_UNIT_STRING} characters")
        return v
    if isinstance(v, (bool, int, float)):
        finite_number(v)
        return v
    raise ValueError(f"expected a number or a number with a unit ('0.2 m/s'), got {shown(v)}")


#: a value of a family: a finite number (SI) or a string "<number> <unit>"
Value = Annotated[float | str, BeforeValidator(_value)]
_ANGLE_UNITS = {"deg": 1.0, "degree": 1.0, "degrees": 1.0, "rad": 180.0 / math.pi, "radian": 180.0 / math.pi,
                "radians": 180.0 / math.pi}


class _Spec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, str_max_length=MAX_TEXT)


class Range(_Spec):
    """``start`` to ``stop`` (both included) in ``num`` values or by ``step``; ``spacing`` linear or log."""

    start: Value
    stop: Value
    num: Annotated[Int, Field(ge=2, le=MAX_MEMBERS)] | None = None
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

    field: Annotated[str, Field(max_length=MAX_PATH)] | None = None
    parameter: Annotated[str, Field(max_length=40)] | None = None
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
            raise ValueError(f"parameter = {shown(self.parameter)}: no such named parameter; known: {sorted(PARAMETERS)}")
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
    vary: Annotated[tuple[Vary, ...], Field(min_length=1, max_length=MAX_SWEPT)]


# ----------------------------------------------------------------------------- values
def split_quantity(value: Value) -> tuple[float, str]:
    """``(magnitude, unit)`` of a number (unit '') or a string ``"<number> <unit>"``."""
    if isinstance(value, (bool, int, float)):
        return finite_number(value), ""
    m = _QUANTITY.fullmatch(value) if isinstance(value, str) and len(value) <= MAX_UNIT_STRING else None
    if m is None:
        raise ValueError(f"{shown(value)} is not a number or a number with a unit ('0.2 m/s')")
    return finite_number(float(m.group(1)), "a family value"), m.group(2)


def range_values(r: Range) -> list[Value]:
    """The values of a range, in the unit of ``start`` (unit strings stay strings)."""
    a, unit = split_quantity(r.start)
    b, unit_b = split_quantity(r.stop)
    if unit_b != unit:
        raise ValueError(f"range: start {shown(r.start)} and stop {shown(r.stop)} must be in the same unit")
    if r.num is not None:
        if r.spacing == "log":
            if not (a > 0 and b > 0):
                raise ValueError(f"a log range needs start and stop > 0 (got {shown(a)}, {shown(b)})")
            xs = np.geomspace(a, b, r.num)
        else:
            xs = np.linspace(a, b, r.num)
    else:
        h, unit_h = split_quantity(r.step)
        if unit_h != unit or h == 0.0 or (b - a) / h < 0:
            raise ValueError(f"range: step {shown(r.step)} must be non-zero, in the unit of start, towards stop")
        count = (b - a) / h  # finite: |b - a| <= 2e30 and |h| >= 1e-30
        if count + 1 > MAX_MEMBERS:
            raise ValueError(f"range: {count + 1:.3g} values; a family has at most {MAX_MEMBERS} members")
        n = int(math.floor(count + 1e-9)) + 1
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
            raise ValueError(f"{shown(value)} is not an angle (deg or rad)")
        return x * _ANGLE_UNITS.get(unit, 1.0)
    if p.unit == "":
        x, unit = split_quantity(value)
        if unit:
            raise ValueError(f"{shown(value)}: {v.parameter} is a plain number")
        return x
    return to_si(value, {"m/s": "velocity", "m": "length"}[p.unit])


def _field_value(v: Vary, value: Value) -> tuple[float, str]:
    """A field's value in SI and its unit (from the model), as the member will have it."""
    conv = field_converter(Scenario, v.field)
    if conv is not None:
        return conv(value), conv.unit
    x, given = split_quantity(value)
    if given:
        raise ValueError(f"{shown(value)}: {v.field} is a plain number (no unit)")
    return x, ""


def _fmt(x: float) -> str:
    """A value as it appears in a member name: shortest %g form, no '+'."""
    return f"{x:.6g}".replace("+", "")


# ----------------------------------------------------------------------------- expansion
def family_of(data: dict) -> Family | None:
    """The validated ``[family]`` table of a file's tables (None if it has none); :class:`FieldErrors`
    naming the fields."""
    raw = data.get("family")
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise FieldErrors([f"family = {shown(raw)}: a table ([family] with [[family.vary]] tables)"])
    try:
        return Family.model_validate(raw)
    except ValidationError as err:
        raise FieldErrors(format_validation_error(err, "family")) from None


def combinations(fam: Family) -> list[tuple[Value, ...]]:
    """The members' values, one tuple per member (one value per vary table)."""
    lists = [_values(v) for v in fam.vary]
    if fam.mode == "zip":
        if len({len(x) for x in lists}) != 1:
            raise ValueError(f"family.mode = 'zip' needs vary tables of equal length (got {[len(x) for x in lists]})")
        return list(zip(*lists))
    n = math.prod(len(x) for x in lists)  # counted before the grid is built
    if n > MAX_MEMBERS:
        raise ValueError(f"family.vary: {' x '.join(str(len(x)) for x in lists)} = {n} members; at most {MAX_MEMBERS}")
    return list(itertools.product(*lists))


def _base_name(data: dict) -> str:
    """The name the members of an unnamed family start with: the file's ``meta.name``, checked first
    (it reaches every member's name and every message about a member)."""
    meta = data.get("meta")
    name = meta.get("name", "family") if isinstance(meta, dict) else "family"
    if not (isinstance(name, str) and re.fullmatch(Meta.model_fields["name"].metadata[0].pattern, name)):
        raise ValueError(f"meta.name = {shown(name)}: the members of a family without family.name are named "
                         f"<meta.name>-<label><value>, so meta.name must be a scene name (a-z, 0-9, _ . -)")
    return name


def member_plan(data: dict, fam: Family, values: tuple[Value, ...]) -> tuple[str, dict, list]:
    """One member: its name, its tables (fields set, meta tagged) and the named parameters to apply.

    Raises
    ------
    ValueError
        For a value that cannot be read, naming the vary table.
    """
    family_name = fam.name or _base_name(data)
    varied = varied_sections(fam)  # the rest is shared with the file's tables (nothing writes it)
    member = {k: copy.deepcopy(v) if k in varied else v for k, v in data.items() if k != "family"}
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
            raise ValueError(f"family.vary[{k}] ({v.what}) value {shown(value)}: {err}") from None
        swept.append({"name": v.what, "label": v.short, "value": si, "unit": unit})
        parts.append(f"{v.short}{_fmt(split_quantity(value)[0])}")
    name = f"{family_name}-{'-'.join(parts)}"
    meta = member.get("meta", {})
    if not isinstance(meta, dict):
        raise ValueError(f"meta = {shown(meta)}: a table ([meta] with name = ...)")
    meta = dict(meta)
    meta.update(name=name, family={"name": family_name, "swept": swept})
    member["meta"] = meta
    return name, member, transforms


def varied_sections(fam: Family) -> frozenset[str]:
    """The top-level sections (tables) of the file that the family's field paths write into."""
    return frozenset(parse_path(v.field)[0] for v in fam.vary if v.field is not None)


#: sections a member is validated whole for varying: the particles (and what they are made from)
#: are most of a scene's validation, and a varied ``particles[*].radius`` changes each one
WHOLE_FOR = frozenset({"particles", "particle_sets", "packing", "sources"})
#: sections particle generation (``particle_sets``, ``packing``: :func:`.generate.resolve`) reads
GENERATION_READS = frozenset({"domain", "walls"})


def validated_in_part(fam: Family, data: dict) -> bool:
    """True if the family's members may be validated in what they vary (:func:`validated_member`):
    they vary only sections of the scene model, none of :data:`WHOLE_FOR`, and none that
    generates their particles (:data:`GENERATION_READS`, when the file has particle sets or a packing)."""
    varied = varied_sections(fam)
    generated = "particle_sets" in data or "packing" in data
    return (varied <= set(Scenario.model_fields) and not varied & WHOLE_FOR
            and not (generated and varied & GENERATION_READS))


def validated_member(member: dict, source: str, base_dir, base: Scenario | None = None,
                     varied: frozenset[str] = frozenset()) -> Scenario:
    """One member's scene: derived from ``base`` (a member of the same family, validated) by
    validating only the ``varied`` sections and ``meta``, and rerunning only the whole-scene checks
    that read a varied section (:meth:`.model.Scenario.with_sections`); validated whole when there is
    no base, and whenever the derived scene fails (so a bad member's errors are exactly those of the
    member validated alone). :class:`ScenarioError` only.
    """
    if base is not None:
        try:
            return base.with_sections({k: member[k] for k in (*sorted(varied), "meta") if k in member})
        except Exception:  # noqa: BLE001 - any failure: validated whole, which names the field
            pass
    return scenario_from_dict(member, source, base_dir)


def apply_parameters(sc: Scenario, transforms: list[tuple[str, float]], source: str) -> Scenario:
    """The validated member with its named parameters applied in order; :class:`ScenarioError` naming
    the parameter (and the field, when the transformed scene is invalid)."""
    for name, value in transforms:
        try:
            sc = PARAMETERS[name].apply(sc, value)
        except ValidationError as err:
            raise ScenarioError(source, [f"{name} = {shown(value)} gives an invalid scene: {p}"
                                         for p in format_validation_error(err)]) from None
        except ValueError as err:
            first = (str(err).splitlines() or [""])[0]
            raise ScenarioError(source, [f"{name} = {shown(value)}: {shown(first, 300)[1:-1]}"]) from None
        except (ArithmeticError, RecursionError) as exc:
            raise ScenarioError(source, [f"{name} = {shown(value)}: out of range ({type(exc).__name__})"]) from None
    return sc


def scenarios_from_dict(data: dict, source: str = "<dict>", base_dir=None) -> list[Scenario]:
    """The scenes of a file's tables: its members if it has a ``[family]``, else the one scene.

    Every member is validated; the first invalid one raises :class:`ScenarioError` whose source
    names the member (``file [member <name>]``) and whose lines name the field. Raises
    :class:`ScenarioError` and nothing else (as :func:`.loader.scenario_from_dict`).
    """
    if not isinstance(data, dict) or "family" not in data:
        return [scenario_from_dict(data, source, base_dir)]
    try:
        return _members(data, source, base_dir)
    except ScenarioError:
        raise
    except FieldErrors as err:
        raise ScenarioError(source, err.problems) from None
    except ValueError as err:
        raise ScenarioError(source, [str(err)[:1000]]) from None  # its values are quoted by shown()
    except RecursionError:
        raise ScenarioError(source, ["family: the file is nested too deeply"]) from None
    except Exception as exc:  # noqa: BLE001 - a harness bug must still not escape as a traceback
        raise ScenarioError(source, [f"(scenario): {INTERNAL} ({type(exc).__name__}: {shown(str(exc), 120)}); "
                                     "please report it with the scenario"]) from None


def _members(data: dict, source: str, base_dir) -> list[Scenario]:
    """The validated members of a family file (:func:`scenarios_from_dict`); ``ValueError`` for the table."""
    fam = family_of(data)
    plans = [member_plan(data, fam, values) for values in combinations(fam)]
    in_part, varied = validated_in_part(fam, data), varied_sections(fam)
    # validated whole: every member, or (in part) the first valid one, the base of the others
    whole = 1 if in_part else len(plans)
    out, problems, bad, base = [], [], 0, None
    for name, member, transforms in plans:
        where = f"{source} [member {name}]"
        try:
            sc = validated_member(member, where, base_dir, base, varied)
            if base is None and in_part:
                base = sc
            out.append(apply_parameters(sc, transforms, where))
        except ScenarioError as err:  # every member is checked: the bad ones are named at once
            bad += 1
            problems += [f"member {name}: {p}" for p in err.problems] if bad <= MAX_NAMED else []
        if out and len(out[0].particles) * whole > MAX_FAMILY_PARTICLES:
            raise ValueError(f"family: {len(plans)} members of {len(out[0].particles)} particles; at most "
                             f"{MAX_FAMILY_PARTICLES} particles over all members")
    if problems:
        more = [f"family: {bad - MAX_NAMED} more invalid member(s) not shown"] if bad > MAX_NAMED else []
        raise ScenarioError(source, problems + more)
    names = [sc.meta.name for sc in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ScenarioError(source, [f"family: members {dup} have the same name (repeated values?)"])
    return out


def load_scenarios(path) -> list[Scenario]:
    """The scenes of a scenario file (a family's members, or the one scene), or of a library name.

    The file is read bounded, as :func:`.loader.load_scenario` reads it; :class:`ScenarioError` only.
    """
    from .loader import library_target, load_scenario, read_scenario_tables

    p = library_target(path)
    data = read_scenario_tables(p)
    if "family" not in data:
        return [load_scenario(p)]
    return scenarios_from_dict(data, str(p), p.parent)
