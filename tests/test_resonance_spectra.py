"""Broadband spectra: the chirp drive, H1 and coherence, and the modes of a damped column driven by the study's chirp."""

from __future__ import annotations

import math

import numpy as np
import pytest
from column_helpers import DT, EVERY, L, TRUE_F, chirp_record, pair_response
from scipy import signal

from demxval.metrics.peaks import find_resonances, name_quarter_wave_modes
from demxval.adapters.results import LayerSeries
from demxval.metrics.spectra import chirp_displacement, layer_transfer_function, transfer_function

FS = 1.0 / (EVERY * DT)  # 625 kHz
BAND = (3e3, 80e3)


def test_chirp_displacement_is_the_engines_formula():
    """d = V / (2 pi f(t)) sin(phi) as adapters/mapping.py writes it, held after T; its velocity is
    V to within k / (2 pi f^2)."""
    t = np.linspace(0.0, 4e-3, 400001)
    big_t, v, f0, f1 = 3e-3, 1e-4, 3e3, 80e3
    d = chirp_displacement(t, f0, f1, big_t, velocity=v)
    k = (f1 - f0) / big_t
    during = t <= big_t
    inst = f0 + k * t[during]
    assert np.allclose(d[during], v / (2 * math.pi * inst) * np.sin(2 * math.pi * f0 * t[during]
                                                                     + math.pi * k * t[during] ** 2), rtol=1e-13)
    assert np.all(d[~during] == d[during][-1])  # held during the ring-down
    vel = np.gradient(d, t)[during][1:-1]
    assert np.all(np.abs(vel) <= v * (1 + k / (2 * math.pi * inst[1:-1] ** 2)) * (1 + 1e-4))
    late = t[during][1:-1] > 2e-3
    assert np.max(np.abs(vel[late])) == pytest.approx(v, rel=2e-3)
    tc = np.clip(t, 0, big_t)
    assert np.allclose(chirp_displacement(t, f0, f1, big_t, amplitude=2e-9),
                       2e-9 * np.sin(2 * math.pi * f0 * tc + math.pi * k * tc**2), rtol=0, atol=1e-20)


def test_h1_of_a_gain_and_delay_is_exact():
    t, x, _ = chirp_record()
    y = np.column_stack([-2.0 * x, np.r_[np.zeros(3), x[:-3]]])
    tf = transfer_function(x, y, FS).band(*BAND)
    assert tf.h1.shape == (len(tf.frequency), 2)
    assert np.allclose(tf.h1[:, 0], -2.0, rtol=1e-9)
    delay = np.exp(-2j * math.pi * tf.frequency * 3 / FS)  # y(t) = x(t - 3 h): H = e^{-i w 3h}
    assert np.max(np.abs(tf.h1[:, 1] - delay)) < 1e-3  # x is at rest at both ends
    assert np.min(tf.coherence[:, 0]) > 1 - 1e-9


@pytest.mark.parametrize("q", [6.0, 10.0])
def test_chirp_on_a_damped_column_recovers_its_modes(q):
    """The lead's chirp (3-80 kHz in 3 ms at constant velocity, 1 ms ring-down, a sample every
    20 steps of 8e-8 s) through the modal column: f within 0.1 %, Q within 3 %."""
    _, x, y = chirp_record(q=q)
    tf = transfer_function(x, y, FS).band(*BAND)
    names = name_quarter_wave_modes(find_resonances(tf.frequency, tf.h1))
    assert names.names == ("lambda/4", "3 lambda/4", "5 lambda/4")
    for p, truth in zip(names.peaks, TRUE_F):
        assert p.ok and p.frequency.value == pytest.approx(truth, rel=1e-3)
        assert p.quality.value == pytest.approx(q, rel=0.03)
    # the estimate adds nothing: H1 equals the exact response to the sampling's precision
    exact = pair_response(tf.frequency, 0.2 * L, 0.4 * L, q)
    assert np.max(np.abs(tf.h1 - exact)) < 2e-2 * np.max(np.abs(exact))


def test_from_a_layer_series():
    """The same record as two layers' mean positions (eq. 8) and the chirp's wall displacement."""
    t, x, y = chirp_record(q=6.0)
    pos = np.column_stack([np.full(len(t), 0.2 * L), 0.4 * L + 0.2 * L * y])
    series = LayerSeries(1, np.arange(len(t)) * EVERY, t, np.array([[0.19, 0.21], [0.39, 0.41]]) * L,
                         np.array([100, 100]), pos)
    tf = layer_transfer_function(series, 0, 1, chirp_displacement(t, 3e3, 80e3, 3e-3, velocity=1e-4), L)
    direct = transfer_function(x, y, FS)
    assert tf.fs == pytest.approx(FS, rel=1e-9)
    inside = (direct.frequency >= BAND[0]) & (direct.frequency <= BAND[1])
    assert np.max(np.abs(tf.h1 - direct.h1)[inside]) < 1e-5 * np.max(np.abs(direct.h1[inside]))  # /(1 + mean y)
    with pytest.raises(ValueError, match="one value per sample time"):
        layer_transfer_function(series, 0, 1, x[:-1], L)


def test_welch_segments_would_bias_the_peaks():
    """Why the whole record is one segment: Hann half-record segments move lambda/4 by ~ -0.8 %."""
    _, x, y = chirp_record(q=6.0)
    dx, dy = np.diff(x), np.diff(y)
    n = len(dx) // 2
    kw = dict(fs=FS, window="hann", nperseg=n, noverlap=n // 2)
    f, pxy = signal.csd(dx, dy, **kw)
    _, pxx = signal.welch(dx, **kw)
    keep = (f >= BAND[0]) & (f <= BAND[1])
    welch = name_quarter_wave_modes(find_resonances(f[keep], (pxy / pxx)[keep]))
    assert abs(welch.peaks[0].frequency.value / TRUE_F[0] - 1) > 3e-3


def test_a_single_resonator_through_lsim():
    """An independent integrator: scipy.signal.lsim of H = 1 / (1 - r^2 + i r / Q) on the sampled chirp."""
    t, x, _ = chirp_record()
    f0, q = 23e3, 8.0
    w0 = 2 * math.pi * f0
    _, y, _ = signal.lsim(([w0 * w0], [1.0, w0 / q, w0 * w0]), x, t)
    tf = transfer_function(x, y, FS).band(*BAND)
    (p,) = find_resonances(tf.frequency, tf.h1)
    assert p.frequency.value == pytest.approx(f0, rel=1e-3)
    assert p.quality.value == pytest.approx(q, rel=0.03)


def test_noise_peak_uncertainty_and_coherence():
    """1 % output noise: the modes stay within their 95 % intervals (t, dof of the fit) in most
    records, and the coherence falls where the chirp does not drive (above 80 kHz)."""
    _, x, y = chirp_record(q=6.0)
    sd = 0.01 * np.max(np.abs(y))
    hits = total = 0
    for seed in range(12):
        yn = y + sd * np.random.default_rng(seed).standard_normal(len(y))
        tf = transfer_function(x, yn, FS)
        names = name_quarter_wave_modes(find_resonances(*_band(tf)))
        for p, truth in zip(names.peaks, TRUE_F):
            lo, hi = p.interval()
            hits += lo <= truth <= hi
            total += 1
    assert hits >= 0.8 * total  # 36 intervals at 95 %: fewer than 29 hits has probability < 1e-3
    inside = (tf.frequency > 5e3) & (tf.frequency < 75e3)
    above = tf.frequency > 150e3
    assert np.median(tf.coherence[inside]) > 0.95 and np.median(tf.coherence[above]) < 0.5


def _band(tf):
    b = tf.band(*BAND)
    return b.frequency, b.h1


def test_bad_records_are_named():
    x = np.zeros(100)
    with pytest.raises(ValueError, match="as many samples"):
        transfer_function(x, np.zeros(99), FS)
    with pytest.raises(ValueError, match="too short"):
        transfer_function(x[:10], x[:10], FS)
    with pytest.raises(ValueError, match="smooth must be an odd"):
        transfer_function(x, x, FS, smooth=4)
    with pytest.raises(ValueError, match="fs must be > 0"):
        transfer_function(x, x, 0.0)
    with pytest.raises(ValueError, match="duration must be > 0"):
        chirp_displacement([0.0], 1e3, 2e3, 0.0, velocity=1.0)
    with pytest.raises(ValueError, match="exactly one of velocity"):
        chirp_displacement([0.0], 1e3, 2e3, 1e-3)
