"""Resonance study summaries: Hertzian scaling with stress, the paper's collapse, softening and linearity.

Hertzian scaling (the paper's eqs. 9-11). A Hertz contact ``F ~ Y R*^(1/2) delta^(3/2)`` under a
confining stress ``sigma ~ F / R*^2`` has ``delta / R* = (sigma / Y)^(2/3)`` (eq. 10): the static
strain ``eps_0`` and, at fixed drive, the local strain of a mode scale as ``sigma^(2/3)``. Its
stiffness ``K_c = d sigma / d eps_0 = Y (sigma / Y)^(1/3)``, so a mode frequency
``f ~ (1 / l_y) sqrt(K_c / rho) ~ (sigma / Y)^(1/6)`` (eq. 11). Fig. 3 (bottom) collapses all
stresses by plotting ``f / (sigma / Y)^(1/6)`` against ``eps_local / (sigma / Y)^(2/3)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .moduli import CONFIDENCE, PowerLaw, linear_fit, power_law

#: Hertz: f ~ sigma^(1/6), local strain ~ sigma^(2/3) (module docstring)
FREQUENCY_EXPONENT = 1.0 / 6.0
STRAIN_EXPONENT = 2.0 / 3.0


@dataclass(frozen=True)
class ScalingExponent:
    """A log-log power law ``value ~ sigma^n``, with its interval set against the expected ``n``.

    Attributes
    ----------
    law : PowerLaw
        The fit (``law.exponent``, ``law.interval``: t-distribution, ``n - 2`` degrees of freedom).
    expected : float
        The theory's exponent (1/6 or 2/3).
    contains_expected : bool
        Is ``expected`` inside the interval?
    deviation : float
        ``exponent - expected``.
    """

    law: PowerLaw
    expected: float
    contains_expected: bool
    deviation: float


def scaling_exponent(stress, values, expected: float, confidence: float = CONFIDENCE) -> ScalingExponent:
    """Fit ``log value = n log sigma + c`` (:func:`demxval.metrics.moduli.power_law`) and compare ``n``.

    Use ``expected = FREQUENCY_EXPONENT`` for ``f(3 lambda/4)`` against ``sigma`` and
    ``STRAIN_EXPONENT`` for the local strain of the mode. The fit is ordinary least squares on
    the logs (the values' own uncertainties are not used: the scatter between packings, which
    the residuals measure, dominates them).

    Raises
    ------
    ValueError
        Fewer than 3 points, a non-positive value (from ``power_law``).
    """
    law = power_law(stress, values, confidence)
    return ScalingExponent(law, float(expected), law.contains(expected), law.exponent - expected)


@dataclass(frozen=True)
class Collapse:
    """The paper's Fig. 3 (bottom): frequencies and local strains rescaled by Hertzian theory.

    ``frequency = f / (sigma / Y)^(1/6)`` [Hz], ``strain = eps_local / (sigma / Y)^(2/3)`` [1];
    ``dimensionless = f l_y sqrt(rho / Y) / (sigma / Y)^(1/6)`` when ``height`` and ``density``
    were given (eq. 11 with its constant left free), else ``None``.
    """

    frequency: np.ndarray
    strain: np.ndarray
    dimensionless: np.ndarray | None
    modulus: float


def hertz_collapse(frequency, local_strain, stress, modulus: float, height: float | None = None,
                   density: float | None = None) -> Collapse:
    """Rescale ``(f, eps_local)`` measured at ``sigma`` so that Hertzian packings collapse.

    Parameters
    ----------
    frequency, local_strain, stress : array_like
        Peak frequency [Hz], local strain amplitude at the peak [1], confining stress [Pa], one
        entry per (packing, drive amplitude).
    modulus : float
        The material modulus ``Y`` of ``sigma / Y`` [Pa]. Any fixed modulus collapses the data;
        the paper writes ``F = Y sqrt(R*) delta^(3/2)``, which makes it (4/3 of) the contact's
        ``Y* = Y / (2 (1 - nu^2))``; pass what the report states.
    height, density : float, optional
        ``l_y`` [m] and the bulk density ``rho`` [kg/m^3] for the dimensionless frequency.

    Raises
    ------
    ValueError
        Mismatched lengths, a non-positive stress or modulus.
    """
    f, e, s = (np.asarray(a, float) for a in (frequency, local_strain, stress))
    if not f.shape == e.shape == s.shape:
        raise ValueError(f"frequency, local_strain and stress must have one shape: {f.shape}, {e.shape}, {s.shape}")
    if np.any(~(s > 0)) or not modulus > 0:
        raise ValueError("stress and modulus must be > 0 Pa")
    r = s / modulus
    fs = f / r ** FREQUENCY_EXPONENT
    dimless = None
    if height is not None and density is not None:
        dimless = fs * height * math.sqrt(density / modulus)
    return Collapse(fs, e / r ** STRAIN_EXPONENT, dimless, float(modulus))


# ============================================================================ softening
@dataclass(frozen=True)
class LinearityThreshold:
    """The smallest drive strain at which a quantity leaves its small-amplitude value.

    Attributes
    ----------
    threshold : float or None
        That drive strain, or ``None`` if every amplitude measured stayed linear.
    bracket : tuple of float
        ``(largest linear drive below it, threshold)``: the response became nonlinear somewhere
        between; ``(largest measured, inf)`` when none departed.
    reference : float
        The small-amplitude value (at the smallest drive).
    departures : numpy.ndarray
        ``(value - reference) / |reference|`` per drive, sorted by drive.
    drive : numpy.ndarray
        The drive strains, sorted.
    criterion : str
        The rule applied, in words.
    """

    threshold: float | None
    bracket: tuple[float, float]
    reference: float
    departures: np.ndarray
    drive: np.ndarray
    criterion: str


def linearity_threshold(drive, values, uncertainties, rel_bound: float, z: float = 1.96) -> LinearityThreshold:
    """Where a peak frequency (or normalised response) stops being independent of the drive.

    The smallest drive strain is the reference. A larger drive ``i`` departs when both

        |v_i - v_0| > z sqrt(u_i^2 + u_0^2)     (significant: outside the combined uncertainty)
        |v_i - v_0| > rel_bound |v_0|           (material: larger than the stated bound)

    hold. Both are needed: significance alone would call a precise measurement's 0.01 % shift
    nonlinear, and a bound alone would call noise a softening. ``rel_bound`` is a tolerance
    (``reports/tolerances.py``: ``LINEARITY_FREQUENCY`` for peak frequencies, whose reason it
    states); ``z = 1.96`` is a two-sided 95 % test per amplitude. The threshold is the first
    departing drive; the bracket is that and the largest non-departing drive below it.

    Parameters
    ----------
    drive : array_like
        Drive strains ``A / l_y`` (any order, at least 2, distinct).
    values, uncertainties : array_like
        Measured quantity per drive and its 1 sigma.
    rel_bound : float
        Relative departure that counts as nonlinear (>= 0).
    z : float
        Coverage factor of the combined uncertainty.

    Raises
    ------
    ValueError
        Fewer than 2 drives, repeated drives, mismatched lengths, a negative bound.
    """
    d, v, u = (np.asarray(a, float) for a in (drive, values, uncertainties))
    if not d.shape == v.shape == u.shape or d.ndim != 1:
        raise ValueError(f"drive, values and uncertainties must be 1-D of one length: {d.shape}, {v.shape}, {u.shape}")
    if len(d) < 2 or len(np.unique(d)) != len(d):
        raise ValueError(f"a linearity threshold needs >= 2 distinct drive strains, got {d.tolist()}")
    if rel_bound < 0 or z < 0:
        raise ValueError(f"rel_bound and z must be >= 0, got {rel_bound}, {z}")
    order = np.argsort(d)
    d, v, u = d[order], v[order], u[order]
    delta = v - v[0]
    out = (np.abs(delta) > z * np.hypot(u, u[0])) & (np.abs(delta) > rel_bound * abs(v[0]))
    out[0] = False
    crit = f"|v - v0| > {z:g} x combined 1 sigma and > {rel_bound:.3g} |v0|, v0 at drive {d[0]:.4g}"
    dep = delta / abs(v[0])
    if not out.any():
        return LinearityThreshold(None, (float(d[-1]), math.inf), float(v[0]), dep, d, crit)
    i = int(np.argmax(out))
    return LinearityThreshold(float(d[i]), (float(d[i - 1]), float(d[i])), float(v[0]), dep, d, crit)


@dataclass(frozen=True)
class Softening:
    """Peak frequency against drive strain: the slope of ``f`` in ``log eps_drive`` and the total shift.

    ``shift`` is ``(f(largest drive) - f(smallest)) / f(smallest)``; ``slope`` the least-squares
    ``d (f / f_0) / d log10(eps_drive)`` (negative when the packing softens), with its 95 %
    half-width (t-distribution; ``nan`` with fewer than 3 drives).
    """

    drive: np.ndarray
    frequency: np.ndarray
    shift: float
    slope: float
    half_width: float


def softening(drive, frequency) -> Softening:
    """Summarise a softening curve (see :class:`Softening`); sorted by drive."""
    d, f = np.asarray(drive, float), np.asarray(frequency, float)
    if d.shape != f.shape or len(d) < 2:
        raise ValueError(f"drive and frequency must have one length >= 2, got {d.shape}, {f.shape}")
    if np.any(~(d > 0)) or np.any(~(f > 0)):
        raise ValueError("drive strains and frequencies must be > 0")
    o = np.argsort(d)
    d, f = d[o], f[o]
    slope, hw = math.nan, math.nan
    if len(d) >= 3 and np.ptp(d) > 0:
        fit = linear_fit(np.log10(d), f / f[0])
        slope, hw = fit.slope, fit.half_width
    return Softening(d, f, float(f[-1] / f[0] - 1.0), slope, hw)
