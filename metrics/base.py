"""What every metric returns: a named, unit-carrying measurement, and its comparison to a reference."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Measurement:
    """One measured (or reference) quantity.

    Attributes
    ----------
    name : str
        Stable identifier, e.g. ``"contact_duration"``; references use the same names.
    value : float
        The value, in SI units.
    unit : str
        Its SI unit (``"1"`` for dimensionless).
    uncertainty : float or None
        Estimated bound of the error the measurement itself adds (e.g. sampling), same unit;
        ``None`` when not estimated. It does not include the engine's integration error.
    note : str
        How it was obtained, in a phrase.
    """

    name: str
    value: float
    unit: str
    uncertainty: float | None = None
    note: str = ""


@dataclass(frozen=True)
class Validity:
    """Where a reference holds, and whether this scene is inside.

    Attributes
    ----------
    reference : str
        Which theory (``"Hertz impact ODE"``, ``"rigid-body impulse theory"``).
    holds : str
        Where it holds, in words, with its conditions.
    inside : bool
        Whether the scene meets them.
    detail : str
        The scene's numbers for the conditions (why it is outside, or how far inside).
    condition : str
        The condition the scene fails (or meets), in a few words (``"in gross sliding only"``).
    """

    reference: str
    holds: str
    inside: bool
    detail: str = ""
    condition: str = ""

    @property
    def reason(self) -> str:
        """What a "no reference" verdict says: which theory, the condition, and this scene's numbers."""
        return f"{self.reference} holds {self.condition or self.holds}" + (f"; here {self.detail}" if self.detail else "")


@dataclass(frozen=True)
class Comparison:
    """A measurement set against a reference value of the same name.

    ``relative_error`` is ``(measured - reference) / |reference|`` (signed), see
    :func:`relative_error`; ``nan`` when the scene is outside the reference's domain
    (``validity.inside`` False: there is no reference to compare with, ``validity.reason`` says why).
    """

    measured: Measurement
    reference: Measurement
    relative_error: float
    validity: Validity | None = None

    @property
    def outside(self) -> str:
        """Why the reference does not hold for this scene ('' when it does)."""
        return self.validity.reason if self.validity is not None and not self.validity.inside else ""

    @property
    def name(self) -> str:
        return self.measured.name

    @property
    def unit(self) -> str:
        return self.measured.unit


def relative_error(value: float, reference: float) -> float:
    """Signed relative error ``(value - reference) / |reference|``.

    Parameters
    ----------
    value, reference : float
        Measured and reference values.

    Returns
    -------
    float
        The relative error; ``nan`` if either is ``nan``.

    Raises
    ------
    ValueError
        If ``reference`` is 0 (a relative error is undefined: compare absolutely).
    """
    if math.isnan(value) or math.isnan(reference):
        return math.nan
    if reference == 0.0:
        raise ValueError("relative error against a zero reference is undefined; compare absolutely")
    return (value - reference) / abs(reference)
