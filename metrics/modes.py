"""Mode identification: the strain profile over the height from many thin layers, fitted against the ideal modes.

Heights ``x`` are measured from the servo-controlled wall, as in
:mod:`demxval.metrics.theory.column` (whose :func:`~demxval.metrics.theory.column.column_strain`
derives the ideal profiles: strain node at the servo wall, antinode at the driven wall).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .lockin import LockIn, analysis_window, local_strain, lock_in
from .theory.column import mode_name, mode_profile, mode_wavenumber


@dataclass(frozen=True)
class StrainProfile:
    """Lock-in strain amplitude and phase of layer pairs over the height at one drive frequency.

    Attributes
    ----------
    x_lower, x_upper : numpy.ndarray
        Mean heights of each pair's two layers over the analysis window, from the servo wall [m].
    height : float
        ``L``, servo wall to driven wall [m].
    frequency : float
        Drive frequency [Hz].
    lock : LockIn
        The lock-in of every pair (arrays of shape (P,)): amplitude, phase and their 1 sigma.
    pairs : numpy.ndarray
        (P, 2) layer indices (lower, upper) in the series.
    """

    x_lower: np.ndarray
    x_upper: np.ndarray
    height: float
    frequency: float
    lock: LockIn
    pairs: np.ndarray

    @property
    def x_mid(self) -> np.ndarray:
        """Pair midpoints [m]."""
        return 0.5 * (self.x_lower + self.x_upper)

    @property
    def complex(self) -> np.ndarray:
        """Complex strain amplitude of each pair (``amplitude exp(i phase)``)."""
        return self.lock.complex

    def identify(self, modes=(1, 2, 3), use_phase: bool = True) -> "ModeIdentification":
        """:func:`identify_mode` on this profile (chi-square with the lock-in uncertainties);
        ``use_phase=False`` fits the amplitudes alone (``magnitude=True``)."""
        return identify_mode(self.x_lower, self.x_upper, self.complex if use_phase else self.lock.amplitude,
                             self.height, modes, self.lock.d_amplitude, magnitude=not use_phase)


def layer_pairs(centres, separation: float | None = None) -> np.ndarray:
    """Pairs of layers ``(lower, upper)``: neighbours, or pairs ``separation`` apart.

    ``centres`` are the layers' heights (any order). ``separation=None`` pairs each layer with
    the next one up. Otherwise each layer is paired with the layer whose centre is nearest to its
    own plus ``separation`` (the paper: ``0.214 l_y``), kept when that is within half the median
    spacing of the layers (so a pair at the top, with no layer that far above, is dropped).

    Raises
    ------
    ValueError
        Fewer than two layers, or no pair at that separation.
    """
    c = np.asarray(centres, float)
    if len(c) < 2:
        raise ValueError(f"a profile needs >= 2 layers, got {len(c)}")
    order = np.argsort(c)
    if separation is None:
        return np.column_stack([order[:-1], order[1:]])
    if not separation > 0:
        raise ValueError(f"separation must be > 0 m, got {separation}")
    cs = c[order]
    tol = 0.5 * float(np.median(np.diff(cs)))
    j = np.clip(np.searchsorted(cs, cs + separation), 1, len(cs) - 1)
    j = np.where(np.abs(cs[j - 1] - cs - separation) < np.abs(cs[j] - cs - separation), j - 1, j)
    keep = (np.abs(cs[j] - cs - separation) <= tol) & (j > np.arange(len(cs)))
    if not keep.any():
        raise ValueError(f"no pair of layers is separation = {separation:.4g} m apart (layers span "
                         f"{cs[0]:.4g}-{cs[-1]:.4g} m)")
    return np.column_stack([order[np.arange(len(cs))[keep]], order[j[keep]]])


def strain_profile(series, frequency: float, servo: float, driven: float, periods: float | None = None,
                   t0: float = 0.0, stop: float | None = None, separation: float | None = None) -> StrainProfile:
    """Strain amplitude and phase profile at one drive frequency from a :class:`LayerSeries`.

    For every pair (:func:`layer_pairs`), ``eps(t)`` of eq. 8 (:func:`~demxval.metrics.lockin.local_strain`,
    ``<dl>`` over the analysis window) and its lock-in (:func:`~demxval.metrics.lockin.lock_in`),
    all pairs at once (one least-squares solve with P right-hand sides).

    Parameters
    ----------
    series : LayerSeries
        Many thin layers (e.g. 60 slabs of 0.2 mm over 12 mm).
    frequency : float
        Drive frequency [Hz].
    servo, driven : float
        Coordinates of the servo wall and the driven wall along the series' axis [m] (where they
        are during the stage); ``x = |position - servo|``, ``L = |driven - servo|``.
    periods, t0, stop :
        As :func:`~demxval.metrics.lockin.lock_in`.
    separation : float, optional
        Distance between the two layers of a pair [m]; neighbouring layers by default.

    Returns
    -------
    StrainProfile
    """
    height = abs(driven - servo)
    if not height > 0:
        raise ValueError(f"servo ({servo}) and driven ({driven}) walls must differ")
    win = analysis_window(series.time, frequency, periods, t0, stop)
    mean_pos = series.position[win].mean(axis=0)
    sign = 1.0 if driven > servo else -1.0
    pairs = layer_pairs(sign * mean_pos, separation)
    pos = series.position
    lo_pos, up_pos = (pos[:, pairs[:, 0]], pos[:, pairs[:, 1]]) if sign > 0 else (pos[:, pairs[:, 1]], pos[:, pairs[:, 0]])
    eps = local_strain(lo_pos, up_pos, win).strain
    lock = lock_in(series.time, eps, frequency, periods, t0, stop)
    x = sign * (mean_pos - servo)
    return StrainProfile(x[pairs[:, 0]], x[pairs[:, 1]], float(height), float(frequency), lock, pairs)


@dataclass(frozen=True)
class ModeIdentification:
    """The profile fitted against each ideal mode; the best fit names the mode.

    Attributes
    ----------
    mode : str
        Name of the best-fitting mode (highest ``R^2``).
    n : int
        Its mode number.
    r2 : dict
        Mode name -> ``R^2`` of its fit (may be negative: worse than a constant).
    amplitude : dict
        Mode name -> fitted (complex) amplitude ``C`` of ``C s_n(x)``.
    chi2 : dict
        Mode name -> reduced chi-square with the given uncertainties (``nan`` without).
    runner_up : str
        The second-best mode.
    margin : float
        ``R^2(best) - R^2(runner-up)``: how decisive the naming is.
    """

    mode: str
    n: int
    r2: dict
    amplitude: dict
    chi2: dict
    runner_up: str
    margin: float


def identify_mode(x_lower, x_upper, values, height: float, modes=(1, 2, 3), sigma=None,
                  magnitude: bool = False) -> ModeIdentification:
    """Name the mode of a measured strain profile by the best least-squares fit to the ideal ones.

    For each mode ``n`` the ideal pair profile ``s_n`` (:func:`~demxval.metrics.theory.column.mode_profile`:
    the mean of ``sin(k_n x)`` over each pair, ``k_n = (2n - 1) pi / (2 L)``) is fitted with a
    free amplitude, ``z ~ C s_n``: ``C = sum(s z) / sum(s^2)`` (complex ``C`` for complex ``z``:
    a common phase; ``s_n`` is real, so a node shows as a sign change, i.e. a phase jump of pi).
    Goodness: ``R^2 = 1 - sum|z - C s_n|^2 / sum|z - mean z|^2``; with ``sigma`` (1 sigma per
    pair) also the reduced chi-square ``sum|z - C s_n|^2 / sigma^2 / (m - k)`` (``k`` = 2 real
    parameters for complex data, 1 for real; a complex residual counts as two real ones).

    Real ``values`` are taken as signed strains. ``magnitude=True`` fits amplitudes alone (phase
    unknown) against ``|s_n|`` with ``C >= 0``: a node then shows only as a zero, not as a sign
    change, which discriminates less.

    Raises
    ------
    ValueError
        Fewer pairs than 3, mismatched shapes, or fewer than two modes to compare.
    """
    x1, x2 = np.asarray(x_lower, float), np.asarray(x_upper, float)
    z = np.asarray(values)
    if not (x1.shape == x2.shape == z.shape) or z.ndim != 1:
        raise ValueError(f"x_lower, x_upper and values must be 1-D of one length: {x1.shape}, {x2.shape}, {z.shape}")
    if len(z) < 3:
        raise ValueError(f"a profile fit needs >= 3 pairs, got {len(z)}")
    if len(modes) < 2:
        raise ValueError(f"modes must name >= 2 modes to compare, got {modes}")
    if magnitude:
        z = np.abs(z)
    sst = float(np.sum(np.abs(z - z.mean()) ** 2))
    k = 2 if np.iscomplexobj(z) else 1
    r2, amp, chi2 = {}, {}, {}
    for n in modes:
        s = mode_profile(n, x1, x2, height)
        s = np.abs(s) if magnitude else s
        c = np.sum(s * z) / np.sum(s * s)
        res = np.abs(z - c * s) ** 2
        name = mode_name(n)
        r2[name], amp[name] = (1.0 - float(res.sum()) / sst if sst > 0 else math.nan), c
        dof = k * len(z) - k
        chi2[name] = float(np.sum(res / np.asarray(sigma, float) ** 2) / dof) if sigma is not None else math.nan
    ranked = sorted(r2, key=lambda m: -r2[m] if np.isfinite(r2[m]) else math.inf)
    best = ranked[0]
    n_best = next(n for n in modes if mode_name(n) == best)
    return ModeIdentification(best, n_best, r2, amp, chi2, ranked[1], r2[best] - r2[ranked[1]])


# ============================================================================ naming by the shape
#: a peak is named by the column mode whose shape its operating shape matches with at least this MAC
#: (below: "unnamed: best X"). 0.9 is the usual threshold of modal testing for "the same mode"; the
#: ideal shapes on the shape layers are mutually orthogonal (MAC 0), so a shape at 0.9 with one of
#: them has at most 0.1 left for all the others together
MAC_NAMED = 0.9


def mac(a, b) -> float:
    """Modal assurance criterion ``|a^H b|^2 / ((a^H a)(b^H b))`` of two (complex) shapes: 1 for the same
    shape up to a complex factor, 0 for orthogonal ones.

    Raises
    ------
    ValueError
        Shapes of different lengths, or a zero shape.
    """
    x, y = np.asarray(a).ravel(), np.asarray(b).ravel()
    if x.shape != y.shape:
        raise ValueError(f"shapes of different lengths: {x.shape} and {y.shape}")
    na, nb = float(np.vdot(x, x).real), float(np.vdot(y, y).real)
    if not (na > 0 and nb > 0):
        raise ValueError("a MAC needs two non-zero shapes")
    return float(abs(np.vdot(x, y)) ** 2 / (na * nb))


def column_shape(n: int, x, height: float, impedance_ratio: float = 0.0) -> np.ndarray:
    """Displacement shape of mode ``n`` of the probe's column at heights ``x`` from the servo wall.

    Derivation (the column of :func:`demxval.metrics.theory.column.column_strain`, ``e^{i w t}``, the
    phase convention of the lock-in and of H1). ``u = A cos(k x) + B sin(k x)``. The driven wall
    imposes the displacement: at resonance the resonant part has its node there, ``k_n L = (2n - 1)
    pi / 2``. The servo wall moves at ``v = gain (sigma - sigma_wall)`` into the particles: for the
    dynamic part, a dashpot of impedance ``Z = 1 / gain`` [Pa s/m] on which the column's stress
    ``M u_x(0) = Z i w u(0)``; with ``M k / w = rho c`` that is ``B = i r A``, ``r = Z / (rho c)``:

        u_n(x) = cos(k_n x) + i r sin(k_n x).

    ``r = 0`` is the ideal free (stress-free) servo end, a displacement antinode; ``r > 0`` adds
    the wave travelling into the dashpot, where the energy goes. The probe's servo has ``r`` of
    0.1-0.2 (the gain ``v_max / sigma``), which lowers the MAC with the ideal shape by ~``r^2``.
    """
    k = mode_wavenumber(n, height)
    xx = np.asarray(x, float)
    return np.cos(k * xx) + 1j * impedance_ratio * np.sin(k * xx)


#: the fixed-fixed column's first modes (servo wall held: L = n lambda / 2), as metrics/network.py names them
FIXED_NAMES = ("lambda/2", "lambda", "3 lambda/2")


def fixed_shape(n: int, x, height: float) -> np.ndarray:
    """Displacement shape of mode ``n`` of the column with both walls held (the fixed-servo probe) at heights
    ``x`` from the servo wall: ``u_n = sin(n pi x / L)``, a node at each wall (``L = n lambda / 2``)."""
    if n < 1 or not height > 0:
        raise ValueError(f"fixed_shape: n = {n} must be >= 1 and height = {height} > 0 m")
    return np.sin(n * math.pi * np.asarray(x, float) / height).astype(complex)


def fixed_name(n: int) -> str:
    """``"lambda/2"``, ``"lambda"``, ``"3 lambda/2"``, ``"2 lambda"``, ... for mode ``n >= 1`` of the fixed-fixed column."""
    if n < 1:
        raise ValueError(f"mode number n must be >= 1, got {n}")
    return FIXED_NAMES[n - 1] if n <= len(FIXED_NAMES) else f"{n / 2:g} lambda"


@dataclass(frozen=True)
class ShapeMatch:
    """An operating shape against the column's mode shapes.

    Attributes
    ----------
    best : str
        The mode whose shape it matches best.
    mac : dict
        Mode name -> MAC.
    runner_up : str
        The second best.
    margin : float
        ``MAC(best) - MAC(runner-up)``.
    threshold : float
        The MAC a name needs (:data:`MAC_NAMED`).
    """

    best: str
    mac: dict
    runner_up: str
    margin: float
    threshold: float = MAC_NAMED

    @property
    def named(self) -> str | None:
        """The mode's name when the best MAC reaches the threshold, else None."""
        return self.best if self.mac[self.best] >= self.threshold else None

    @property
    def best_mac(self) -> float:
        """MAC with the best-matching shape."""
        return self.mac[self.best]

    def label(self) -> str:
        """``"3 lambda/4"``, or ``"unnamed: best 3 lambda/4"`` below the threshold."""
        return self.named or f"unnamed: best {self.best}"


def match_shape(shape, x, height: float, modes=(1, 2, 3), impedance: float = 0.0, density: float | None = None,
                frequency: float | None = None, threshold: float = MAC_NAMED, held: bool = False) -> ShapeMatch:
    """The MAC of a measured (complex) displacement shape with each mode's :func:`column_shape`.

    ``x``: the layers' heights from the servo wall [m], ``height`` the column ``L``. With the servo's
    ``impedance`` [Pa s/m] > 0, the bulk ``density`` [kg/m^3] and the peak's ``frequency`` [Hz], mode
    ``n``'s shape has ``r = Z / (rho c_n)`` with the wave speed that mode would need at this
    frequency, ``c_n = 4 L f / (2n - 1)``; else the ideal ``r = 0``. ``held``: the servo wall was held (the
    fixed-servo probe), so the shapes are the fixed-fixed column's (:func:`fixed_shape`, :data:`FIXED_NAMES`).

    Raises
    ------
    ValueError
        Fewer than 3 layers, ``x`` and ``shape`` of different lengths, fewer than two modes.
    """
    z, xx = np.asarray(shape), np.asarray(x, float)
    if z.ndim != 1 or z.shape != xx.shape:
        raise ValueError(f"shape and x must be 1-D of one length: {z.shape} and {xx.shape}")
    if len(z) < 3:
        raise ValueError(f"a shape needs >= 3 layers, got {len(z)}")
    if len(modes) < 2:
        raise ValueError(f"modes must name >= 2 modes to compare, got {modes}")
    values = {}
    for n in modes:
        if held:
            values[fixed_name(n)] = mac(z, fixed_shape(n, xx, height))
            continue
        r = 0.0
        if impedance > 0 and density and frequency:
            r = impedance / (density * 4.0 * height * frequency / (2 * n - 1))
        values[mode_name(n)] = mac(z, column_shape(n, xx, height, r))
    ranked = sorted(values, key=lambda m: -values[m])
    return ShapeMatch(ranked[0], values, ranked[1], values[ranked[0]] - values[ranked[1]], threshold)


@dataclass(frozen=True)
class LayerResponse:
    """The displacement transfer function of each shape layer against the drive.

    ``h[:, k] = U_k(f) / D(f)``: layer ``k``'s mean displacement along ``x`` (from the servo wall
    towards the driven wall) over the wall's drive displacement into the particles (H1 of one
    segment, :func:`demxval.metrics.spectra.transfer_function`); ``x`` the layers' mean heights
    from the servo wall [m], ``counts`` their beads.
    """

    frequency: np.ndarray
    h: np.ndarray
    x: np.ndarray
    height: float
    counts: np.ndarray

    def shape_at(self, frequency: float) -> np.ndarray:
        """The complex operating shape at the bin nearest ``frequency`` (K,)."""
        return self.h[int(np.argmin(np.abs(self.frequency - frequency)))]


def modal_coordinate(resp: LayerResponse, n: int, held: bool = False) -> np.ndarray:
    """The layers' response filtered onto mode ``n``'s ideal shape: ``q(f) = s^H H(f) / (s^H s)``, (F,).

    The ideal shapes on equal layers are orthogonal, so the other modes' resonances leave ``q`` (as far
    as the real shapes are the ideal ones): one peak per mode, whose fit does not depend on which of
    several local maxima of a pair's |H1| one takes (a modal filter).
    """
    shape = fixed_shape(n, resp.x, resp.height) if held else column_shape(n, resp.x, resp.height)
    return resp.h @ np.conj(shape) / float(np.vdot(shape, shape).real)


def layer_response(series, drive, servo: float, driven: float) -> LayerResponse:
    """:class:`LayerResponse` from a layers series (T samples, K layers) and the drive displacement [m]."""
    from .lockin import sample_spacing
    from .spectra import transfer_function

    d = np.asarray(drive, float)
    if d.shape != series.time.shape:
        raise ValueError(f"drive must have one value per sample time: {d.shape} vs {series.time.shape}")
    height = abs(driven - servo)
    if not height > 0:
        raise ValueError(f"servo ({servo}) and driven ({driven}) walls must differ")
    sign = 1.0 if driven > servo else -1.0
    u = sign * (series.position - series.position[0])
    tf = transfer_function(d, u, 1.0 / sample_spacing(series.time))
    x = sign * (series.position.mean(axis=0) - servo)
    return LayerResponse(tf.frequency, np.asarray(tf.h1), x, float(height), np.asarray(series.count))


def displacement_profile(series, frequency: float, servo: float, driven: float, periods: float | None = None,
                         t0: float = 0.0, stop: float | None = None) -> tuple[np.ndarray, LockIn]:
    """The complex displacement amplitude of every layer at one drive frequency (lock-in of each layer's
    mean position, :func:`~demxval.metrics.lockin.lock_in`): (heights from the servo wall [m], LockIn)."""
    sign = 1.0 if driven > servo else -1.0
    win = analysis_window(series.time, frequency, periods, t0, stop)
    u = sign * (series.position - series.position[win].mean(axis=0))
    lock = lock_in(series.time, u, frequency, periods, t0, stop)
    return sign * (series.position[win].mean(axis=0) - servo), lock


# ============================================================================ harmonics
#: a peak within this (relative) of an integer multiple of a stronger peak's frequency is a harmonic
#: candidate: the bins are ~1 % of a 20-60 kHz peak at ci size, and peak fits scatter by ~0.5 %
HARMONIC_WINDOW = 0.02


def harmonic_of(frequencies, heights, i: int, orders=(2, 3), window: float = HARMONIC_WINDOW):
    """``(j, m)`` when peak ``i`` sits within ``window`` of ``m`` times a stronger peak ``j``'s frequency
    (the strongest such ``j``), else None. A nonlinear contact response to a strong mode at ``f``
    puts power at ``2f, 3f``: in ``|H1|`` that is a peak whose height grows with the drive."""
    f, h = np.asarray(frequencies, float), np.asarray(heights, float)
    best = None
    for j in range(len(f)):
        if j == i or not h[j] > h[i]:
            continue
        for m in orders:
            if abs(f[i] / (m * f[j]) - 1.0) <= window and (best is None or h[j] > h[best[0]]):
                best = (j, m)
    return best


def drive_exponent(height_low: float, height_high: float, drive_ratio: float) -> float:
    """``log(h_high / h_low) / log(drive_ratio)``: how a peak's ``|H1|`` height grows with the drive.

    ``|H1| = |Y / X|`` of a linear mode does not depend on the drive (exponent 0); a second harmonic's
    output grows as the drive squared, so its ``|H1|`` as the drive (exponent 1).
    """
    if not (height_low > 0 and height_high > 0 and drive_ratio > 0 and drive_ratio != 1):
        raise ValueError(f"heights must be > 0 and the drive ratio > 0 and != 1, got {height_low}, {height_high}, "
                         f"{drive_ratio}")
    return float(math.log(height_high / height_low) / math.log(drive_ratio))
