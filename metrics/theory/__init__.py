"""Theory references: Hertz impact, rigid-body oblique impact, effective medium theory, the driven 1D column."""

from .column import (
    MODE_NAMES, column_strain, mode_frequency, mode_name, mode_profile, pair_strain, quarter_wave_prediction,
)
from .emt import EffectiveModuli, digby, walton
from .hertz import ClosedForm, HertzContact, ImpactHistory, closed_form, integrate_impact
from .oblique import (
    ObliqueRebound, PairRebound, pair_spin_impact, sliding_threshold, sphere_plane_oblique,
)

__all__ = [
    "MODE_NAMES", "column_strain", "mode_frequency", "mode_name", "mode_profile", "pair_strain",
    "quarter_wave_prediction",
    "ClosedForm", "HertzContact", "ImpactHistory", "closed_form", "integrate_impact",
    "EffectiveModuli", "digby", "walton",
    "ObliqueRebound", "PairRebound", "pair_spin_impact", "sliding_threshold", "sphere_plane_oblique",
]
