"""The paper's lock-in on synthetic records: eq. 8, the one-period detrend, the sine fit and its uncertainty."""

from __future__ import annotations

import math

import numpy as np
import pytest
from column_helpers import DT, EVERY, L, layer_series, pair_response

from demxval.adapters.results import LayerSeries
from demxval.metrics.lockin import (
    analysis_window, detrend_gain, layer_strain, local_strain, lock_in, moving_average, moving_average_weights,
    response,
)

H = EVERY * DT  # 1.6 us between samples


@pytest.mark.parametrize("p", [4.0, 10.0, 27.173913, 50.0, 51.0, 50.37])
def test_moving_average_weights_are_one_period(p):
    w = moving_average_weights(p)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    assert np.allclose(w, w[::-1])  # centred: a linear drift passes unchanged
    # the exact mean over one period of the piecewise-linear interpolant: a ramp sampled anywhere
    x = 0.37 + np.arange(len(w)) * 0.1
    assert np.sum(w * x) == pytest.approx(x[len(w) // 2], rel=1e-14)
    assert len(w) == 2 * int(p // 2) + 3


def test_even_integer_period_annihilates_the_drive_and_the_gain_matches_the_filter():
    assert detrend_gain(50.0) == pytest.approx(0.0, abs=1e-15)  # trapezoid rule over a full period
    for p in (27.173913, 10.3, 4.5):  # non-integer: what survives is G, applied to a pure sine
        t = np.arange(4000)
        x = np.sin(2 * math.pi * t / p + 0.3)
        ma = moving_average(x, p)
        ok = np.isfinite(ma)
        assert np.max(np.abs(ma[ok] - detrend_gain(p) * x[ok])) < 1e-12
    assert abs(detrend_gain(27.173913)) < 1e-4 and abs(detrend_gain(10.3)) < 1e-3


def test_moving_average_removes_a_linear_drift_exactly_and_works_on_columns():
    t = np.arange(3000) * H
    drift = np.column_stack([1.0 + 2e-3 * t / t[-1], -5e-6 + 1e-7 * t / t[-1]])
    ma = moving_average(drift, 27.17)
    ok = np.isfinite(ma[:, 0])
    assert np.max(np.abs((drift - ma)[ok])) < 1e-14
    assert (~ok).sum() == 2 * (int(27.17 // 2) + 1)  # half a period (plus one) undefined at each end


def test_lock_in_recovers_amplitude_and_phase_under_drift_at_a_fractional_period():
    f, t0, amp, phi = 23e3, 3.2e-4, 3e-6, 2.4  # 27.17 samples per period
    t = t0 + np.arange(int(100 * 1 / (f * H))) * H
    tau = t - t0
    eps = amp * np.sin(2 * math.pi * f * tau + phi) + 4e-6 * tau / tau[-1] - 3e-6 * (tau / tau[-1]) ** 2
    lk = lock_in(t, eps, f, periods=60, t0=t0)
    assert lk.amplitude == pytest.approx(amp, rel=1e-8)
    assert lk.phase == pytest.approx(phi, abs=1e-8)
    assert lk.periods == pytest.approx(60, abs=0.5 / lk.samples_per_period)
    assert lk.stop < t[-1] - 0.4 / f  # ends half a period before the record: the centred average's margin
    plain = lock_in(t, eps, f, periods=60, t0=t0, detrend=False)
    assert abs(plain.amplitude - amp) > 1e3 * abs(lk.amplitude - amp)  # without the detrend the drift leaks in


def test_lock_in_uncertainty_covers_the_truth_at_the_stated_rate():
    """400 noisy records fitted at once: the 1.96 sigma intervals must cover ~95 % of them."""
    f, amp, phi, sd = 31.7e3, 2e-6, -1.1, 2e-7  # 19.7 samples per period, SNR per sample 10
    n_seeds = 400
    t = np.arange(int(100 / (f * H))) * H
    rng = np.random.default_rng(12)
    eps = amp * np.sin(2 * math.pi * f * t + phi)[:, None] + sd * rng.standard_normal((len(t), n_seeds))
    lk = lock_in(t, eps, f, periods=60)
    cover_a = np.mean(np.abs(lk.amplitude - amp) <= 1.96 * lk.d_amplitude)
    cover_p = np.mean(np.abs(lk.phase - phi) <= 1.96 * lk.d_phase)
    # binomial: 95 % of 400 has a standard deviation of 1.1 %; 0.92-0.98 is ~2.7 of them
    assert 0.92 <= cover_a <= 0.98 and 0.92 <= cover_p <= 0.98
    assert np.std(lk.amplitude) == pytest.approx(np.mean(lk.d_amplitude), rel=0.1)
    expect = sd * math.sqrt(2.0 / lk.samples)  # white noise: var(a) = 2 s^2 / n
    assert np.mean(lk.d_amplitude) == pytest.approx(expect, rel=0.05)


def test_local_strain_is_eq_8_over_the_window():
    t = np.arange(1000) * H
    lower = 2.4e-3 + 1e-9 * np.sin(t * 1e5)
    upper = 4.8e-3 + 3e-9 * np.sin(t * 1e5)
    win = slice(200, 800)
    ls = local_strain(lower, upper, win)
    dl = upper - lower
    assert ls.gap == pytest.approx(dl[win].mean(), rel=1e-15)
    assert np.allclose(ls.strain, (dl - dl[win].mean()) / dl[win].mean(), rtol=0, atol=1e-18)
    with pytest.raises(ValueError, match="upper layer must lie above"):
        local_strain(upper, lower)


def test_layer_strain_orders_layers_by_height_and_names_bad_indices():
    s = layer_series(20e3, 1e-8, 6.0, [0.2 * L, 0.4 * L], periods=10)
    a, b = layer_strain(s, 0, 1), layer_strain(s, 1, 0)
    assert np.array_equal(a.strain, b.strain) and a.gap > 0
    with pytest.raises(ValueError, match="upper = 2 is not a layer index"):
        layer_strain(s, 0, 2)
    with pytest.raises(ValueError, match="same layer"):
        layer_strain(s, 1, 1)


def test_stepped_point_response_matches_the_column():
    """eps_local / eps_drive and its phase of the modal column at the paper's pair (0.2 and 0.4 l_y)."""
    f, amp, q = 21e3, 5e-9, 6.0
    s = layer_series(f, amp, q, [0.2 * L, 0.4 * L], periods=100, noise=2e-12, drift=3e-9, seed=3)
    win = analysis_window(s.time, f, periods=60)
    eps = layer_strain(s, 0, 1, win)
    lk = lock_in(s.time, eps.strain, f, periods=60)
    r = response(lk, amp, L)
    exact = -pair_response(f, 0.2 * L, 0.4 * L, q)[0] * (0.2 * L) / eps.gap  # u_L = -d; eq. 8 divides by <dl>
    assert r.value == pytest.approx(abs(exact), rel=1e-3)
    assert abs(r.value - abs(exact)) <= 4 * r.uncertainty
    assert np.angle(lk.complex / exact) == pytest.approx(0.0, abs=4 * lk.d_phase + 1e-4)
    assert r.unit == "1" and "eps_drive" in r.note


def test_bad_input_names_the_argument():
    t = np.arange(500) * H
    x = np.sin(2 * math.pi * 50e3 * t)
    with pytest.raises(ValueError, match="too few samples per period at frequency"):
        lock_in(t, x, 200e3)  # 3.1 samples per period
    with pytest.raises(ValueError, match="periods = 60 is longer than the record"):
        lock_in(t, x, 50e3, periods=60)  # the record holds 40 periods
    with pytest.raises(ValueError, match="uniformly sampled"):
        lock_in(np.r_[t[:10], t[10:] + 1e-7], x, 50e3)
    with pytest.raises(ValueError, match="frequency must be > 0"):
        lock_in(t, x, -1.0)
    with pytest.raises(ValueError, match="signal has 499 samples"):
        lock_in(t, x[:-1], 50e3)
    with pytest.raises(ValueError, match="drive amplitude must be > 0"):
        response(lock_in(t, x, 50e3, periods=20), 0.0, L)
    series = LayerSeries(1, np.arange(3), np.arange(3) * H, np.zeros((1, 2)), np.ones(1), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="lower = 1 is not a layer index"):
        layer_strain(series, 1, 0)
