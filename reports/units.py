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


_PA = ("stress", "wall_stress", "mean_stress", "axial_stress_contacts", "mean_stress_contacts", "constrained_modulus",
       "shear_modulus", "youngs_modulus", "constrained_modulus_uncertainty", "shear_modulus_uncertainty",
       "youngs_modulus_uncertainty", "youngs")
_S = ("dt", "at dt", "wall_time", "loop_time", "startup_time", "wall_time_total", "loop_time_min", "loop_time_max",
      "loop_time_double", "loop_time_float128", "engine_time")
_ONE = ("steps_per_contact", "rel_error", "tolerance", "predicted_error", "rel_difference", "largest rel. difference",
        "dt_error_estimate", "dt_tolerance", "error_at_finest_dt", "finest_steps_per_contact", "observed_order",
        "packing_fraction", "packing_fraction_core", "packing_fraction_core_box", "coordination",
        "coordination_nonrattler", "rattler_fraction", "load_bearing_contacts_per_particle", "lateral_stress_ratio",
        "kinetic_elastic_ratio", "unbalanced_force_ratio", "wall_stress_error", "worst_wall_stress_error",
        "max_kinetic_elastic_ratio", "poisson_ratio", "phi", "z_load", "z_nonrattler", "harness_overhead",
        "harness_overhead_median", "exponent", "ci_low", "ci_high", "emt_exponent", "dt_rayleigh", "fraction",
        "standard_error", "difference", "error", "error_sem", "poisson_ratio_uncertainty", "requested", "mapped",
        "native input", "mapped error", "native error", "error_spread", "best_error", "level")
#: the unit of every column name the reports use (html.table heads each with its unit, at its reading
#: prefix); a summary column ``<name>_mean`` / ``<name>_std`` takes ``<name>``'s unit
COLUMN_UNITS = {**{c: "Pa" for c in _PA}, **{c: "s" for c in _S}, **{c: "1" for c in _ONE},
                "particle_steps_per_s": "particle-steps/s", "particle_steps_per_s_median": "particle-steps/s"}
COLUMN_UNITS.update({f"{c}_{s}": u for c, u in list(COLUMN_UNITS.items()) for s in ("mean", "std")})
