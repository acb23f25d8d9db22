"""The 1D elastic column of the resonance set-up: quarter-wave modes, strain profiles, f(lambda/4) from M.

Geometry and conventions used throughout (see :func:`column_strain` for the derivation): the
column occupies ``0 <= x <= L``, ``x`` measured from the servo-controlled wall (the paper's bottom
wall) towards the driven wall (the top wall, at ``x = L``); ``L`` is the sample height ``l_y``,
wall to wall. Mode ``n = 1, 2, 3`` is the ``lambda/4, 3 lambda/4, 5 lambda/4`` mode.
"""

from __future__ import annotations

import math

import numpy as np

from ..base import Measurement

#: mode number n -> the name the paper gives it (L = (2n - 1) lambda / 4)
MODE_NAMES = {1: "lambda/4", 2: "3 lambda/4", 3: "5 lambda/4"}


def mode_name(n: int) -> str:
    """``"lambda/4"``, ``"3 lambda/4"``, ``"5 lambda/4"``, ... for mode ``n >= 1``."""
    if n < 1:
        raise ValueError(f"mode number n must be >= 1, got {n}")
    return MODE_NAMES.get(n, f"{2 * n - 1} lambda/4")


def mode_wavenumber(n: int, height: float) -> float:
    """Wave number of mode ``n``: ``k_n = (2n - 1) pi / (2 L)`` [1/m] (``L = (2n - 1) lambda/4``)."""
    if not height > 0:
        raise ValueError(f"height must be > 0 m, got {height}")
    mode_name(n)
    return (2 * n - 1) * math.pi / (2.0 * height)


def mode_frequency(n: int, wave_speed: float, height: float) -> float:
    """Resonance frequency of mode ``n`` of the column: ``f_n = (2n - 1) c / (4 L)`` [Hz]."""
    return mode_wavenumber(n, height) * wave_speed / (2.0 * math.pi)


def column_strain(x, frequency: float, wave_speed: float, height: float, quality: float | None = None):
    """Complex strain amplitude of the driven column per unit drive strain, at heights ``x``.

    Derivation. The column obeys the 1D wave equation ``rho u_tt = M u_xx`` (``u`` the
    displacement along ``x``, ``M`` the P-wave modulus, ``c = sqrt(M / rho)``) on
    ``0 <= x <= L``. Boundary conditions of the set-up:

    - at ``x = L`` the driven wall imposes the displacement, ``u(L, t) = U sin(w t)``;
    - at ``x = 0`` the servo wall keeps the wall stress at ``sigma``, so the *dynamic* stress
      vanishes there: ``M u_x(0, t) = 0`` (an ideal servo; a real one is nearly so at the mode
      frequencies, ENGINE-NOTES "Probing a column").

    The steady state ``u = X(x) sin(w t)`` needs ``X'' + k^2 X = 0`` with ``k = w / c``;
    ``X'(0) = 0`` leaves ``X = C cos(k x)`` and ``X(L) = U`` gives ``C = U / cos(k L)``:

        u(x, t) = U cos(k x) / cos(k L) sin(w t),
        eps(x, t) = u_x = -U k sin(k x) / cos(k L) sin(w t).

    The response diverges where ``cos(k L) = 0``: ``k L = (2n - 1) pi / 2``, i.e.
    ``L = lambda/4, 3 lambda/4, 5 lambda/4`` and ``f_n = (2n - 1) c / (4 L)``. At resonance the
    strain profile is ``sin(k_n x)``: a strain NODE at the servo wall ``x = 0`` (where the
    displacement has its antinode) and a strain ANTINODE at the driven wall ``x = L`` (where the
    displacement, bounded by ``U``, is a node of the resonant motion). Inside, further strain
    nodes sit at ``x = 2 j L / (2n - 1)``, ``j = 1 .. n - 1``: for ``3 lambda/4`` at
    ``x = 2L/3 = 0.667 L`` (the paper's "node at 0.66 l_y"), for ``5 lambda/4`` at ``0.4 L`` and
    ``0.8 L``. As ``w -> 0`` the column translates rigidly with the wall (the servo wall follows)
    and the strain vanishes as ``(k L)^2 x / L``.

    Damping (optional) with a frequency-independent quality factor ``Q``: the modulus becomes
    ``M (1 + i / Q)``, i.e. ``k = w / (c sqrt(1 + i / Q))``; the same formulas hold with complex
    ``k`` (a phase now varies along the height, and the peaks are finite, of half-power width
    ``f_n / Q``).

    Parameters
    ----------
    x : array_like
        Heights from the servo wall [m], ``0 <= x <= L``.
    frequency : float
        Drive frequency [Hz].
    wave_speed : float
        ``c = sqrt(M / rho)`` [m/s].
    height : float
        ``L`` [m].
    quality : float, optional
        ``Q`` of the damped column; ``None`` for the ideal (undamped) one.

    Returns
    -------
    numpy.ndarray (complex)
        ``eps(x) / (U / L) = -k L sin(k x) / cos(k L)``: multiply by ``U / L`` (the signed drive
        strain) for the strain amplitude; the phase is relative to ``u(L, t)``.
    """
    x = np.asarray(x, float)
    k = _wavenumber(frequency, wave_speed, quality)
    return -k * height * np.sin(k * x) / np.cos(k * height)


def pair_strain(x_lower, x_upper, frequency: float, wave_speed: float, height: float,
                quality: float | None = None):
    """Strain between two heights per unit drive strain: what a pair of layers measures.

    ``(u(x2) - u(x1)) / (x2 - x1) / (U / L) = L (cos k x2 - cos k x1) / (cos(k L) (x2 - x1))``,
    the mean of :func:`column_strain` over ``[x1, x2]`` (``u`` as derived there).
    """
    x1, x2 = np.asarray(x_lower, float), np.asarray(x_upper, float)
    k = _wavenumber(frequency, wave_speed, quality)
    return height * (np.cos(k * x2) - np.cos(k * x1)) / (np.cos(k * height) * (x2 - x1))


def mode_profile(n: int, x_lower, x_upper, height: float) -> np.ndarray:
    """Ideal strain profile of mode ``n`` as seen by layer pairs: the mean of ``sin(k_n x)`` over
    each pair ``[x1, x2]``, ``(cos k_n x1 - cos k_n x2) / (k_n (x2 - x1))`` (unit amplitude).

    At resonance the strain of the ideal column is ``proportional to sin(k_n x)`` (see
    :func:`column_strain`); a pair of layers ``x2 - x1`` apart measures its mean over the pair,
    which is ``sin(k_n x_mid)`` times ``sinc``-like factor ``sin(k_n D / 2) / (k_n D / 2)``
    (``D = x2 - x1``; 0.96 for the paper's 0.214 l_y pairs at ``3 lambda/4``). When
    ``x1 == x2`` (a point) the point value ``sin(k_n x)`` is returned.
    """
    x1, x2 = np.broadcast_arrays(np.asarray(x_lower, float), np.asarray(x_upper, float))
    k = mode_wavenumber(n, height)
    d = x2 - x1
    point = np.abs(d) < 1e-12 * height
    safe = np.where(point, 1.0, d)
    return np.where(point, np.sin(k * x1), (np.cos(k * x1) - np.cos(k * x2)) / (k * safe))


def _wavenumber(frequency: float, wave_speed: float, quality: float | None) -> complex | float:
    if not wave_speed > 0:
        raise ValueError(f"wave_speed must be > 0 m/s, got {wave_speed}")
    if quality is not None and not quality > 0:
        raise ValueError(f"quality must be > 0 (or None for no damping), got {quality}")
    w = 2.0 * math.pi * frequency
    return w / wave_speed if quality is None else w / (wave_speed * np.sqrt(1.0 + 1j / quality))


def quarter_wave_prediction(modulus: float, packing_fraction: float, solid_density: float, height: float,
                            d_modulus: float = 0.0, d_packing_fraction: float = 0.0,
                            d_height: float = 0.0, n: int = 1) -> Measurement:
    """Predicted frequency of mode ``n`` from a measured P-wave modulus.

    ``f_n = (2n - 1) sqrt(M / rho_bulk) / (4 l_y)`` with ``rho_bulk = phi rho_s``
    (:func:`mode_frequency` with ``c = sqrt(M / rho_bulk)``); ``n = 1`` is
    ``f(lambda/4) = sqrt(M / rho_bulk) / (4 l_y)``. Uncertainties of ``M``, ``phi`` and ``l_y``
    (independent) are propagated to first order:
    ``(df/f)^2 = (dM / 2M)^2 + (dphi / 2phi)^2 + (dl / l)^2``.

    Parameters
    ----------
    modulus : float
        Constrained (P-wave) modulus ``M`` [Pa] (e.g. from :func:`demxval.metrics.moduli.constrained_modulus`).
    packing_fraction : float
        ``phi``, in (0, 1).
    solid_density : float
        Density of the grains ``rho_s`` [kg/m^3].
    height : float
        Sample height ``l_y`` [m].
    d_modulus, d_packing_fraction, d_height : float
        Their uncertainties (same units).
    n : int
        Mode number (1 for lambda/4).

    Returns
    -------
    Measurement
        ``"f_quarter_wave_predicted"`` [Hz] (named ``f_mode{n}_predicted`` for ``n > 1``).
    """
    if not modulus > 0:
        raise ValueError(f"modulus must be > 0 Pa, got {modulus}")
    if not 0 < packing_fraction < 1:
        raise ValueError(f"packing_fraction must be in (0, 1), got {packing_fraction}")
    if not solid_density > 0:
        raise ValueError(f"solid_density must be > 0 kg/m^3, got {solid_density}")
    rho = packing_fraction * solid_density
    f = mode_frequency(n, math.sqrt(modulus / rho), height)
    rel = math.sqrt((d_modulus / (2 * modulus)) ** 2 + (d_packing_fraction / (2 * packing_fraction)) ** 2
                    + (d_height / height) ** 2)
    name = "f_quarter_wave_predicted" if n == 1 else f"f_mode{n}_predicted"
    return Measurement(name, f, "Hz", f * rel,
                       f"(2n-1) sqrt(M / (phi rho_s)) / (4 l_y), n = {n} ({mode_name(n)}), "
                       f"M = {modulus:.4g} Pa, rho_bulk = {rho:.4g} kg/m^3")
