"""Broadband transfer function of a chirp record: H1 = P_xy / P_xx, coherence, and the chirp drive.

Input ``x(t) = d(t) / l_y`` (the drive strain: the wall's displacement into the particles over the
sample height, from the wall table or :func:`chirp_displacement`), output ``y(t)`` the local strain of
eq. 8; ``H1(f)`` is then directly the complex ``eps_local / eps_drive`` of a stepped-sine point
(same phase convention, :mod:`demxval.metrics.lockin`), and its peaks are refined by
:func:`demxval.metrics.peaks.find_resonances` on ``pad = 1`` bins within the chirp's band
(:meth:`TransferFunction.band`). Why one unwindowed segment of differenced records: see
:func:`transfer_function`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.ndimage import uniform_filter1d

from .lockin import layer_strain, sample_spacing


@dataclass(frozen=True)
class TransferFunction:
    """H1 estimate of ``y / x`` and the coherence, on the one-sided frequency grid.

    Attributes
    ----------
    frequency : numpy.ndarray
        [Hz], (F,).
    h1 : numpy.ndarray (complex)
        ``P_xy / P_xx``, (F,) or (F, P) for P outputs.
    coherence : numpy.ndarray
        ``|P_xy|^2 / (P_xx P_yy)`` in [0, 1].
    pxx, pyy : numpy.ndarray
        Auto spectral densities of input and output [unit^2 / Hz].
    nperseg, noverlap, nfft : int
        Segment length, overlap and FFT length used (samples).
    window : str
        The segment window.
    segments : int
        Number of segments averaged.
    fs : float
        Sampling rate [Hz].
    """

    frequency: np.ndarray
    h1: np.ndarray
    coherence: np.ndarray
    pxx: np.ndarray
    pyy: np.ndarray
    nperseg: int
    noverlap: int
    nfft: int
    window: str
    segments: int
    fs: float

    def band(self, fmin: float, fmax: float) -> "TransferFunction":
        """The same estimate restricted to ``fmin <= f <= fmax``."""
        keep = (self.frequency >= fmin) & (self.frequency <= fmax)
        if keep.sum() < 5:
            raise ValueError(f"band {fmin:.6g}-{fmax:.6g} Hz holds {int(keep.sum())} frequencies; need >= 5")
        return TransferFunction(self.frequency[keep], self.h1[keep], self.coherence[keep], self.pxx[keep],
                                self.pyy[keep], self.nperseg, self.noverlap, self.nfft, self.window,
                                self.segments, self.fs)


def transfer_function(x, y, fs: float, smooth: int = 5, pad: int = 1, difference: bool = True) -> TransferFunction:
    """H1 transfer function and coherence of a chirp-and-ring-down record.

    ``H1 = P_xy / P_xx`` and ``gamma^2 = |P_xy|^2 / (P_xx P_yy)``, with the spectral densities of
    ``scipy.signal.csd`` / ``scipy.signal.welch`` (``P_xy = conj(X) Y``, so ``H1 = Y / X``: the
    phase convention of :mod:`demxval.metrics.lockin`).

    Segments (the choice, and why). A chirp followed by a ring-down is a transient, not a
    stationary signal: each frequency is excited once, while the sweep passes it, and the
    response rings for ``Q / (pi f)`` after (0.25 ms for ``Q = 6`` at 7.5 kHz). Welch averaging
    over segments therefore averages nothing (a frequency lives in one segment) and cuts the
    ring-down of that segment's modes into the next: on a 1D damped column driven by the chirp of
    the study (3-80 kHz in 3 ms, 1 ms ring-down, Q = 6) Hann segments of half the record
    (50 % overlap) moved the lambda/4 peak by -1.2 % and 3 lambda/4 by -0.2 %, quarter-record
    segments by -4.0 % and +1.5 % (the whole record: +0.002 % and +0.001 %). So:

    - ``nperseg`` = the whole record, one segment, ``noverlap = 0``;
    - window: rectangular (``"boxcar"``): the record starts at rest and ends rung down, so no
      taper is needed, and a taper would weight the start of the sweep (the lowest modes) and
      the ring-down away;
    - ``difference=True``: both records are first-differenced before the transform. A constant
      wall-velocity chirp leaves the wall displaced when it stops, a step that the periodic
      extension of the DFT would wrap around to the start, an input the system never saw; the
      differenced records (velocities, times the sampling interval) both start and end at ~0.
      The same linear filter applied to input and output leaves ``H1`` unchanged (and the
      signal-to-noise ratio of each bin too). This replaces a mean or linear detrend: with the
      chirp stopping at 5 % of its largest displacement, the mean-detrended ``H1`` of the column
      was 1.7 % off the exact one (peaks up to 0.07 %), the differenced one 0.1 % (0.05 %);
    - ``pad``: FFT length ``pad`` times the record (zero padding) interpolates the curve for a
      plot; fit peaks on ``pad = 1``, whose bins are independent for white noise (interpolated
      bins are not, which would make a fit's covariance optimistic).

    With these, ``H1`` of a linear system rung down within the record is exact to the sampling
    (the test against the damped column recovers its modes from ``H1`` as from the exact ``H``).
    The frequency resolution is ``fs / N``, one over the record length (250 Hz for 4 ms).

    Coherence needs averaging; over one segment ``gamma^2 = 1`` identically. It is computed from
    the same periodograms averaged over ``smooth`` neighbouring bins (Daniell band averaging,
    ``scipy.ndimage.uniform_filter1d``): ~1 where the output is linear in the input, falling
    where noise, nonlinearity or a band without drive energy dominate. Near a sharp peak ``H``
    itself varies over the ``smooth`` bins, which lowers ``gamma^2`` slightly even for a perfect
    linear system (a resolution bias; ``smooth`` bins should span less than the narrowest peak
    width ``f0 / Q``).

    Parameters
    ----------
    x : array_like
        Input record, (T,): the drive strain ``d(t) / l_y`` (from the wall table or
        :func:`chirp_displacement`).
    y : array_like
        Output record(s), (T,) or (T, P): the local strain of one or P layer pairs.
    fs : float
        Sampling rate [Hz] (``1 / (every dt)``).
    smooth : int
        Bins averaged for the coherence (odd, >= 3).
    pad : int
        Zero-padding factor of the FFT (>= 1).
    difference : bool
        First-difference both records (see above).

    Returns
    -------
    TransferFunction

    Raises
    ------
    ValueError
        Records of different length, too short (< 16 samples), ``smooth`` or ``pad`` out of range.
    """
    xa, ya = np.asarray(x, float), np.asarray(y, float)
    _check_records(xa, ya, fs, smooth, pad)
    if difference:
        xa, ya = np.diff(xa), np.diff(ya, axis=0)
    n = len(xa)
    xb = xa.reshape((n,) + (1,) * (ya.ndim - 1))
    kw = dict(fs=fs, window="boxcar", nperseg=n, noverlap=0, detrend=False, axis=0)
    f, pxy = signal.csd(xb, ya, nfft=pad * n, **kw)
    _, pxx = signal.welch(xb, nfft=pad * n, **kw)
    _, pyy = signal.welch(ya, nfft=pad * n, **kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        h1 = pxy / pxx
    coh = _band_coherence(pxy, pxx, pyy, smooth * pad)
    pxx = pxx[:, 0] if ya.ndim > 1 else pxx
    return TransferFunction(f, h1, coh, pxx, pyy, n, 0, pad * n, "boxcar", 1, float(fs))


def _check_records(x, y, fs, smooth, pad) -> None:
    if x.ndim != 1:
        raise ValueError(f"x (the input record) must be 1-D, got shape {x.shape}")
    if y.shape[0] != x.shape[0]:
        raise ValueError(f"x and y must have as many samples: {x.shape[0]} and {y.shape[0]}")
    if len(x) < 16:
        raise ValueError(f"records of {len(x)} samples are too short for a spectrum (need >= 16)")
    if not fs > 0:
        raise ValueError(f"fs must be > 0 Hz, got {fs}")
    if smooth < 3 or smooth % 2 == 0:
        raise ValueError(f"smooth must be an odd number of bins >= 3, got {smooth}")
    if pad < 1:
        raise ValueError(f"pad must be >= 1, got {pad}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("the records hold non-finite values")


def _band_coherence(pxy, pxx, pyy, width: int) -> np.ndarray:
    def avg(a):
        return uniform_filter1d(a, width, axis=0, mode="nearest")

    sxy = avg(pxy.real) + 1j * avg(pxy.imag)
    with np.errstate(divide="ignore", invalid="ignore"):
        coh = np.abs(sxy) ** 2 / (avg(pxx) * avg(pyy))
    return np.clip(np.nan_to_num(coh, nan=0.0), 0.0, 1.0)


def chirp_displacement(time, f_start: float, f_stop: float, duration: float, velocity: float | None = None,
                       amplitude: float | None = None) -> np.ndarray:
    """Wall displacement of the engines' linear chirp (``scenarios.probing.Broadband``), then held.

    With ``k = (f1 - f0) / T`` and the phase ``phi(t) = 2 pi f0 t + pi k t^2`` (instantaneous
    frequency ``f(t) = f0 + k t``), for ``0 <= t <= T``:

        constant velocity amplitude V:      d(t) = V / (2 pi f(t)) sin(phi(t))
        constant displacement amplitude A:  d(t) = A sin(phi(t))

    and ``d(t) = d(T)`` afterwards (the ring-down: the wall holds where it stopped). This is the
    formula the adapters write into the decks and runners (``adapters/mapping.py``
    ``chirp_constants``, ``stage_rules.chirp_offset``); the wall's velocity is
    ``V cos(phi) - V k sin(phi) / (2 pi f^2)``, i.e. ``V`` to within ``k / (2 pi f^2)`` (0.45 at
    the start of a 3-80 kHz sweep in 3 ms, 6e-4 at its end). The displacement is along the drive,
    positive into the particles; divide by ``l_y`` for the drive strain. The wall table, when
    recorded, is the authority: this is for records that only have the layers.

    Parameters
    ----------
    time : array_like
        Times from the start of the chirp stage [s].
    f_start, f_stop : float
        ``f0``, ``f1`` [Hz], both > 0.
    duration : float
        ``T`` [s].
    velocity, amplitude : float
        Exactly one: ``V`` [m/s] or ``A`` [m].

    Returns
    -------
    numpy.ndarray
        ``d(t)`` [m].
    """
    if not duration > 0:
        raise ValueError(f"duration must be > 0 s, got {duration}")
    if not (f_start > 0 and f_stop > 0):
        raise ValueError(f"chirp frequencies must be > 0 Hz; got f_start = {f_start}, f_stop = {f_stop}")
    if (velocity is None) == (amplitude is None):
        raise ValueError("give exactly one of velocity (m/s) or amplitude (m)")
    t = np.clip(np.asarray(time, float), 0.0, duration)
    k = (f_stop - f_start) / duration
    wave = np.sin(2.0 * math.pi * f_start * t + math.pi * k * t * t)
    if velocity is not None:
        return velocity / (2.0 * math.pi) / (f_start + k * t) * wave
    return amplitude * wave


def layer_transfer_function(series, lower: int, upper: int, drive, height: float, **kw) -> TransferFunction:
    """:func:`transfer_function` from the drive displacement to the local strain of two layers.

    ``drive`` is the wall's displacement into the particles [m] at ``series.time`` (e.g.
    ``chirp_displacement(series.time - t0, ...)``, or the wall table interpolated to those
    times), ``x = drive / height``; ``y`` is eq. 8's strain between layers ``lower`` and
    ``upper`` with ``<dl>`` over the whole record. ``kw`` go to :func:`transfer_function`.
    """
    d = np.asarray(drive, float)
    if d.shape != series.time.shape:
        raise ValueError(f"drive must have one value per sample time: {d.shape} vs {series.time.shape}")
    if not height > 0:
        raise ValueError(f"height must be > 0 m, got {height}")
    fs = 1.0 / sample_spacing(series.time)
    return transfer_function(d / height, layer_strain(series, lower, upper).strain, fs, **kw)
