"""The ring-down fit (metrics/ringdown.py) on synthetic free decays whose frequencies and Q are known."""

import math

import numpy as np
import pytest

from demxval.metrics.ringdown import fit_ringdown, resolved

#: the study's ring-down: 0.8 ms sampled every 20 steps of ~4e-8 s (1.25 MHz)
FS, DURATION = 1.25e6, 0.8e-3


def decay(modes, noise: float, seed: int, offset: float = 3e-7):
    """Samples of ``offset + sum A e^{-pi f t / Q} cos(2 pi f t + phi)`` plus white noise of rms ``noise``."""
    rng = np.random.default_rng(seed)
    t = 1.7e-3 + np.arange(int(DURATION * FS)) / FS  # a window that does not start at 0
    s = t - t[0]
    y = offset + sum(a * np.exp(-math.pi * f * s / q) * np.cos(2 * math.pi * f * s + ph) for f, q, a, ph in modes)
    return t, y + noise * rng.standard_normal(t.size)


#: a servo-capped 3 lambda/4 beside a broad lambda/4 and a sharp 5 lambda/4 (smoke 10 kPa-like)
MODES = [(7.0e3, 6.0, 1e-7, 0.3), (22.8e3, 55.0, 2e-7, -1.1), (37.0e3, 120.0, 5e-8, 2.0)]


def test_recovers_frequencies_and_q_within_their_errors():
    t, y = decay(MODES, noise=2e-9, seed=1)
    fit = fit_ringdown(t, y, [6.8e3, 23.1e3, 36.6e3], [4.0, 80.0, 60.0])  # starts off by ~1-3 %, Q by 30-50 %
    assert fit.ok, fit.note
    for c, (f, q, _, _) in zip(fit.components, MODES):
        # 4 sigma and 2 %: the 1 sigma is a real error (below), and 2 % is far below the |H1| bins' bias
        assert abs(c.frequency.value - f) <= 4 * c.frequency.uncertainty
        assert abs(c.quality.value - q) <= 4 * c.quality.uncertainty
        assert abs(c.quality.value / q - 1) < 0.02


def test_standard_errors_are_the_scatter_over_noise():
    """Over 20 noise realisations the fitted Q's spread matches the fits' own 1 sigma within a factor 1.6."""
    qs, sds = [], []
    for seed in range(20):
        t, y = decay(MODES, noise=2e-8, seed=seed)
        c = fit_ringdown(t, y, [7e3, 22.8e3, 37e3], [6, 55, 120]).components[1]
        qs.append(c.quality.value)
        sds.append(c.quality.uncertainty)
    spread, claimed = float(np.std(qs, ddof=1)), float(np.mean(sds))
    assert 1 / 1.6 < spread / claimed < 1.6
    assert abs(np.mean(qs) / 55.0 - 1) < 3 * spread / math.sqrt(20) / 55.0 + 0.01


def test_high_q_mode_shorter_than_its_decay_time():
    """Q = 150 at 22.8 kHz decays in tau = 2.1 ms, longer than the 0.8 ms record; the fit still finds it,
    where |H1| of a 3.8 ms record (263 Hz bins against f / (3 Q) = 51 Hz) cannot resolve it."""
    t, y = decay([(22.8e3, 150.0, 2e-7, 0.4)], noise=2e-9, seed=3)
    c = fit_ringdown(t, y, [22.9e3], [60.0]).components[0]
    assert abs(c.quality.value / 150 - 1) < 0.03
    assert not resolved(1 / 3.8e-3, 22.8e3, 150.0)
    assert resolved(1 / 3.8e-3, 22.8e3, 20.0)


def test_a_wrong_model_misses():
    """One component started at the wrong mode (a neighbour 8 % away) does not reproduce the true Q: the fit
    reports what the data are, so a test of it can fail."""
    t, y = decay(MODES, noise=2e-9, seed=4)
    fit = fit_ringdown(t, y, [22.8e3], [55.0])  # lambda/4 and 5 lambda/4 left out of the model
    assert fit.r2 < 0.99


@pytest.mark.parametrize("kw, match", [
    (dict(frequencies=[]), "at least one"),
    (dict(frequencies=[7e5]), "Nyquist"),
    (dict(frequencies=[-1.0]), "Nyquist"),
])
def test_bad_input(kw, match):
    t, y = decay(MODES, noise=1e-9, seed=0)
    with pytest.raises(ValueError, match=match):
        fit_ringdown(t, y, **kw)


def test_too_few_samples_and_shapes():
    t, y = decay(MODES, noise=1e-9, seed=0)
    with pytest.raises(ValueError, match="samples"):
        fit_ringdown(t[:20], y[:20], [7e3, 22e3])
    with pytest.raises(ValueError, match="one length"):
        fit_ringdown(t, y[:-1], [7e3])
