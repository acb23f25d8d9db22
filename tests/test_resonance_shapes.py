"""Peaks named by their operating shape: the MAC, the column's mode shapes under the probe's boundaries,
naming on synthetic shapes with known answers (one where the 1 : 3 : 5 comb names wrong), harmonics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from column_helpers import L, TRUE_F, chirp_layers

from demxval.metrics.modes import (MAC_NAMED, LayerResponse, column_shape, drive_exponent, harmonic_of,
                                   layer_response, mac, match_shape)
from demxval.metrics.peaks import find_resonances
from demxval.metrics.probe import name_peaks

X = (np.arange(11) + 0.5) * L / 11  # the shape layers' centres: 11 equal layers wall to wall


def test_mac_is_one_for_the_same_shape_up_to_a_complex_factor_and_zero_for_orthogonal_ones():
    a = column_shape(2, X, L)
    assert mac(a, (0.3 - 2j) * a) == pytest.approx(1.0, abs=1e-12)
    assert mac([1, 0], [0, 1]) == 0.0
    assert mac([1, 1j], [1, -1j]) == pytest.approx(0.0, abs=1e-15)  # a^H b = 1 - 1 = 0
    with pytest.raises(ValueError, match="different lengths"):
        mac([1, 2], [1, 2, 3])
    with pytest.raises(ValueError, match="non-zero"):
        mac([0, 0], [1, 2])


def test_the_ideal_quarter_wave_shapes_on_equal_layers_are_orthogonal():
    """Sampled at the centres of K equal layers, cos(k_n x) are DCT-IV basis vectors: MAC exactly 0."""
    for k in (6, 11, 12):
        x = (np.arange(k) + 0.5) * L / k
        for n, m in ((1, 2), (1, 3), (2, 3)):
            assert mac(column_shape(n, x, L), column_shape(m, x, L)) == pytest.approx(0.0, abs=1e-24)


def test_the_servo_dashpot_shape_satisfies_its_boundary_condition():
    """u = cos(kx) + i r sin(kx): M u_x(0) = i w Z u(0) with r = Z / (rho c); node of the resonant part at L."""
    rho, c, z = 1500.0, 300.0, 5e4
    n = 2
    k = (2 * n - 1) * math.pi / (2 * L)
    w, r = k * c, z / (rho * c)
    h = 1e-9
    ux0 = (column_shape(n, [h], L, r)[0] - column_shape(n, [-h], L, r)[0]) / (2 * h)
    assert rho * c * c * ux0 == pytest.approx(1j * w * z * column_shape(n, [0.0], L, r)[0], rel=1e-6)
    assert abs(column_shape(n, [L], L, 0.0)[0]) < 1e-15
    # the MAC with the ideal shape falls by about r^2 (here r = 0.11)
    assert 1.0 - mac(column_shape(n, X, L, r), column_shape(n, X, L)) == pytest.approx(r * r, rel=0.1)


def test_match_names_above_the_threshold_and_reports_the_margin():
    rng = np.random.default_rng(3)
    noisy = column_shape(2, X, L) + 0.05 * (rng.standard_normal(11) + 1j * rng.standard_normal(11))
    m = match_shape(noisy, X, L)
    assert m.named == "3 lambda/4" and m.best_mac > 0.98 and m.margin > 0.9 and m.label() == "3 lambda/4"
    mixed = column_shape(2, X, L) + 0.8 * column_shape(3, X, L)  # two modes overlapping: neither shape
    m = match_shape(mixed, X, L)
    assert m.named is None and m.best == "3 lambda/4" and m.mac["3 lambda/4"] == pytest.approx(1 / 1.64, rel=1e-9)
    assert m.label() == "unnamed: best 3 lambda/4" and m.runner_up == "5 lambda/4"
    with pytest.raises(ValueError, match=">= 3 layers"):
        match_shape([1, 2], [0.0, 1e-3], L)


def test_the_modal_column_under_the_chirp_names_its_three_modes_by_shape():
    """The chirp record of the damped modal column (tests/column_helpers.py, modes at 7.5, 22.5, 37.5 kHz):
    the shape layers' transfer functions at each pair peak trace that mode's shape, MAC >= 0.9."""
    t, d, series = chirp_layers(q=20.0)
    resp = layer_response(series, d, servo=0.0, driven=L)
    assert resp.h.shape == (len(resp.frequency), 11) and resp.x == pytest.approx(X, abs=1e-5)
    pair = resp.h[:, 4] - resp.h[:, 2]  # a pair's displacement difference (strain up to a factor)
    peaks = find_resonances(resp.frequency, pair, band=(3e3, 60e3))
    named, modes, comb, _ = name_peaks(peaks, resp)
    assert set(modes) == {"lambda/4", "3 lambda/4", "5 lambda/4"}
    for n, f in enumerate(TRUE_F, start=1):
        p = modes[{1: "lambda/4", 2: "3 lambda/4", 3: "5 lambda/4"}[n]]
        assert p.peak.frequency.value == pytest.approx(f, rel=5e-3)
        assert p.match.best_mac >= MAC_NAMED and p.match.margin > 0.8
        assert p.filtered.frequency.value == pytest.approx(f, rel=5e-3)  # the modal filter's own fit
    assert comb is not None and all(n.comb in (None, n.name) for n in named if n.peak.ok)


def _resonance(f, f0, q, amp):
    r = f / f0
    return amp / (1 - r * r + 1j * r / q)


def test_the_shape_names_right_where_the_comb_names_wrong():
    """Modes off the 1 : 3 : 5 comb (lambda/4 at 8, 3 lambda/4 at 20, 5 lambda/4 at 30 kHz: an impedance
    boundary and dispersion do that) and a strong rattler-like resonance at 6.4 kHz moving one layer:
    the comb (6.4 x 1 : 3 : 5 = 6.4, 19.2, 32 within 12 %) calls 6.4 kHz lambda/4; the shapes call it
    unnamed and 8 kHz lambda/4."""
    f = np.linspace(3e3, 40e3, 1481)
    local = np.zeros(11)
    local[5] = 1.0
    parts = [(8e3, 10.0, 0.6, column_shape(1, X, L)), (20e3, 20.0, 1.0, column_shape(2, X, L)),
             (30e3, 20.0, 0.8, column_shape(3, X, L)), (6.4e3, 40.0, 0.6, local)]
    h = sum(_resonance(f, f0, q, a)[:, None] * s[None, :] for f0, q, a, s in parts)
    resp = LayerResponse(f, h, X, L, np.full(11, 80))
    curve = sum(_resonance(f, f0, q, a) for f0, q, a, _ in parts)  # every peak seen by the "pair"
    peaks = find_resonances(f, curve)
    named, modes, comb, _ = name_peaks(peaks, resp)
    by_f = {round(n.peak.frequency.value / 1e2) / 10: n for n in named}
    assert by_f[6.4].comb == "lambda/4" and by_f[6.4].name is None  # the comb names it; its shape does not
    assert by_f[8.0].name == "lambda/4" and by_f[8.0].comb != "lambda/4"
    assert modes["3 lambda/4"].peak.frequency.value == pytest.approx(20e3, rel=1e-3)
    assert modes["5 lambda/4"].peak.frequency.value == pytest.approx(30e3, rel=1e-3)


def test_a_peak_at_twice_a_stronger_one_is_a_harmonic_candidate():
    f, h = [19.5e3, 26.2e3, 52.4e3, 39.2e3], [10.0, 4.0, 1.0, 0.5]
    assert harmonic_of(f, h, 2) == (1, 2)  # 52.4 = 2 x 26.2
    assert harmonic_of(f, h, 3) == (0, 2)  # 39.2 ~ 2 x 19.5 (0.5 %)
    assert harmonic_of(f, h, 1) is None and harmonic_of(f, h, 0) is None  # the stronger ones are not
    assert harmonic_of([20e3, 40e3], [1.0, 2.0], 1) is None  # stronger than its "fundamental": not one


def test_an_unnamed_peak_at_twice_a_named_one_is_labelled_a_harmonic():
    f = np.linspace(3e3, 50e3, 1881)
    odd = np.cos(np.arange(11) * 2.1) * np.linspace(1, 0.2, 11)  # no column shape (MAC < 0.5 with each)
    parts = [(20e3, 20.0, 1.0, column_shape(2, X, L)), (40e3, 40.0, 0.3, odd)]
    h = sum(_resonance(f, f0, q, a)[:, None] * s[None, :] for f0, q, a, s in parts)
    peaks = find_resonances(f, sum(_resonance(f, f0, q, a) for f0, q, a, _ in parts))
    named, modes, _, _ = name_peaks(peaks, LayerResponse(f, h, X, L, np.full(11, 80)))
    second = next(n for n in named if abs(n.peak.frequency.value - 40e3) < 200)
    assert second.name is None and second.harmonic is not None and second.label(peaks) == "harmonic 2x (20 kHz)"
    assert list(modes) == ["3 lambda/4"]


def test_a_harmonic_grows_with_the_drive_and_a_mode_does_not():
    assert drive_exponent(2.0, 2.0, 3.0) == pytest.approx(0.0)
    assert drive_exponent(1.0, 3.0, 3.0) == pytest.approx(1.0)  # |H1| of a 2nd harmonic ~ drive
    with pytest.raises(ValueError, match="drive ratio"):
        drive_exponent(1.0, 2.0, 1.0)


def test_a_stepped_sine_at_a_mode_traces_its_shape_on_the_shape_layers():
    """The modal column driven at 22.5 kHz (3 lambda/4, Q = 8) with layer noise: the lock-in of each
    layer's displacement names 3 lambda/4; driven at 37.5 kHz, 5 lambda/4 (MAC 0.93 there: at Q = 8 the
    column's forced motion with the wall and the neighbouring modes' tails are a tenth of the shape)."""
    from column_helpers import layer_series

    from demxval.metrics.modes import displacement_profile

    for n, name in ((2, "3 lambda/4"), (3, "5 lambda/4")):
        s = layer_series(TRUE_F[n - 1], 1e-9, 8.0, X, periods=40, noise=2e-11, seed=n)
        x, lock = displacement_profile(s, TRUE_F[n - 1], servo=0.0, driven=L, periods=30)
        m = match_shape(lock.complex, x, L)
        assert m.named == name and m.margin > 0.8, m


def test_fixed_fixed_shapes_name_a_held_column_and_not_a_servoed_one():
    """With the servo wall held the column's modes are sin(n pi x / L) (L = n lambda / 2): a held run's shape
    is named by them, and the same shape is not a quarter-wave mode of the servo-end column."""
    import numpy as np

    from demxval.metrics.modes import FIXED_NAMES, fixed_shape, match_shape

    height = 0.01
    x = (np.arange(6) + 0.5) / 6 * height
    for n, name in enumerate(FIXED_NAMES, start=1):
        m = match_shape(fixed_shape(n, x, height) * (0.3 - 0.7j), x, height, held=True)
        assert m.named == name and m.best_mac > 0.999
    free = match_shape(fixed_shape(2, x, height), x, height)
    assert free.named is None  # the "lambda" shape (node mid-height) is no quarter-wave mode
