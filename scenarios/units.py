"""Unit strings on input ("65 GPa", "0.2 m/s"), converted once to SI floats.

A bare number is taken as already in SI. A string is parsed with pint and must have the
dimension the field expects; anything else is a validation error naming the expected unit.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Annotated

import pint
from pydantic import BeforeValidator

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


@lru_cache(maxsize=1)
def _registry() -> pint.UnitRegistry:
    return pint.UnitRegistry()


def to_si(value: object, kind: str) -> float:
    """Convert a number (already SI) or a unit string to an SI float of dimension ``kind``.

    Raises
    ------
    ValueError
        If the string does not parse, or parses to another dimension.
    """
    dim, unit = DIMENSIONS[kind]
    if isinstance(value, bool):
        raise ValueError(f"expected a {kind} in {unit}, got a boolean")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):
        raise ValueError(f"expected a {kind} in {unit} (a number or a string like '1 {unit}')")
    ureg = _registry()
    try:
        q = ureg.Quantity(value.strip())
    except Exception as exc:  # pint raises several unrelated exception types
        raise ValueError(f"cannot read {value!r} as a {kind}: {exc}") from None
    if isinstance(q, (int, float)) or q.dimensionless:
        if kind == "angular_velocity" and (q.dimensionless or str(q.units) == "radian"):
            raise ValueError(f"{value!r} has no time unit; a {kind} is in {unit}")
        raise ValueError(f"{value!r} has no unit; write a number for SI or a {kind} like '1 {unit}'")
    if not q.check(dim):
        raise ValueError(f"{value!r} is not a {kind}: expected units of {unit}")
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
