"""Q from the free decay after the chirp: a least-squares fit of damped sinusoids to the ring-down record.

Why a second Q. The broadband Q (:func:`demxval.metrics.peaks.find_resonances` on ``|H1|``) is the
half-power width of a peak on the DFT grid of the chirp-and-ring-down record, whose bins are
``1 / T_record`` wide (263 Hz for the study's 3 ms chirp and 0.8 ms ring-down). A peak narrower than a
few bins is not resolved: its fitted width is set by the grid and the truncated ring-down, not by the
mode. Issue 19 asks for bins at most ``f / (3 Q)`` (three bins across the half-power width) before an
``|H1|`` Q is trusted. The ring-down fit has no grid: after the chirp the drive wall is held, so each
mode rings freely as ``A e^{-t / tau} cos(2 pi f t + phi)``, and ``f`` and ``tau`` are parameters of a
time-domain model fitted to the samples directly (no window, no bin width, no transfer function
enters). ``Q = pi f tau`` (a mode of quality Q loses amplitude at ``gamma = 1 / tau = omega / (2 Q)``).
The two estimates share only the record's samples, so where the bins resolve the peak they must agree
within their errors, and where they do not the ring-down's Q is the one to read.

Model (variable projection). Over the ring-down samples ``t`` (from the ring-down's start),

    y(t) = c0 + c1 t + sum_k e^{-gamma_k t} (a_k cos(2 pi f_k t) + b_k sin(2 pi f_k t)),

``c0 + c1 t`` the static offset and a slow drift of the pair's gap. For given ``(f_k, gamma_k)`` the
amplitudes are linear, solved by least squares; ``scipy.optimize.least_squares`` moves ``(f_k,
gamma_k)`` only (each ``f_k`` within :data:`FREQUENCY_RANGE` of its start, ``gamma_k >= 0``). The
standard errors are those of the full model at the optimum: ``cov = s^2 (J^T J)^-1`` with the analytic
Jacobian of every parameter and ``s^2`` the residual variance (``n - p`` degrees of freedom), ``Q``'s
by propagation through ``Q = pi f / gamma`` with the covariance of ``(f, gamma)``. The residuals of a
DEM record are not white (modes left out of the model, rattle), so these errors are a lower bound;
the fit is checked on a synthetic sum of damped sinusoids with noise (tests/test_ringdown.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .base import Measurement

#: how far (relative) a component's frequency may move from its start (the |H1| peak): a bin is ~1 % of a
#: 20-60 kHz peak and the fits differ by less; a wider range lets two components swap or merge
FREQUENCY_RANGE = 0.1
#: fewest samples per fitted parameter (a fit with fewer is refused)
MIN_SAMPLES_PER_PARAMETER = 4


@dataclass(frozen=True)
class DecayComponent:
    """One damped sinusoid of a ring-down fit: frequency [Hz], Q, decay rate gamma = 1 / tau [1/s], amplitude
    at the ring-down's start (same unit as the record), each with its 1 sigma where it has one."""

    frequency: Measurement
    quality: Measurement
    decay_rate: Measurement
    amplitude: float
    start: float
    #: the frequency ended on its range's bound (FREQUENCY_RANGE): the component fitted something else than
    #: the peak it started at, or Q reached its bound (gamma = 0): read neither
    at_bound: bool = False


@dataclass(frozen=True)
class RingdownFit:
    """A ring-down fit: its components (in the order of the start frequencies), the samples, the record's
    duration [s], ``r2`` over the samples, degrees of freedom, and status ("ok", "failed") with a note."""

    components: tuple[DecayComponent, ...]
    n_samples: int
    duration: float
    r2: float
    dof: int
    status: str
    note: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def _basis(t: np.ndarray, f: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Columns [1, t, e^{-g t} cos(w t), e^{-g t} sin(w t) per component] (T, 2 + 2K); ``t`` scaled to [0, 1]."""
    w = 2.0 * math.pi * f
    env = np.exp(-np.outer(t, g))
    return np.column_stack([np.ones_like(t), t / t[-1], *(env * np.cos(np.outer(t, w))).T,
                            *(env * np.sin(np.outer(t, w))).T])


def _amplitudes(t, y, f, g):
    a = _basis(t, f, g)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    return coef, y - a @ coef


def _jacobian(t, f, g, coef) -> np.ndarray:
    """d model / d (c0, c1, a_k, b_k, f_k, gamma_k), (T, 2 + 4K)."""
    k = len(f)
    a = _basis(t, f, g)
    ak, bk = coef[2:2 + k], coef[2 + k:]
    w = 2.0 * math.pi * f
    env = np.exp(-np.outer(t, g))
    c, s = np.cos(np.outer(t, w)), np.sin(np.outer(t, w))
    comp = env * (c * ak + s * bk)
    dfreq = 2.0 * math.pi * t[:, None] * env * (-s * ak + c * bk)
    dgamma = -t[:, None] * comp
    return np.column_stack([a, dfreq, dgamma])


def fit_ringdown(time, y, frequencies, qualities=None) -> RingdownFit:
    """Fit a sum of damped sinusoids to a free decay ``y(time)`` (module docstring).

    Parameters
    ----------
    time : array_like
        Sample times [s], (T,), uniformly spaced or not; the fit's ``t`` is ``time - time[0]``.
    y : array_like
        The record, (T,) (e.g. the pair's local strain over the ring-down).
    frequencies : sequence of float
        Start frequencies [Hz], one per component (e.g. the ``|H1|`` peaks).
    qualities : sequence of float, optional
        Start Q per component (e.g. the ``|H1|`` fits'); 20 where absent or not finite.

    Returns
    -------
    RingdownFit
        Status "failed" (with the reason) when the optimiser fails or the covariance is singular.

    Raises
    ------
    ValueError
        Records of different lengths, no component, a start frequency not in (0, Nyquist), too few samples.
    """
    t = np.asarray(time, float)
    yy = np.asarray(y, float)
    f0 = np.asarray(list(frequencies), float)
    if t.ndim != 1 or yy.shape != t.shape:
        raise ValueError(f"time and y must be 1-D of one length: {t.shape} and {yy.shape}")
    if f0.size == 0:
        raise ValueError("frequencies: a ring-down fit needs at least one start frequency")
    t = t - t[0]
    n, p = t.size, 2 + 4 * f0.size
    if n < MIN_SAMPLES_PER_PARAMETER * p:
        raise ValueError(f"the ring-down holds {n} samples, fewer than {MIN_SAMPLES_PER_PARAMETER} per parameter "
                         f"({p} parameters for {f0.size} components)")
    nyquist = 0.5 / float(np.median(np.diff(t)))
    if np.any(f0 <= 0) or np.any(f0 >= nyquist):
        raise ValueError(f"frequencies = {f0.tolist()}: each must be in (0, {nyquist:.6g}) Hz (the record's Nyquist)")
    q0 = np.array([q if q is not None and math.isfinite(q) and q > 0 else 20.0
                   for q in (qualities if qualities is not None else [None] * f0.size)], float)
    g0 = math.pi * f0 / q0
    span = float(t[-1])
    unit = float(np.std(yy)) or 1.0  # the optimiser's tolerances are absolute: fit the record in units of its spread

    def residual(x):
        return _amplitudes(t, yy / unit, x[:f0.size], x[f0.size:])[1]

    lo = np.concatenate([f0 * (1 - FREQUENCY_RANGE), np.zeros_like(g0)])
    hi = np.concatenate([f0 * (1 + FREQUENCY_RANGE), 2.0 * math.pi * f0])
    x0 = np.clip(np.concatenate([f0, g0]), lo, hi)
    try:
        sol = least_squares(residual, x0, bounds=(lo, hi), x_scale=np.concatenate([f0 * 1e-3, g0 + 1.0 / span]))
    except (ValueError, np.linalg.LinAlgError) as exc:
        return RingdownFit((), n, span, math.nan, n - p, "failed", f"optimiser: {exc}")
    f, g = sol.x[:f0.size], sol.x[f0.size:]
    coef, res = _amplitudes(t, yy, f, g)
    dof = n - p
    s2 = float(res @ res) / dof
    jac = _jacobian(t, f, g, coef)
    scale = np.linalg.norm(jac, axis=0)
    scale[scale == 0] = 1.0
    try:
        cov = np.linalg.inv((jac / scale).T @ (jac / scale)) * s2 / np.outer(scale, scale)
    except np.linalg.LinAlgError:
        return RingdownFit((), n, span, math.nan, dof, "failed", "singular covariance (two components merged?)")
    tot = float(np.sum((yy - yy.mean()) ** 2))
    r2 = 1.0 - float(res @ res) / tot if tot > 0 else math.nan
    k = f0.size
    comps = []
    for i in range(k):
        fi, gi = 2 + 2 * k + i, 2 + 3 * k + i
        var_f, var_g, cov_fg = cov[fi, fi], cov[gi, gi], cov[fi, gi]
        q = math.pi * f[i] / g[i] if g[i] > 0 else math.inf
        # Q = pi f / gamma: dQ/df = pi / gamma, dQ/dgamma = -pi f / gamma^2
        dq_df, dq_dg = (math.pi / g[i], -math.pi * f[i] / g[i] ** 2) if g[i] > 0 else (math.nan, math.nan)
        var_q = dq_df ** 2 * var_f + dq_dg ** 2 * var_g + 2 * dq_df * dq_dg * cov_fg
        comps.append(DecayComponent(
            Measurement("ringdown_frequency", float(f[i]), "Hz", _sd(var_f), "damped-sinusoid fit of the ring-down"),
            Measurement("ringdown_Q", float(q), "1", _sd(var_q), "pi f tau of the ring-down fit"),
            Measurement("decay_rate", float(g[i]), "1/s", _sd(var_g), "1 / tau"),
            float(math.hypot(coef[2 + i], coef[2 + k + i])), float(f0[i]),
            bool(np.isclose(f[i], lo[i], rtol=1e-6) or np.isclose(f[i], hi[i], rtol=1e-6) or g[i] <= 0)))
    status, note = "ok", ""
    if not sol.success:
        status, note = "failed", f"optimiser: {sol.message}"
    return RingdownFit(tuple(comps), n, span, r2, dof, status, note)


def _sd(var: float) -> float | None:
    return float(math.sqrt(var)) if math.isfinite(var) and var >= 0 else None


def resolved(bin_width: float, frequency: float, quality: float) -> bool:
    """Issue 19's criterion for trusting an ``|H1|`` fit's Q: the record's bins at most ``f / (3 Q)`` wide
    (three bins across the half-power width ``f / Q``)."""
    return bool(math.isfinite(quality) and quality > 0 and bin_width <= frequency / (3.0 * quality))
