"""Peaks of response curves: single-mode fits on exact curves, noisy stepped-sine sweeps, flags and naming."""

from __future__ import annotations

import math

import numpy as np
import pytest
from column_helpers import L, TRUE_F, layer_series, pair_response

from demxval.metrics.lockin import stepped_point, sweep_curve
from demxval.metrics.peaks import find_resonances, fit_peak, locate_peaks, name_quarter_wave_modes, single_mode


def oscillator(f, f0=23e3, q=6.0, complex_=True):
    """A driven damped oscillator, H = 1 / (1 - r^2 + i r / Q), with a complex constant background."""
    return single_mode(f, f0, q, 2.0 - 1.0j, (0.3 + 0.2j,), complex_)


@pytest.mark.parametrize("background", ["constant", "quadratic"])
def test_single_oscillator_is_recovered_exactly(background):
    f = np.linspace(5e3, 45e3, 161)
    (p,) = find_resonances(f, oscillator(f), background=background)
    assert p.ok and p.frequency.value == pytest.approx(23e3, rel=1e-8)
    assert p.quality.value == pytest.approx(6.0, rel=1e-7)
    assert p.width.value == pytest.approx(23e3 / 6.0, rel=1e-7)
    assert p.r2 > 1 - 1e-12 and p.frequency.unit == "Hz" and p.quality.unit == "1"


def test_magnitude_model_recovers_the_oscillator_within_its_uncertainty():
    """|R / D + B| with R real is the magnitude model; on noiseless magnitudes Levenberg-Marquardt
    crawls (no phase, a vanishing residual), so the data carry a little noise, as real ones do."""
    f = np.linspace(5e3, 45e3, 161)
    y = oscillator(f, complex_=False) + 1e-3 * np.random.default_rng(4).standard_normal(len(f))
    (p,) = find_resonances(f, y)
    assert p.ok and p.frequency.uncertainty < 5e-4 * 23e3  # 1e-4 noise on a peak of height 13
    assert abs(p.frequency.value - 23e3) < 3 * p.frequency.uncertainty
    assert abs(p.quality.value - 6.0) < 3 * p.quality.uncertainty


def test_peak_frequency_is_the_maximum_of_the_fitted_curve():
    f = np.linspace(5e3, 45e3, 401)
    y = np.abs(single_mode(f, 23e3, 3.0, 1.0, (), True))
    (p,) = find_resonances(f, y, background="none")
    assert p.peak_frequency == pytest.approx(23e3 * math.sqrt(1 - 1 / (2 * 3.0**2)), rel=1e-4)  # grid of 4001
    assert p.height.value == pytest.approx(y.max(), rel=1e-3)


def test_frequency_uncertainty_covers_the_truth():
    """200 noisy sparse sweeps of one oscillator: the 95 % t-intervals must cover ~95 %."""
    f = np.arange(10e3, 40e3, 300.0)
    clean = oscillator(f)
    hits_f = hits_q = 0
    for seed in range(200):
        rng = np.random.default_rng(seed)
        y = clean + 0.05 * (rng.standard_normal(len(f)) + 1j * rng.standard_normal(len(f)))
        p = fit_peak(f, y, int(np.argmax(np.abs(y))), sigma=np.full(len(f), 0.05))
        lo, hi = p.interval()
        hits_f += lo <= 23e3 <= hi
        hits_q += abs(p.quality.value - 6.0) <= 1.96 * p.quality.uncertainty
    assert 0.90 * 200 <= hits_f <= 0.99 * 200  # binomial sd of 95 % of 200: 1.5 %
    assert 0.90 * 200 <= hits_q <= 0.99 * 200


def test_stepped_sine_sweep_finds_the_three_modes_of_the_column():
    """The paper's protocol end to end: 300 Hz steps, 100 periods each, the last 60 analysed."""
    q, amp = 6.0, 5e-9
    freqs = np.arange(3e3, 45e3 + 1, 300.0)
    points = [stepped_point(layer_series(f, amp, q, [0.2 * L, 0.4 * L], noise=2e-11, drift=2e-9, seed=i), 0, 1, f,
                            amp, L, periods=60) for i, f in enumerate(freqs[::-1])]  # any order
    f, z, dz = sweep_curve(points)
    assert np.array_equal(f, freqs) and points[0].magnitude.unit == "1"
    peaks = find_resonances(f, z, sigma=dz)
    names = name_quarter_wave_modes(peaks)
    assert names.names == ("lambda/4", "3 lambda/4", "5 lambda/4")
    exact = name_quarter_wave_modes(find_resonances(freqs, -pair_response(freqs, 0.2 * L, 0.4 * L, q)))
    for p, e, truth in zip(names.peaks, exact.peaks, TRUE_F):
        assert p.frequency.value == pytest.approx(e.frequency.value, abs=4 * p.frequency.uncertainty)
        assert p.frequency.value == pytest.approx(truth, rel=2e-3)  # single-mode fit of overlapping modes
        assert p.quality.value == pytest.approx(q, rel=0.05)
    assert names.max_ratio_error < 5e-3 and names.fundamental == pytest.approx(TRUE_F[0], rel=2e-3)


def test_magnitude_only_sweep_is_usable():
    freqs = np.arange(3e3, 45e3 + 1, 300.0)
    y = np.abs(pair_response(freqs, 0.2 * L, 0.4 * L, 10.0))
    names = name_quarter_wave_modes(find_resonances(freqs, y))
    for p, truth in zip(names.peaks, TRUE_F):
        assert p.ok and p.frequency.value == pytest.approx(truth, rel=1e-4)


def test_edge_and_failed_fits_are_flagged():
    f = np.linspace(10e3, 23.5e3, 60)  # the range ends just past the maximum of a broad peak
    y = oscillator(f, q=3.0)
    (p,) = [fit_peak(f, y, int(np.argmax(np.abs(y))))]
    assert p.status == "edge" and "end of the range" in p.note
    full = np.linspace(10e3, 40e3, 121)  # the same through a band that cuts the peak
    (b,) = find_resonances(full, oscillator(full, q=3.0), band=(10e3, 23.5e3))
    assert b.status == "edge" and full[b.index] == pytest.approx(f[p.index], abs=130.0)
    rng = np.random.default_rng(1)
    flat = 1.0 + 0.01 * rng.standard_normal(40)  # no resonance: a noise bump
    bump = fit_peak(np.linspace(1e3, 2e3, 40), flat, int(np.argmax(flat)))
    assert not bump.ok  # flat everywhere above half its height: edge (or failed), never "ok"


def test_no_peak_is_a_clear_error():
    f = np.linspace(1e3, 1e4, 100)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="no peak found in response"):
        find_resonances(f, 1.0 + 1e-3 * rng.standard_normal(100), snr=50.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        locate_peaks(f[::-1], np.ones(100))
    with pytest.raises(ValueError, match="background = 'cubic'"):
        fit_peak(f, oscillator(f, f0=5e3), 40, background="cubic")
    with pytest.raises(ValueError, match="index = 100 is outside"):
        fit_peak(f, oscillator(f, f0=5e3), 100)
    with pytest.raises(ValueError, match="no usable peak"):
        name_quarter_wave_modes([])


def test_a_missing_mode_shows_in_the_ratio_error():
    """A pair on the 3 lambda/4 node (x = 2L/3) misses that mode: naming by order then fails visibly."""
    freqs = np.arange(3e3, 60e3 + 1, 300.0)
    y = pair_response(freqs, 2 / 3 * L - 2e-4, 2 / 3 * L + 2e-4, 10.0)
    names = name_quarter_wave_modes(find_resonances(freqs, y))
    assert names.ratios[1] == pytest.approx(5.0, rel=0.01)  # the "3 lambda/4" slot holds 5 lambda/4
    assert names.max_ratio_error > 0.5
