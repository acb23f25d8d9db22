"""The table of common units (scenarios/units.py) reads values exactly as pint does."""

from __future__ import annotations

import random

import pytest

from demxval.scenarios import units
from demxval.scenarios.units import COMMON_UNITS, DIMENSIONS, to_si


@pytest.mark.parametrize("text", sorted(COMMON_UNITS))
def test_common_unit_is_pints(text):
    """Factor and kinds of each table entry are pint's, and pint's SI value of every magnitude is
    ``magnitude * factor`` (the same double), so reading through the table changes no value."""
    reg = units._registry()
    q = reg.Quantity(1.0, units._units(text))
    factor, kinds = COMMON_UNITS[text]
    assert float(q.to_base_units().magnitude) == factor
    assert kinds == tuple(k for k, (dim, _) in DIMENSIONS.items() if q.check(dim))
    rng = random.Random(text)
    for _ in range(2000):
        m = rng.choice([rng.uniform(-1e3, 1e3), 10 ** rng.uniform(-20, 20), rng.randint(0, 10**6) / 10 ** rng.randint(0, 8)])
        assert float(reg.Quantity(m, units._units(text)).to_base_units().magnitude) == m * factor


def test_table_and_pint_agree_on_strings_and_errors(monkeypatch):
    """The same unit strings give the same values, and the same errors, with the table and without."""
    cases = [("65 GPa", "pressure"), ("2500 kg/m^3", "density"), ("0.4 mm", "length"), ("-0.1 m/s", "velocity"),
             ("200 us", "time"), ("3 1/s", "frequency"), ("1.5 g/cm^3", "density"), ("0.4 mm", "velocity"),
             ("1e999 mm", "length"), ("1e-40 m", "length"), ("5 Hz", "angular_velocity")]

    def read(value, kind):
        try:
            return to_si(value, kind)
        except ValueError as err:
            return str(err)

    with_table = [read(v, k) for v, k in cases]
    monkeypatch.setattr(units, "COMMON_UNITS", {})
    assert with_table == [read(v, k) for v, k in cases]
