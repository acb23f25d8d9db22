"""Unit strings on input ("65 GPa", "0.2 m/s"), read by a strict parser and converted once to SI floats.

A bare number is taken as already in SI. A string must be a number followed by unit tokens and
nothing else (:data:`UNIT_PATTERN`, at most :data:`MAX_UNIT_STRING` characters); only the unit
part goes to pint, and it must have the dimension the field expects. pint never sees a whole
input string: it evaluates ``**`` of big integers exactly, in C, where no timeout can stop it
(``"9**9**9 mm"``), its parser is quadratic in the string length, and it drops what follows a
``#`` silently. Every value returned is finite.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from typing import Annotated

from pydantic import BeforeValidator

from .show import shown

#: field kind -> (pint dimensionality, SI unit shown in messages)
DIMENSIONS = {
    "length": ("[length]", "m"),
    "time": ("[time]", "s"),
    "velocity": ("[length] / [time]", "m/s"),
    "acceleration": ("[length] / [time] ** 2", "m/s^2"),
    "angular_velocity": ("1 / [time]", "rad/s"),
    "pressure": ("[pressure]", "Pa"),
    "density": ("[mass] / [length] ** 3", "kg/m^3"),
    "damping": ("[mass] / [time]", "kg/s"),
    "frequency": ("1 / [time]", "Hz"),
}

#: longest unit string read ("2500 kg/m^3" is 11 characters)
MAX_UNIT_STRING = 64
#: a decimal number: optional sign, digits with an optional point, an exponent of at most 3 digits
NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d{1,3})?"
#: one unit name (letters, micro signs, underscores) with an optional one-digit power: m, s^2, m**-3
_TOKEN = r"[A-Za-z\u00b5\u03bc_]{1,32}(?:(?:\^|\*\*)[+-]?[1-9])?"
#: unit tokens joined by *, / or spaces, optionally after "1/": "kg/m^3", "m s^-1", "1/s"
UNIT = rf"(?:1\s*/\s*)?{_TOKEN}(?:\s*[*/]\s*{_TOKEN}|\s+{_TOKEN}){{0,7}}"
UNIT_PATTERN = re.compile(rf"\s*({NUMBER})\s*({UNIT})\s*")
_BARE_NUMBER = re.compile(rf"\s*{NUMBER}\s*")
#: the largest integer taken as a number (TOML's own range: 64-bit signed)
MAX_INT = 2**63 - 1
#: every number (SI) is 0 or of magnitude in [1/MAX_MAGNITUDE, MAX_MAGNITUDE]: far beyond any DEM
#: scene, and small enough that the physics (r^3 rho v^2 / Y ...) never overflows a double
MAX_MAGNITUDE = 1e30


#: the unit strings scenes use most, as pint reads them: unit text -> (SI factor, the kinds it is a
#: unit of). A value in one of them is ``magnitude * factor``, the very double pint's
#: ``to_base_units`` gives (tests/test_units.py checks both against pint), so a scene written in
#: these units is read without importing pint and building its registry (0.6 s, more than the rest of
#: ``demxval validate``); any other unit text goes to pint.
COMMON_UNITS = {
    "m": (1.0, ("length",)),
    "mm": (0.001, ("length",)),
    "um": (1e-06, ("length",)),
    "cm": (0.01, ("length",)),
    "km": (1000.0, ("length",)),
    "s": (1.0, ("time",)),
    "ms": (0.001, ("time",)),
    "us": (1e-06, ("time",)),
    "ns": (1e-09, ("time",)),
    "m/s": (1.0, ("velocity",)),
    "mm/s": (0.001, ("velocity",)),
    "cm/s": (0.01, ("velocity",)),
    "m/s^2": (1.0, ("acceleration",)),
    "kg/m^3": (1.0, ("density",)),
    "g/cm^3": (999.9999999999999, ("density",)),
    "Pa": (1.0, ("pressure",)),
    "kPa": (1000.0, ("pressure",)),
    "MPa": (1000000.0, ("pressure",)),
    "GPa": (1000000000.0, ("pressure",)),
    "kg/s": (1.0, ("damping",)),
    "rad/s": (1.0, ("angular_velocity", "frequency")),
    "Hz": (1.0, ("angular_velocity", "frequency")),
    "kHz": (1000.0, ("angular_velocity", "frequency")),
    "1/s": (1.0, ("angular_velocity", "frequency")),
}


@lru_cache(maxsize=1)
def _registry() -> "pint.UnitRegistry":  # noqa: F821 - imported on the first unit string
    import pint  # 0.2 s: a scene written in SI numbers never needs it

    return pint.UnitRegistry()


@lru_cache(maxsize=256)
def _units(text: str):
    """pint's units of a unit string that already matched :data:`UNIT` (bounded, no numbers)."""
    return _registry().parse_units(text)


def finite_number(value: object, what: str = "a number") -> float:
    """A finite float from an int or float (never a bool); ``ValueError`` naming ``what`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"expected {what}, got {shown(value)}")
    if isinstance(value, int) and abs(value) > MAX_INT:
        raise ValueError(f"{shown(value)} is out of range for {what}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{shown(value)} is not a finite number ({what})")
    return in_range(x, value, what)


def in_range(x: float, given: object, what: str) -> float:
    """``x`` if it is 0 or of magnitude within [1/MAX_MAGNITUDE, MAX_MAGNITUDE]; ``ValueError`` otherwise."""
    if x != 0.0 and not 1.0 / MAX_MAGNITUDE <= abs(x) <= MAX_MAGNITUDE:
        raise ValueError(f"{shown(given)} is out of range for {what}: numbers are 0 or of magnitude "
                         f"{1.0 / MAX_MAGNITUDE:g} .. {MAX_MAGNITUDE:g} (SI)")
    return x


def to_si(value: object, kind: str) -> float:
    """Convert a number (already SI) or a unit string to a finite SI float of dimension ``kind``.

    Raises
    ------
    ValueError
        If the string is not a number and units, is too long, names an unknown unit, has another
        dimension, or the value is not finite.
    """
    dim, unit = DIMENSIONS[kind]
    if isinstance(value, bool):
        raise ValueError(f"expected a {kind} in {unit}, got a boolean")
    if isinstance(value, (int, float)):
        return finite_number(value, f"a {kind} in {unit}")
    if not isinstance(value, str):
        raise ValueError(f"expected a {kind} in {unit} (a number or a string like '1 {unit}')")
    if len(value) > MAX_UNIT_STRING:
        raise ValueError(f"{shown(value)} is too long for a {kind} ({len(value)} characters; at most "
                         f"{MAX_UNIT_STRING}): write a number and its unit, like '1 {unit}'")
    m = UNIT_PATTERN.fullmatch(value)
    if m is None:
        if _BARE_NUMBER.fullmatch(value):
            raise ValueError(f"{shown(value)} has no unit; write a number for SI or a {kind} like '1 {unit}'")
        raise ValueError(f"cannot read {shown(value)} as a {kind}: write a number, then units, nothing else "
                         f"(like '1 {unit}')")
    return _convert(value, float(m.group(1)), m.group(2), kind)


def _convert(value: str, magnitude: float, unit_text: str, kind: str) -> float:
    """SI value of ``magnitude`` in the units ``unit_text`` (checked: known, of dimension ``kind``)."""
    dim, unit = DIMENSIONS[kind]
    common = COMMON_UNITS.get(unit_text)
    if common is None:
        si = _pint_si(value, magnitude, unit_text, kind)
    elif kind not in common[1]:
        raise ValueError(f"{shown(value)} is not a {kind}: expected units of {unit}")
    else:
        si = magnitude * common[0]
    if not math.isfinite(magnitude) or not math.isfinite(si):
        raise ValueError(f"{shown(value)} is not a finite {kind}")
    return in_range(si, value, f"a {kind} in {unit}")


def _pint_si(value: str, magnitude: float, unit_text: str, kind: str) -> float:
    """pint's SI value of ``magnitude`` in ``unit_text``, checked: known units of dimension ``kind``."""
    dim, unit = DIMENSIONS[kind]
    try:
        units = _units(unit_text)
    except Exception as exc:  # noqa: BLE001 - pint raises several unrelated exception types
        raise ValueError(f"cannot read {shown(value)} as a {kind}: {shown(str(exc), 80)}") from None
    q = _registry().Quantity(magnitude, units)
    if q.dimensionless:
        if kind == "angular_velocity":
            raise ValueError(f"{shown(value)} has no time unit; a {kind} is in {unit}")
        raise ValueError(f"{shown(value)} has no unit; write a number for SI or a {kind} like '1 {unit}'")
    if not q.check(dim):
        raise ValueError(f"{shown(value)} is not a {kind}: expected units of {unit}")
    return float(q.to_base_units().magnitude)


class ToSI:
    """The conversion a quantity field applies, ``to_si(value, kind)``; the field's kind is readable
    (the JSON schema and families name a field's unit from it)."""

    def __init__(self, kind: str):
        self.kind = kind

    def __call__(self, value: object) -> float:
        return to_si(value, self.kind)

    @property
    def unit(self) -> str:
        """The SI unit of the kind (m, Pa, ...)."""
        return DIMENSIONS[self.kind][1]


def quantity(kind: str) -> BeforeValidator:
    """A pydantic validator that turns a unit string of ``kind`` into an SI float."""
    return BeforeValidator(ToSI(kind))


Length = Annotated[float, quantity("length")]
Time = Annotated[float, quantity("time")]
Velocity = Annotated[float, quantity("velocity")]
Acceleration = Annotated[float, quantity("acceleration")]
AngularVelocity = Annotated[float, quantity("angular_velocity")]
Pressure = Annotated[float, quantity("pressure")]
Density = Annotated[float, quantity("density")]
DampingCoefficient = Annotated[float, quantity("damping")]
Frequency = Annotated[float, quantity("frequency")]


def length_si(value: object) -> float:
    """A length of a scenario dict (a number in m, or a quantity string like "5 mm") in m."""
    return to_si(value, "length")


def si_domain(data: dict) -> dict:
    """The ``domain`` table of a scenario dict (before validation) in SI: lo, hi [m], periodic."""
    d = data.get("domain", {})
    return {"lo": [length_si(c) for c in d["lo"]], "hi": [length_si(c) for c in d["hi"]],
            "periodic": d.get("periodic", (False, False, False))}
