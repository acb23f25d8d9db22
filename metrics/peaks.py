"""Resonance peaks of a response curve: local maxima above the noise, refined by a single-mode fit.

The curve is either stepped-sine points (sparse, each with a lock-in uncertainty) or a broadband
transfer function (dense); complex values (phase known) or magnitudes. Each peak is refined by a
least-squares fit over its neighbourhood of the single-mode model (``r = f / f0``)

    complex:    H(f) = R / (1 - r^2 + i r / Q) + B(f)           (R, B complex)
    magnitude: |H(f)| = | A0 / (1 - r^2 + i r / Q) + B(f) |      (A0 real, B complex)

with ``B`` a polynomial in ``(f - f_ref) / f_ref`` (``f_ref`` the starting guess of ``f0``):
constant, linear or quadratic (the default: the tails of the neighbouring modes of a column vary
across a broad peak; on the damped 1D column of tests/column_helpers.py with Q = 6 a constant
background left the three modes -0.06, +0.02 and +0.15 % off and Q up to 13 % low, a quadratic
one +0.002, +0.001 and -0.04 % and Q within 2.2 %; at Q = 4, where the modes overlap more, the
quadratic fit is within 0.05, 0.12 and 0.44 %; at Q >= 10 within 0.005 %). The magnitude model keeps the background complex:
a mode and the tails of the others add as complex numbers, and a real additive background on
``|H|`` moved the lambda/4 peak of the column by 1-2 %. ``f0`` is the undamped
natural frequency of the mode (the modulus of its pole over 2 pi): the quantity
``sqrt(M / rho) / (4 l_y)`` predicts, and the one both the stepped sweep and the broadband spectrum
are reduced to, so they compare like for like. The maximum of the fitted curve is
``peak_frequency`` (``f0 sqrt(1 - 1 / (2 Q^2))`` without background). The width is the
half-power bandwidth ``f0 / Q``. A complex residue with a complex background also absorbs the
slowly varying numerator of a base-driven column (``w^2 / (w0^2 - w^2 + i w w0 / Q) = -1 +
(w0^2 + i w w0 / Q) / (...)``), so ``f0`` stays the pole's frequency there too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import optimize, signal, stats

from .base import Measurement
from .theory.column import mode_name

#: default neighbourhood of a peak: contiguous points down to this fraction of its height
FIT_LEVEL = 0.5
#: default prominence threshold: this many noise standard deviations ...
PEAK_SNR = 5.0
#: ... and at least this fraction of the curve's maximum
PEAK_MIN_RELATIVE = 0.05
#: the neighbourhood of a peak is widened until the fit has at least this many degrees of freedom
MIN_DOF = 8
#: points of the sliding window the local noise is estimated over
NOISE_WINDOW = 41
BACKGROUNDS = ("none", "constant", "linear", "quadratic")


@dataclass(frozen=True)
class Peak:
    """One refined resonance peak.

    Attributes
    ----------
    frequency : Measurement
        ``f0`` [Hz], the fitted mode's natural frequency, with its 1 sigma (fit covariance).
    width : Measurement
        Half-power bandwidth ``f0 / Q`` [Hz].
    quality : Measurement
        ``Q`` [1].
    height : Measurement
        Maximum of the fitted ``|H|`` (same unit as the curve).
    peak_frequency : float
        Where the fitted ``|H|`` is largest [Hz].
    index : int
        Index of the local maximum in the input curve.
    fit_range : tuple of float
        First and last frequency fitted [Hz].
    n_points : int
        Points fitted.
    r2 : float
        ``1 - sum|res|^2 / sum|y - mean y|^2`` over the fitted points.
    model : str
        ``"complex"`` or ``"magnitude"``, and the background.
    dof : int
        Degrees of freedom of the fit (real residuals minus parameters): use the t-distribution
        with ``dof`` for an interval (:meth:`interval`).
    status : str
        ``"ok"``, ``"edge"`` (the peak or its neighbourhood reaches the end of the range: the
        fit may be biased) or ``"failed"`` (no usable fit; see ``note``).
    note : str
        Why a fit failed, or what bounded it.
    """

    frequency: Measurement
    width: Measurement
    quality: Measurement
    height: Measurement
    peak_frequency: float
    index: int
    fit_range: tuple[float, float]
    n_points: int
    r2: float
    model: str
    dof: int
    status: str
    note: str = ""

    @property
    def ok(self) -> bool:
        """The fit converged and the peak is inside the range."""
        return self.status == "ok"

    def interval(self, confidence: float = 0.95) -> tuple[float, float]:
        """Confidence interval of the frequency (t-distribution with :attr:`dof` degrees of freedom)."""
        t = stats.t.ppf(0.5 + confidence / 2.0, max(self.dof, 1))
        u = self.frequency.uncertainty
        return self.frequency.value - t * u, self.frequency.value + t * u


# ============================================================================ locating
def noise_level(y) -> float:
    """Robust noise standard deviation of a curve: ``1.4826 median|D2 y| / sqrt(6)``.

    ``D2`` is the second difference (white noise of variance ``s^2`` gives ``var(D2) = 6 s^2``;
    a smooth curve adds its curvature, so on a sparse sweep this overestimates the noise, the
    safe side for a threshold). Complex curves: the magnitude's.
    """
    a = np.abs(np.asarray(y))
    if len(a) < 3:
        raise ValueError(f"a noise estimate needs >= 3 points, got {len(a)}")
    return float(1.4826 * np.median(np.abs(np.diff(a, 2))) / math.sqrt(6.0))


def local_noise(y, window: int = NOISE_WINDOW) -> np.ndarray:
    """:func:`noise_level` in a sliding window of ``window`` points around each point.

    The noise of a transfer function is not uniform: ``H1`` divides the output noise by the input
    spectrum, which a constant-velocity chirp makes fall as ``1/f`` (and which vanishes outside
    the chirp's band), so one global level would pass noise peaks at high frequency and miss
    small peaks at low frequency. Curves shorter than ``window`` get the global level.
    """
    a = np.abs(np.asarray(y))
    if len(a) <= window:
        return np.full(len(a), noise_level(a))
    d2 = np.abs(np.diff(a, 2))
    d2 = np.concatenate([d2[:1], d2, d2[-1:]])
    half = window // 2
    padded = np.pad(d2, half, mode="edge")
    med = np.median(sliding_window_view(padded, 2 * half + 1), axis=-1)
    return 1.4826 * med / math.sqrt(6.0)


def locate_peaks(frequency, response, sigma=None, snr: float = PEAK_SNR,
                 min_relative: float = PEAK_MIN_RELATIVE, band=None) -> np.ndarray:
    """Indices of the local maxima of ``|response|`` that stand out of the noise.

    A maximum is kept when its prominence (``scipy.signal.find_peaks``: height above the higher
    of the two valleys that separate it from higher ground) exceeds ``snr`` times the noise at
    that point and ``min_relative * max|response|``. The noise is ``sigma`` when given (per
    point), else :func:`local_noise`. ``band = (fmin, fmax)`` restricts the search (e.g. to the
    chirp's band).

    Returns
    -------
    numpy.ndarray of int
        Indices into ``frequency``, increasing.
    """
    f, y = _curve(frequency, response)
    a = np.abs(y)
    lo, hi = (0, len(f)) if band is None else (int(np.searchsorted(f, band[0])), int(np.searchsorted(f, band[1], "right")))
    if hi - lo < 3:
        raise ValueError(f"band = {band} holds {max(hi - lo, 0)} points of the curve; need >= 3")
    sub = a[lo:hi]
    noise = np.asarray(sigma, float)[lo:hi] if sigma is not None else local_noise(sub)
    idx, props = signal.find_peaks(sub, prominence=0.0)
    keep = props["prominences"] > np.maximum(snr * noise[idx], min_relative * sub.max())
    return idx[keep] + lo


def _curve(frequency, response) -> tuple[np.ndarray, np.ndarray]:
    f = np.asarray(frequency, float)
    y = np.asarray(response)
    if f.ndim != 1 or y.shape != f.shape:
        raise ValueError(f"frequency and response must be 1-D of one length, got {f.shape} and {y.shape}")
    if len(f) < 5:
        raise ValueError(f"a response curve needs >= 5 points, got {len(f)}")
    if np.any(np.diff(f) <= 0):
        raise ValueError("frequency must be strictly increasing")
    if not np.all(np.isfinite(y)):
        raise ValueError("response holds non-finite values")
    return f, y


# ============================================================================ the model
def single_mode(f, f0: float, q: float, residue, background=(), complex_: bool = True, f_ref: float | None = None):
    """The single-mode model of the module docstring at frequencies ``f``.

    ``background`` holds the coefficients ``(B0, B1, B2)`` (as many as its order) of
    ``B(f) = sum_j B_j x^j``, ``x = (f - f_ref) / f_ref`` (``f_ref`` defaults to ``f0``; a fit
    fixes it at the starting guess, which spans the same polynomials).
    """
    f = np.asarray(f, float)
    r = f / f0
    h = residue / (1.0 - r * r + 1j * r / q) + _basis(f, f0 if f_ref is None else f_ref, len(background)) @ \
        np.asarray(background, complex).reshape(-1)
    return h if complex_ else np.abs(h)


def _basis(f, f_ref: float, nb: int) -> np.ndarray:
    x = (np.asarray(f, float) - f_ref) / f_ref
    return np.vander(x, nb, increasing=True) if nb else np.zeros((len(x), 0))


def _model(f, p, complex_: bool, basis):
    """Model values and their complex derivatives with respect to every parameter, (n,), (n, k)."""
    f0, q = p[0], p[1]
    k = 4 if complex_ else 3
    res = p[2] + 1j * p[3] if complex_ else p[2]
    bg = p[k::2] + 1j * p[k + 1::2]
    r = f / f0
    d = 1.0 - r * r + 1j * r / q
    g = -res / (d * d)
    cols = [g * (2.0 * r * r / f0 - 1j * r / (q * f0)), g * (-1j * r / (q * q)), 1.0 / d]
    if complex_:
        cols.append(1j / d)
    for j in range(basis.shape[1]):
        cols += [basis[:, j], 1j * basis[:, j]]
    return res / d + basis @ bg, np.column_stack(cols)


def _initial(f, y, i, complex_: bool, nb: int) -> np.ndarray:
    a = np.abs(y)
    f0 = f[i]
    if 0 < i < len(f) - 1:  # parabola through the three points around the maximum
        den = a[i - 1] - 2 * a[i] + a[i + 1]
        if den < 0:
            f0 = f[i] + 0.5 * (a[i - 1] - a[i + 1]) / den * 0.5 * (f[i + 1] - f[i - 1])
    half = a[i] / math.sqrt(2.0)
    q = max(f0 / max(_crossing(f, a, i, half, +1) - _crossing(f, a, i, half, -1), 1e-12 * f0), 0.6)
    if complex_:
        res = 1j * y[i] / q  # R / (i / Q) = y at resonance
        return np.array([f0, q, res.real, res.imag] + [0.0, 0.0] * nb)
    return np.array([f0, q, a[i] / q] + [0.0, 0.0] * nb)


def _crossing(f, a, i, level, step: int) -> float:
    """Frequency where ``a`` first falls below ``level`` walking from ``i`` by ``step`` (linear
    interpolation); the end of the curve if it never does."""
    j = i
    while 0 <= j + step < len(a) and a[j + step] >= level:
        j += step
    k = j + step
    if not 0 <= k < len(a):
        return float(f[j])
    return float(f[j] + (f[k] - f[j]) * (a[j] - level) / (a[j] - a[k]))


# ============================================================================ fitting
def fit_peak(frequency, response, index: int, sigma=None, level: float = FIT_LEVEL,
             background: str = "quadratic", limits: tuple[int, int] | None = None) -> Peak:
    """Refine the local maximum at ``index`` by a single-mode fit over its neighbourhood.

    The neighbourhood is the contiguous run of points around ``index`` with ``|H| >= level *
    |H[index]|``, kept within ``limits`` (index range ``[lo, hi)``; :func:`find_resonances`
    passes the valleys towards the neighbouring peaks), widened to at least
    ``MIN_DOF`` degrees of freedom. Complex ``response`` is fitted with the complex model, real
    with the magnitude model (module docstring). Least squares (Levenberg-Marquardt,
    ``scipy.optimize.least_squares(method="lm")``, analytic Jacobian), weighted by ``1/sigma``
    when the per-point 1 sigma
    ``sigma`` is given (for complex data, the same in the real and imaginary part, as a lock-in
    gives). Covariance ``(J^T J)^-1`` times the reduced chi-square when no ``sigma`` is given,
    times ``max(1, reduced chi-square)`` when it is (stated errors are trusted unless the scatter
    shows them too small).

    Returns
    -------
    Peak
        With ``status`` ``"failed"`` (and a ``note``) when the fit did not converge, left its
        range, or has no finite covariance; ``"edge"`` when the neighbourhood reaches the end of
        the curve while still above ``level``.
    """
    f, y = _curve(frequency, response)
    if not 0 <= index < len(f):
        raise ValueError(f"index = {index} is outside the curve (0..{len(f) - 1})")
    if background not in BACKGROUNDS:
        raise ValueError(f"background = {background!r}; allowed: {BACKGROUNDS}")
    complex_ = np.iscomplexobj(y)
    nb = BACKGROUNDS.index(background)
    npar = (4 if complex_ else 3) + 2 * nb
    bounds = (0, len(f)) if limits is None else (max(0, limits[0]), min(len(f), limits[1]))
    minimum = (npar // 2 + MIN_DOF // 2) if complex_ else npar + MIN_DOF
    lo, hi, edge = _neighbourhood(np.abs(y), index, level, minimum, bounds)
    s = None if sigma is None else np.asarray(sigma, float)[lo:hi]
    fit = _least_squares(f[lo:hi], y[lo:hi], s, index - lo, complex_, nb)
    return _peak(f, y, index, lo, hi, edge, fit, complex_, nb, background)


def _neighbourhood(a: np.ndarray, i: int, level: float, minimum: int, bounds) -> tuple[int, int, bool]:
    """``[lo, hi)`` around ``i`` above ``level * a[i]`` within ``bounds``; ``edge`` if it hits an
    end of the curve still above level (or the maximum is an end point)."""
    thr, (b0, b1) = level * a[i], bounds
    lo = i
    while lo > b0 and a[lo - 1] >= thr:
        lo -= 1
    hi = i + 1
    while hi < b1 and a[hi] >= thr:
        hi += 1
    edge = (lo == 0 and a[0] >= thr) or (hi == len(a) and a[-1] >= thr) or i in (0, len(a) - 1)
    while hi - lo < minimum and (lo > 0 or hi < len(a)):
        lo, hi = max(lo - 1, 0), min(hi + 1, len(a))
    return lo, hi, edge


@dataclass(frozen=True)
class _Fit:
    p: np.ndarray
    cov: np.ndarray | None
    success: bool
    message: str
    dof: int
    f_ref: float


def _least_squares(f, y, s, i, complex_: bool, nb: int) -> _Fit:
    """Levenberg-Marquardt (MINPACK, scaled by the Jacobian's columns) with the analytic Jacobian."""
    w = np.ones(len(f)) if s is None else 1.0 / s
    ww = np.tile(w, 2) if complex_ else w
    p0 = _initial(f, y, i, complex_, nb)
    basis = _basis(f, p0[0], nb)

    def fun_jac(p):
        h, jac = _model(f, p, complex_, basis)
        if complex_:
            return np.concatenate([(h - y).real, (h - y).imag]) * ww, np.concatenate([jac.real, jac.imag]) * ww[:, None]
        m = np.abs(h)
        return (m - y) * w, (np.conj(h)[:, None] * jac).real * (w / np.where(m > 0, m, 1.0))[:, None]

    try:
        r = optimize.least_squares(lambda p: fun_jac(p)[0], p0, jac=lambda p: fun_jac(p)[1], method="lm", xtol=1e-12, ftol=1e-12,
                                   gtol=1e-12, max_nfev=100 * len(p0))
    except (ValueError, np.linalg.LinAlgError) as exc:  # pragma: no cover - scipy guards most
        return _Fit(p0, None, False, f"least squares raised {exc}", 0, p0[0])
    dof = r.fun.size - len(p0)
    return _Fit(r.x, _covariance(r.jac, r.fun, dof, s is not None), bool(r.success), str(r.message), int(dof),
                float(p0[0]))


def _covariance(jac, fun, dof: int, stated: bool) -> np.ndarray | None:
    if dof <= 0:
        return None
    try:
        cov = np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return None
    chi2 = float(np.sum(fun**2)) / dof
    cov = cov * (max(1.0, chi2) if stated else chi2)
    return cov if np.all(np.isfinite(cov)) and np.all(np.diag(cov) >= 0) else None


def _peak(f, y, index, lo, hi, edge, fit: _Fit, complex_, nb, background) -> Peak:
    f0, q = float(fit.p[0]), float(fit.p[1])
    model = f"{'complex' if complex_ else 'magnitude'} + {background} background"
    fr = (float(f[lo]), float(f[hi - 1]))
    status, note = "edge" if edge else "ok", "neighbourhood reaches the end of the range" if edge else ""
    problem = _problem(fit, fr, f0, q)
    if problem:
        status, note = "failed", problem
    grid = np.linspace(fr[0], fr[1], 4001)
    h_grid, _ = _model(grid, fit.p, complex_, _basis(grid, fit.f_ref, nb))
    j = int(np.argmax(np.abs(h_grid)))
    cov = fit.cov if fit.cov is not None else np.full((len(fit.p),) * 2, np.nan)
    d_f0, d_q = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
    d_w = (f0 / q) * math.sqrt(max((d_f0 / f0) ** 2 + (d_q / q) ** 2 - 2 * cov[0, 1] / (f0 * q), 0.0))
    h_max, jac = _model(grid[j:j + 1], fit.p, complex_, _basis(grid[j:j + 1], fit.f_ref, nb))
    g = (np.conj(h_max[0]) * jac[0]).real / abs(h_max[0])  # d|H|/dp at the maximum (it moves to 2nd order)
    y_fit = y[lo:hi]
    h_fit, _ = _model(f[lo:hi], fit.p, complex_, _basis(f[lo:hi], fit.f_ref, nb))
    resid = (h_fit if complex_ else np.abs(h_fit)) - y_fit
    sst = float(np.sum(np.abs(y_fit - y_fit.mean()) ** 2))
    return Peak(Measurement("resonance_frequency", f0, "Hz", d_f0, f"f0 of the {model} fit"),
                Measurement("resonance_width", f0 / q, "Hz", d_w, "half-power bandwidth f0 / Q"),
                Measurement("quality_factor", q, "1", d_q, "Q of the single-mode fit"),
                Measurement("peak_height", float(abs(h_max[0])), "1", float(math.sqrt(max(g @ cov @ g, 0.0))),
                            "maximum of the fitted |H|"),
                float(grid[j]), int(index), fr, hi - lo,
                1.0 - float(np.sum(np.abs(resid) ** 2)) / sst if sst > 0 else math.nan, model, fit.dof, status, note)


def _problem(fit: _Fit, fr, f0, q) -> str:
    if not fit.success:
        return f"the fit did not converge: {fit.message}"
    if fit.cov is None:
        return "no finite covariance (too few points or a degenerate fit)"
    if not fr[0] <= f0 <= fr[1]:
        return f"f0 = {f0:.6g} Hz left the fitted range {fr[0]:.6g}-{fr[1]:.6g} Hz"
    if math.sqrt(fit.cov[0, 0]) > (fr[1] - fr[0]):
        return "f0's uncertainty exceeds the fitted range"
    if q <= 0.5:
        return f"Q = {q:.3g} <= 0.5: no resonance"
    return ""


def fit_single_mode(frequency, response, sigma=None, background: str = "constant") -> Peak:
    """The complex single-mode fit through every point given (no neighbourhood search): ``f0``, ``Q``,
    the complex residue and a complex background, by least squares on the complex values.

    For a stepped sine whose points were placed around a peak (the resonance study's ring-up windows,
    ``f0 (1 +- 2 / Q)``): the model of the module docstring, ``R / (1 - r^2 + i r / Q) + B``, which is
    ``A / (f0^2 - f^2 + i f f0 / Q) + B`` with ``A = R f0^2``; weighted by ``1 / sigma`` (the lock-in's
    1 sigma, the same in the real and imaginary parts), the covariance scaled by ``max(1, reduced
    chi-square)`` (the points' scatter is trusted when it exceeds their stated errors: a lock-in's
    error assumes white residuals). ``f0``'s 1 sigma is ``peak.frequency.uncertainty``.

    Raises
    ------
    ValueError
        Fewer than 5 points (:func:`_curve`), or than the fit has parameters (complex data: 2 real
        values a point), frequencies not increasing, or a real ``response``.
    """
    f, y = _curve(frequency, response)
    if not np.iscomplexobj(y):
        raise ValueError("fit_single_mode needs complex responses (the lock-in's phase)")
    if background not in BACKGROUNDS:
        raise ValueError(f"background = {background!r}; allowed: {BACKGROUNDS}")
    nb = BACKGROUNDS.index(background)
    if 2 * len(f) <= 4 + 2 * nb:
        raise ValueError(f"{len(f)} points for a complex single-mode fit with a {background} background: need "
                         f"> {(4 + 2 * nb) // 2} (2 real values a point, {4 + 2 * nb} parameters)")
    s = None if sigma is None else np.asarray(sigma, float)
    i = int(np.argmax(np.abs(y)))
    fit = _least_squares(f, y, s, i, True, nb)
    return _peak(f, y, i, 0, len(f), False, fit, True, nb, background)


def find_resonances(frequency, response, sigma=None, band=None, snr: float = PEAK_SNR,
                    min_relative: float = PEAK_MIN_RELATIVE, level: float = FIT_LEVEL,
                    background: str = "quadratic") -> list[Peak]:
    """:func:`locate_peaks` then :func:`fit_peak` on each: every resonance of a curve, by frequency.

    Raises
    ------
    ValueError
        If no peak stands out of the noise (naming the threshold), or on a bad curve.
    """
    idx = locate_peaks(frequency, response, sigma, snr, min_relative, band)
    a = np.abs(np.asarray(response))
    if len(idx) == 0:
        raise ValueError(f"no peak found in response (max {a.max():.4g}, noise {noise_level(a):.3g}; "
                         f"threshold: prominence > max({snr} x noise, {min_relative} x max))")
    f, y = _curve(frequency, response)
    lo, hi = (0, len(f)) if band is None else (int(np.searchsorted(f, band[0])), int(np.searchsorted(f, band[1], "right")))
    f, y, a, s = f[lo:hi], y[lo:hi], a[lo:hi], None if sigma is None else np.asarray(sigma, float)[lo:hi]
    idx = idx - lo  # fit inside the band, so that reaching its end flags the peak as "edge"
    valleys = [0] + [int(i + np.argmin(a[i:j + 1])) for i, j in zip(idx[:-1], idx[1:])] + [len(f) - 1]
    return [replace(fit_peak(f, y, int(i), s, level, background, (valleys[k], valleys[k + 1] + 1)), index=int(i) + lo)
            for k, i in enumerate(idx)]


# ============================================================================ naming
@dataclass(frozen=True)
class ModeAssignment:
    """The lowest peaks named lambda/4, 3 lambda/4, 5 lambda/4, and how far they are from 1 : 3 : 5.

    ``fundamental`` is the least-squares ``f1`` of ``f_n = (2n - 1) f1`` over the named peaks;
    ``ratios`` the measured ``f_n / f_1``; ``ratio_errors`` their relative deviation from
    ``2n - 1`` (``(f_n / f_1) / (2n - 1) - 1``); ``max_ratio_error`` the largest ``|.|``.
    """

    names: tuple[str, ...]
    peaks: tuple[Peak, ...]
    fundamental: float
    ratios: tuple[float, ...]
    ratio_errors: tuple[float, ...]
    max_ratio_error: float

    def peak(self, name: str) -> Peak:
        """The peak named ``name`` (``"3 lambda/4"``...)."""
        if name not in self.names:
            raise ValueError(f"no peak named {name!r}; named: {self.names}")
        return self.peaks[self.names.index(name)]


def name_quarter_wave_modes(peaks, count: int = 3) -> ModeAssignment:
    """Name the ``count`` lowest usable peaks (status not ``"failed"``) ``lambda/4, 3 lambda/4, 5 lambda/4``.

    This assumes the lowest peaks are the first modes, in order; a layer pair sitting on a node
    of a mode misses that peak (:mod:`demxval.metrics.theory.column`), which the ratio errors then
    show (a missing 3 lambda/4 makes the "3 lambda/4" peak sit at ~5 f1). The caller confirms a
    name with the strain profile (:func:`demxval.metrics.modes.identify_mode`).
    """
    usable = sorted((p for p in peaks if p.status != "failed"), key=lambda p: p.frequency.value)[:count]
    if not usable:
        raise ValueError("no usable peak to name (all failed, or none given)")
    m = np.array([2 * n - 1 for n in range(1, len(usable) + 1)], float)
    fr = np.array([p.frequency.value for p in usable])
    f1 = float(np.sum(m * fr) / np.sum(m * m))
    ratios = tuple(float(x) for x in fr / fr[0])
    errors = tuple(float(r / k - 1.0) for r, k in zip(ratios, m))
    return ModeAssignment(tuple(mode_name(n) for n in range(1, len(usable) + 1)), tuple(usable), f1, ratios,
                          errors, float(np.max(np.abs(errors))))


def name_by_ratio(peaks, count: int = 3, window: float = 0.12) -> ModeAssignment:
    """Name peaks ``lambda/4, 3 lambda/4, 5 lambda/4`` by the best ``1 : 3 : 5`` comb, a mode may be missing.

    A real column shows more peaks than its quarter-wave modes (transverse and rattler resonances,
    noise) and may barely show one of them (a pair near a node, a heavily damped fundamental), so
    the lowest peaks are not reliably the first modes (:func:`name_quarter_wave_modes` assumes they
    are). Here every usable peak (status ``"ok"``) is tried as the n-th mode of a comb
    ``f_n = (2n - 1) f_1``; each tooth takes the highest peak within ``window`` (relative) of it;
    the comb whose teeth hold the largest summed height wins (ties: more teeth), and ``f_1`` is then
    refined by least squares over its teeth. Raises ``ValueError`` when no comb has two teeth.
    """
    usable = [p for p in peaks if p.status == "ok"]
    best = None
    for p in usable:
        for n in range(1, count + 1):
            f1 = p.frequency.value / (2 * n - 1)
            teeth = {}
            for k in range(1, count + 1):
                near = [q for q in usable if abs(q.frequency.value / ((2 * k - 1) * f1) - 1.0) < window]
                if near:
                    teeth[k] = max(near, key=lambda q: q.height.value)
            score = (sum(q.height.value for q in teeth.values()), len(teeth))
            if len(teeth) >= 2 and len({id(q) for q in teeth.values()}) == len(teeth) and (best is None or score > best[0]):
                best = (score, teeth)
    if best is None:
        raise ValueError(f"no 1 : 3 : 5 comb of at least two of the {len(usable)} usable peaks within {window:.0%}")
    teeth = dict(sorted(best[1].items()))
    m = np.array([2 * k - 1 for k in teeth], float)
    fr = np.array([q.frequency.value for q in teeth.values()])
    f1 = float(np.sum(m * fr) / np.sum(m * m))
    ratios = tuple(float(x) for x in fr / f1)
    errors = tuple(float(r / k - 1.0) for r, k in zip(ratios, m))
    return ModeAssignment(tuple(mode_name(k) for k in teeth), tuple(teeth.values()), f1, ratios, errors,
                          float(np.max(np.abs(errors))))


@dataclass(frozen=True)
class CurveShift:
    """The relative frequency shift ``s`` that maps one response curve onto another around a peak.

    ``other(f) ~ g reference(f / (1 + s))`` in magnitude over ``band``, with a free gain ``g``:
    ``s > 0`` means the other curve's features sit at higher frequencies. ``uncertainty`` is the
    1 sigma of ``s`` from the residuals (Gauss-Newton), ``points`` the samples compared.
    """

    shift: float
    uncertainty: float
    gain: float
    band: tuple[float, float]
    points: int


def curve_shift(frequency, reference, other, band: tuple[float, float], other_frequency=None) -> CurveShift:
    """Differential peak comparison: the shift of ``|other|`` against ``|reference|`` over ``band`` [Hz].

    Two records of the same packing (the same scene at ``dt`` and ``dt/2``, or two engines) share
    most of their fine structure (it is this packing's response, not noise), so the shift between
    the whole curves around a peak is far better determined than the difference of two separate
    peak fits, whose uncertainties count that structure as noise twice. ``other`` is on
    ``other_frequency`` (default: ``frequency``); the reference is interpolated (linearly, in
    frequency) to ``f / (1 + s)`` at the other's frequencies inside the band.
    """
    f = np.asarray(frequency, float)
    fo = f if other_frequency is None else np.asarray(other_frequency, float)
    a, b = np.abs(np.asarray(reference)), np.abs(np.asarray(other))
    if f.shape != a.shape or fo.shape != b.shape:
        raise ValueError(f"each curve needs its frequencies: {f.shape} vs {a.shape}, {fo.shape} vs {b.shape}")
    lo, hi = band
    m = (fo >= lo) & (fo <= hi)
    if m.sum() < 5:
        raise ValueError(f"band {band} holds {int(m.sum())} points; at least 5 are needed")

    def resid(p):
        s, g = p
        return g * np.interp(fo[m] / (1.0 + s), f, a) - b[m]

    fit = optimize.least_squares(resid, x0=(0.0, 1.0), x_scale=(1e-3, 1.0), method="lm")
    cov = _covariance(fit.jac, fit.fun, max(1, int(m.sum()) - 2), False)
    ds = math.sqrt(cov[0, 0]) if cov is not None else math.nan
    return CurveShift(float(fit.x[0]), float(ds), float(fit.x[1]), (float(lo), float(hi)), int(m.sum()))
