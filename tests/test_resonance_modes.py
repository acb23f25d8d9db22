"""The ideal column (boundary conditions, nodes, resonances) and mode identification from many thin layers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from column_helpers import L, TRUE_F, layer_series
from scipy.integrate import quad

from demxval.metrics.modes import identify_mode, layer_pairs, strain_profile
from demxval.metrics.theory.column import (
    column_strain, mode_frequency, mode_name, mode_profile, mode_wavenumber, pair_strain,
)

C = 360.0
CENTRES = (np.arange(60) + 0.5) * 2e-4  # 60 slabs of 0.2 mm over 12 mm


def test_column_satisfies_its_boundary_conditions_and_resonates_at_odd_quarter_waves():
    f = 16e3
    assert column_strain(0.0, f, C, L) == 0.0  # servo wall: no dynamic stress, a strain node
    # u(L) = U: the strain integrates to u(L) - u(0) with u(0) = U / cos(kL)
    k = 2 * math.pi * f / C
    integral = quad(lambda x: column_strain(x, f, C, L).real / L, 0, L)[0]
    assert integral == pytest.approx(1.0 - 1.0 / math.cos(k * L), rel=1e-10)
    for n in (1, 2, 3):
        fn = mode_frequency(n, C, L)
        assert fn == pytest.approx(TRUE_F[n - 1], rel=1e-14)
        assert abs(column_strain(L, fn * (1 + 1e-6), C, L)) > 1e5  # diverges at kL = (2n - 1) pi / 2
    assert mode_name(2) == "3 lambda/4" and mode_name(4) == "7 lambda/4"
    with pytest.raises(ValueError, match="mode number n must be >= 1"):
        mode_wavenumber(0, L)


def test_damped_column_peaks_are_finite_with_the_right_width():
    q = 20.0
    f = np.linspace(0.9, 1.1, 4001) * TRUE_F[1]
    r = np.abs(column_strain(L, f, C, L, quality=q))
    above = f[r >= r.max() / math.sqrt(2)]
    assert (above[-1] - above[0]) / TRUE_F[1] == pytest.approx(1 / q, rel=0.02)


def test_mode_profiles_have_their_nodes_where_derived():
    x = np.linspace(0, L, 100001)
    s2, s3 = mode_profile(2, x, x, L), mode_profile(3, x, x, L)
    nodes2 = x[np.nonzero(np.diff(np.sign(s2[1:])))[0] + 1]
    nodes3 = x[np.nonzero(np.diff(np.sign(s3[1:])))[0] + 1]
    assert nodes2 / L == pytest.approx([2 / 3], abs=2e-5)  # the paper's "node at 0.66 l_y"
    assert nodes3 / L == pytest.approx([0.4, 0.8], abs=2e-5)
    assert s2[0] == 0 and abs(s2[-1]) == pytest.approx(1.0)  # node at the servo wall, antinode at the drive


def test_pair_profiles_are_the_mean_over_the_pair():
    x1, x2 = 0.3 * L, 0.3 * L + 0.214 * L
    mean = quad(lambda x: math.sin(mode_wavenumber(2, L) * x), x1, x2)[0] / (x2 - x1)
    assert mode_profile(2, x1, x2, L) == pytest.approx(mean, rel=1e-12)
    exact = quad(lambda x: column_strain(x, 20e3, C, L).real, x1, x2)[0] / (x2 - x1)
    assert pair_strain(x1, x2, 20e3, C, L).real == pytest.approx(exact, rel=1e-10)


def test_layer_pairs_neighbours_and_fixed_separation():
    pairs = layer_pairs(CENTRES[::-1])  # any order
    assert len(pairs) == 59 and np.all(CENTRES[::-1][pairs[:, 1]] > CENTRES[::-1][pairs[:, 0]])
    far = layer_pairs(CENTRES, 0.214 * L)
    gaps = CENTRES[far[:, 1]] - CENTRES[far[:, 0]]
    assert np.all(np.abs(gaps - 0.214 * L) <= 1e-4) and len(far) == 60 - 13
    with pytest.raises(ValueError, match="no pair of layers is separation"):
        layer_pairs(CENTRES, 2 * L)


@pytest.mark.parametrize("n, separation", [(1, None), (2, None), (3, None), (2, 0.214 * L), (3, 0.214 * L)])
def test_modes_are_named_from_a_noisy_profile(n, separation):
    """60 slabs, the modal column (Q = 8) driven at its mode n; position noise of 5e-9 m per sample
    leaves neighbouring pairs a lock-in amplitude only ~3.5 times its uncertainty."""
    f = TRUE_F[n - 1]
    s = layer_series(f, 5e-9, 8.0, CENTRES, periods=100, noise=5e-9, drift=1e-9, seed=n)
    prof = strain_profile(s, f, servo=0.0, driven=L, periods=60, separation=separation)
    ident = prof.identify()
    assert ident.mode == mode_name(n)
    # the damped column's profile is not exactly sin(k_n x) (a phase along the height, the other
    # modes' tails): R^2 ~ 0.77-0.96 here; the runner-up stays below ~0.1
    assert ident.r2[ident.mode] > 0.7 and ident.margin > 0.5
    if separation is None:
        assert len(prof.x_mid) == 59 and prof.lock.amplitude.shape == (59,)


def test_amplitudes_alone_still_name_the_mode_but_fit_worse():
    """Without the phase a node is only a dip, which noise fills (amplitudes are biased up)."""
    f = TRUE_F[1]
    prof = strain_profile(layer_series(f, 5e-9, 8.0, CENTRES, noise=5e-9, seed=2), f, servo=0.0, driven=L,
                          periods=60)
    with_phase, without = prof.identify(), prof.identify(use_phase=False)
    assert without.mode == with_phase.mode == "3 lambda/4"
    assert without.r2["3 lambda/4"] < with_phase.r2["3 lambda/4"] - 0.1  # 0.62 against 0.86 here


def test_orientation_does_not_matter():
    f = TRUE_F[1]
    up = strain_profile(layer_series(f, 5e-9, 8.0, CENTRES), f, servo=0.0, driven=L, periods=60)
    down = strain_profile(layer_series(f, 5e-9, 8.0, CENTRES, flip=True), f, servo=L, driven=0.0, periods=60)
    assert np.allclose(up.x_mid, down.x_mid, atol=1e-12)  # both ordered from the servo wall
    assert np.allclose(up.complex, down.complex, rtol=1e-6)
    assert down.identify().mode == "3 lambda/4"


def test_identification_reports_how_decisive_it_is():
    """Pure noise: some mode 'wins', but with a poor R^2 and a small margin: the reader can tell."""
    rng = np.random.default_rng(5)
    x1, x2 = CENTRES[:-1], CENTRES[1:]
    z = rng.standard_normal(59) + 1j * rng.standard_normal(59)
    ident = identify_mode(x1, x2, z, L)
    assert ident.r2[ident.mode] < 0.2 and ident.margin < 0.2
    with pytest.raises(ValueError, match="needs >= 3 pairs"):
        identify_mode(x1[:2], x2[:2], z[:2], L)
    with pytest.raises(ValueError, match=">= 2 modes"):
        identify_mode(x1, x2, z, L, modes=(2,))
    with pytest.raises(ValueError, match="must differ"):
        strain_profile(layer_series(1e4, 1e-9, 8.0, CENTRES[:5], periods=10), 1e4, servo=L, driven=L)
