"""The paper's lock-in: local strain between two layers, one-period moving-average detrend, sine fit.

Conventions. The drive is ``d(t) = A sin(w (t - t0))``, ``t0`` the start of the stage (the
wall's displacement into the particles, as ``scenarios.model.Motion`` defines it), ``w = 2 pi f``.
A lock-in fit returns ``eps(t) = eps_local sin(w (t - t0) + phi)``, i.e. the complex amplitude
``Z = eps_local exp(i phi)`` with ``eps(t) = Im(Z exp(i w (t - t0)))``: the same convention as a
Fourier transfer function ``Y(f) / X(f)`` of ``numpy.fft`` / ``scipy.signal`` (``e^{-i w t}``
kernel), so a stepped-sine point ``Z / (A / l_y)`` and a broadband ``H1(f)`` are directly
comparable. With the top wall driven into the particles (``d > 0`` compresses) and ``eps``
positive in extension (eq. 8), the quasi-static response is in antiphase: ``phi = +-pi``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import Measurement

#: below this many samples per drive period the sine and cosine regressors become nearly
#: collinear on the sample grid (at 2 per period sin(w t) can vanish at every sample) and the
#: one-period average is a 2-3 sample kernel; the paper samples 50 times per period.
MIN_SAMPLES_PER_PERIOD = 4
#: relative jitter of the sample spacing accepted as uniform (engines sample every N steps exactly)
UNIFORM_RTOL = 1e-6


# ============================================================================ local strain
@dataclass(frozen=True)
class LocalStrain:
    """``eps(t) = (dl(t) - <dl>) / <dl>`` (eq. 8) and the mean gap ``<dl>`` [m] it is relative to.

    ``strain`` has the shape of the positions given, (T,) or (T, P) for P pairs; ``gap`` is a
    float or (P,).
    """

    strain: np.ndarray
    gap: np.ndarray | float


def local_strain(lower, upper, window=None) -> LocalStrain:
    """Local strain between two layers (the paper's eq. 8).

    ``dl(t) = y_upper(t) - y_lower(t)`` (mean positions of the two layers along the drive axis),
    ``eps(t) = (dl(t) - <dl>) / <dl>``, ``<dl>`` the mean of ``dl`` over ``window``.

    Parameters
    ----------
    lower, upper : array_like
        Mean positions [m] of the lower and upper layer, shape (T,) or (T, P) (P pairs at once).
    window : slice or boolean array, optional
        Samples the mean ``<dl>`` is taken over (the analysis window, see :func:`analysis_window`);
        all samples by default.

    Returns
    -------
    LocalStrain

    Raises
    ------
    ValueError
        If the shapes differ, the window is empty, or a mean gap is not positive (``upper`` is
        not above ``lower``).
    """
    lo, up = np.asarray(lower, float), np.asarray(upper, float)
    if lo.shape != up.shape:
        raise ValueError(f"lower and upper must have one shape, got {lo.shape} and {up.shape}")
    dl = up - lo
    sel = dl[window] if window is not None else dl
    if sel.shape[0] == 0:
        raise ValueError("window selects no sample")
    gap = sel.mean(axis=0)
    if np.any(~(gap > 0)):
        raise ValueError(f"the upper layer must lie above the lower one: mean gap {gap} m")
    return LocalStrain((dl - gap) / gap, gap if np.ndim(gap) else float(gap))


def layer_strain(series, lower: int, upper: int, window=None) -> LocalStrain:
    """:func:`local_strain` between layers ``lower`` and ``upper`` of a :class:`~demxval.adapters.results.LayerSeries`.

    The two are ordered by their starting bounds, so ``dl`` is always top minus bottom (positive).
    """
    k = series.position.shape[1]
    for name, idx in (("lower", lower), ("upper", upper)):
        if not 0 <= idx < k:
            raise ValueError(f"{name} = {idx} is not a layer index; the series has {k} layers (0..{k - 1})")
    if lower == upper:
        raise ValueError(f"lower and upper are the same layer ({lower})")
    a, b = sorted((lower, upper), key=lambda i: float(np.mean(series.bounds[i])))
    return local_strain(series.position[:, a], series.position[:, b], window)


# ============================================================================ sampling and window
def sample_spacing(time) -> float:
    """Spacing ``h`` [s] of uniformly sampled times; ValueError (naming ``time``) otherwise."""
    t = np.asarray(time, float)
    if t.ndim != 1 or len(t) < 2:
        raise ValueError(f"time must be a 1-D array of >= 2 samples, got shape {t.shape}")
    d = np.diff(t)
    h = float(np.median(d))
    if not h > 0 or np.max(np.abs(d - h)) > UNIFORM_RTOL * h:
        raise ValueError(f"time must be uniformly sampled and increasing; spacing from {d.min():.6g} to "
                         f"{d.max():.6g} s")
    return h


def samples_per_period(time, frequency: float) -> float:
    """``p = 1 / (f h)``: samples per drive period (ValueError if below :data:`MIN_SAMPLES_PER_PERIOD`)."""
    if not frequency > 0:
        raise ValueError(f"frequency must be > 0 Hz, got {frequency}")
    p = 1.0 / (frequency * sample_spacing(time))
    if p < MIN_SAMPLES_PER_PERIOD:
        raise ValueError(f"too few samples per period at frequency = {frequency:.6g} Hz: {p:.3g} "
                         f"(need >= {MIN_SAMPLES_PER_PERIOD}; sample more often)")
    return p


def analysis_window(time, frequency: float, periods: float | None = None, t0: float | None = None,
                    stop: float | None = None, detrend: bool = True) -> slice:
    """The samples a lock-in analyses: the last ``periods`` periods of the stage.

    The stage is ``t0 <= t <= stop`` (default: the whole record). With ``detrend`` the centred
    one-period average (:func:`moving_average`) is defined only from ``m + 1`` samples after the
    stage's first sample to ``m + 1`` before its last (``m = floor(p / 2)``), so the window is the
    last ``round(periods p)`` samples of that part: it ends about half a period before the stage
    ends. ``periods = None`` takes all of it.

    Raises
    ------
    ValueError
        If the stage holds too few samples, or ``periods`` asks for more than it holds.
    """
    t = np.asarray(time, float)
    p = samples_per_period(t, frequency)
    first, last = _stage_bounds(t, t0, stop)
    margin = _half_width(p) + 1 if detrend else 0
    lo, hi = first + margin, last - margin
    avail = (hi - lo) / p
    if hi - lo < 3 or (periods is None and avail < 1.0):
        raise ValueError(f"the stage (t0 = {t0}, stop = {stop}) holds {last - first} samples, {avail:.3g} usable "
                         f"periods at {frequency:.6g} Hz: too short for a lock-in")
    if periods is None:
        return slice(lo, hi)
    if not periods > 0:
        raise ValueError(f"periods must be > 0, got {periods}")
    n = int(round(periods * p))
    if n > hi - lo:
        raise ValueError(f"periods = {periods} is longer than the record: it holds {avail:.4g} usable periods "
                         f"at {frequency:.6g} Hz ({hi - lo} samples{', after the detrend margins' if detrend else ''})")
    return slice(hi - n, hi)


def _stage_bounds(t: np.ndarray, t0: float | None, stop: float | None) -> tuple[int, int]:
    """Index range ``[first, last)`` of the samples with ``t0 <= t <= stop`` (half a sample of slack)."""
    h = sample_spacing(t)
    first = 0 if t0 is None else int(np.searchsorted(t, t0 - 0.5 * h))
    last = len(t) if stop is None else int(np.searchsorted(t, stop + 0.5 * h))
    return first, last


# ============================================================================ detrend
def _half_width(p: float) -> int:
    return int(math.floor(p / 2.0))


def moving_average_weights(p: float) -> np.ndarray:
    """Weights of the centred one-period moving average for ``p`` (not necessarily integer)
    samples per period, offsets ``-(m+1) .. m+1`` with ``m = floor(p/2)``; they sum to 1.

    The average is the exact mean over one period, ``(1/T) int_{t-T/2}^{t+T/2} x(s) ds``, of the
    piecewise-linear interpolant of the samples. With ``q = p/2 = m + r`` (``0 <= r < 1``) the
    trapezoid rule over ``[-m, m]`` plus the partial intervals ``[m, m + r]`` on each side give
    weights (times ``1/p``): 1 for ``|j| < m``, ``1/2 + r - r^2/2`` at ``|j| = m`` and ``r^2/2``
    at ``|j| = m + 1``. For an integer even ``p`` this is the trapezoid rule over exactly one
    period, which annihilates a sinusoid at the drive frequency; otherwise a small fraction
    ``G(f)`` of it survives (see :func:`detrend_gain`), which the lock-in divides out.
    """
    m = _half_width(p)
    r = p / 2.0 - m
    w = np.ones(2 * m + 3)
    w[0] = w[-1] = r * r / 2.0
    w[1] = w[-2] = 0.5 + r - r * r / 2.0
    return w / p


def detrend_gain(p: float) -> float:
    """``G = sum_j w_j cos(2 pi j / p)``: the moving average's (real, symmetric-kernel) response at
    the drive frequency. Detrending multiplies the drive-frequency component by ``1 - G``."""
    w = moving_average_weights(p)
    j = np.arange(len(w)) - (len(w) - 1) // 2
    return float(np.sum(w * np.cos(2.0 * math.pi * j / p)))


def moving_average(x, p: float) -> np.ndarray:
    """Centred one-period moving average of ``x`` (shape (T,) or (T, P)) along axis 0.

    Weights from :func:`moving_average_weights`; computed with cumulative sums (O(T P), any
    ``p``). Samples closer than ``m + 1`` to either end, where the window does not fit, are
    ``nan``.
    """
    x = np.asarray(x, float)
    w = moving_average_weights(p)
    m = (len(w) - 3) // 2
    n = x.shape[0]
    out = np.full(x.shape, np.nan)
    if n < 2 * m + 3:
        return out
    ref = x[0]
    x = x - ref  # cumulative sums of a signal far from 0 would lose digits
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
    a, b = m + 1, n - m - 1  # out[i] for a <= i < b; slices, not index arrays (10x faster on (T, P))
    inner = c[a + m:b + m] - c[a - m + 1:b - m + 1]  # sum of x[i-m+1 .. i+m-1]
    out[a:b] = (w[m + 1] * inner + w[1] * (x[a - m:b - m] + x[a + m:b + m])
                + w[0] * (x[a - m - 1:b - m - 1] + x[a + m + 1:b + m + 1])) + ref
    return out


# ============================================================================ lock-in
@dataclass(frozen=True)
class LockIn:
    """Result of a lock-in fit ``eps(t) = amplitude sin(w (t - t0) + phase) + offset``.

    Fields are floats for one signal, arrays of shape (P,) for P signals fitted at once.

    Attributes
    ----------
    frequency : float
        Drive frequency [Hz].
    amplitude, d_amplitude : float or ndarray
        ``eps_local`` and its standard uncertainty (1 sigma, from the fit residuals), same unit as
        the signal (1 for a strain); corrected for the detrend's gain (``/(1 - detrend_gain)``).
    phase, d_phase : float or ndarray
        ``phi`` [rad] in ``(-pi, pi]`` relative to the drive ``A sin(w (t - t0))``, and its 1 sigma.
    offset : float or ndarray
        The fitted constant (after the detrend, ~0).
    residual_rms : float or ndarray
        RMS of the fit residuals.
    samples, periods, samples_per_period : int, float, float
        Size of the window analysed.
    start, stop : float
        Times [s] of its first and last sample.
    detrend_gain : float
        ``G`` of :func:`detrend_gain` (0 without detrend).
    """

    frequency: float
    amplitude: np.ndarray | float
    d_amplitude: np.ndarray | float
    phase: np.ndarray | float
    d_phase: np.ndarray | float
    offset: np.ndarray | float
    residual_rms: np.ndarray | float
    samples: int
    periods: float
    samples_per_period: float
    start: float
    stop: float
    detrend_gain: float

    @property
    def complex(self):
        """``Z = amplitude exp(i phase)``: ``eps(t) = Im(Z exp(i w (t - t0)))``."""
        return self.amplitude * np.exp(1j * np.asarray(self.phase))


def lock_in(time, signal, frequency: float, periods: float | None = None, t0: float = 0.0,
            stop: float | None = None, detrend: bool = True) -> LockIn:
    """The paper's lock-in at a known drive frequency: detrend, then least-squares sine fit.

    1. Detrend (``detrend=True``): subtract the centred one-period moving average
       (:func:`moving_average`; a non-integer number ``p`` of samples per period is handled by
       averaging the linear interpolant over exactly one period, see
       :func:`moving_average_weights`). A linear drift is removed exactly (the kernel is
       symmetric and sums to one); the drive-frequency component is scaled by ``1 - G``
       (:func:`detrend_gain`, ``|G| < 1e-3`` at ``p >= 10``), which is divided out afterwards.
    2. Fit ``eps = a sin(w tau) + b cos(w tau) + c``, ``tau = t - t0``, by linear least squares
       over the window of :func:`analysis_window` (the last ``periods`` periods; the window need
       not be a whole number of samples per period: the fit is unbiased for any window, the
       constant ``c`` takes any residual offset).
    3. ``amplitude = hypot(a, b)``, ``phase = atan2(b, a)`` (so ``eps = amplitude sin(w tau + phase)``).
       Uncertainties: the standard least-squares covariance ``s^2 (X^T X)^-1`` with
       ``s^2 = RSS / (n - 3)``, propagated to first order:
       ``var(amp) = (a^2 Vaa + 2ab Vab + b^2 Vbb) / amp^2``,
       ``var(phase) = (b^2 Vaa - 2ab Vab + a^2 Vbb) / amp^4``.
       This assumes residuals uncorrelated from sample to sample; coloured noise (the packing's
       own fluctuations) makes it optimistic, and the amplitude is biased upwards by
       ``~ d_amplitude^2 / (2 amplitude)`` when the signal is near the noise (Rice).

    Parameters
    ----------
    time : array_like
        Sample times [s], (T,), uniform.
    signal : array_like
        ``eps(t)``, (T,) or (T, P) (P signals fitted at once, e.g. every pair of a profile).
    frequency : float
        Drive frequency ``f`` [Hz].
    periods : float, optional
        Periods analysed (the paper: 60 of 100); all usable ones by default.
    t0 : float
        Start of the stage [s]: the drive's phase origin, and the first sample used.
    stop : float, optional
        End of the stage [s] (default: end of the record).
    detrend : bool
        Apply the one-period moving-average detrend (the paper's).

    Returns
    -------
    LockIn

    Raises
    ------
    ValueError
        Too few samples per period, a window longer than the record, non-uniform time,
        mismatched shapes.
    """
    t = np.asarray(time, float)
    y = np.asarray(signal, float)
    if y.shape[0] != t.shape[0]:
        raise ValueError(f"signal has {y.shape[0]} samples along axis 0, time has {t.shape[0]}")
    p = samples_per_period(t, frequency)
    win = analysis_window(t, frequency, periods, t0, stop, detrend)
    first, last = _stage_bounds(t, t0, stop)
    gain = 0.0
    if detrend:
        stage = y[first:last]
        y = (stage - moving_average(stage, p))[win.start - first:win.stop - first]
        gain = detrend_gain(p)
    else:
        y = y[win]
    tw = t[win]
    return _fit_sine(tw, y, frequency, t0, p, gain)


def _fit_sine(t, y, frequency, t0, p, gain) -> LockIn:
    """Linear least squares of ``y`` on (sin, cos, 1) and the amplitude/phase covariance."""
    wt = 2.0 * math.pi * frequency * (t - t0)
    x = np.column_stack([np.sin(wt), np.cos(wt), np.ones_like(wt)])
    xtx = x.T @ x  # normal equations: sin, cos and 1 are near-orthogonal over >= 1 period (cond ~ 2)
    if np.linalg.cond(xtx) > 1e8:
        raise ValueError(f"the sine fit at {frequency:.6g} Hz is degenerate (window of {len(t)} samples)")
    cinv = np.linalg.inv(xtx)
    coef = cinv @ (x.T @ y)
    n = len(t)
    resid = y - x @ coef
    s2 = np.sum(resid**2, axis=0) / (n - 3)
    a, b, c = coef[0], coef[1], coef[2]
    vaa, vbb, vab = s2 * cinv[0, 0], s2 * cinv[1, 1], s2 * cinv[0, 1]
    amp = np.hypot(a, b)
    safe = np.where(amp > 0, amp, np.inf)
    d_amp = np.sqrt((a * a * vaa + 2 * a * b * vab + b * b * vbb)) / safe
    d_amp = np.where(amp > 0, d_amp, np.sqrt(0.5 * (vaa + vbb)))
    d_ph = np.sqrt(b * b * vaa - 2 * a * b * vab + a * a * vbb) / safe**2
    scale = 1.0 / (1.0 - gain)
    f = (lambda v: float(v)) if np.ndim(amp) == 0 else (lambda v: v)
    return LockIn(float(frequency), f(amp * scale), f(d_amp * scale), f(np.arctan2(b, a)),
                  f(np.where(amp > 0, d_ph, np.pi)), f(c), f(np.sqrt(np.mean(resid**2, axis=0))), n,
                  n / p, p, float(t[0]), float(t[-1]), gain)


def drive_strain(amplitude: float, height: float) -> float:
    """``eps_drive = A / l_y`` (``l_y`` the sample height, wall to wall)."""
    if not amplitude > 0:
        raise ValueError(f"drive amplitude must be > 0 m, got {amplitude}")
    if not height > 0:
        raise ValueError(f"height must be > 0 m, got {height}")
    return amplitude / height


def response(lock: LockIn, amplitude: float, height: float) -> Measurement:
    """``eps_local / eps_drive`` with ``eps_drive = A / l_y``, and its uncertainty (from the lock-in's).

    The complex response ``lock.complex / eps_drive`` carries the phase relative to the drive.
    """
    if np.ndim(lock.amplitude) != 0:
        raise ValueError("response() takes the lock-in of one signal; divide lock.complex by drive_strain() "
                         "for many")
    e = drive_strain(amplitude, height)
    return Measurement("response", lock.amplitude / e, "1", lock.d_amplitude / e,
                       f"eps_local / eps_drive at {lock.frequency:.6g} Hz, eps_drive = {e:.4g}, lock-in over "
                       f"{lock.periods:.4g} periods ({lock.samples_per_period:.4g} samples each)")


# ============================================================================ a stepped-sine point
@dataclass(frozen=True)
class SweepPoint:
    """One frequency of a stepped-sine sweep: the complex response and its uncertainty.

    ``response = Z / eps_drive`` (``Z`` the lock-in's complex amplitude, phase relative to the
    drive), ``d_response`` its 1 sigma (the same for the real and imaginary parts, and for
    ``|response|``), ``gap`` the mean distance ``<dl>`` between the two layers [m].
    """

    frequency: float
    response: complex
    d_response: float
    lock: LockIn
    gap: float

    @property
    def magnitude(self) -> Measurement:
        """``eps_local / eps_drive`` as a measurement."""
        return Measurement("response", abs(self.response), "1", self.d_response,
                           f"eps_local / eps_drive at {self.frequency:.6g} Hz")


def stepped_point(series, lower: int, upper: int, frequency: float, amplitude: float, height: float,
                  periods: float | None = None, t0: float = 0.0, stop: float | None = None) -> SweepPoint:
    """The paper's analysis of one sweep frequency from a :class:`~demxval.adapters.results.LayerSeries`.

    :func:`analysis_window` (the last ``periods`` periods of the stage ``[t0, stop]``), the local
    strain between layers ``lower`` and ``upper`` with ``<dl>`` over that window
    (:func:`layer_strain`), :func:`lock_in`, and the response over ``eps_drive = A / l_y``
    (:func:`drive_strain`). Collect the points with :func:`sweep_curve` for
    :func:`demxval.metrics.peaks.find_resonances`.
    """
    win = analysis_window(series.time, frequency, periods, t0, stop)
    eps = layer_strain(series, lower, upper, win)
    lock = lock_in(series.time, eps.strain, frequency, periods, t0, stop)
    e = drive_strain(amplitude, height)
    return SweepPoint(float(frequency), complex(lock.complex) / e, lock.d_amplitude / e, lock, float(eps.gap))


def sweep_curve(points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(frequency, complex response, 1 sigma)`` arrays of sweep points, sorted by frequency."""
    pts = sorted(points, key=lambda p: p.frequency)
    if not pts:
        raise ValueError("no sweep points")
    return (np.array([p.frequency for p in pts]), np.array([p.response for p in pts]),
            np.array([p.d_response for p in pts]))
