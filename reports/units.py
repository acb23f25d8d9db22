"""Units for reading: an SI prefix per column (MPa, kPa, us) chosen from its values, the unit in every header."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

#: prefixes from large to small (ASCII "u" for micro, as in the plots' axis labels)
PREFIXES = ((1e9, "G"), (1e6, "M"), (1e3, "k"), (1.0, ""), (1e-3, "m"), (1e-6, "u"), (1e-9, "n"))
#: units that take a prefix (the first unit of a compound one: "m/s" -> "mm/s"); others are shown as
#: they are (1, rad, deg, particle-steps/s...)
PREFIXABLE = ("Pa", "N", "m", "s", "J", "Hz", "N m", "m/s")


def prefix_for(values, unit: str) -> tuple[float, str]:
    """The factor and unit to show ``values`` [``unit``] in: the prefix that puts the median of
    their finite non-zero magnitudes in [1, 1000) (``(1.0, unit)`` for units without prefixes)."""
    if unit not in PREFIXABLE:
        return 1.0, unit
    mags = np.abs(np.asarray([v for v in values if isinstance(v, (int, float)) and math.isfinite(v) and v != 0],
                             dtype=float))
    if mags.size == 0:
        return 1.0, unit
    typical = float(np.median(mags))
    for factor, prefix in PREFIXES:
        if typical >= factor:
            return factor, prefix + unit
    return PREFIXES[-1][0], PREFIXES[-1][1] + unit


def with_units(df: pd.DataFrame, units: dict[str, str]) -> pd.DataFrame:
    """``df`` with each column of ``units`` scaled to its reading prefix and headed ``name [unit]``
    (columns not in ``units`` unchanged; "1" is shown as ``[-]``)."""
    out = df.copy()
    names = {}
    for col, unit in units.items():
        if col not in out:
            continue
        factor, shown = prefix_for(out[col].tolist(), unit)
        if factor != 1.0:
            out[col] = [v / factor if isinstance(v, (int, float)) and not isinstance(v, bool) else v for v in out[col]]
        names[col] = f"{col} [{'-' if shown == '1' else shown}]"
    return out.rename(columns=names)


def fmt_si(value: float, unit: str, digits: int = 4) -> str:
    """One value with its reading prefix: ``211.3 MPa``, ``55 kPa``, ``3.417 us``."""
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        return ""
    factor, shown = prefix_for([value], unit)
    return f"{value / factor:.{digits}g} {'' if shown == '1' else shown}".rstrip()
